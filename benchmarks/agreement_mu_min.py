"""lp against socp on the same self-made networks as bench_mu_min.py: the
difference of their certificates, socp's bracket lower end against lp, socp's
balance residual and its solve counts.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/agreement_mu_min.py \\
        [--n 30 128] [--seeds 0 1]

Needs the ``socp`` extra (cvxpy, clarabel).  N = 1024 takes about a minute
per network for socp.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "benchmarks")]

from bench_mu_min import networks  # noqa: E402
from plugins.stability.lp import LPEstimator  # noqa: E402
from plugins.stability.socp import SOCPEstimator  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[30, 128])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = ap.parse_args()
    print("| N | seed | m | lp mu_min | socp - lp | socp lower end - lp | socp residual | socp solves | socp s |")
    print("|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for n in args.n:
        for seed in args.seeds:
            for m, net in networks(n, (1, 2, 4) if n <= 128 else (4,), seed):
                a = LPEstimator().mu_min(net)
                b = SOCPEstimator().mu_min(net)
                worst = max(worst, abs(b.mu_min - a.mu_min))
                print(f"| {n} | {seed} | {net.saddle_order} | {a.mu_min:.12f} | {b.mu_min - a.mu_min:+.2e} | "
                      f"{b.info['mu_lower'] - a.mu_min:+.2e} | {b.residual:.1e} | {b.info['solves']} | "
                      f"{b.seconds:.2f} |", flush=True)
    print(f"\nlargest |socp - lp|: {worst:.2e}")


if __name__ == "__main__":
    main()
