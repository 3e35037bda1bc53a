"""Freeze the 3D networks on which socp was not exact into socp_3d_cases.npz.

Run once, from the repository root (one core, ~30 s: numba compiles the
jamming enumerator and monte_carlo):

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python tests/data/make_socp_3d_cases.py

* ``bench64s2``: ``benchmarks/bench_mu_min_3d.py:sphere_network(64, 2)``
  (overcompressed spheres, contacts deleted to saddle order 2), where socp
  returned 0.9999 "optimal" against lp_pyramid's proven [0.3884, 0.3961];
* ``jammed16``: ``jammed_network(16, 0, 0.3)`` of the same bench (Cundall-Strack
  spheres at jamming onset, mu = 0.3, trial 0), where socp was 1.2e-5 above
  monte_carlo's checked certificate; that certificate (``jammed16/mc_f_n``,
  ``jammed16/mc_f_t``, monte_carlo 4 x 25000 moves) is stored too;
* ``jammed32s1``: ``jammed_network(32, 1, 1.0)`` (mu = 1, trial 1; it has free
  spins, N_c = 53 < 2N' = 54), which the first fix of the above called
  infeasible: its force-variable null-space retry at mu = 1e6 came back
  "optimal" with V < 1/2, while monte_carlo certifies 0.912 (stored as
  ``jammed32s1/mc_f_n``, ``jammed32s1/mc_f_t``, default budget).

Each network is stored field by field (``<name>/<field>`` of
:class:`framework.physics.packing.ContactNetwork`), so the tests rebuild it
without relaxing or jamming anything.
"""
from __future__ import annotations

import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from bench_mu_min_3d import jammed_network, sphere_network  # noqa: E402
from framework.physics.balance import check_certificate  # noqa: E402
from plugins.stability.monte_carlo import MonteCarloEstimator  # noqa: E402


def main():
    warnings.simplefilter("ignore", UserWarning)
    nets = {"bench64s2": sphere_network(64, 2), "jammed16": jammed_network(16, 0, 0.3),
            "jammed32s1": jammed_network(32, 1, 1.0)}
    out = {f"{name}/{f.name}": np.asarray(getattr(net, f.name))
           for name, net in nets.items() for f in dataclasses.fields(net)}
    mc = MonteCarloEstimator({"n_moves": 25000, "restarts": 4}).mu_min(nets["jammed16"])
    cert = check_certificate(nets["jammed16"], mc.f_n, mc.f_t)
    print(f"jammed16: monte_carlo {mc.mu_min!r}, checked ratio {cert.max_ratio!r}, residual {cert.residual:.1e}")
    out["jammed16/mc_f_n"], out["jammed16/mc_f_t"] = mc.f_n, mc.f_t
    mc = MonteCarloEstimator().mu_min(nets["jammed32s1"])
    cert = check_certificate(nets["jammed32s1"], mc.f_n, mc.f_t)
    print(f"jammed32s1: monte_carlo {mc.mu_min!r}, checked ratio {cert.max_ratio!r}, residual {cert.residual:.1e}")
    out["jammed32s1/mc_f_n"], out["jammed32s1/mc_f_t"] = mc.f_n, mc.f_t
    np.savez_compressed(Path(__file__).parent / "socp_3d_cases.npz", **out)


if __name__ == "__main__":
    main()
