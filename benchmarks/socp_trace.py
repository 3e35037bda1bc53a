"""socp's bisection, step by step, on the stored 3D networks where it once was not exact.

The networks of tests/data/socp_3d_cases.npz (tests/data/make_socp_3d_cases.py):
``bench64s2`` (benchmarks/bench_mu_min_3d.py:sphere_network(64, 2)) and
``jammed16`` (jammed_network(16, 0, 0.3), with monte_carlo's certificate).
For each clarabel solve of a decision: the friction, the formulation
(``force``, ``force/unit rows``, ``force/no equilibration``, ``angle``),
clarabel's status, V and the outcome ("stable" when the checked forces were
accepted, else "-": unstable if optimal with V < 1/2, otherwise rejected).
Then socp's result against lp_pyramid (K = 16, a proven bracket) and, for
jammed16, the stored monte_carlo certificate (checked here).  The solves
are traced by wrapping the module's own functions; nothing in socp changes::

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/socp_trace.py [bench64s2 jammed16] [--facets 16]
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import plugins.stability.socp as socp  # noqa: E402
from framework.physics.balance import check_certificate  # noqa: E402
from plugins.stability.lp import PyramidLPEstimator  # noqa: E402
from test_stability_3d import CASES, stored_network  # noqa: E402

TRACE: list[dict] = []


def traced():
    """Wrap _decision_program, _clarabel and repair_certificate to record every decision solve."""
    make, solve, repair = socp._decision_program, socp._clarabel, socp.repair_certificate

    def decision_program(cp, prob, form="force"):
        problem, set_mu, forces = make(cp, prob, form)
        label = form + ("/unit rows" if prob.__class__.__name__ == "SimpleNamespace" else "")

        def set_traced(value):
            TRACE.append({"mu": value, "form": label, "problem": problem})
            set_mu(value)
        return problem, set_traced, forces

    def clarabel(cp, problem, tol, **settings):
        ok = solve(cp, problem, tol, **settings)
        if TRACE and TRACE[-1].get("problem") is problem:
            e = TRACE[-1]
            e.update(status=problem.status if ok else "SolverError", V=problem.value if ok else None)
            if settings:
                e["form"] += "/no equilibration"
        return ok

    def repair_certificate(*args, **kw):
        if TRACE and "status" in TRACE[-1]:
            TRACE[-1]["stable"] = True
        return repair(*args, **kw)

    socp._decision_program, socp._clarabel, socp.repair_certificate = decision_program, clarabel, repair_certificate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("names", nargs="*", default=["bench64s2", "jammed16"])
    ap.add_argument("--facets", type=int, default=16)
    args = ap.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    traced()
    for name in args.names:
        net = stored_network(name)
        TRACE.clear()
        r = socp.SOCPEstimator().mu_min(net)
        print(f"== {name}: {len(TRACE)} decision solves")
        for e in (e for e in TRACE if "status" in e):
            v = "-" if e["V"] is None else f"{e['V']:.3g}"
            print(f"  mu = {e['mu']:.10g}  {e['form']:28s} {e['status']:20s} V = {v:9s} "
                  f"{'stable' if e.get('stable') else '-'}")
        info = {k: v for k, v in r.info.items() if k != "undecided_mu"}
        print(f"socp: mu_min = {r.mu_min!r} ({r.status}), {info}")
        q = PyramidLPEstimator({"facets": args.facets}).mu_min(net)
        print(f"lp_pyramid K = {args.facets}: [{q.info['mu_lower']!r}, {q.mu_min!r}]")
        if name == "jammed16":
            z = np.load(CASES)
            mc = check_certificate(net, z["jammed16/mc_f_n"], z["jammed16/mc_f_t"])
            print(f"monte_carlo certificate (stored, checked): {mc.max_ratio!r} (residual {mc.residual:.1e}); "
                  f"socp / mc - 1 = {r.mu_min / mc.max_ratio - 1:.2e}")


if __name__ == "__main__":
    main()
