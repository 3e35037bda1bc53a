"""The paper pipeline stage by stage: an earlier protocol against today's,
on the same seeds, in one run (issue 15, docs/performance.md).

    .venv/bin/python benchmarks/bench_paper.py [--scale 0.1] [--families 4] [--workers 2]
        [--baseline before_issue15 | regrow2] [--db sqlite:///results/bench_paper.db] [--report-only]

Writes a ``tradeoff`` experiment (``bench_paper``) whose base is
``experiments/paper.yaml`` reduced: every ensemble's trials times ``--scale``
(at least one unit), the spring network on the first ``--families``
parents, the mu_min stage's packings per (N, mu) times ``--scale``.  Its two
settings are ``old`` (the overrides of ``--baseline`` in BASELINES:
``before_issue15``, what the shipped files did before issue 15, or
``regrow2``, the Cundall-Strack ensembles with the step regrown by 2
instead of 2.5) and ``new`` (the shipped files as they are).  Stages a
setting leaves alone run once and are shared.  The trade-off runs with
``families run --executor process --workers W`` from a fresh database (an
SQLite file is removed first: a resumed run finalizes its stages again and
moves their finish times), then the script prints, per stage,
the wall seconds (the stage's experiment row, created to finished), the CPU
seconds of its work units (compilation excluded), and old / new ratios;
then ``families compare`` of every jamming ensemble, old against new.
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from framework.experiments import load  # noqa: E402

# earlier protocols, each a set of `families run --set` overrides of stages
_ENSEMBLES = ("cs_n30", "cs_n64", "cs_n128")
BASELINES = {
    # what the shipped files did before issue 15
    "before_issue15": {
        **{cs: ["enumerator.params.compress_floor=null", "enumerator.params.regrow_factor=2.0"] for cs in _ENSEMBLES},
        "n6_spring_network": ["branches_per_unit=1000000"],   # one unit per (parent, m)
    },
    # the ensembles as shipped before the step regrew by 2.5 ('The regrowth lattice')
    "regrow2": {cs: ["enumerator.params.regrow_factor=2.0"] for cs in _ENSEMBLES},
}


def reduced_paper(scale: float, families: int) -> dict:
    cfg = load(ROOT / "experiments" / "paper.yaml")
    stages = []
    for st in cfg.stages:
        st = dict(st)
        if st["kind"] == "jamming_ensemble":
            per = int(st.get("trials_per_unit", 50))
            trials = max(1, round(st["trials"] * scale))
            st["trials"], st["trials_per_unit"] = trials, min(per, trials)
        elif st["kind"] == "spring_network":
            st["parents"] = {**st["parents"], "families": list(range(families))}
        elif st["kind"] == "stability" and st["packings"].get("limit"):
            st["packings"] = {**st["packings"], "limit": max(1, round(st["packings"]["limit"] * scale))}
        if "figures" in st:
            st["figures"] = []
        stages.append(st)
    return {"name": "paper", "kind": "pipeline", "stages": stages}


def ratio(a: float, b: float, least: float) -> str:
    """a / b, or a dash when either is below ``least`` (the stored times have
    1 s resolution; unit CPU seconds below 0.1 s are start-up noise)."""
    return f"{a / b:.2f}" if min(a, b) >= least else "–"


def seconds(a: str, b: str | None) -> float:
    if not b:
        return float("nan")
    return (dt.datetime.fromisoformat(b) - dt.datetime.fromisoformat(a)).total_seconds()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=0.1)
    ap.add_argument("--families", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline", choices=sorted(BASELINES), default="before_issue15",
                    help="the 'old' setting (see BASELINES)")
    ap.add_argument("--report-only", action="store_true",
                    help="print the tables of an earlier run in --db without running anything")
    ap.add_argument("--db", default=f"sqlite:///{ROOT / 'results' / 'bench_paper.db'}")
    args = ap.parse_args(argv)
    base = reduced_paper(args.scale, args.families)
    names = [st["name"] for st in base["stages"]]
    old = [f"{stage}.{item}" for stage, items in BASELINES[args.baseline].items() if stage in names for item in items]
    tradeoff = {"name": "bench_paper", "kind": "tradeoff", "base": base,
                "settings": [{"label": "old", "set": old}, {"label": "new", "default": True}], "figures": []}
    total = float("nan")
    if not args.report_only:
        if args.db.startswith("sqlite:///"):
            path = Path(args.db[len("sqlite:///"):])
            path.parent.mkdir(parents=True, exist_ok=True)
            path.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            cfg_path = Path(tmp) / "bench_paper.yaml"
            cfg_path.write_text(yaml.safe_dump(tradeoff, sort_keys=False))
            cmd = [sys.executable, "-m", "framework.cli", "--db", args.db, "run", str(cfg_path),
                   "--executor", "process", "--workers", str(args.workers), "--no-progress",
                   "--stages", "sequential"]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL, env={**os.environ})
            total = time.perf_counter() - t0
    import framework

    db = framework.open(args.db)
    store = db.store
    print(f"bench_paper: baseline {args.baseline}, scale {args.scale}, {args.families} spring-network parents, "
          f"{args.workers} workers; " + ("tables of an earlier run\n" if args.report_only else
                                         f"the whole trade-off (both settings) {total:.0f} s wall\n"))
    print("| stage | old wall s | new wall s | old/new | old CPU s | new CPU s | old/new |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    sums = {"old": [0.0, 0.0], "new": [0.0, 0.0]}
    for stage in names:
        row = []
        for k, label in enumerate(("old", "new")):
            exp = store.find_experiment(f"bench_paper.s{k}.{stage}") or store.find_experiment(f"bench_paper.s0.{stage}")
            wall = seconds(exp.created, exp.finished)
            _, cpu = store.sql("select coalesce(sum(cpu_seconds), 0) from work_units where experiment_id = :e",
                               {"e": exp.id})
            shared = exp.name.startswith("bench_paper.s0.") and k == 1
            row.append((wall, float(cpu[0][0]), shared))
            if not shared:
                sums[label][0] += wall
                sums[label][1] += float(cpu[0][0])
        (w0, c0, _), (w1, c1, sh) = row
        if sh:
            print(f"| {stage} | {w0:.1f} | (shared) | – | {c0:.1f} | (shared) | – |")
            sums["new"][0] += w0
            sums["new"][1] += c0
        else:
            print(f"| {stage} | {w0:.1f} | {w1:.1f} | {ratio(w0, w1, 1.0)} | {c0:.1f} | {c1:.1f} | "
                  f"{ratio(c0, c1, 0.1)} |")
    (w0, c0), (w1, c1) = sums["old"], sums["new"]
    print(f"| **paper** | {w0:.1f} | {w1:.1f} | {ratio(w0, w1, 1.0)} | {c0:.1f} | {c1:.1f} | {ratio(c0, c1, 0.1)} |\n")
    for stage in names:
        a, b = f"bench_paper.s0.{stage}", f"bench_paper.s1.{stage}"
        if stage.startswith("cs_") and store.find_experiment(b) is not None:
            print(f"families compare {a} {b}:")
            sys.stdout.flush()
            subprocess.run([sys.executable, "-m", "framework.cli", "--db", args.db, "compare", a, b], cwd=ROOT,
                           check=True)
            print()
            out = subprocess.run([sys.executable, "-m", "framework.cli", "--db", args.db, "compare", a, b, "--format",
                                  "json"], cwd=ROOT, check=True, capture_output=True, text=True).stdout
            rows = [r for r in json.loads(out) if r["error"] and r["error"] > 0.0]
            beyond = [sum(abs(r["difference"]) > z * r["error"] for r in rows) for z in (2, 3)]
            print(f"{stage}: {len(rows)} comparisons with a statistical error; {beyond[0]} differ by more than 2 "
                  f"errors, {beyond[1]} by more than 3")
            print(f"{stage}: packings of the same seed that are the same packing (phi_J equal bit for bit), per mu:")
            print("  " + ", ".join(f"{mu:g}: {same}/{n}" for mu, same, n in same_packings(store, a, b)) + "\n")


def same_packings(store, a: str, b: str) -> list[tuple[float, int, int]]:
    """Per mu: how many trials (same unit key and trial index, hence the same
    seed) end at the same phi_J bit for bit in experiments ``a`` and ``b``, of
    how many stored in both."""
    phis = []
    for name in (a, b):
        _, rows = store.sql("select p.mu, w.key, p.trial, p.phi from packings p join work_units w on "
                            "w.id = p.unit_id where p.experiment_id = :e", {"e": store.find_experiment(name).id})
        phis.append({(key, trial): (float(mu), phi) for mu, key, trial, phi in rows})
    out: dict[float, list[int]] = {}
    for k, (mu, phi) in phis[0].items():
        if k in phis[1]:
            c = out.setdefault(mu, [0, 0])
            c[0] += int(phis[1][k][1] == phi)
            c[1] += 1
    return [(mu, same, n) for mu, (same, n) in sorted(out.items())]


if __name__ == "__main__":
    main()
