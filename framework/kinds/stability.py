"""Experiment kind ``stability``: mu_min of stored packings with one or more
StabilityEstimator plugins, and the speed/accuracy trade between them.

The packings come from a stored experiment, chosen by a query (experiment
name, N, mu, m, status, a limit). Each (packing, estimator) gives one row of
``mu_min`` with the certificate forces; ``finalize`` writes per-(N, mu, m)
means as observables and, against the ``reference`` estimator, one
``benchmarks`` row per other estimator: its mean seconds and its mean and
largest error, so that a sweep of, say, Monte Carlo move counts is a
trade-off front in the database.

Non-finite results are kept and counted apart (see :class:`Stability`): inf
(no friction stabilises the network) is stored as inf, a failure (an
estimator that raised, or an invalid network) as value NULL with its reason
in ``status``; means and errors are over finite values and carry their own
counts.
"""
from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator
from sqlalchemy import select

from framework import plotting
from framework.config import (INF_OK, LIST_MAX, NAME_MAX, TRIALS_MAX, ConfigError, ConfigModel, ExperimentConfig,
                              FieldProblems, PluginRef)
from framework.experiments import ExperimentKind, Unit
from framework.physics.packing import ContactNetwork
from framework.store import (BenchmarkRow, MuMinRow, Observable, PackingRow, encode_array, parameters_key,
                             row_packing)


class PackingQuery(ConfigModel):
    """Which stored packings to analyse."""

    experiment: str = Field(min_length=1, max_length=NAME_MAX, description="name of a stored experiment with packings")
    n: list[int] | None = Field(None, max_length=LIST_MAX)
    mu: list[float] | None = Field(None, max_length=LIST_MAX, json_schema_extra=INF_OK)
    m: list[int] | None = Field(None, max_length=LIST_MAX)
    status: str | None = Field("jammed", description="packing status to keep (null: all)")
    limit: int | None = Field(None, ge=1, le=TRIALS_MAX, description="at most this many packings per (n, mu)")

    @field_validator("n", "mu", "m", mode="before")
    @classmethod
    def _listify(cls, v):
        return v if v is None or isinstance(v, (list, tuple)) else [v]


class StabilityConfig(ExperimentConfig):
    """Limits: at most LIST_MAX estimators; a unit of ``packings_per_unit``
    packings carries their positions to a worker and their certificate forces
    back (~100 N bytes per packing and estimator), so 10^4 packings per unit
    stay within a worker's memory at any stored N."""

    plugin_fields = {"estimators": "stability"}

    kind: Literal["stability"]
    packings: PackingQuery
    estimators: list[PluginRef] = Field(min_length=1, max_length=LIST_MAX,
                                        description="stability plugins to run on every packing")
    reference: int = Field(0, ge=0, lt=LIST_MAX, description="index in `estimators` of the most accurate one")
    min_contacts: Literal["auto", 2, 3, 4] = Field(
        "auto", description="rattler threshold: auto takes the source experiment's contact law, "
                            "in the packings' dimension (ContactLaw.min_contacts_in)")
    packings_per_unit: int = Field(20, ge=1, le=10_000)
    store_forces: bool = Field(True, description="store the certificate forces of every result")

    @model_validator(mode="after")
    def _reference_in_range(self):
        if self.reference >= len(self.estimators):
            raise FieldProblems([("reference", f"index {self.reference} but only {len(self.estimators)} "
                                  f"estimators (0 to {len(self.estimators) - 1} accepted)")])
        return self


def _select(store, q: PackingQuery) -> list[int]:
    exp = store.find_experiment(q.experiment)
    with store.sessions() as s:
        stmt = select(PackingRow.id, PackingRow.n, PackingRow.mu).where(PackingRow.experiment_id == exp.id)
        if q.n:
            stmt = stmt.where(PackingRow.n.in_(q.n))
        if q.mu:
            stmt = stmt.where(PackingRow.mu.in_(q.mu))
        if q.m:
            stmt = stmt.where(PackingRow.saddle_order.in_(q.m))
        if q.status:
            stmt = stmt.where(PackingRow.status == q.status)
        rows = list(s.execute(stmt.order_by(PackingRow.id)))
    if q.limit is None:
        return [r[0] for r in rows]
    kept, seen = [], {}
    for pid, n, mu in rows:
        if seen.get((n, mu), 0) < q.limit:
            seen[(n, mu)] = seen.get((n, mu), 0) + 1
            kept.append(pid)
    return kept


