"""Experiment kind ``tradeoff``: what a faster setting costs in accuracy, for
any knob of any experiment (see :class:`Tradeoff`; results and recommendations
in docs/tradeoffs.md)."""
from __future__ import annotations

import json
import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from framework import plotting_tradeoff
from framework.config import (LIST_MAX, ConfigError, ConfigModel, ExperimentConfig, FieldProblems, join_path,
                              parse_config, split_problem)
from framework.experiments import ExperimentKind
from framework.store import BenchmarkRow


# -- the general trade-off: any knob of any experiment -------------------------------
class TradeoffSetting(ConfigModel):
    """One setting: overrides of the base config, written as ``families run
    --set`` takes them (``minimizer.params.ftol=1e-7``; for a pipeline base
    ``stages.1.trials=100`` or the stage's name: ``cs_n30.trials=100``)."""

    label: str = Field(min_length=1, max_length=200)
    set: list[str] = Field(default_factory=list, max_length=LIST_MAX, description="KEY=VALUE overrides")
    default: bool = Field(False, description="the shipped default (marked in the figure)")


def _resolve_base(base, base_dir) -> dict:
    """The base config as a self-contained mapping: a YAML path read, a pipeline's
    stage files read in (so the stored config needs no files)."""
    from pathlib import Path

    from framework.config import read_yaml

    if isinstance(base, str):
        path = Path(base_dir or ".") / base
        base = read_yaml(path)
        base_dir = path.parent
    if base.get("kind") == "pipeline":
        from framework.kinds.pipeline import expand_stages

        problems = []
        stages = [st for _, st in expand_stages(base.get("stages", []), Path(base_dir or "."), problems)]
        if problems:
            raise FieldProblems([(f"base.stages.{where}", msg) for where, msg in problems])
        base = {**base, "stages": stages}
    return base


def _stage_path(base: dict, item: str) -> str:
    """``NAME.rest=VALUE`` -> ``stages.K.rest=VALUE`` when NAME is a stage of a pipeline base."""
    if base.get("kind") != "pipeline":
        return item
    head, dot, rest = item.partition(".")
    for k, st in enumerate(base.get("stages", [])):
        if isinstance(st, dict) and st.get("name") == head and dot:
            return f"stages.{k}.{rest}"
    return item


def _rename(x, names: dict):
    if isinstance(x, str):
        return names.get(x, x)
    if isinstance(x, dict):
        return {k: _rename(v, names) for k, v in x.items()}
    if isinstance(x, list):
        return [_rename(v, names) for v in x]
    return x


def _overridden(base: dict, setting: TradeoffSetting, k: int, registry, source: str) -> list[dict]:
    from framework.config import apply_overrides
    from framework.experiments import experiment_kinds

    data = apply_overrides(base, [_stage_path(base, i) for i in setting.set], f"{source}.{k}.set", None,
                           experiment_kinds(registry)) if setting.set else base
    return data["stages"] if data.get("kind") == "pipeline" else [data]


def _refers(x, names: set) -> set:
    if isinstance(x, str):
        return {x} & names
    if isinstance(x, dict):
        return set().union(*(_refers(v, names) for k, v in x.items() if k != "name")) if x else set()
    if isinstance(x, list):
        return set().union(*(_refers(v, names) for v in x)) if x else set()
    return set()


def setting_stages(name: str, base: dict, settings: list[TradeoffSetting], k: int, registry=None,
                   share: bool = True, source: str = "settings") -> list[tuple[str, dict]]:
    """(original stage name, config mapping) of setting ``k``: the base with the
    setting's overrides, each experiment renamed ``NAME.sK.STAGE`` and every
    reference to a renamed stage (an exact string, e.g. ``packings.experiment``)
    renamed alike; figures left to the trade-off itself. With ``share``, a stage
    that is the same as in the reference setting (same config, and every stage
    it reads shared too) is the reference's experiment, run once."""
    stages = _overridden(base, settings[k], k, registry, source)
    ref = _overridden(base, settings[0], 0, registry, source) if k and share else None
    originals = {st.get("name") for st in stages if isinstance(st, dict)}
    names, shared = {}, set()
    for j, st in enumerate(stages):
        orig = st.get("name")
        same = ref is not None and j < len(ref) and ref[j] == st and _refers(st, originals) <= shared
        if same:
            shared.add(orig)
        names[orig] = f"{name}.s{0 if same else k}.{orig}"
    return [(st["name"], {**_rename(st, names), "figures": []}) for st in stages]


