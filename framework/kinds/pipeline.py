"""Experiment kind ``pipeline``: several experiments in one file, run in order.

Each stage is a complete experiment config (its own name and kind), given
inline or as the path of another YAML file (relative to the pipeline's own
file); a later stage may read what an earlier one stored (a fit reads an
ensemble, a prediction reads fits). Every stage is validated before anything
runs, and each is resumable on its own, like any experiment.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator

from framework.config import ConfigError, ExperimentConfig, parse_config, read_yaml
from framework.experiments import ExperimentKind


class PipelineConfig(ExperimentConfig):
    kind: Literal["pipeline"]
    stages: list[dict[str, Any] | str] = Field(
        min_length=1, description="experiment configs (inline, or YAML paths relative to this file), run in order")

    @field_validator("stages")
    @classmethod
    def _stages(cls, stages, info: ValidationInfo):
        from framework.experiments import experiment_kinds

        registry = (info.context or {}).get("registry")
        base = Path((info.context or {}).get("base_dir") or ".")
        kinds = experiment_kinds(registry)
        names = set()
        resolved = []
        for k, stage in enumerate(stages):
            if isinstance(stage, str):
                try:
                    stage = read_yaml(base / stage)
                except ConfigError as exc:
                    raise ValueError(f"stages.{k}: " + "; ".join(exc.problems) + f" ({base / stage})") from None
            resolved.append(stage)
            if stage.get("kind") == "pipeline":
                raise ValueError(f"stage {k}: a pipeline cannot hold another pipeline")
            try:
                cfg = parse_config(stage, f"stage {k}", kinds, registry)
            except ConfigError as exc:
                raise ValueError("; ".join(f"stages.{k}: {p}" for p in exc.problems)) from None
            if cfg.name in names:
                raise ValueError(f"stages.{k}.name: {cfg.name!r} names two stages")
            names.add(cfg.name)
        return resolved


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
