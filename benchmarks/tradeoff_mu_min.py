"""monte_carlo accuracy against lp versus its cost, on the same self-made
networks (N = 30 and 128, several m from deleted backbone contacts).

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/tradeoff_mu_min.py [--n 30 128]

Prints, per network and number of moves, the relative error
(mu_mc - mu_lp) / mu_lp (never negative beyond round-off: mu_mc is the
ratio of forces it found) and the seconds of each estimator.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from bench_mu_min import networks  # noqa: E402
from plugins.stability.lp import LPEstimator  # noqa: E402
from plugins.stability.monte_carlo import MonteCarloEstimator  # noqa: E402

MOVES = (100, 1000, 10_000, 100_000)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[30, 128])
    ap.add_argument("--moves", type=int, nargs="+", default=list(MOVES))
    args = ap.parse_args()
    MonteCarloEstimator({"n_moves": 10}).mu_min(networks(30, [1])[0][1])  # compile, untimed
    print(f"{'N':>5} {'m':>3} {'lp mu_min':>12} {'lp s':>8} {'moves':>8} {'mc mu_min':>12} {'rel err':>10} {'mc s':>8}")
    for n in args.n:
        for m, net in networks(n, (1, 2, 4)):
            t = time.perf_counter()
            ref = LPEstimator().mu_min(net).mu_min
            t_lp = time.perf_counter() - t
            for moves in args.moves:
                r = MonteCarloEstimator({"n_moves": moves}).mu_min(net)
                err = (r.mu_min - ref) / ref
                print(f"{n:5d} {net.saddle_order:3d} {ref:12.6g} {t_lp:8.3f} {moves:8d} {r.mu_min:12.6g} "
                      f"{err:10.3g} {r.seconds:8.3f}")


if __name__ == "__main__":
    main()
