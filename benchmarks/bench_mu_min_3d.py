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
    args = ap.parse_args()
    warnings.simplefilter("ignore", UserWarning)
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
