"""Seconds per frictional packing at jamming onset (Cundall–Strack, FIRE with
rotations, compress/decompress to 1e-16 < V/N < 2e-16), per (N, mu, minimizer).

Each trial is one packing from its own random initial state (phi_start 0.6,
dphi 1e-3, the jamming defaults); numba compilation is excluded by one
warm-up trial; the median and the mean over ``--trials`` packings are
reported (the mean is what an ensemble costs; slow outliers are the
difference), with the fraction that reached the window ("jammed").
One core (OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1).

    .venv/bin/python benchmarks/bench_frictional_packing.py [--n 30 128] [--mu 0.01 1] [--trials 10]
        [--minimizer fire damped_md]
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.interfaces import EnumerationTask  # noqa: E402
from framework.physics.packing import bidisperse_diameters  # noqa: E402
from plugins.contact_laws.cundall_strack import CundallStrack  # noqa: E402
from plugins.enumerators.jamming import Jamming  # noqa: E402
from plugins.minimizers.damped_md import DampedMD  # noqa: E402
from plugins.minimizers.fire import Fire  # noqa: E402

MINIMIZERS = {"fire": Fire, "damped_md": DampedMD}


def time_packings(n, mu, minimizer, trials, seed=11):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                           minimizer=MINIMIZERS[minimizer](), seed=seed, count=trials)
    enum = Jamming()
    seconds, jammed = [], 0
    gen = enum.generate(task)
    while True:
        t = time.perf_counter()
        try:
            p = next(gen)
        except StopIteration:
            break
        seconds.append(time.perf_counter() - t)
        jammed += p.meta["status"] == "jammed"
    return seconds, jammed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[30, 128])
    ap.add_argument("--mu", type=float, nargs="+", default=[0.01, 1.0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--minimizer", nargs="+", default=["fire"], choices=sorted(MINIMIZERS))
    args = ap.parse_args(argv)
    print(f"{'N':>5} {'mu':>6} {'minimizer':>10} {'median s':>9} {'mean s':>8} {'max s':>8} {'jammed':>7}")
    for name in args.minimizer:
        time_packings(args.n[0], args.mu[0], name, 1, seed=0)  # compile
        for n in args.n:
            for mu in args.mu:
                sec, ok = time_packings(n, mu, name, args.trials)
                print(f"{n:>5} {mu:>6g} {name:>10} {statistics.median(sec):>9.3f} {np.mean(sec):>8.3f} "
                      f"{max(sec):>8.3f} {ok:>4}/{len(sec)}")


if __name__ == "__main__":
    main()
