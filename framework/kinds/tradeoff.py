"""Experiment kind ``jamming_tradeoff``: what a faster setting costs in accuracy.

One base ``jamming_ensemble`` config and a list of settings (overrides of
its plugin blocks, e.g. a looser FIRE tolerance, a wider V/N window, larger
compression steps). Every setting jams the *same* random initial states
(the same trial seeds), so each packing has a partner made with the first
setting, the reference (put the most accurate one first). Per setting the
``benchmarks`` table gets the mean seconds per packing and the mean
|phi_J - phi_J(reference)| over partners, with the fraction of partners
that are the same packing (same N', phi_J and spectrum within the grouping
tolerances); ``families plot tradeoff`` draws the front.
"""
from __future__ import annotations

import math
import time
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from framework import plotting
from framework.config import (LIST_MAX, ConfigError, ExperimentConfig, FieldProblems, join_path, parse_config,
                              split_problem)
from framework.experiments import ExperimentKind, Unit
from framework.store import BenchmarkRow, decode_array


def _setting_config(base: dict, override: dict, k: int, registry):
    from framework.experiments import experiment_kinds

    data = {**base, **{key: v for key, v in override.items() if key != "label"},
            "name": f"setting{k}", "kind": "jamming_ensemble"}
    return parse_config(data, f"settings.{k}", experiment_kinds(registry), registry)


class JammingTradeoffConfig(ExperimentConfig):
    kind: Literal["jamming_tradeoff"]
    base: dict[str, Any] = Field(description="a jamming_ensemble config without name and kind")
    settings: list[dict[str, Any]] = Field(min_length=2, max_length=LIST_MAX,
                                           description="overrides; the first is the reference")

    @field_validator("settings")
    @classmethod
    def _validate(cls, settings, info: ValidationInfo):
        base = info.data.get("base") or {}
        registry = (info.context or {}).get("registry")
        problems = []
        for k, s in enumerate(settings):
            try:
                _setting_config(base, s, k, registry)
            except ConfigError as exc:
                problems += [(join_path(str(k), path), f"{msg} (setting with base)")
                             for path, msg in map(split_problem, exc.problems)]
        if problems:
            raise FieldProblems(problems)
        return settings

    def label(self, k: int) -> str:
        return str(self.settings[k].get("label", f"setting {k}"))


class JammingTradeoff(ExperimentKind):
    name = "jamming_tradeoff"
    Config = JammingTradeoffConfig
    description = "the same trials under several jamming settings: seconds against phi_J error"
    plots = {"tradeoff": plotting.tradeoff}

    def units(self, cfg, store):
        from framework.kinds.jamming_ensemble import JammingEnsemble

        out = []
        for k in range(len(cfg.settings)):
            sub = _setting_config(cfg.base, cfg.settings[k], k, None)
            # the same unit seeds for every setting: partners share initial states
            for u in JammingEnsemble().units(sub.model_copy(update={"seed": cfg.seed}), store):
                out.append(Unit(f"setting={k}/{u.key}", u.seed, dict(u.payload, setting=k)))
        return out

    def execute(self, cfg, unit, registry):
        from framework.kinds.jamming_ensemble import JammingEnsemble

        sub = _setting_config(cfg.base, cfg.settings[unit.payload["setting"]], unit.payload["setting"], registry)
        t0 = time.perf_counter()
        result = JammingEnsemble().execute(sub, unit, registry)
        seconds = (time.perf_counter() - t0) / max(len(result), 1)
        for packing, _, _ in result:
            packing.meta["setting"] = unit.payload["setting"]
            packing.meta["seconds"] = seconds
            packing.meta["partner"] = unit.key.split("/", 1)[1]  # the unit key without the setting
        return result

    def persist(self, session, experiment, unit_row, result):
        from framework.kinds.jamming_ensemble import JammingEnsemble

        JammingEnsemble().persist(session, experiment, unit_row, result)

    def finalize(self, store, experiment, cfg):
        from framework.kinds.jamming_ensemble import Grouping

        rows = store.packings(experiment.id)
        grouping = Grouping(**cfg.base.get("grouping", {}))
        by = {}
        for r in rows:
            key = (r.meta["partner"], r.trial)
            by.setdefault(r.meta["setting"], {})[key] = r
        ref = by.get(0, {})
        summary = {}
        with store.transaction() as s:
            s.query(BenchmarkRow).filter(BenchmarkRow.experiment_id == experiment.id).delete()
            for k in range(len(cfg.settings)):
                mine = by.get(k, {})
                errs, same, secs = [], [], []
                for key, r in mine.items():
                    secs.append(r.meta["seconds"])
                    p = ref.get(key)
                    if p is None or r.status != "jammed" or p.status != "jammed":
                        continue
                    errs.append(abs(r.phi - p.phi))
                    sa, sb = decode_array(r.spectrum), decode_array(p.spectrum)
                    same.append(r.n_prime == p.n_prime and abs(r.phi - p.phi) <= grouping.phi_tol
                                and sa.shape == sb.shape and float(np.max(np.abs(sa - sb), initial=0.0))
                                <= grouping.spectrum_tol)
                entry = {"label": cfg.label(k), "packings": len(mine),
                         "jammed": sum(r.status == "jammed" for r in mine.values()),
                         "seconds_per_packing": float(np.mean(secs)) if secs else math.nan,
                         "phi_error_mean": float(np.mean(errs)) if errs else math.nan,
                         "phi_error_max": float(np.max(errs)) if errs else math.nan,
                         "same_packing_fraction": float(np.mean(same)) if same else math.nan}
                summary[cfg.label(k)] = entry
                s.add(BenchmarkRow(experiment_id=experiment.id, subject="jamming",
                                   setting={"label": cfg.label(k), **cfg.settings[k]},
                                   seconds=entry["seconds_per_packing"], error=entry["phi_error_mean"],
                                   info=entry))
        return summary

