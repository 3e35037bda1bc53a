"""A pipeline's stages one after another against side by side (issue 15,
docs/performance.md, 'Stages side by side').

    .venv/bin/python benchmarks/bench_stages.py [--file experiments/paper.yaml] [--scale 0.1]
        [--families 2] [--workers 2] [--repeats 1] [--modes sequential concurrent]
        [--baseline REV] [--keep DIR]

Runs ``families run FILE --executor process --workers W --stages MODE`` for
MODE = sequential and concurrent, each from a fresh SQLite database, the two
alternating (the first repeat starts with sequential, the next with
concurrent, ...), and prints per run the wall seconds of the whole command
and the CPU seconds of its work units.  ``--baseline REV`` adds the
concurrent stages of another commit (a temporary git worktree; its own
code runs the same reduced file), to measure a change of the scheduler;
``--modes`` picks the modes of this checkout.  ``experiments/paper.yaml`` is
reduced as in ``bench_paper.py`` (every ensemble's trials times
``--scale``, the spring network on ``--families`` parents, the mu_min
stage's packings times ``--scale``; no figures); other files run as they
are.

Then it checks that every run stored the results of the first: every row of
packings, mu_min, observables, fits, volumes, branches and branch points,
keyed by what identifies it (experiment name, unit key, trial; a packing
referred to by such a key, not by its row id, which depends on the order in
which concurrent stages commit; unit keys and observable parameters that
name row ids, a spring-network unit's parent and a stability unit's range,
translated the same way), equal field by field, bytes for arrays.
Timings (seconds columns, observables of time) are left out of the check.
Exit code 1 when anything differs.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import re
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_paper import reduced_paper  # noqa: E402

MODES = ("sequential", "concurrent")


def _timing(name: str) -> bool:
    return "second" in name or "time" in name


# unit keys that name packings by row id: a spring-network unit's parent, a stability unit's range
_ID_IN_KEY = re.compile(r"(parent|packings)=(\d+)(\.\.(\d+))?")


def _by_packing(key: str, pk: dict) -> str:
    """``key`` with the row ids it names replaced by those packings' own keys."""
    def sub(m):
        ids = [int(m.group(2))] + ([int(m.group(4))] if m.group(4) else [])
        return f"{m.group(1)}=" + "..".join(repr(pk.get(i)) for i in ids)
    return _ID_IN_KEY.sub(sub, key)


def canonical(path: Path) -> dict[str, dict]:
    """The stored results of a run, keyed independently of row ids."""
    c = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    exp = dict(c.execute("select id, name from experiments"))
    raw = {i: (e, k) for i, e, k in c.execute("select id, experiment_id, key from work_units")}
    out: dict[str, dict] = {t: {} for t in ("packings", "mu_min", "observables", "fits", "volumes", "branches",
                                            "branch_points")}
    # packings of units whose keys name no row id first (the ensembles), then the
    # keys that name their ids (a spring-network unit's parent=ID) in those terms
    pk = {}
    cols = [r[1] for r in c.execute("pragma table_info(packings)")]
    rows = [dict(zip(cols, row)) for row in c.execute("select * from packings")]
    unit: dict[int, tuple] = {}

    def unit_key(uid):
        if uid not in unit:
            e, k = raw[uid]
            unit[uid] = (exp[e], _by_packing(k, pk))
        return unit[uid]

    for named in (False, True):
        for r in rows:
            if r["unit_id"] is None or bool(_ID_IN_KEY.search(raw[r["unit_id"]][1])) != named:
                continue
            key = unit_key(r["unit_id"]) + (r["trial"],)
            pk[r["id"]] = key
            out["packings"][key] = tuple(v for k, v in r.items() if k not in ("id", "experiment_id", "unit_id"))
    for r in rows:
        if r["unit_id"] is None:
            key = (exp[r["experiment_id"]], r["trial"])
            pk[r["id"]] = key
            out["packings"][key] = tuple(v for k, v in r.items() if k not in ("id", "experiment_id", "unit_id"))
    for uid in raw:
        unit_key(uid)
    for e, u, p, est, params, value, status, residual, forces in c.execute(
            "select experiment_id, unit_id, packing_id, estimator, params, value, status, residual, forces from mu_min"):
        # keyed by the packing, not the unit: a stability unit's key names the row ids of its packings
        out["mu_min"][(exp[e], pk.get(p), est, params)] = (value, status, residual, forces)
    for e, name, params, value, error, count in c.execute(
            "select experiment_id, observable, parameters, value, error, count from observables"):
        if not _timing(name):
            p = json.loads(params)
            if "parent" in p:                 # a spring-network parent, by its packing's row id
                p["parent"] = pk.get(p["parent"])
            out["observables"][(exp[e], name, json.dumps(p, sort_keys=True))] = (value, error, count)
    for e, model, mp, n, fitted, errors, ll, chi2, dof, info in c.execute(
            "select experiment_id, model, model_params, n, fitted, errors, log_likelihood, chi2, dof, info from fits"):
        out["fits"][(exp[e], model, mp, n)] = (fitted, errors, ll, chi2, dof, info)
    for e, m, mu, measure, volume, nb in c.execute(
            "select experiment_id, m, mu, measure, volume, n_branches from volumes"):
        out["volumes"][(exp[e], m, mu, measure)] = (volume, nb)
    branch, same = {}, collections.Counter()
    cols = [r[1] for r in c.execute("pragma table_info(branches)")]
    for row in c.execute("select * from branches"):
        r = dict(zip(cols, row))
        info = {k: v for k, v in json.loads(r["info"] or "{}").items() if not _timing(k)}
        key = (exp[r["experiment_id"]], unit.get(r["unit_id"]), pk.get(r["parent_packing_id"]), r["m"],
               r["broken"], r["measure"])
        same[key] += 1                        # several branches may share the rest: their rank in row order
        key = key + (same[key] - 1,)
        branch[r["id"]] = key
        out["branches"][key] = (r["solver"], r["n_points"], r["end_reason"], r["genuine"],
                                json.dumps(info, sort_keys=True))
    for b, p, index, lambdas, arclength, mu_min, weight in c.execute(
            'select branch_id, packing_id, "index", lambdas, arclength, mu_min, weight from branch_points'):
        out["branch_points"][(branch[b], index)] = (pk.get(p), lambdas, arclength, mu_min, weight)
    c.close()
    return out