class TradeoffConfig(ExperimentConfig):
    """Limits: settings <= LIST_MAX; each setting runs the whole base."""

    kind: Literal["tradeoff"]
    base: dict[str, Any] | str = Field(description="an experiment config (any kind; a pipeline's stages are "
                                                   "compared one by one), inline or a YAML path")
    settings: list[TradeoffSetting] = Field(min_length=2, max_length=LIST_MAX,
                                            description="the first is the reference (the most accurate)")
    share: bool = Field(True, description="a stage left as in the reference setting (and reading only such "
                                          "stages) is run once and shared")
    compare: list[str] = Field(default_factory=list, max_length=LIST_MAX,
                               description="subjects for the figure and summary, e.g. 'cs.z', 'cs.packings.phi_J' "
                                           "(default: every observable the stages share)")

    @field_validator("base")
    @classmethod
    def _base(cls, base, info: ValidationInfo):
        base = _resolve_base(base, (info.context or {}).get("base_dir"))
        if base.get("kind") == "tradeoff":
            raise ValueError("a trade-off cannot vary another trade-off")
        return base

    @model_validator(mode="after")
    def _settings(self, info: ValidationInfo):
        from framework.experiments import experiment_kinds

        registry = (info.context or {}).get("registry")
        kinds = experiment_kinds(registry)
        problems = []
        for k in range(len(self.settings)):
            try:
                for _, st in setting_stages(self.name, self.base, self.settings, k, registry, self.share):
                    parse_config(st, f"settings.{k}", kinds, registry)
            except ConfigError as exc:
                problems += [(join_path(f"settings.{k}", path), f"{msg} (base with this setting)")
                             for path, msg in map(split_problem, exc.problems)]
        if problems:
            raise FieldProblems(problems)
        return self


def _original_names(parameters: str, stages) -> str:
    """Parameters that name a stage (a prediction's ``fit``) name it as the base
    does, so that settings compare at the same parameters."""
    for orig, st in stages:
        if st["name"] != orig:
            parameters = parameters.replace(json.dumps(st["name"]), json.dumps(orig))
    return parameters


def _paired_packings(ref_rows, rows, ref_keys, keys, phi_tol):
    """Per-packing differences between partners (same unit key and trial: the
    same initial state): phi_J, N_c, m, and whether it is the same packing."""
    ref = {(ref_keys[r.unit_id], r.trial): r for r in ref_rows if r.status == "jammed"}
    pairs = [(ref[(keys[r.unit_id], r.trial)], r) for r in rows
             if r.status == "jammed" and (keys[r.unit_id], r.trial) in ref]
    if not pairs:
        return {}
    dphi = np.array([b.phi - a.phi for a, b in pairs])
    dnc = np.array([b.n_contacts - a.n_contacts for a, b in pairs], dtype=float)
    same_m = np.array([a.saddle_order == b.saddle_order for a, b in pairs], dtype=float)
    same = np.array([a.n_prime == b.n_prime and abs(b.phi - a.phi) <= phi_tol for a, b in pairs], dtype=float)

    def paired(x):
        se = float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0
        return {"bias": float(x.mean()), "stat_error": se, "mean_abs": float(np.abs(x).mean()), "pairs": int(x.size)}

    return {"packings.phi_J": paired(dphi), "packings.N_c": paired(dnc),
            "packings.same_m": {"bias": float(same_m.mean() - 1.0), "stat_error": 0.0,
                                "mean_abs": float(1.0 - same_m.mean()), "pairs": len(pairs)},
            "packings.same_packing": {"bias": float(same.mean() - 1.0), "stat_error": 0.0,
                                      "mean_abs": float(1.0 - same.mean()), "pairs": len(pairs)}}


