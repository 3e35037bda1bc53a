"""monte_carlo accuracy against lp versus its cost, on the same self-made
networks as bench_mu_min.py (N = 30 and 128, m = 1, 2, 4 from deleted
backbone contacts); lp and socp seconds beside.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/tradeoff_mu_min.py \\
        [--n 30 128] [--budgets 100 1000 10000 100000] [--restarts 4] [--png docs/mu_min_tradeoff.png]

A budget is the total number of moves, split over ``--restarts`` restarts.
``--spread K`` prints instead the median [min, max] of the error over seeds
0..K-1 for each network and budget.
Prints a markdown table of the relative error (mu_mc - mu_lp) / mu_lp
(never negative beyond round-off: mu_mc is the ratio of forces it found)
and the seconds of each estimator (one run each, numba compiled first), and
draws error against seconds (monte_carlo at increasing budgets as a line per
network, lp and socp as points at their own seconds, error 0 drawn at the
plot's floor).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "benchmarks")]

from bench_mu_min import networks  # noqa: E402
from plugins.stability.lp import LPEstimator  # noqa: E402
from plugins.stability.monte_carlo import MonteCarloEstimator  # noqa: E402

BUDGETS = (100, 1000, 10_000, 100_000)
FLOOR = 1e-9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[30, 128])
    ap.add_argument("--budgets", type=int, nargs="+", default=list(BUDGETS))
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-socp", action="store_true")
    ap.add_argument("--png", default=None)
    ap.add_argument("--spread", type=int, default=0,
                    help="instead of the table: median [min, max] of the error over seeds 0..SPREAD-1")
    args = ap.parse_args()
    if args.spread:
        return spread(args)
    MonteCarloEstimator({"n_moves": 10}).mu_min(networks(30, [1])[0][1])  # compile, untimed
    socp = None
    if not args.no_socp:
        from plugins.stability.socp import SOCPEstimator
        socp = SOCPEstimator()
    rows = []
    head = "| N | m | lp mu_min | lp s | socp err | socp s | " + " | ".join(
        f"mc {b:g}: err (s)" for b in args.budgets) + " |"
    print(head)
    print("|" + "---|" * (6 + len(args.budgets)))
    for n in args.n:
        for m, net in networks(n, (1, 2, 4)):
            lp = LPEstimator().mu_min(net)
            ref = lp.mu_min
            s_err = s_sec = float("nan")
            if socp is not None:
                sr = socp.mu_min(net)
                s_err, s_sec = (sr.mu_min - ref) / ref, sr.seconds
            mc = []
            for b in args.budgets:
                per = max(1, b // args.restarts)
                r = MonteCarloEstimator({"n_moves": per, "restarts": args.restarts,
                                         "seed": args.seed}).mu_min(net)
                mc.append(((r.mu_min - ref) / ref, r.seconds))
            rows.append((n, net.saddle_order, ref, lp.seconds, s_err, s_sec, mc))
            print(f"| {n} | {net.saddle_order} | {ref:.6g} | {lp.seconds:.3f} | {s_err:.1e} | {s_sec:.2f} | "
                  + " | ".join(f"{e:.2e} ({t:.3f})" for e, t in mc) + " |", flush=True)
    if args.png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 4.5))
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for i, (n, m, ref, t_lp, s_err, s_sec, mc) in enumerate(rows):
            c = colors[i % len(colors)]
            ax.plot([t for _, t in mc], [max(e, FLOOR) for e, _ in mc], "-o", color=c, ms=4,
                    label=f"monte_carlo N={n} m={m}")
            ax.plot([t_lp], [FLOOR], "s", color=c, ms=7, mfc="none")
            if s_sec == s_sec:
                ax.plot([s_sec], [max(s_err, FLOOR)], "^", color=c, ms=7, mfc="none")
        ax.plot([], [], "ks", mfc="none", label="lp (exact, drawn at the floor)")
        ax.plot([], [], "k^", mfc="none", label="socp")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("seconds per network (one core)")
        ax.set_ylabel("relative error of mu_min against lp")
        ax.set_title(f"mu_min: monte_carlo budgets {', '.join(f'{b:g}' for b in args.budgets)} moves "
                     f"({args.restarts} restarts)", fontsize=9)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(args.png, dpi=120)
        print(f"wrote {args.png}")


def spread(args):
    """Seed spread of monte_carlo's relative error, per network and budget."""
    import statistics
    MonteCarloEstimator({"n_moves": 10}).mu_min(networks(30, [1])[0][1])  # compile, untimed
    print("| N, m | " + " | ".join(f"{args.restarts} x {max(1, b // args.restarts)} moves" for b in args.budgets)
          + " |")
    print("|" + "---|" * (1 + len(args.budgets)))
    for n in args.n:
        for m, net in networks(n, (1, 2, 4)):
            ref = LPEstimator().mu_min(net).mu_min
            cells = []
            for b in args.budgets:
                errs = [(MonteCarloEstimator({"n_moves": max(1, b // args.restarts), "restarts": args.restarts,
                                              "seed": sd}).mu_min(net).mu_min - ref) / ref
                        for sd in range(args.spread)]
                cells.append(f"{statistics.median(errs):.3g} [{min(errs):.2g}, {max(errs):.2g}]")
            print(f"| {n}, {net.saddle_order} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
