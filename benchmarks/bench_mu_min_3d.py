"""mu_min of 3D sphere networks: socp (exact) against the lp_pyramid bracket.

Networks (tests/packing_factory.py, nothing saved): bidisperse spheres at
phi = 0.70 (above phi_J ~ 0.65), pre-relaxed and relaxed with the harmonic
frictionless energy (overcompressed, z ~ 8), then backbone contacts deleted
at random (seeded) to saddle order m = N/32, so that normal forces alone no
longer balance and mu_min > 0.  For each network: socp's seconds and value,
and for K = 4, 8, 16 facets lp_pyramid's seconds, its bracket
[mu_lower, mu_min] relative to socp and its width mu_min / mu_lower - 1
(bounded by 1/cos(pi/K) - 1: 0.414, 0.082, 0.020).  Median of ``--repeats``
runs per estimator.  Run one process on one core:

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_mu_min_3d.py [--n 32 64 128 256]

``--mc``: monte_carlo against socp instead, on ``--seeds`` packings per N
(packing seeds), for each ``--budgets`` entry (moves per restart x restarts):
the relative excess ``mu_mc / mu_socp - 1`` (median, max, min: negative is
monte_carlo's checked certificate below socp's value), the fraction within
1 % of socp, and the median seconds per packing (socp; monte_carlo with its
QR null space).  The networks are the ones above, or with ``--below-max J``
deleted further to saddle order m_max - J (a small null space), or with
``--jammed MU`` Cundall-Strack spheres at jamming onset from the jamming
enumerator (FIRE, as tests/test_spheres_jamming.py; trial = seed).  Only
packings socp calls "optimal" are compared.  ``--check`` adds lp_pyramid
(K = 16) per packing: how often socp's value lies above lp_pyramid's checked
certificate (socp then is not the minimum), and the smallest ``mu_mc /
mu_lower - 1`` against its proven lower end (never negative)::

    ... bench_mu_min_3d.py --mc --n 32 --seeds 0 1 2 3 4 5 6 7 --budgets 5000x4 25000x4 [--below-max 6 | --jammed 0.3] [--check]
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from framework.physics.packing import Packing, box_for_fraction  # noqa: E402
from packing_factory import bidisperse_diameters, network, order_m_network, prerelax, relax  # noqa: E402
from plugins.stability.lp import PyramidLPEstimator  # noqa: E402
from plugins.stability.monte_carlo import MonteCarloEstimator  # noqa: E402
from plugins.stability.socp import SOCPEstimator  # noqa: E402

FACETS = (4, 8, 16)


def sphere_network(n: int, seed: int = 0, phi: float = 0.70):
    """The relaxed overcompressed sphere packing of ``seed`` with contacts
    deleted to saddle order N/32 (rattlers with 2 contacts)."""
    rng = np.random.default_rng(seed)
    diam = bidisperse_diameters(n)
    box = box_for_fraction(diam, phi, 3)
    pos, energy = relax(prerelax(rng.uniform(0.0, 1.0, (n, 3)) * box, diam, box), diam, box)
    net = network(Packing(pos, diam, box, energy=energy), 2)
    return order_m_network(net, max(1, n // 32), seed=1, min_contacts=2)


def jammed_network(n: int, seed: int, mu: float):
    """Trial ``seed`` of the jamming enumerator's sphere task (Cundall-Strack at
    ``mu``, FIRE, N = n, phi_start 0.45, task seed 2), frictional rattlers (2);
    None if that trial did not jam."""
    from framework.interfaces import EnumerationTask
    from plugins.contact_laws.cundall_strack import CundallStrack
    from plugins.enumerators.jamming import Jamming
    from plugins.minimizers.fire import Fire

    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}), minimizer=Fire(),
                           seed=2, count=seed + 1, d=3)
    rng = np.random.default_rng(np.random.SeedSequence(2).spawn(seed + 1)[seed])
    p = Jamming({"phi_start": 0.45}).jam_one(task, rng)
    if p.meta["status"] != "jammed":
        return None
    return network(p, 2)


def mc_table(args):
    """monte_carlo against socp (see the module docstring, ``--mc``)."""
    budgets = [tuple(int(v) for v in b.split("x")) for b in args.budgets]
    head = ["N", "packings", "null dim (median)", "socp s", "budget", "median excess", "max excess",
            "min excess", "mc <= 1.01 socp", "mc s"]
    if args.check:
        head += ["socp above lp_pyramid", "min mc / mu_lower - 1"]
    rows = []
    for n in args.n:
        nets = []
        for seed in args.seeds:
            if args.jammed is not None:
                net = jammed_network(n, seed, args.jammed)
            else:
                net = sphere_network(n, seed)
                if args.below_max is not None:
                    net = order_m_network(net, net.max_saddle_order - args.below_max, seed=1, min_contacts=2)
            if net is None:
                continue
            t_s, exact = timed(SOCPEstimator(), net, 1)
            if exact.status == "optimal":      # finite and exact: something to compare with
                proof = PyramidLPEstimator({"facets": 16}).mu_min(net) if args.check else None
                nets.append((net, exact, proof, t_s))
        if not nets:
            print(f"{n}: no packing with a finite socp value among seeds {args.seeds}", flush=True)
            continue
        for moves, restarts in budgets:
            excess, secs, dims, above_proof = [], [], [], []
            for net, exact, proof, _ in nets:
                t_m, r = timed(MonteCarloEstimator({"n_moves": moves, "restarts": restarts}), net, 1)
                excess.append(r.mu_min / exact.mu_min - 1.0 if exact.mu_min > 0 else r.mu_min)
                secs.append(t_m)
                dims.append(r.info.get("null_dim", 0))
                if proof is not None:
                    above_proof.append(r.mu_min / proof.info["mu_lower"] - 1.0)
            within = sum(e <= 0.01 for e in excess)
            row = [f"{n}", f"{len(nets)}", f"{statistics.median(dims):.0f}",
                   f"{statistics.median(t for *_, t in nets):.2f}", f"{moves}x{restarts}",
                   f"{statistics.median(excess):.2e}", f"{max(excess):.2e}", f"{min(excess):.1e}",
                   f"{within}/{len(nets)}", f"{statistics.median(secs):.2f}"]
            if args.check:
                # socp's value above lp_pyramid's checked certificate: not the minimum
                wrong = sum(e.mu_min > q.mu_min * (1 + 1e-8) for _, e, q, _ in nets)
                row += [f"{wrong}/{len(nets)}", f"{min(above_proof):.1e}"]
            rows.append(row)
            print(" | ".join(row), flush=True)
    print()
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(row) + " |")


def timed(est, net, repeats):
    times, result = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        result = est.mu_min(net)
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[32, 64, 128, 256])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mc", action="store_true", help="monte_carlo against socp instead of the lp_pyramid table")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--budgets", nargs="+", default=["5000x4", "25000x4"])
    ap.add_argument("--below-max", type=int, default=None)
    ap.add_argument("--jammed", type=float, default=None)
    ap.add_argument("--check", action="store_true",
                    help="--mc: also lp_pyramid (K = 16) per packing, a proof below and a certificate above")
    args = ap.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    if args.mc:
        MonteCarloEstimator({"n_moves": 100}).mu_min(sphere_network(32))      # numba compiled before timing
        mc_table(args)
        return
    rows = []
    for n in args.n:
        net = sphere_network(n)
        t_s, exact = timed(SOCPEstimator(), net, args.repeats)
        row = [f"{n}", f"{net.n_prime}", f"{net.n_contacts}", f"{net.saddle_order}",
               f"{exact.mu_min:.6f} ({exact.status})", f"{t_s:.2f}"]
        for k in FACETS:
            t_k, r = timed(PyramidLPEstimator({"facets": k}), net, args.repeats)
            lo = r.info["mu_lower"]
            inside = lo <= exact.mu_min * (1 + 1e-8) and exact.mu_min <= r.mu_min * (1 + 1e-8)
            row.append(f"{t_k:.2f} | {lo / exact.mu_min:.4f}-{r.mu_min / exact.mu_min:.4f} "
                       f"| {r.mu_min / lo - 1:.4f} (<= {1 / math.cos(math.pi / k) - 1:.3f}){'' if inside else ' !'}")
        rows.append(row)
        print(" | ".join(row), flush=True)
    head = ["N", "N'", "contacts", "m", "socp mu_min", "socp s"]
    for k in FACETS:
        head += [f"K={k} s", f"K={k} [lower, upper] / socp", f"K={k} width (bound)"]
    print()
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
