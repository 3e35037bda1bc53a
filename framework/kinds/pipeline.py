"""Experiment kind ``pipeline``: several experiments in one file, run in order.

Each stage is a complete experiment config (its own name and kind), given
inline or as the path of another YAML file (relative to the pipeline's own
file); a later stage may read what an earlier one stored (a fit reads an
ensemble, a prediction reads fits). A stage given as the path of another
pipeline's file includes that pipeline's stages in its place, so a pipeline
can be built from pipelines (``experiments/paper.yaml``); inline stages are
never pipelines. Every stage is validated before anything runs, and each is
resumable on its own, like any experiment.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator

from framework.config import (LIST_MAX, ConfigError, ExperimentConfig, FieldProblems, join_path, parse_config,
                              read_yaml, split_problem)
from framework.experiments import ExperimentKind
from framework.jsonfloat import json_restore


class PipelineConfig(ExperimentConfig):
    kind: Literal["pipeline"]
    stages: list[dict[str, Any] | str] = Field(
        min_length=1, max_length=LIST_MAX,
        description="experiment configs (inline, or YAML paths relative to this file), run in order")

    @field_validator("stages")
    @classmethod
    def _stages(cls, stages, info: ValidationInfo):
        from framework.experiments import experiment_kinds

        registry = (info.context or {}).get("registry")
        base = Path((info.context or {}).get("base_dir") or ".")
        kinds = experiment_kinds(registry)
        names = {}
        resolved, problems = [], []
        for k, stage in expand_stages(stages, base, problems):
            resolved.append(stage)
            if stage.get("kind") == "pipeline":
                problems.append((f"{k}.kind", "an inline stage cannot be a pipeline; give the pipeline's YAML "
                                 "path as the stage to include its stages"))
                continue
            try:
                cfg = parse_config(stage, f"stage {k}", kinds, registry)
            except ConfigError as exc:
                problems += [(join_path(str(k), path), msg) for path, msg in map(split_problem, exc.problems)]
                continue
            if cfg.name in names:
                problems.append((f"{k}.name", f"{cfg.name!r} names two stages ({names[cfg.name]} and {k})"))
            names.setdefault(cfg.name, k)
        if problems:
            raise FieldProblems(problems)
        return resolved


def expand_stages(stages, base: Path, problems: list, path: str = "", seen: tuple = ()):
    """(field path, config) of every stage in order.  A stage given as the
    path of a pipeline's YAML file contributes that pipeline's stages (its
    own paths relative to its own file), so ``paper.yaml`` can include
    ``paper_fig4.yaml``; a file that includes itself, directly or not, is
    refused.  Problems are appended to ``problems``."""
    for k, stage in enumerate(stages):
        where = f"{path}{k}"
        if isinstance(stage, str):
            file = (base / stage).resolve()
            try:
                stage = read_yaml(base / stage)
            except ConfigError as exc:
                problems += [(where, f"{p} ({base / stage})") for p in exc.problems]
                continue
            stage = json_restore(stage)     # a stored config's "Infinity" is inf again
            if isinstance(stage, dict) and stage.get("kind") == "pipeline":
                if file in seen:
                    problems.append((where, f"{file} includes itself"))
                    continue
                inner = stage.get("stages")
                if not isinstance(inner, list) or not inner:
                    problems.append((f"{where}.stages", f"the pipeline in {file} needs a list of stages"))
                    continue
                yield from expand_stages(inner, file.parent, problems, f"{where}.stages.", seen + (file,))
                continue
            yield where, stage
        elif isinstance(stage, dict):
            yield where, json_restore(stage)
        else:
            problems.append((where, f"a stage is a mapping (an experiment config) or a YAML path, "
                             f"not {type(stage).__name__}"))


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