def _paired_mu_min(session, ref_id, exp_id):
    """mu_min of partner source packings (same unit key and trial of the source
    experiment: the same initial state) by the estimator in the same place of
    the list (a setting may swap lp for Monte Carlo): relative differences over pairs where both are finite;
    disagreements on finiteness counted."""
    from framework.store import MuMinRow, PackingRow, WorkUnit

    def table(eid):
        out, seen = {}, {}
        q = (session.query(MuMinRow.estimator, MuMinRow.value, WorkUnit.key, PackingRow.trial)
             .join(PackingRow, PackingRow.id == MuMinRow.packing_id)
             .join(WorkUnit, WorkUnit.id == PackingRow.unit_id)
             .filter(MuMinRow.experiment_id == eid).order_by(MuMinRow.id))
        for _estimator, value, key, trial in q:
            j = seen.get((key, trial), 0)
            seen[(key, trial)] = j + 1
            out[(key, trial, j)] = value
        return out

    a, b = table(ref_id), table(exp_id)
    keys = [k for k in b if k in a]
    if not keys:
        return {}
    both = [(a[k], b[k]) for k in keys if math.isfinite(a[k]) and math.isfinite(b[k]) and a[k] > 0]
    rel = np.array([(y - x) / x for x, y in both]) if both else np.zeros(0)
    finite_mismatch = sum(math.isfinite(a[k]) != math.isfinite(b[k]) for k in keys)
    out = {"pairs": len(keys), "finite_mismatch": int(finite_mismatch)}
    if rel.size:
        out.update(bias=float(rel.mean()), stat_error=float(rel.std(ddof=1) / np.sqrt(rel.size)) if rel.size > 1
                   else 0.0, mean_abs=float(np.abs(rel).mean()), max_abs=float(np.abs(rel).max()),
                   within_1pct=float(np.mean(np.abs(rel) <= 0.01)))
    return {"mu_min.relative": out}


