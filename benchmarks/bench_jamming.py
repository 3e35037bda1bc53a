"""Seconds per jammed frictionless packing (numba plugins) against the
plain-numpy reference of the same algorithm, measured in the same run, and
pair evaluations per second of the force kernels.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_jamming.py

Both sides start from the same random state (same seed), so they follow the
same protocol; the script prints both phi_J as a check.  For N = 1024 the
numpy side is too slow to run to the end; its cost is its measured time per
FIRE step (on the configuration the numba run jammed) times the number of
steps the numba run needed, and the row is marked "extrapolated".
"""
from __future__ import annotations

import os
import statistics
import sys
import time
import warnings

import numpy as np
from numba import njit

sys.path.insert(0, os.path.dirname(__file__))
warnings.filterwarnings("ignore", category=RuntimeWarning)

import numpy_reference as ref  # noqa: E402
from framework.physics.packing import bidisperse_diameters, box_for_fraction  # noqa: E402
from plugins.contact_laws.frictionless import Frictionless, forces_all_pairs, forces_cells  # noqa: E402
from plugins.enumerators.jamming import initial_state, jam  # noqa: E402
from plugins.minimizers.fire import Fire  # noqa: E402


def median_time(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def numba_packing(n, seed):
    d = bidisperse_diameters(n)
    pos, box = initial_state(n, d, 0.6, np.random.default_rng(seed))
    law, fire = Frictionless(), Fire()
    fk, lp = law.force_kernel(n, box_for_fraction(d, 0.95), d)
    relax, mp = fire.kernel(law)
    status, e, cycles, steps = jam(relax, fk, pos, d, box, lp, mp, 1e-16, 2e-16, 1e-3, 1e-15, 100_000)
    return pos, box, status, steps, np.pi * np.sum(d ** 2) / 4 / np.prod(box)


def numpy_packing(n, seed):
    d = bidisperse_diameters(n)
    pos, box = initial_state(n, d, 0.6, np.random.default_rng(seed))
    status, e, cycles, steps = ref.jam(pos, d, box)
    return pos, box, status, steps, np.pi * np.sum(d ** 2) / 4 / np.prod(box)


def bench_packings(trials):
    print("seconds per jammed packing (median of trials, same seeds both sides)")
    print(f"{'N':>6} {'numba s':>10} {'numpy s':>10} {'ratio':>8} {'steps':>9}  phi_J numba / numpy")
    numba_packing(6, 0)  # compile (cached after the first run)
    for n, k in trials:
        tn, tp, phis, steps_n = [], [], [], []
        for seed in range(k):
            t, (pos, box, st, steps, phi) = median_time(lambda: numba_packing(n, seed), repeats=1)
            tn.append(t)
            steps_n.append(steps)
            if n <= 128:
                t2, (_, _, st2, steps2, phi2) = median_time(lambda: numpy_packing(n, seed), repeats=1)
                tp.append(t2)
                phis.append(f"{phi:.8f}/{phi2:.8f}")
            else:
                forces = ref.PairForces(bidisperse_diameters(n))
                per_step, _ = median_time(lambda: forces(pos, box), repeats=5)
                tp.append(per_step * steps)  # extrapolated, see module docstring
                phis.append(f"{phi:.8f}/extrapolated")
        a, b = statistics.median(tn), statistics.median(tp)
        print(f"{n:>6} {a:>10.4g} {b:>10.4g} {b / a:>8.1f} {int(statistics.median(steps_n)):>9}  {phis[0]}")


@njit
def _repeat(kernel, pos, d, box, lp, F, reps):
    e = 0.0
    for _ in range(reps):
        e += kernel(pos, d, box, lp, F)
    return e


def bench_kernels():
    print("\nforce kernel: pair distance evaluations per second (phi = 0.84, random state);")
    print("numba kernels called in a numba loop, numpy called from Python (its natural use)")
    print(f"{'N':>6} {'all pairs':>12} {'cells':>12} {'numpy':>12} {'best/numpy':>11}")
    rng = np.random.default_rng(0)
    for n in (6, 30, 64, 128, 256, 1024):
        d = bidisperse_diameters(n)
        box = box_for_fraction(d, 0.84)
        pos = rng.random((n, 2)) * box
        F = np.empty_like(pos)
        pairs = n * (n - 1) / 2
        reps = max(20, int(2e6 / pairs))
        rates = []
        for k in (forces_all_pairs, forces_cells):
            _repeat(k, pos, d, box, np.zeros(0), F, 1)  # compile outside the timing
            t, _ = median_time(lambda: _repeat(k, pos, d, box, np.zeros(0), F, reps))
            rates.append(pairs * reps / t)
        npf = ref.PairForces(d)
        reps_np = max(3, reps // 100)
        t, _ = median_time(lambda: [npf(pos, box) for _ in range(reps_np)])
        rates.append(pairs * reps_np / t)
        print(f"{n:>6} {rates[0]:>12.3g} {rates[1]:>12.3g} {rates[2]:>12.3g} {max(rates[:2]) / rates[2]:>11.0f}")


def bench_compile():
    """First-call cost a user waits for: one N = 6 trial in a fresh process
    with an empty numba cache (compile), then again with the cache filled."""
    import subprocess
    import tempfile

    code = ("import time; t = time.perf_counter(); import numpy as np; "
            "from framework.interfaces import EnumerationTask; "
            "from framework.physics.packing import bidisperse_diameters; "
            "from plugins.contact_laws.frictionless import Frictionless; "
            "from plugins.minimizers.fire import Fire; from plugins.enumerators.jamming import Jamming; "
            "t1 = time.perf_counter(); "
            "next(Jamming().generate(EnumerationTask(6, bidisperse_diameters(6), Frictionless(), Fire(), 0))); "
            "print(t1 - t, time.perf_counter() - t1)")
    print("\nfirst call: import seconds, first N = 6 trial seconds (fresh process)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty numba cache (compile)", "filled cache"):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            imp, first = map(float, out.stdout.split())
            print(f"  {label:<28} import {imp:6.2f} s   first trial {first:6.2f} s")


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    bench_compile()
    bench_kernels()
    bench_packings([(6, 20), (30, 3)] if quick else [(6, 50), (30, 5), (128, 3), (1024, 1)])
