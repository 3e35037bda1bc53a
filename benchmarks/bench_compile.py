"""First call of a fresh process: the kernel loops compiled per process
(old: ``jam(relax, kernel, ...)`` called from Python, as before issue 15)
against the same loops specialised and cached by framework/jit.py (new),
each with an empty and with a warm numba cache.

    .venv/bin/python benchmarks/bench_compile.py [--repeats 3] [--run]

Each row is a fresh ``python -c`` subprocess with its own
``NUMBA_CACHE_DIR`` (and so its own folder of generated modules): *empty* is
a new folder, *warm* one that a previous process of the same path filled.
The old path is the current code with ``FAMILIES_JIT_CACHE=0``, which makes
``framework.jit.bind`` hand back ``functools.partial(jam, relax, kernel)``:
the call HEAD made before issue 15, compiled in every process.

Printed per row: import seconds; the first trial's CPU seconds
(time.process_time, which other work on a shared machine does not inflate)
and wall seconds; the seconds of numba ``numba:compile`` events in it (the
clock of framework/experiments.py).  Warm rows are the minimum over
``--repeats`` processes, empty rows one process each.  The ratio column is
old / new of the first trial's CPU seconds.

``--run`` adds one `families run experiments/n6_frictionless.yaml` (one unit
of 250 trials, serial, a fresh SQLite file, warm caches) per path and prints
the unit's stored ``compile_seconds`` and ``cpu_seconds``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TRIAL = """
import json, time
t0, c0 = time.perf_counter(), time.process_time()
from framework.experiments import compile_clock
clock = compile_clock()
from framework.interfaces import EnumerationTask
from framework.physics.packing import bidisperse_diameters
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.fire import Fire
law = {law}
t1, c1 = time.perf_counter(), time.process_time()
p = next(Jamming().generate(EnumerationTask({n}, bidisperse_diameters({n}), law, Fire(), seed=0)))
t2, c2 = time.perf_counter(), time.process_time()
assert p.meta["status"] == "jammed"
print(json.dumps({{"import": t1 - t0, "cpu": c2 - c1, "wall": t2 - t1, "compile": clock.total}}))
"""

CASES = {"N = 6 frictionless": ("Frictionless()", 6),
         "N = 30 Cundall-Strack mu = 0.1": ("CundallStrack({'mu': 0.1})", 30)}
PATHS = {"old": "0", "new": "1"}


def fresh(code: str, cache: str, path: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, FAMILIES_JIT_CACHE=PATHS[path],
               OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env.pop("FAMILIES_JIT_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.splitlines()[-1])


def first_calls(repeats: int) -> None:
    print("first trial of a fresh process (CPU s = time.process_time; warm rows: min of "
          f"{repeats} processes)")
    print(f"{'case':<32} {'cache':<6} {'path':<4} {'import s':>9} {'trial CPU s':>12} {'trial wall s':>13} "
          f"{'compile s':>10} {'old/new':>8}")
    for label, (law, n) in CASES.items():
        code = TRIAL.format(law=law, n=n)
        with tempfile.TemporaryDirectory() as tmp:
            rows = {}
            for path in PATHS:                      # one measurement at a time
                empty = os.path.join(tmp, f"{path}-empty")
                rows[("empty", path)] = fresh(code, empty, path)
                warm = os.path.join(tmp, f"{path}-warm")
                fresh(code, warm, path)             # fill
                runs = [fresh(code, warm, path) for _ in range(repeats)]
                rows[("warm", path)] = {k: min(r[k] for r in runs) for k in runs[0]}
            for cache in ("empty", "warm"):
                for path in PATHS:
                    r = rows[(cache, path)]
                    ratio = (f"{rows[(cache, 'old')]['cpu'] / rows[(cache, 'new')]['cpu']:8.1f}"
                             if path == "new" else "")
                    print(f"{label:<32} {cache:<6} {path:<4} {r['import']:9.2f} {r['cpu']:12.3f} "
                          f"{r['wall']:13.3f} {r['compile']:10.2f} {ratio:>8}")


def families_run() -> None:
    print("\nfamilies run experiments/n6_frictionless.yaml --set trials=250 --set trials_per_unit=250 "
          "(one unit, serial, warm caches)")
    print(f"{'path':<4} {'unit compile_seconds':>21} {'unit cpu_seconds':>17}")
    families = str(Path(sys.executable).with_name("families"))
    for path in PATHS:
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, FAMILIES_JIT_CACHE=PATHS[path], OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
            db = f"sqlite:///{tmp}/bench.db"
            cmd = [families, "--db", db, "run", str(ROOT / "experiments/n6_frictionless.yaml"),
                   "--set", "trials=250", "--set", "trials_per_unit=250", "--no-progress"]
            for _ in range(2):  # the first run warms the caches of this path; the second is measured
                subprocess.run(cmd + ["--replace"], cwd=tmp, env=env, capture_output=True, check=True)
            out = subprocess.run([families, "--db", db, "query", "--format", "json", "--sql",
                                  "select compile_seconds, cpu_seconds from work_units"],
                                 cwd=tmp, env=env, capture_output=True, text=True, check=True)
            row = json.loads(out.stdout)[0]
            print(f"{path:<4} {row['compile_seconds']:21.3f} {row['cpu_seconds']:17.3f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--run", action="store_true", help="also time one unit of families run per path")
    args = ap.parse_args()
    first_calls(args.repeats)
    if args.run:
        families_run()
