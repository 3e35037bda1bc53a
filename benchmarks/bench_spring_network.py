"""Seconds per branch point of the two spring-network solvers, side by side
in one run, at N = 6 and N = 30, with their accuracy.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_spring_network.py [branches]

For each N one m = 0 frictionless parent is jammed (seeded), and the first
``branches`` (default 3) m = 1 branches are traced by

* ``direct``  pseudo-arclength continuation, ds = 5e-3 (Newton, numpy);
* ``springs`` springs + compression/decompression at every point,
  dlambda = 1e-2 (numba jam + FIRE), ends bisected in lambda;

and timed (the numba compile is paid by a warm-up branch first and
reported separately).  "s/point" is trace seconds over branch nodes; the
points of the two solvers are not the same (arclength grid vs lambda grid),
so the accuracy columns are the largest constraint violation |r/s - lambda|
of the points and the largest distance in (positions, L) between the
springs points and the direct solution at the same lambda.  mu_min (LP) per
point is timed once per N, since the experiment pays it for either solver.
"""
from __future__ import annotations

import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
warnings.filterwarnings("ignore", category=RuntimeWarning)

from framework.interfaces import EnumerationTask  # noqa: E402
from framework.physics.packing import bidisperse_diameters, observe  # noqa: E402
from plugins.contact_laws.frictionless import Frictionless  # noqa: E402
from plugins.enumerators.continuation import Tracer  # noqa: E402
from plugins.enumerators.jamming import Jamming  # noqa: E402
from plugins.enumerators.spring_network import SpringNetwork  # noqa: E402
from plugins.minimizers.fire import Fire  # noqa: E402


def parent(n: int, seed: int):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=Frictionless(), minimizer=Fire(),
                           seed=seed, count=20)
    for p in Jamming().generate(task):
        _, obs = observe(p, 3)
        if p.meta["status"] == "jammed" and obs.saddle_order == 0:
            return p
    raise RuntimeError(f"no m = 0 packing of N = {n} in 20 trials")


def bench(n: int, branches: int):
    p = parent(n, seed=3)
    direct = SpringNetwork({"ds": 5e-3})
    springs = SpringNetwork({"solver": "springs", "dlambda": 1e-2})
    law, fire = Frictionless(), Fire()
    base = direct.system(p)
    t = time.perf_counter()
    springs.trace(base.with_broken((0,)), fire, law)   # compile
    compile_s = time.perf_counter() - t
    rows = []
    lp = None
    try:
        from plugins.stability.lp import LPEstimator

        lp = LPEstimator()
    except ImportError:
        pass
    for name, enum in (("direct", direct), ("springs", springs)):
        nodes, secs, err, dist = 0, 0.0, 0.0, 0.0
        for b in range(min(branches, base.k)):
            sysm = base.with_broken((b,))
            t = time.perf_counter()
            br = enum.trace(sysm, fire, law)
            secs += time.perf_counter() - t
            nodes += len(br.nodes)
            err = max(err, max(sysm.constraint_error(nd.u, nd.lam) for nd in br.nodes))
            if name == "springs":
                ref = direct.trace(sysm)
                tr = Tracer(sysm, direct.params)
                lam_d = np.array([nd.lam[0] for nd in ref.nodes])
                for nd in br.nodes:
                    k = int(np.argmin(np.abs(lam_d - nd.lam[0])))
                    u, ok = tr.newton(ref.nodes[k].u, nd.lam)
                    if ok:
                        dist = max(dist, float(np.max(np.abs(u - nd.u))))
        rows.append((n, name, nodes, secs / nodes, err, dist if name == "springs" else 0.0))
    lp_s = float("nan")
    if lp is not None:
        br = direct.trace(base.with_broken((0,)))
        t = time.perf_counter()
        for nd in br.nodes:
            lp.mu_min(br.system.kept_network(nd.u))
        lp_s = (time.perf_counter() - t) / len(br.nodes)
    return rows, compile_s, lp_s, base


def main():
    branches = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    print(f"{'N':>4} {'solver':>8} {'points':>7} {'s/point':>10} {'max|r/s-lam|':>13} {'max|du| vs direct':>18}")
    for n in (6, 30):
        rows, compile_s, lp_s, base = bench(n, branches)
        for r in rows:
            print(f"{r[0]:>4} {r[1]:>8} {r[2]:>7} {r[3]:>10.2e} {r[4]:>13.1e} {r[5]:>18.1e}")
        print(f"     N' = {base.n_prime}, N_c^0 = {base.k}; springs first-call (compile + one branch) "
              f"{compile_s:.2f} s; mu_min (lp) {lp_s:.2e} s/point")


if __name__ == "__main__":
    main()
