"""Experiment kind ``pipeline``: several experiments in one file, run in order.

Each stage is a complete experiment config (its own name and kind); a later
stage may read what an earlier one stored (a fit reads an ensemble, a
prediction reads fits). Every stage is validated before anything runs, and
each is resumable on its own, like any experiment.
"""
from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator

from framework.config import ConfigError, ExperimentConfig, parse_config
from framework.experiments import ExperimentKind


class PipelineConfig(ExperimentConfig):
    kind: Literal["pipeline"]
    stages: list[dict[str, Any]] = Field(min_length=1, description="experiment configs, run in order")

    @field_validator("stages")
    @classmethod
    def _stages(cls, stages, info: ValidationInfo):
        from framework.experiments import experiment_kinds

        registry = (info.context or {}).get("registry")
        kinds = experiment_kinds(registry)
        names = set()
        for k, stage in enumerate(stages):
            if stage.get("kind") == "pipeline":
                raise ValueError(f"stage {k}: a pipeline cannot hold another pipeline")
            try:
                cfg = parse_config(stage, f"stage {k}", kinds, registry)
            except ConfigError as exc:
                raise ValueError("; ".join(f"stages.{k}: {p}" for p in exc.problems)) from None
            if cfg.name in names:
                raise ValueError(f"stages.{k}.name: {cfg.name!r} names two stages")
            names.add(cfg.name)
        return stages


class Pipeline(ExperimentKind):
    name = "pipeline"
    Config = PipelineConfig
    description = "several experiments in order (for example the chain of a figure)"

    def stages(self, cfg, registry=None):
        from framework.experiments import experiment_kinds

        kinds = experiment_kinds(registry)
        return [parse_config(s, f"{cfg.name}.stages.{k}", kinds, registry) for k, s in enumerate(cfg.stages)]

    def units(self, cfg, store):
        return []

    def execute(self, cfg, unit, registry):  # a pipeline has no units of its own
        raise RuntimeError("a pipeline runs its stages, it has no work units")

    def persist(self, session, experiment, unit_row, result):
        raise RuntimeError("a pipeline runs its stages, it has no work units")

    def finalize(self, store, experiment, cfg):
        return {"stages": [s["name"] for s in cfg.stages]}