class Tradeoff(ExperimentKind):
    """Experiment kind ``tradeoff``: the same experiment (or pipeline) under
    several settings, on the same seeds; per setting, the seconds it took and the
    error of every observable against the first setting (the reference).

    Errors are split into the systematic part, the bias of the setting's value
    against the reference's, and the statistical part, the standard error of
    that difference. Observables (``observables`` table: phi_J, <z>, <m>, P_m
    per mu, N_s, mu_min summaries, fitted delta, predicted <z>, ...) are compared
    at equal parameters, their errors combined in quadrature (an upper bound:
    shared seeds correlate the two). Partners are compared one by one where
    they exist: packings made from the same initial state (same unit key and
    trial), mu_min of the same source packing, V_m(mu) at the same mu. One
    ``benchmarks`` row per (setting, subject, parameters)."""

    name = "tradeoff"
    Config = TradeoffConfig
    description = "any knob of any experiment on the same seeds: seconds against error per observable"
    plots = {"front": plotting_tradeoff.front}

    def stages(self, cfg, registry=None):
        from framework.experiments import experiment_kinds

        kinds = experiment_kinds(registry)
        out, seen = [], set()
        for k in range(len(cfg.settings)):
            for _, st in setting_stages(cfg.name, cfg.base, cfg.settings, k, registry, cfg.share):
                if st["name"] not in seen:          # a shared stage runs once
                    seen.add(st["name"])
                    out.append(parse_config(st, f"{cfg.name}.settings.{k}", kinds, registry))
        return out

    def units(self, cfg, store):
        return []

    def execute(self, cfg, unit, registry):  # the settings' experiments do the work
        raise RuntimeError("a trade-off runs its settings' experiments, it has no work units")

    def persist(self, session, experiment, unit_row, result):
        raise RuntimeError("a trade-off runs its settings' experiments, it has no work units")

    def finalize(self, store, experiment, cfg):
        from sqlalchemy import func, select

        from framework.store import VolumeRow, WorkUnit

        plan = [setting_stages(cfg.name, cfg.base, cfg.settings, k, share=cfg.share) for k in range(len(cfg.settings))]
        exps = [{orig: store.find_experiment(st["name"]) for orig, st in stages} for stages in plan]
        phi_tol = {orig: (st.get("grouping") or {}).get("phi_tol", 1e-6) for orig, st in plan[0]}
        summary = {"settings": []}
        reference: dict[str, tuple] = {}
        with store.transaction() as s:
            s.query(BenchmarkRow).filter(BenchmarkRow.experiment_id == experiment.id).delete()
            # CPU seconds (compilation excluded): settings run one after the other, maybe
            # beside other work, and CPU time does not grow with the load
            seconds = [{orig: float(s.execute(select(func.coalesce(func.sum(
                func.coalesce(WorkUnit.cpu_seconds, WorkUnit.seconds)), 0.0))
                                              .where(WorkUnit.experiment_id == e.id)).scalar())
                        for orig, e in ex.items()} for ex in exps]
            for k, setting in enumerate(cfg.settings):
                tag = {"k": k, "label": setting.label, "set": setting.set, "default": setting.default}
                entry = {"label": setting.label, "default": setting.default, "seconds": sum(seconds[k].values()),
                         "stages": {}}
                for orig, e in exps[k].items():
                    e0 = exps[0][orig]
                    rows = []
                    ref = {(o.observable, _original_names(o.parameters, plan[0])): o
                           for o in store.observables(e0.id)}
                    for o in store.observables(e.id):
                        r = ref.get((o.observable, _original_names(o.parameters, plan[k])))
                        if r is None:
                            continue
                        bias = o.value - r.value
                        stat = math.hypot(o.error or 0.0, r.error or 0.0)
                        rows.append((f"{orig}.{o.observable}", o.parameters, bias, stat,
                                     {"value": o.value, "reference": r.value, "count": o.count,
                                      "reference_count": r.count}))
                    if orig not in reference:     # the reference's rows, read once for every setting
                        reference[orig] = (store.packings(e0.id), store.unit_keys(e0.id))
                    pk = _paired_packings(*reference[orig][:1], store.packings(e.id), reference[orig][1],
                                          store.unit_keys(e.id), phi_tol[orig])
                    rows += [(f"{orig}.{name}", "{}", v["bias"], v["stat_error"], v) for name, v in pk.items()]
                    rows += [(f"{orig}.{name}", "{}", v.get("bias", math.nan), v.get("stat_error", math.nan), v)
                             for name, v in _paired_mu_min(s, e0.id, e.id).items()]
                    vref = {(v.m, v.mu, v.measure): v.volume
                            for v in s.query(VolumeRow).filter(VolumeRow.experiment_id == e0.id)}
                    for v in s.query(VolumeRow).filter(VolumeRow.experiment_id == e.id):
                        r = vref.get((v.m, v.mu, v.measure))
                        if r and v.mu > 0:
                            rows.append((f"{orig}.V_m.{v.measure}", json.dumps({"m": v.m, "mu": v.mu}),
                                         (v.volume - r) / r, 0.0, {"value": v.volume, "reference": r,
                                                                   "relative": True}))
                    worst = {}
                    for subject, params, bias, stat, info in rows:
                        s.add(BenchmarkRow(experiment_id=experiment.id, subject=subject,
                                           setting=dict(tag, parameters=json.loads(params)), seconds=seconds[k][orig],
                                           error=abs(bias), info=dict(info, bias=bias, stat_error=stat)))
                        w = worst.get(subject)
                        if w is None or abs(bias) > abs(w["bias"]):
                            worst[subject] = {"bias": bias, "stat_error": stat, "parameters": json.loads(params)}
                    entry["stages"][orig] = {"seconds": seconds[k][orig],
                                             "worst": {sub: w for sub, w in worst.items()
                                                       if not cfg.compare or sub in cfg.compare}}
                summary["settings"].append(entry)
        return summary
