"""CPU seconds of spring-network units (experiments/n6_spring_network.yaml),
the code of this checkout against a baseline commit, side by side in one
script, with a check that both give the same branches.

    .venv/bin/python benchmarks/bench_spring_units.py [--baseline 1be32bb] [--repeats 2]
        [--db sqlite:////path/paper.db] [--units parent=3/m=2/branches=32-48 parent=27/m=1 ...] [--profile]

The baseline is checked out into a temporary git worktree; every
measurement is a fresh subprocess (``PYTHONPATH`` the checkout under test)
that loads the experiment file of *that* checkout, plans the units from the
database's ``n6_frictionless`` parents (``--db``; without it a temporary
SQLite file is filled by ``families run experiments/n6_frictionless.yaml``
first), executes one branch of an m = 1 and of an m = 2 unit to warm up
(compilation and caches are not measured), then the chosen units, and reports the CPU seconds of those
(``time.process_time``: other work on a shared machine does not inflate
it).  Each unit runs in its own process, the two code versions alternating
unit by unit, ``--repeats`` times each; the table gives the minimum per
version and the ratio baseline / new.

``--profile``: the first unit once more in each version under cProfile,
and the share of its time in mu_min (and the set-up around HiGHS inside
it) and in the trace.

Agreement: per unit, both versions must trace the same number of nodes on
every branch; printed are the largest relative difference of V_m(mu)
(both measures, every mu of the grid) and of the branch points' mu_min.
"""
from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_UNITS = ["parent=3/m=2/branches=32-48", "parent=21/m=2/branches=32-48", "parent=27/m=1", "parent=5/m=1"]

CHILD = r"""
import dataclasses, os, pickle, sys, time
root, db, out = sys.argv[1], sys.argv[2], sys.argv[3]
keys = sys.argv[4:]
from framework.experiments import experiment_kinds, load
from framework.plugins import default_registry
from framework.store import Store
reg = default_registry()
cfg = load(os.path.join(root, "experiments", "n6_spring_network.yaml"), reg)
kind = experiment_kinds(reg)["spring_network"]
units = {u.key: u for u in kind.units(cfg, Store(db, create=False))}
missing = [k for k in keys if k not in units]
if missing:
    sys.exit(f"no such unit: {missing}; units are e.g. {sorted(units)[:4]}")
# warm-up (compilation, caches): the first branch of an m = 1 unit and of an m = 2 unit
for order in ("/m=1", "/m=2"):
    u = next(u for k, u in units.items() if order in k)
    kind.execute(cfg, dataclasses.replace(u, payload={**u.payload, "count": 1}), reg)
result, cpu = {}, {}
prof = None
if os.environ.get("BENCH_PROFILE"):
    import cProfile
    prof = cProfile.Profile()
for key in keys:
    t0 = time.process_time()
    if prof is not None:
        prof.enable()
    r = kind.execute(cfg, units[key], reg)
    if prof is not None:
        prof.disable()
    cpu[key] = time.process_time() - t0
    result[key] = [{"volumes": b["volumes"], "nodes": len(b["trace"].nodes),
                    "mus": [None if p["mu"] is None else p["mu"].mu_min for p in b["points"]]}
                   for b in r["branches"]]
pickle.dump({"cpu": cpu, "result": result}, open(out, "wb"))
if prof is not None:
    prof.dump_stats(out + ".prof")
"""