def _min_contacts(cfg: StabilityConfig, store, registry, d: int = 2) -> int:
    """The rattler threshold for packings of dimension ``d``."""
    if cfg.min_contacts != "auto":
        return int(cfg.min_contacts)
    src = store.find_experiment(cfg.packings.experiment)
    law = (src.config or {}).get("contact_law", {})
    name = law.get("name") if isinstance(law, dict) else law
    if not name:
        raise ConfigError("<config>", [f"min_contacts: experiment {src.name!r} names no contact law; "
                                       "set min_contacts: 2, 3 or 4 (got 'auto')"], cfg.name)
    return registry.get("contact_law", name).min_contacts_in(d)


def certificate_forces(res) -> np.ndarray:
    """The stored ``forces`` of a mu_min result, one column per contact:
    rows f_n, f_t (2, K) in 2D; f_n, f_t,x, f_t,y, f_t,z (4, K) in 3D."""
    return np.vstack([res.f_n, np.asarray(res.f_t).T])


def db_float(x) -> float | None:
    """A float for a nullable REAL column: NaN (a failed estimate) as NULL, inf kept."""
    x = float(x)
    return None if math.isnan(x) else x


def finite_summary(values) -> dict:
    """Counts of a list of mu_min values: finite, infinite (no friction
    stabilises the network) and failed (NaN / NULL: the estimator gave no number)."""
    v = np.array([np.nan if x is None else x for x in values], dtype=float)
    return {"count": int(v.size), "finite": int(np.isfinite(v).sum()), "infinite": int(np.isinf(v).sum()),
            "failed": int(np.isnan(v).sum())}


