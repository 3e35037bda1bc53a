"""The experiment registry and the engine that runs an experiment.

An experiment kind is an :class:`ExperimentKind`: a pydantic ``Config``
model, a list of independent work units, a pure ``execute`` (runs in a
worker, may not touch the database), a ``persist`` that writes one unit's
rows inside its transaction, and a ``finalize`` that derives summaries
(observables) once all units are in.  Kinds are registered through the
``families_experiment_kinds`` hook, like plugins.

The engine (:func:`run_experiment`) makes runs resumable: an experiment is
identified by its name and config hash; units already stored are skipped;
each unit commits with all its rows in one transaction.
"""
from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

from framework import __version__
from framework.config import ConfigError, ExperimentConfig, canonical_json, parse_config
from framework.plugins import Registry, default_registry
from framework.store import Experiment, Store, WorkUnit, host, utcnow


@dataclass(frozen=True)
class Unit:
    """One independent piece of work: a stable key, its seed and its inputs."""

    key: str
    seed: int
    payload: dict = field(default_factory=dict)


class ExperimentKind(ABC):
    name: ClassVar[str]
    Config: ClassVar[type[ExperimentConfig]]
    description: ClassVar[str] = ""
    # named figures: name -> function(store, experiment_row, config, path) -> path
    plots: ClassVar[dict[str, Callable]] = {}

    @abstractmethod
    def units(self, cfg: ExperimentConfig, store: Store) -> list[Unit]:
        """All work units of ``cfg`` (may read earlier experiments' rows)."""

    @abstractmethod
    def execute(self, cfg: ExperimentConfig, unit: Unit, registry: Registry) -> Any:
        """Compute one unit; pure and deterministic in ``unit.seed``."""

    @abstractmethod
    def persist(self, session, experiment: Experiment, unit_row: WorkUnit, result: Any) -> None:
        """Add the rows of one unit's result to ``session``."""

    def finalize(self, store: Store, experiment: Experiment, cfg: ExperimentConfig) -> dict:
        """Summaries once every unit is stored; returns the summary JSON."""
        return {}

    def check(self, cfg: ExperimentConfig, store: Store) -> None:
        """Refuse a config that cannot run against this database (ConfigError)."""

    def stages(self, cfg: ExperimentConfig, registry: Registry | None = None) -> list[ExperimentConfig]:
        """Experiments to run, in order, before this one's own units (pipelines)."""
        return []


class ExperimentConflict(ValueError):
    pass


def experiment_kinds(registry: Registry | None = None) -> dict[str, ExperimentKind]:
    reg = registry or default_registry()
    return {k.name: k for k in reg.experiment_kinds()}


def load(path, registry: Registry | None = None) -> ExperimentConfig:
    from framework.config import load_config

    return load_config(path, experiment_kinds(registry), registry)


def execute_unit(kind_name: str, cfg_json: str, unit: Unit):
    """Worker entry point (picklable): rebuild the config, run one unit."""
    import json

    reg = default_registry()
    kinds = experiment_kinds(reg)
    cfg = parse_config(json.loads(cfg_json), "<worker>", kinds, reg)
    t0 = time.perf_counter()
    result = kinds[kind_name].execute(cfg, unit, reg)
    return result, time.perf_counter() - t0


def run_experiment(cfg: ExperimentConfig, store: Store, executor=None, progress: bool = True,
                   replace: bool = False, registry: Registry | None = None, figures: bool = True) -> Experiment:
    """Run (or resume) ``cfg`` (and the stages of a pipeline first), draw its
    figures when ``figures``, and return its experiment row."""
    from framework.execution import SerialExecutor, progress_bar

    reg = registry or default_registry()
    kind = experiment_kinds(reg)[cfg.kind]
    for stage in kind.stages(cfg, reg):
        run_experiment(stage, store, executor, progress, replace, reg, figures)
    kind.check(cfg, store)
    chash = cfg.config_hash()
    exp = store.find_experiment(cfg.name)
    if exp is not None and exp.config_hash != chash:
        if not replace:
            raise ExperimentConflict(
                f"experiment {cfg.name!r} is already stored with a different configuration "
                f"(hash {exp.config_hash}, now {chash}); rename it, or pass --replace to discard the old run")
        store.delete_experiment(exp.id)
        exp = None
    if exp is None:
        with store.transaction() as s:
            exp = Experiment(name=cfg.name, kind=cfg.kind, config=cfg.model_dump(mode="json"),
                             config_hash=chash, code_version=__version__, status="running")
            s.add(exp)
    units = kind.units(cfg, store)
    done = store.done_units(exp.id)
    todo = [u for u in units if u.key not in done]
    executor = executor or SerialExecutor()
    cfg_json = canonical_json(cfg)
    bar = progress_bar(total=len(units), initial=len(units) - len(todo), desc=cfg.name, enabled=progress)
    try:
        for unit, (result, seconds) in zip(todo, executor.map(execute_unit, cfg.kind, cfg_json, todo)):
            with store.transaction() as s:
                row = WorkUnit(experiment_id=exp.id, key=unit.key, seed=unit.seed, status="done",
                               seconds=seconds, host=host())
                s.add(row)
                s.flush()
                kind.persist(s, exp, row, result)
            bar.update(1)
    finally:
        bar.close()
    summary = kind.finalize(store, exp, cfg)
    if figures and cfg.figures:
        from pathlib import Path

        summary = dict(summary, figures={f: str(kind.plots[f](store, exp, cfg, Path(cfg.figure_dir) /
                                                            f"{exp.name}_{f}.png")) for f in cfg.figures})
    with store.transaction() as s:
        row = s.get(Experiment, exp.id)
        row.status, row.finished, row.summary = "done", utcnow(), summary
        exp = row
    return exp


__all__ = ["ExperimentKind", "Unit", "run_experiment", "experiment_kinds", "load", "ConfigError",
           "ExperimentConflict"]