def run_child(tree: Path, db: str, keys: list[str], profile: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.pkl")
        env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
        if profile:
            env["BENCH_PROFILE"] = "1"
        subprocess.run([sys.executable, "-c", CHILD, str(tree), db, out, *keys], cwd=tree, env=env, check=True)
        got = pickle.load(open(out, "rb"))
        if profile:
            got["profile"] = profile_shares(out + ".prof")
        return got


#: (label, file suffix, function name) of what the profile reports, as shares of the unit
PROFILED = [
    ("mu_min of the nodes (lp)", "plugins/stability/lp.py", "mu_min"),
    ("  HiGHS's own solves (run)", "~", "<built-in method highspy._core.run>"),
    ("  balance_problem", "framework/physics/balance.py", "balance_problem"),
    ("  the cone LP's set-up (cone_model)", "plugins/stability/cone_lp.py", "cone_model"),
    ("  check_certificate", "framework/physics/balance.py", "check_certificate"),
    ("  numpy.roots", "numpy/lib/_polynomial_impl.py", "roots"),
    ("the trace (branch nodes, margins, critical points, fans)", "plugins/enumerators/continuation.py", "trace"),
    ("  margins", "plugins/enumerators/continuation.py", "margins"),
    ("  frictional_margin", "plugins/enumerators/spring_constraints.py", "frictional_margin"),
    ("  scipy.optimize.linprog", "scipy/optimize/_linprog.py", "linprog"),
]


def profile_shares(path: str) -> dict:
    """Cumulative seconds of the PROFILED functions over the profiled total."""
    import pstats
    st = pstats.Stats(path)
    total = st.total_tt
    out = {}
    for label, suffix, func in PROFILED:
        cum = sum(v[3] for (file, _, name), v in st.stats.items() if name == func and file.endswith(suffix))
        out[label] = cum / total if total else 0.0
    return out


def rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    if a is None or b is None or not (abs(a) < float("inf") and abs(b) < float("inf")):
        return float("inf")
    return abs(a - b) / max(abs(a), abs(b))


def agreement(base: list, new: list) -> tuple[bool, float, float]:
    same_nodes = len(base) == len(new) and all(x["nodes"] == y["nodes"] for x, y in zip(base, new))
    dv = dmu = 0.0
    for x, y in zip(base, new):
        for meas in x["volumes"]:
            dv = max([dv] + [rel(p, q) for p, q in zip(x["volumes"][meas], y["volumes"][meas])])
        dmu = max([dmu] + [rel(p, q) for p, q in zip(x["mus"], y["mus"])])
    return same_nodes, dv, dmu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="1be32bb", help="git revision to compare with (default: before issue 15's "
                                                          "spring-network set-up changes)")
    ap.add_argument("--db", default=None, help="database with n6_frictionless (default: a fresh temporary one)")
    ap.add_argument("--units", nargs="+", default=DEFAULT_UNITS)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--profile", action="store_true",
                    help="also run the first unit once under cProfile in each version and print where it goes")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base_tree = Path(tmp) / "baseline"
        subprocess.run(["git", "worktree", "add", "-f", "--detach", str(base_tree), args.baseline], cwd=ROOT,
                       check=True, capture_output=True)
        try:
            db = args.db
            if db is None:
                db = f"sqlite:///{tmp}/parents.db"
                subprocess.run([sys.executable, "-m", "framework.cli", "--db", db, "run",
                                "experiments/n6_frictionless.yaml", "--no-progress"], cwd=ROOT, check=True,
                               env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True)
            # one process per unit and version, the versions alternating unit by unit, so that
            # a change in the machine's speed (seen here: 2x within minutes) hits both alike
            runs = {"baseline": [], "new": []}
            for rep in range(args.repeats):
                got = {"baseline": {"cpu": {}, "result": {}}, "new": {"cpu": {}, "result": {}}}
                for key in args.units:
                    for name, tree in (("baseline", base_tree), ("new", ROOT)):
                        r = run_child(tree, db, [key])
                        got[name]["cpu"].update(r["cpu"])
                        got[name]["result"].update(r["result"])
                    print(f"repeat {rep + 1}/{args.repeats} {key}: baseline {got['baseline']['cpu'][key]:.2f}, "
                          f"new {got['new']['cpu'][key]:.2f} CPU s", file=sys.stderr, flush=True)
                for name in runs:
                    runs[name].append(got[name])
            if args.profile:
                shares = {name: run_child(tree, db, args.units[:1], profile=True)["profile"]
                          for name, tree in (("baseline", base_tree), ("new", ROOT))}
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_tree)], cwd=ROOT, capture_output=True)
    print(f"spring-network units, baseline {args.baseline} against this checkout; CPU s, minimum of "
          f"{args.repeats} processes each\n")
    print("| unit | branches | CPU s baseline | CPU s new | baseline / new | same nodes | max rel dV | max rel dmu_min |")
    print("|---|---:|---:|---:|---:|---|---:|---:|")
    tb = tn = 0.0
    for key in args.units:
        b = min(r["cpu"][key] for r in runs["baseline"])
        n = min(r["cpu"][key] for r in runs["new"])
        tb, tn = tb + b, tn + n
        same, dv, dmu = agreement(runs["baseline"][0]["result"][key], runs["new"][0]["result"][key])
        print(f"| {key} | {len(runs['new'][0]['result'][key])} | {b:.2f} | {n:.2f} | {b / n:.2f} | "
              f"{'yes' if same else 'NO'} | {dv:.1e} | {dmu:.1e} |")
    print(f"| **all** | | {tb:.2f} | {tn:.2f} | **{tb / tn:.2f}** | | | |")
    if args.profile:
        print(f"\nwhere {args.units[0]} goes (cProfile, share of the profiled unit; the profiler inflates "
              "Python-level work against compiled work)\n")
        print("| | baseline | new |\n|---|---:|---:|")
        for label, _, _ in PROFILED:
            print(f"| {label} | {shares['baseline'][label]:.0%} | {shares['new'][label]:.0%} |")


if __name__ == "__main__":
    main()

