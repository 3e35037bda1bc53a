"""mu_min per packing for N = 30, 128, 1024 with each estimator, side by side.

Self-made packings (tests/packing_factory.py, nothing saved): an isostatic
jamming-onset packing for N = 30 and 128 (an overcompressed one at
phi = 0.86 for N = 1024), with backbone contacts deleted to order m, so that
mu_min > 0.  "previous default" is the lp estimator with HiGHS's default
dual steepest-edge pricing (``pricing = "steepest_edge"``), the default
before devex pricing.  The baseline is plain HiGHS bisection with cold
scipy.optimize.linprog solves.  Median of >= 3 repeats; numba compiled
before timing.  Run one process on one core:

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_mu_min.py [--n 30 128 1024]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from packing_factory import jammed_onset_packing, network, order_m_network, random_packing  # noqa: E402
from plugins.stability.lp import LPEstimator  # noqa: E402
from plugins.stability.monte_carlo import MonteCarloEstimator  # noqa: E402
from plugins.stability.socp import SOCPEstimator  # noqa: E402

ESTIMATORS = {
    "baseline (bisection, cold linprog)": lambda: LPEstimator({"method": "bisection", "backend": "linprog"}),
    "lp newton (default: auto backend)": lambda: LPEstimator(),
    "lp newton, steepest-edge pricing (previous default)": lambda: LPEstimator({"pricing": "steepest_edge"}),
    "lp newton, edge form + IPM far jumps": lambda: LPEstimator({"backend": "highs_edge", "ipm_min_contacts": 0}),
    "lp bisection (warm HiGHS)": lambda: LPEstimator({"method": "bisection"}),
    "socp (clarabel)": lambda: SOCPEstimator(),
    "monte_carlo 20000 moves": lambda: MonteCarloEstimator({"n_moves": 20000}),
}


def networks(n, ms, seed=0):
    """(m, network) for each m, from one packing of ``seed``."""
    p = jammed_onset_packing(n, seed) if n <= 128 else random_packing(n, 0.86, seed)
    net = network(p, 3)
    return [(m, order_m_network(net, m, seed=m, min_contacts=2)) for m in ms]


def median_seconds(est, net, repeats):
    times, value = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        value = est.mu_min(net).mu_min
        times.append(time.perf_counter() - t)
    return statistics.median(times), value


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[30, 128, 1024])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip", nargs="*", default=[], help="estimator labels to skip (substring)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="packing seeds")
    args = ap.parse_args()
    warm = networks(30, [1])[0][1]
    MonteCarloEstimator({"n_moves": 10}).mu_min(warm)  # numba compile / cache load, untimed
    for n in args.n:
        ms = (1, 2, 4) if n <= 128 else (4,)
        for seed, (m, net) in ((s, mn) for s in args.seeds for mn in networks(n, ms, s)):
            print(f"\nN = {n}, seed {seed}, m = {net.saddle_order} (asked {m}), N' = {net.n_prime}, "
                  f"N_c = {net.n_contacts}")
            base = None
            for label, make in ESTIMATORS.items():
                if any(s in label for s in args.skip):
                    continue
                sec, val = median_seconds(make(), net, args.repeats)
                base = sec if base is None else base
                print(f"  {label:36s} mu_min = {val:.10g}  {1e3 * sec:9.1f} ms  speed-up x{base / sec:6.2f}")


if __name__ == "__main__":
    main()
