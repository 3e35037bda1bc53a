"""lp on the nodes of spring-network units: started from phi = 0 (``mu_min``)
against started near the previous node's value (``mu_min_near``, as the
spring_network kind does), and the gap between each certificate and its
proven lower end (docs/stability.md, 'Tolerances', 'A start near the answer').

    .venv/bin/python benchmarks/lp_start_gaps.py --db sqlite:////path/with/n6_frictionless.db
        [--units parent=3/m=2/branches=32-48 parent=27/m=1]

Traces each unit's branches once, then runs both ways on the same kept
networks and prints per unit: networks, CPU seconds, mean LP solves, the
largest relative difference of mu_min between the two ways, and, over the
networks with 0 < mu_min < inf, how many gaps (mu_min - mu_lower) / mu_min
exceed 1e-7 and 1e-4, and the largest.  With ``PYTHONPATH`` an older
checkout (before ``mu_min_near``) it measures that code's ``mu_min`` only:

    git worktree add /tmp/old f52db10
    PYTHONPATH=/tmp/old .venv/bin/python benchmarks/lp_start_gaps.py --db ...
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

if not any(Path(p).joinpath("framework").is_dir() for p in sys.path[1:] if p):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.experiments import experiment_kinds, load  # noqa: E402
from framework.physics.balance import BalanceError  # noqa: E402
from framework.physics.packing import Packing  # noqa: E402
from framework.plugins import default_registry  # noqa: E402
from framework.store import Store  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]   # its experiments/n6_spring_network.yaml


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--units", nargs="+", default=["parent=3/m=2/branches=32-48", "parent=27/m=1"])
    args = ap.parse_args(argv)
    reg = default_registry()
    cfg = load(ROOT / "experiments" / "n6_spring_network.yaml", reg)
    kind = experiment_kinds(reg)["spring_network"]
    units = {u.key: u for u in kind.units(cfg, Store(args.db, create=False))}
    enum, est = cfg.enumerator.create("enumerator", reg), cfg.stability.create("stability", reg)
    print("| unit | way | networks | CPU s | mean LPs | max rel d mu_min | gaps > 1e-7 | gaps > 1e-4 | max gap |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for key in args.units:
        pl = units[key].payload
        parent = Packing(np.array(pl["positions"]), np.array(pl["diameters"]), np.array(pl["box"]))
        branches = [[br.system.kept_network(nd.u) for nd in br.nodes]
                    for br in enum.trace_parent(parent, pl["m"], None, None, pl["first"], pl["count"])]
        base = None
        # code from before mu_min_near (PYTHONPATH of an older checkout): the first way only
        for way in ("mu_min", "mu_min_near")[:2 if hasattr(est, "mu_min_near") else 1]:
            t0, res = time.process_time(), []
            for nets in branches:
                near = None
                for net in nets:
                    try:
                        r = est.mu_min(net) if way == "mu_min" or near is None else est.mu_min_near(net, near)
                    except BalanceError:
                        r = None
                    res.append(r)
                    if r is not None and math.isfinite(r.mu_min) and r.mu_min > 0.0:
                        near = r.mu_min
            cpu = time.process_time() - t0
            ok = [r for r in res if r is not None]
            gaps = np.array([(r.mu_min - r.info["mu_lower"]) / r.mu_min for r in ok
                             if math.isfinite(r.mu_min) and r.mu_min > 0.0])
            if base is None:
                base, diff = res, "-"
            else:
                d = [abs(a.mu_min - b.mu_min) / max(abs(a.mu_min), abs(b.mu_min))
                     for a, b in zip(base, res) if a is not None and b is not None
                     and math.isfinite(a.mu_min) and math.isfinite(b.mu_min) and a.mu_min != b.mu_min]
                diff = f"{max(d, default=0.0):.1e}"
            print(f"| {key} | {way} | {len(res)} | {cpu:.2f} | {np.mean([r.info.get('lp_solves', 0) for r in ok]):.2f} "
                  f"| {diff} | {int((gaps > 1e-7).sum())} of {gaps.size} | {int((gaps > 1e-4).sum())} | "
                  f"{gaps.max(initial=0.0):.1e} |", flush=True)


if __name__ == "__main__":
    main()