class Stability(ExperimentKind):
    """Summaries keep non-finite results apart: per (N, mu, m) and estimator,
    ``mu_min_mean/LABEL`` is the mean over the finite values with its standard
    error and ``count`` = the number of finite values; ``mu_min_infinite/LABEL``
    and ``mu_min_failed/LABEL`` hold how many were inf and how many failed
    (value = that number, count = all results of the group).  Against the
    reference, errors are taken over the packings where both are finite
    (``error_count``); ``both_infinite`` and ``one_infinite`` count the pairs
    left out, ``failed`` those where either estimate failed."""

    name = "stability"
    Config = StabilityConfig
    description = "mu_min of stored packings per StabilityEstimator; trade-off against a reference"
    plots = {"tradeoff": plotting.tradeoff}

    def check(self, cfg, store):
        from framework.plugins import default_registry

        if store.find_experiment(cfg.packings.experiment) is None:
            stored = sorted({e.name for e in store.experiments()})
            raise ConfigError("<config>", [f"packings.experiment: no stored experiment named "
                                           f"{cfg.packings.experiment!r}; run it first (stored: "
                                           f"{', '.join(stored) or 'none'})"], cfg.name)
        if not _select(store, cfg.packings):
            raise ConfigError("<config>", [f"packings: the query selects no packing of "
                                           f"{cfg.packings.experiment!r} (n, mu, m, status: "
                                           f"{cfg.packings.n}, {cfg.packings.mu}, {cfg.packings.m}, "
                                           f"{cfg.packings.status!r})"], cfg.name)
        _min_contacts(cfg, store, default_registry())

    def units(self, cfg, store):
        from framework.plugins import default_registry

        ids = _select(store, cfg.packings)
        thresholds = {d: _min_contacts(cfg, store, default_registry(), d) for d in (2, 3)}
        rows = {r.id: r for r in store.packings(store.find_experiment(cfg.packings.experiment).id, ids=ids)}
        per = cfg.packings_per_unit
        out = []
        for u in range(math.ceil(len(ids) / per)):
            chunk = ids[u * per:(u + 1) * per]
            payload = {"packings": []}
            for pid in chunk:
                p = row_packing(rows[pid])
                payload["packings"].append({"id": pid, "positions": p.positions, "diameters": p.diameters,
                                            "box": p.box, "min_contacts": thresholds[p.d]})
            out.append(Unit(f"packings={chunk[0]}..{chunk[-1]}", cfg.seed + u, payload))
        return out

    def execute(self, cfg, unit, registry):
        from framework.physics.packing import Packing

        estimators = [ref.create("stability", registry) for ref in cfg.estimators]
        results = []
        for item in unit.payload["packings"]:
            packing = Packing(item["positions"], item["diameters"], item["box"])
            # one network per packing, shared by every estimator
            net = ContactNetwork.from_packing(packing, item["min_contacts"])
            for ref, est in zip(cfg.estimators, estimators):
                t0 = time.perf_counter()
                try:
                    res = est.mu_min(net)
                    results.append((item["id"], ref, res.mu_min, res.status, res.residual, res.seconds,
                                    certificate_forces(res) if cfg.store_forces else None))
                except ValueError as exc:  # invalid network: a clear status, not a number
                    results.append((item["id"], ref, math.nan, f"invalid: {exc}", math.nan,
                                    time.perf_counter() - t0, None))
                except Exception as exc:   # noqa: BLE001 -- an estimator failure is a result, not a crash
                    results.append((item["id"], ref, math.nan, f"failed: {type(exc).__name__}: {exc}", math.nan,
                                    time.perf_counter() - t0, None))
        return results

    def persist(self, session, experiment, unit_row, result):
        for pid, ref, value, status, residual, seconds, forces in result:
            session.add(MuMinRow(experiment_id=experiment.id, unit_id=unit_row.id, packing_id=pid,
                                 estimator=ref.name, params=ref.params, value=db_float(value),
                                 status=str(status)[:200], residual=db_float(residual), seconds=float(seconds),
                                 forces=encode_array(forces)))

    def finalize(self, store, experiment, cfg):
        with store.sessions() as s:
            res = list(s.execute(
                select(MuMinRow.packing_id, MuMinRow.estimator, MuMinRow.params, MuMinRow.value,
                       MuMinRow.seconds, PackingRow.n, PackingRow.mu, PackingRow.saddle_order)
                .join(PackingRow, PackingRow.id == MuMinRow.packing_id)
                .where(MuMinRow.experiment_id == experiment.id)))
        labels = [_label(r) for r in cfg.estimators]
        by = {lab: {} for lab in labels}
        for pid, name, params, value, seconds, n, mu, m in res:
            value = math.nan if value is None else float(value)
            by[_label(PluginRef(name=name, params=params))][pid] = (value, seconds, n, mu, m)
        ref = labels[cfg.reference]
        summary = {"estimators": {}}
        with store.transaction() as s:
            s.query(Observable).filter(Observable.experiment_id == experiment.id).delete()
            s.query(BenchmarkRow).filter(BenchmarkRow.experiment_id == experiment.id).delete()
            for lab, est_cfg in zip(labels, cfg.estimators):
                rows = by[lab]
                groups = {}
                for value, seconds, n, mu, m in rows.values():
                    groups.setdefault((n, mu, m), []).append(value)
                for (n, mu, m), vals in sorted(groups.items()):
                    self._group_observables(s, experiment, lab, parameters_key(n=n, mu=mu, m=m), vals)
                entry = dict(self._against_reference(rows, by[ref]), **{
                    f"mu_min_{k}": v for k, v in finite_summary([r[0] for r in rows.values()]).items()})
                secs = np.array([r[1] for r in rows.values()])
                entry["seconds_mean"] = float(secs.mean()) if secs.size else None
                summary["estimators"][lab] = entry
                s.add(BenchmarkRow(experiment_id=experiment.id, subject=f"mu_min/{est_cfg.name}",
                                   setting={"estimator": est_cfg.name, "params": est_cfg.params, "label": lab},
                                   seconds=entry["seconds_mean"] or 0.0, error=entry["error_mean"],
                                   info={k: v for k, v in entry.items() if k not in ("seconds_mean", "error_mean")}
                                   | {"reference": ref}))
        return summary

    @staticmethod
    def _group_observables(s, experiment, lab, params, vals):
        v = np.asarray(vals, dtype=float)
        fin = v[np.isfinite(v)]
        s.add(Observable(experiment_id=experiment.id, observable=f"mu_min_mean/{lab}", parameters=params,
                         value=float(fin.mean()) if fin.size else math.nan,
                         error=float(fin.std(ddof=1) / np.sqrt(fin.size)) if fin.size > 1 else 0.0,
                         count=int(fin.size)))
        for what, k in (("infinite", int(np.isinf(v).sum())), ("failed", int(np.isnan(v).sum()))):
            if k:
                s.add(Observable(experiment_id=experiment.id, observable=f"mu_min_{what}/{lab}",
                                 parameters=params, value=float(k), error=0.0, count=int(v.size)))

    @staticmethod
    def _against_reference(rows: dict, reference: dict) -> dict:
        """|mu_min - mu_min(reference)| over the packings both estimated finitely;
        the other common packings counted by why they are left out."""
        common = [p for p in rows if p in reference]
        pairs = [(rows[p][0], reference[p][0]) for p in common]
        err = np.array([abs(a - b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)])
        return {"packings": len(rows), "compared": len(common),
                "error_count": int(err.size),
                "error_mean": float(err.mean()) if err.size else None,
                "error_max": float(err.max()) if err.size else None,
                "both_infinite": sum(1 for a, b in pairs if math.isinf(a) and math.isinf(b)),
                "one_infinite": sum(1 for a, b in pairs if math.isinf(a) != math.isinf(b)
                                    and not (math.isnan(a) or math.isnan(b))),
                "failed": sum(1 for a, b in pairs if math.isnan(a) or math.isnan(b))}


def _label(ref: PluginRef) -> str:
    """A short, stable label of an estimator and its non-default params."""
    import json

    return f"{ref.name}:{json.dumps(ref.params, sort_keys=True)}"
