"""Experiment kind ``jamming_ensemble``: packings at jamming onset over a grid
of N and mu, every packing stored, distinct packings grouped.

Work units: for each (N, mu), ``ceil(trials / trials_per_unit)`` units of
``trials_per_unit`` trials each; unit seeds derive from the master seed and
(N, mu index, unit index) through numpy's SeedSequence, so every unit is
independent and reproducible on its own.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from framework import plotting
from framework.config import (INF_OK, LIST_MAX, N_MAX, PER_UNIT_MAX, RUN_MEMORY, TRIALS_MAX, WORKER_MEMORY,
                              ConfigModel, ExperimentConfig, FieldProblems, PluginRef, packing_row_bytes)
from framework.experiments import ExperimentKind, Unit
from framework.interfaces import EnumerationTask
from framework.physics.packing import bidisperse_diameters, group_distinct, isostatic_contacts, observe
from framework.plugins import default_registry
from framework.store import Observable, PackingRow, decode_array, decode_dict, packing_row, parameters_key


class Grouping(ConfigModel):
    """When two packings are the same: same N', |d phi_J| <= phi_tol and the
    sorted distance-matrix spectra of the non-rattlers within spectrum_tol.

    Defaults: at the V/N window 1e-16..2e-16 overlaps are ~1e-8, so phi_J is
    reproducible to ~1e-8; distinct N = 6 packings differ in phi_J by
    > 1e-4.  1e-6 sits between the two with two decades either side.
    """

    phi_tol: float = Field(1e-6, gt=0, lt=0.1)
    spectrum_tol: float = Field(1e-5, gt=0, lt=1.0)


class JammingEnsembleConfig(ExperimentConfig):
    """Limits (framework/config.py): N <= N_MAX = 4096, where one packing's
    distance-matrix spectrum needs ~56 N^2 bytes (0.94 GB) of a worker's 1 GiB;
    trials <= 10^7 per (N, mu); and all the packings of the run, held by
    finalize at ~(2 KB + 256 N bytes) each, within 4 GiB."""

    plugin_fields = {"contact_law": "contact_law", "minimizer": "minimizer", "enumerator": "enumerator"}
    hash_omits_default = frozenset({"d"})

    kind: Literal["jamming_ensemble"]
    d: Literal[2, 3] = Field(2, description="dimension of the scene: bidisperse disks in a square cell (2) or "
                                            "spheres in a cubic cell (3)")
    n: list[int] = Field(min_length=1, max_length=LIST_MAX,
                         description=f"system sizes (even, 4 to {N_MAX}: a packing's distance-matrix spectrum "
                                     "takes ~56 N^2 bytes, 0.94 GB at the limit)")
    mu: list[float] = Field([0.0], min_length=1, max_length=LIST_MAX, json_schema_extra=INF_OK,
                            description="friction coefficients (>= 0; inf means no sliding)")
    diameter_ratio: float = Field(1.4, gt=1.0, le=10.0)
    trials: int = Field(ge=1, le=TRIALS_MAX, description=f"trials per (N, mu), 1 to {TRIALS_MAX:.0e}; all the "
                        "run's packings must also fit finalize's 4 GiB (~2 KB + 256 N bytes each)")
    trials_per_unit: int = Field(50, ge=1, le=PER_UNIT_MAX, description="trials in one work unit (one "
                                 "transaction; its packings within a worker's 1 GiB)")
    contact_law: PluginRef = PluginRef(name="frictionless")
    minimizer: PluginRef = PluginRef(name="fire")
    enumerator: PluginRef = PluginRef(name="jamming")
    grouping: Grouping = Grouping()
    store_contact_forces: bool = Field(True, description=(
        "store per-contact pairs, shifts, distances, f_n, f_t, sliding with every packing; false saves "
        "~1.5 kB per N = 30 Cundall-Strack packing (~31 bytes per contact, compressed; the other "
        "arrays take ~2.6 kB), keeping only the sliding fraction"))

    @field_validator("n", "mu", mode="before")
    @classmethod
    def _listify(cls, v):
        return v if isinstance(v, (list, tuple)) else [v]

    @model_validator(mode="before")
    @classmethod
    def _mu_only_in_the_grid(cls, data):
        law = data.get("contact_law") if isinstance(data, dict) else None
        if isinstance(law, dict) and isinstance(law.get("params"), dict) and "mu" in law["params"]:
            raise FieldProblems([("contact_law.params.mu", "set friction with the top-level `mu` list "
                                  "(one value or a grid), not in the contact law's params")])
        return data

    @field_validator("n")
    @classmethod
    def _even(cls, ns):
        for n in ns:
            if n < 4 or n % 2 or n > N_MAX:
                raise ValueError(f"N must be an even integer from 4 to {N_MAX} for the 50/50 bidisperse mix "
                                 f"(a packing's spectrum takes ~56 N^2 bytes) (got {n})")
        return ns

    @field_validator("mu")
    @classmethod
    def _mu(cls, mus):
        for m in mus:
            if not m >= 0:
                raise ValueError(f"mu must be >= 0 (0 to inf accepted, got {m})")
        if len(set(mus)) != len(mus):
            raise ValueError(f"mu lists a value twice: {mus}")
        return mus

    @field_validator("n")
    @classmethod
    def _distinct_n(cls, ns):
        if len(set(ns)) != len(ns):
            raise ValueError(f"n lists a value twice: {ns}")
        return ns

    @model_validator(mode="after")
    def _fits_in_memory(self):
        """All the run's packings, as finalize holds them, within RUN_MEMORY;
        one unit's, as a worker returns them, within WORKER_MEMORY."""
        total = sum(self.trials * len(self.mu) * packing_row_bytes(n) for n in self.n)
        if total > RUN_MEMORY:
            raise FieldProblems([("trials", f"{self.trials} trials x {len(self.mu)} mu x N in {self.n} makes "
                                  f"~{total / 2 ** 30:.1f} GiB of packings for finalize to hold (~2 KB + 256 N "
                                  f"bytes each); at most {RUN_MEMORY // 2 ** 30} GiB: fewer trials, mu or N, "
                                  "or several experiments")])
        unit = min(self.trials_per_unit, self.trials) * packing_row_bytes(max(self.n))
        if unit > WORKER_MEMORY:
            raise FieldProblems([("trials_per_unit", f"{self.trials_per_unit} packings of N = {max(self.n)} "
                                  f"make ~{unit / 2 ** 30:.1f} GiB in one unit; at most "
                                  f"{WORKER_MEMORY // 2 ** 30} GiB: use fewer trials per unit")])
        return self

    @model_validator(mode="after")
    def _law_and_minimizer_fit(self, info: ValidationInfo):
        registry = (info.context or {}).get("registry") or default_registry()
        law_cls = registry.get("contact_law", self.contact_law.name)
        if "mu" not in law_cls.Params.model_fields and any(m != 0 for m in self.mu):
            raise FieldProblems([("mu", f"contact law {self.contact_law.name!r} has no friction; "
                                  f"use mu: [0] or a frictional law (got {self.mu})")])
        if "mu" in law_cls.Params.model_fields:
            # the grid sets mu; the law's own default must not sit in the stored config
            params = {k: v for k, v in self.contact_law.params.items() if k != "mu"}
            object.__setattr__(self, "contact_law", PluginRef(name=self.contact_law.name, params=params))
        minimizer = self.minimizer.create("minimizer", registry)
        for mu in self.mu:
            law = _law_for(self, mu, registry).uses()
            if not minimizer.supports(law):
                raise FieldProblems([("minimizer", f"{self.minimizer.name!r} cannot serve contact law "
                                      f"{law.name!r} at mu = {mu} (it needs rotations or history); "
                                      f"available: {', '.join(registry.names('minimizer'))}")])
        return self


