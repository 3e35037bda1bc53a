"""How V_1/mu and V_2/mu^2 at small mu, and the small-mu slopes, move when
the spring network's resolution knobs are halved (or the fan's rays doubled),
when branches stop at spring-tension ends, and without nodes at the zeros.

    .venv/bin/python benchmarks/spring_network_convergence.py DB_URL [--workers W] [families ...]

DB_URL must hold ``n6_frictionless`` (the parents).  The shipped
``experiments/n6_spring_network.yaml`` is run on the chosen parent families
(default 0 1 2 3) once as it is and once per variant below, each as its own
experiment (``sn_conv_<variant>``) so that ``families compare`` sets any two
side by side; the table printed here gives, per variant, the relative change
of V_m(mu)/mu^m at the experiment's ``prefactor_mu`` against the shipped
settings, the slopes, and the run's unit seconds (as stored in work_units;
units run serially or on a pool of W worker processes).
"""
from __future__ import annotations

import copy
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from framework.config import parse_config, read_yaml  # noqa: E402
from framework.execution import ProcessExecutor, SerialExecutor  # noqa: E402
from framework.experiments import experiment_kinds, run_experiment  # noqa: E402
from framework.plugins import default_registry  # noqa: E402
from framework.store import Store  # noqa: E402

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(HERE, "experiments", "n6_spring_network.yaml")


def variants(params: dict) -> dict[str, dict]:
    return {
        "shipped": {},
        "ds_half": {"ds": params["ds"] / 2},
        "dlambda_half": {"dlambda": params["dlambda"] / 2},
        "rays_double": {"fan_rays": params["fan_rays"] * 2},
        "rings_plus2": {"fan_rings": params["fan_rings"] + 2},
        "refine_plus2": {"event_refine": params["event_refine"] + 2},
        "tension_spring": {"tension": "spring"},
        "no_zero_nodes": {"events": False, "fans": False},
    }


def main(url: str, families: list[int], workers: int = 1) -> None:
    reg = default_registry()
    kinds = experiment_kinds(reg)
    base = read_yaml(SHIPPED)
    store = Store(url)
    rows = {}
    for name, change in variants(base["enumerator"]["params"]).items():
        raw = copy.deepcopy(base)
        raw["name"] = f"sn_conv_{name}"
        raw["parents"]["families"] = families
        raw["enumerator"]["params"].update(change)
        raw.pop("figures", None)
        cfg = parse_config(raw, SHIPPED, kinds, reg)
        executor = ProcessExecutor(workers) if workers > 1 else SerialExecutor()
        exp = run_experiment(cfg, store, executor, progress=False, registry=reg, figures=False)
        # unit seconds as stored: the run's cost, also when it was resumed from the store
        _, cost = store.sql("select sum(seconds) from work_units where experiment_id = :e", {"e": exp.id})
        wall = float(cost[0][0] or 0.0)
        obs = {(o.observable, o.parameters): o for o in store.observables(exp.id)}
        # no volume_prefactor observable: V_m = 0 at prefactor_mu (NaN)
        pref = {m: next((o.value for (k, p), o in obs.items() if k == "volume_prefactor"
                         and f'"m": {m}' in p and '"measure": "configuration"' in p), float("nan"))
                for m in (1, 2)}
        slopes = {(m, o.parameters): o.value for (k, p), o in obs.items() if k == "volume_slope"
                  and '"measure": "configuration"' in p for m in (1, 2) if f'"m": {m}' in p}
        rows[name] = (pref, slopes, wall, change)
    ref = rows["shipped"][0]
    print(f"parents: families {families}; V_m/mu^m at prefactor_mu = {base.get('prefactor_mu', 1e-3)}, "
          "configuration measure, genuine branches")
    print(f"{'variant':14s} {'change':28s} {'V1/mu':>10s} {'dV1':>8s} {'V2/mu^2':>10s} {'dV2':>8s} {'seconds':>8s}")
    for name, (pref, slopes, wall, change) in rows.items():
        d1 = pref[1] / ref[1] - 1.0
        d2 = pref[2] / ref[2] - 1.0
        print(f"{name:14s} {str(change):28s} {pref[1]:10.5g} {d1:+8.2%} {pref[2]:10.5g} {d2:+8.2%} {wall:8.1f}")
    print("\nslopes of log V_m^(1/m) against log mu (configuration):")
    for name, (_, slopes, _, _) in rows.items():
        print(f"  {name:14s} " + "; ".join(f"m={m} {p}: {v:.4f}" for (m, p), v in sorted(slopes.items())))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    args = sys.argv[2:]
    workers = 1
    if "--workers" in args:
        i = args.index("--workers")
        workers = int(args[i + 1])
        del args[i:i + 2]
    main(sys.argv[1], [int(a) for a in args] or [0, 1, 2, 3], workers)
