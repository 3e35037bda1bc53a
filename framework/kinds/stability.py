"""Experiment kind ``stability``: mu_min of stored packings with one or more
StabilityEstimator plugins, and the speed/accuracy trade between them.

The packings come from a stored experiment, chosen by a query (experiment
name, N, mu, m, status, a limit). Each (packing, estimator) gives one row of
``mu_min`` with the certificate forces; ``finalize`` writes per-(N, mu, m)
means as observables and, against the ``reference`` estimator, one
``benchmarks`` row per other estimator: its mean seconds and its mean and
largest error, so that a sweep of, say, Monte Carlo move counts is a
trade-off front in the database.
"""
from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy import select

from framework import plotting
from framework.config import ConfigError, ExperimentConfig, PluginRef
from framework.experiments import ExperimentKind, Unit
from framework.packing import ContactNetwork
from framework.store import (BenchmarkRow, MuMinRow, Observable, PackingRow, encode_array, parameters_key,
                             row_packing)


class PackingQuery(BaseModel):
    """Which stored packings to analyse."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    experiment: str = Field(min_length=1, description="name of a stored experiment with packings")
    n: list[int] | None = None
    mu: list[float] | None = None
    m: list[int] | None = None
    status: str | None = Field("jammed", description="packing status to keep (null: all)")
    limit: int | None = Field(None, ge=1, description="at most this many packings per (n, mu)")

    @field_validator("n", "mu", "m", mode="before")
    @classmethod
    def _listify(cls, v):
        return v if v is None or isinstance(v, (list, tuple)) else [v]


class StabilityConfig(ExperimentConfig):
    plugin_fields = {"estimators": "stability"}

    kind: Literal["stability"]
    packings: PackingQuery
    estimators: list[PluginRef] = Field(min_length=1, description="stability plugins to run on every packing")
    reference: int = Field(0, ge=0, description="index in `estimators` of the most accurate one")
    min_contacts: Literal["auto", 2, 3] = Field(
        "auto", description="rattler threshold: auto takes the source experiment's contact law")
    packings_per_unit: int = Field(20, ge=1)
    store_forces: bool = Field(True, description="store the certificate forces of every result")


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


def _min_contacts(cfg: StabilityConfig, store, registry) -> int:
    if cfg.min_contacts != "auto":
        return int(cfg.min_contacts)
    src = store.find_experiment(cfg.packings.experiment)
    law = (src.config or {}).get("contact_law", {})
    name = law.get("name") if isinstance(law, dict) else law
    if not name:
        raise ConfigError("<config>", [f"min_contacts: experiment {src.name!r} names no contact law; set 2 or 3"])
    return registry.get("contact_law", name).min_contacts


class Stability(ExperimentKind):
    name = "stability"
    Config = StabilityConfig
    description = "mu_min of stored packings per StabilityEstimator; trade-off against a reference"
    plots = {"tradeoff": plotting.tradeoff}

    def check(self, cfg, store):
        if store.find_experiment(cfg.packings.experiment) is None:
            raise ConfigError("<config>", [f"packings.experiment: no stored experiment named "
                                           f"{cfg.packings.experiment!r}; run it first"])
        if cfg.reference >= len(cfg.estimators):
            raise ConfigError("<config>", [f"reference: index {cfg.reference} but only "
                                           f"{len(cfg.estimators)} estimators"])
        if not _select(store, cfg.packings):
            raise ConfigError("<config>", ["packings: the query selects no packing"])

    def units(self, cfg, store):
        from framework.plugins import default_registry

        ids = _select(store, cfg.packings)
        min_contacts = _min_contacts(cfg, store, default_registry())
        rows = {r.id: r for r in store.packings(store.find_experiment(cfg.packings.experiment).id, ids=ids)}
        per = cfg.packings_per_unit
        out = []
        for u in range(math.ceil(len(ids) / per)):
            chunk = ids[u * per:(u + 1) * per]
            payload = {"min_contacts": min_contacts, "packings": []}
            for pid in chunk:
                p = row_packing(rows[pid])
                payload["packings"].append({"id": pid, "positions": p.positions, "diameters": p.diameters,
                                            "box": p.box})
            out.append(Unit(f"packings={chunk[0]}..{chunk[-1]}", cfg.seed + u, payload))
        return out

    def execute(self, cfg, unit, registry):
        from framework.packing import Packing

        estimators = [ref.create("stability", registry) for ref in cfg.estimators]
        results = []
        for item in unit.payload["packings"]:
            packing = Packing(item["positions"], item["diameters"], item["box"])
            # one network per packing, shared by every estimator
            net = ContactNetwork.from_packing(packing, unit.payload["min_contacts"])
            for ref, est in zip(cfg.estimators, estimators):
                t0 = time.perf_counter()
                try:
                    res = est.mu_min(net)
                    results.append((item["id"], ref, res.mu_min, res.status, res.residual, res.seconds,
                                    np.stack([res.f_n, res.f_t]) if cfg.store_forces else None))
                except ValueError as exc:  # invalid network: a clear status, not a number
                    results.append((item["id"], ref, float("nan"), f"invalid: {exc}"[:40], float("nan"),
                                    time.perf_counter() - t0, None))
        return results

    def persist(self, session, experiment, unit_row, result):
        for pid, ref, value, status, residual, seconds, forces in result:
            session.add(MuMinRow(experiment_id=experiment.id, unit_id=unit_row.id, packing_id=pid,
                                 estimator=ref.name, params=ref.params, value=float(value), status=status,
                                 residual=float(residual), seconds=float(seconds), forces=encode_array(forces)))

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
                    v = np.asarray(vals, dtype=float)
                    fin = v[np.isfinite(v)]
                    s.add(Observable(experiment_id=experiment.id, observable=f"mu_min_mean/{lab}",
                                     parameters=parameters_key(n=n, mu=mu, m=m),
                                     value=float(fin.mean()) if fin.size else float("nan"),
                                     error=float(fin.std(ddof=1) / np.sqrt(fin.size)) if fin.size > 1 else 0.0,
                                     count=int(v.size)))
                secs = np.array([r[1] for r in rows.values()])
                common = [pid for pid in rows if pid in by[ref]]
                err = np.array([abs(rows[p][0] - by[ref][p][0]) for p in common
                                if np.isfinite(rows[p][0]) and np.isfinite(by[ref][p][0])])
                entry = {"packings": len(rows), "seconds_mean": float(secs.mean()) if secs.size else None,
                         "error_mean": float(err.mean()) if err.size else None,
                         "error_max": float(err.max()) if err.size else None}
                summary["estimators"][lab] = entry
                s.add(BenchmarkRow(experiment_id=experiment.id, subject=f"mu_min/{est_cfg.name}",
                                   setting={"estimator": est_cfg.name, "params": est_cfg.params, "label": lab},
                                   seconds=entry["seconds_mean"] or 0.0, error=entry["error_mean"],
                                   info={"error_max": entry["error_max"], "reference": ref,
                                         "packings": len(rows)}))
        return summary


def _label(ref: PluginRef) -> str:
    """A short, stable label of an estimator and its non-default params."""
    import json

    return f"{ref.name}:{json.dumps(ref.params, sort_keys=True)}"