def _law_for(cfg: JammingEnsembleConfig, mu: float, registry):
    cls = registry.get("contact_law", cfg.contact_law.name)
    params = dict(cfg.contact_law.params)
    if "mu" in cls.Params.model_fields:
        params["mu"] = mu
    return cls(params)


class JammingEnsemble(ExperimentKind):
    name = "jamming_ensemble"
    Config = JammingEnsembleConfig
    description = "packings at jamming onset over N and mu; distinct packings grouped"
    plots = {"q2_phi": plotting.q2_phi, "z_mu": plotting.ensemble_z_mu, "P_m": plotting.ensemble_pm}

    def units(self, cfg, store):
        out = []
        per = cfg.trials_per_unit
        for n in cfg.n:
            for k_mu, mu in enumerate(cfg.mu):
                for u in range(math.ceil(cfg.trials / per)):
                    seed = int(np.random.SeedSequence([cfg.seed, n, k_mu, u]).generate_state(1, np.uint64)[0] >> np.uint64(1))
                    count = min(per, cfg.trials - u * per)
                    out.append(Unit(f"n={n}/mu={mu!r}/u={u}", seed, {"n": n, "mu": mu, "count": count}))
        return out

    def schedule(self, cfg, units):
        """Largest N first, then largest mu: a packing costs more the larger
        both are (docs/performance.md), so the slowest units start first and
        the run does not end on one worker's long tail."""
        rank = {mu: k for k, mu in enumerate(sorted(cfg.mu))}
        return sorted(units, key=lambda u: (-u.payload["n"], -rank[u.payload["mu"]]))

    def execute(self, cfg, unit, registry):
        n, mu = unit.payload["n"], unit.payload["mu"]
        law = _law_for(cfg, mu, registry)
        minimizer = cfg.minimizer.create("minimizer", registry)
        enumerator = cfg.enumerator.create("enumerator", registry)
        task = EnumerationTask(n=n, diameters=bidisperse_diameters(n, cfg.diameter_ratio), law=law,
                               minimizer=minimizer, seed=unit.seed, count=unit.payload["count"], d=cfg.d)
        results = []
        served = law.uses()
        for packing in enumerator.generate(task):
            cf = packing.contact_forces
            if cfg.store_contact_forces and cf is None:
                packing = packing.with_(contact_forces=served.contact_forces(packing))
            elif not cfg.store_contact_forces and cf is not None:
                # per-contact forces are stored only when asked for; keep the summary
                packing.meta["sliding_fraction"] = float(np.mean(cf["sliding"])) if len(cf["sliding"]) else 0.0
                packing = packing.with_(contact_forces=None)
            net, obs = observe(packing, served.min_contacts_in(packing.d))
            results.append((packing, net, obs))
        return results

    def persist(self, session, experiment, unit_row, result):
        for packing, net, obs in result:
            session.add(packing_row(packing, net, obs, experiment_id=experiment.id, unit_id=unit_row.id,
                                    trial=int(packing.meta.get("trial", 0))))

    def finalize(self, store, experiment, cfg):
        # labels in order of first appearance over (unit, trial), not over row ids:
        # runs that share the units commit them in any order
        order = {u.key: k for k, u in enumerate(self.units(cfg, store))}
        keys = store.unit_keys(experiment.id)
        rows = sorted(store.packings(experiment.id), key=lambda r: (order.get(keys[r.unit_id], len(order)), r.trial))
        summary = {"groups": []}
        with store.transaction() as s:
            s.query(Observable).filter(Observable.experiment_id == experiment.id).delete()
            for n in cfg.n:
                for mu in cfg.mu:
                    group = [r for r in rows if r.n == n and r.mu == float(mu)]
                    summary["groups"].append(self._summarise(s, experiment, cfg, n, mu, group))
        return summary

    def _summarise(self, s, experiment, cfg, n, mu, group):
        ok = [r for r in group if r.status == "jammed"]
        labels = group_distinct(np.array([r.phi for r in ok]), [decode_array(r.spectrum) for r in ok],
                                np.array([r.n_prime for r in ok]), cfg.grouping.phi_tol, cfg.grouping.spectrum_tol)
        for r, lab in zip(ok, labels):
            s.query(PackingRow).filter(PackingRow.id == r.id).update({"family": int(lab)})
        m0 = {int(lab) for r, lab in zip(ok, labels) if r.saddle_order == 0}
        params = parameters_key(n=n, mu=mu)
        count = len(ok)

        def add(name, values, error=None, count_=None):
            values = np.asarray(values, dtype=float)
            if values.size == 0:
                return None
            val = float(values.mean())
            err = float(values.std(ddof=1) / np.sqrt(values.size)) if (error is None and values.size > 1) else float(error or 0.0)
            s.add(Observable(experiment_id=experiment.id, observable=name, parameters=params, value=val,
                             error=err, count=int(count_ if count_ is not None else values.size)))
            return val

        out = {"n": n, "mu": mu, "trials": len(group), "jammed": count,
               "distinct": int(labels.max() + 1) if count else 0, "N_s": len(m0)}
        s.add(Observable(experiment_id=experiment.id, observable="N_s", parameters=params, value=float(len(m0)),
                         error=0.0, count=count))
        s.add(Observable(experiment_id=experiment.id, observable="distinct", parameters=params,
                         value=float(out["distinct"]), error=0.0, count=count))
        out["z_mean"] = add("z_mean", [r.z for r in ok])
        out["m_mean"] = add("m_mean", [r.saddle_order for r in ok])
        out["phi_mean"] = add("phi_mean", [r.phi for r in ok])
        out["rattler_fraction"] = add("rattler_fraction", [1 - r.n_prime / r.n for r in ok])
        out["isostatic_fraction"] = add("isostatic_fraction",
                                        [r.n_prime > 0 and r.n_contacts == isostatic_contacts(r.n_prime, cfg.d) for r in ok])
        out["in_window_fraction"] = add("in_window_fraction", [_in_window(r) for r in ok])
        out["sliding_fraction"] = add("sliding_fraction", [x for x in (_sliding(r) for r in ok) if x is not None])
        ms = np.array([r.saddle_order for r in ok], dtype=int)
        out["P_m"] = {}
        for m in sorted(set(ms.tolist())):
            p = float(np.mean(ms == m))
            err = float(np.sqrt(p * (1 - p) / len(ms)))
            s.add(Observable(experiment_id=experiment.id, observable="P_m", parameters=parameters_key(n=n, mu=mu, m=m),
                             value=p, error=err, count=int(np.sum(ms == m))))
            out["P_m"][str(m)] = p
        return out


def _sliding(row) -> float | None:
    """Fraction of a packing's contacts that slide (|f_t| = mu f_n within the law's tolerance)."""
    if row.contact_forces is not None:
        sliding = decode_dict(row.contact_forces)["sliding"]
        return float(np.mean(sliding)) if sliding.size else 0.0
    return (row.meta or {}).get("sliding_fraction")


def _in_window(row) -> bool:
    """Whether V/N lies in the energy window the enumerator recorded."""
    lo, hi = (row.meta or {}).get("window", (0.0, float("inf")))
    return bool(lo < row.energy / row.n < hi)