def differences(a: dict, b: dict) -> dict[str, int]:
    """Per table, the number of keys missing on either side or whose values differ."""
    return {t: len(set(a[t]) ^ set(b[t])) + sum(a[t][k] != b[t][k] for k in set(a[t]) & set(b[t])) for t in a}


def cpu_seconds(path: Path) -> float:
    c = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    (cpu,), = c.execute("select coalesce(sum(cpu_seconds), 0) from work_units")
    c.close()
    return float(cpu)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--file", default=str(ROOT / "experiments" / "paper.yaml"))
    ap.add_argument("--scale", type=float, default=0.1, help="experiments/paper.yaml only: trials times this")
    ap.add_argument("--families", type=int, default=2, help="experiments/paper.yaml only: spring-network parents")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES),
                    help="stage modes of this checkout to run (default: both)")
    ap.add_argument("--baseline", default=None, metavar="REV",
                    help="also run REV (a git revision, checked out into a temporary worktree) with concurrent "
                         "stages, alternating with this checkout's runs")
    ap.add_argument("--keep", default=None, help="folder to keep the databases in (default: a temporary one)")
    args = ap.parse_args(argv)
    tmp = tempfile.TemporaryDirectory()
    folder = Path(args.keep or tmp.name)
    folder.mkdir(parents=True, exist_ok=True)
    if Path(args.file).resolve() == (ROOT / "experiments" / "paper.yaml").resolve():
        cfg_path = folder / "paper_reduced.yaml"
        cfg_path.write_text(yaml.safe_dump(reduced_paper(args.scale, args.families), sort_keys=False))
        what = f"experiments/paper.yaml reduced (scale {args.scale}, {args.families} spring-network parents)"
    else:
        cfg_path, what = Path(args.file).resolve(), args.file
    # (label, code tree, stage mode)
    variants = [(mode, ROOT, mode) for mode in args.modes]
    if args.baseline:
        tree = Path(tmp.name) / "baseline"
        subprocess.run(["git", "worktree", "add", "-f", "--detach", str(tree), args.baseline], cwd=ROOT, check=True,
                       capture_output=True)
        variants.insert(0, (f"concurrent@{args.baseline}", tree, "concurrent"))
    print(f"bench_stages: {what}, --executor process --workers {args.workers}\n")
    print("| repeat | stages | wall s | unit CPU s |")
    print("|---:|---|---:|---:|")
    walls: dict[str, list[float]] = {label: [] for label, _, _ in variants}
    dbs: dict[str, Path] = {}
    try:
        for rep in range(args.repeats):
            for label, tree, mode in (variants if rep % 2 == 0 else variants[::-1]):
                db = folder / f"{label.replace('@', '_')}_{rep}.db"
                db.unlink(missing_ok=True)
                cmd = [sys.executable, "-m", "framework.cli", "--db", f"sqlite:///{db}", "run", str(cfg_path),
                       "--executor", "process", "--workers", str(args.workers), "--no-progress", "--stages", mode]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, cwd=tree, stdout=subprocess.DEVNULL,
                               env={**os.environ, "PYTHONPATH": str(tree)})
                wall = time.perf_counter() - t0
                walls[label].append(wall)
                dbs.setdefault(label, db)
                print(f"| {rep} | {label} | {wall:.1f} | {cpu_seconds(db):.1f} |", flush=True)
    finally:
        if args.baseline:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    best = {label: min(w) for label, w in walls.items()}
    first = variants[0][0]
    print("\nwall, minimum over repeats: " + ", ".join(f"{label} {w:.1f} s" for label, w in best.items()))
    for label in list(best)[1:]:
        print(f"{first} / {label}: {best[first] / best[label]:.2f}")
    ref = canonical(dbs[first])
    counts = {t: len(v) for t, v in ref.items()}
    bad = False
    for label in list(dbs)[1:]:
        diff = differences(ref, canonical(dbs[label]))
        bad = bad or any(diff.values())
        print(f"same results, {first} and {label}: " +
              ", ".join(f"{t} {counts[t] - diff[t]}/{counts[t]}" for t in counts))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
