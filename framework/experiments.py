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

Pipelines (:func:`run_stages`): a stage runs as soon as every earlier stage
it reads is finished (:meth:`ExperimentKind.reads`), side by side with the
others on one pool of workers, so that no worker idles while any stage has
work; ``stages="sequential"`` runs them one after another in file order.
"""
from __future__ import annotations

import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

from framework.version import code_version
from framework.config import ConfigError, ExperimentConfig, canonical_json, parse_config
from framework.plugins import Registry, default_registry
from framework.store import Experiment, Heartbeat, Store, WorkUnit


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

    def schedule(self, cfg: ExperimentConfig, units: list[Unit]) -> list[Unit]:
        """The order in which ``units`` (those not done yet) are handed to the
        executor.  Handing out the longest first keeps every worker busy to
        the end; nothing may depend on it (a unit's seed, its results and
        every label or sum over units follow :meth:`units`).  Default: as
        :meth:`units` lists them."""
        return units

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

    def reads(self, cfg: ExperimentConfig) -> set[str]:
        """Every string that may name an experiment whose stored rows ``cfg``
        reads.  In a pipeline a stage waits for each *earlier* stage whose
        name is in this set (:func:`stage_dependencies`).  Default: every
        string value of the config (experiments are referred to by name,
        ``{experiment: cs_n30}``, ``fits: [...]``); a string that only looks
        like a stage's name costs concurrency, never correctness.  A kind that
        reads stored results by any other route must override this."""
        return {v for v in _strings(cfg.model_dump(mode="json")) if v != cfg.name}


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _strings(v)


class ExperimentConflict(ValueError):
    pass


def experiment_kinds(registry: Registry | None = None) -> dict[str, ExperimentKind]:
    reg = registry or default_registry()
    return {k.name: k for k in reg.experiment_kinds()}


def load(path, registry: Registry | None = None) -> ExperimentConfig:
    from framework.config import load_config

    return load_config(path, experiment_kinds(registry), registry)


class _CompileClock:
    """Seconds this process has spent in numba compilation (cache loads included),
    from numba's ``numba:compile`` events, outermost events only."""

    def __init__(self):
        self.total, self.cpu, self._depth, self._start, self._cpu_start = 0.0, 0.0, 0, 0.0, 0.0

    def on_start(self, _event):
        if self._depth == 0:
            self._start, self._cpu_start = time.perf_counter(), time.process_time()
        self._depth += 1

    def on_end(self, _event):
        self._depth -= 1
        if self._depth == 0:
            self.total += time.perf_counter() - self._start
            self.cpu += time.process_time() - self._cpu_start


_COMPILE_CLOCK: _CompileClock | None = None


def compile_clock() -> _CompileClock:
    global _COMPILE_CLOCK
    if _COMPILE_CLOCK is None:
        from numba.core import event

        clock = _CompileClock()
        listener = type("CompileListener", (event.Listener,), {"on_start": lambda self, e: clock.on_start(e),
                                                                "on_end": lambda self, e: clock.on_end(e)})()
        event.register("numba:compile", listener)
        _COMPILE_CLOCK = clock
    return _COMPILE_CLOCK


def execute_unit(kind_name: str, cfg_json: str, unit: Unit):
    """Worker entry point (picklable): rebuild the config, run one unit. Returns
    (result, wall seconds of computation, wall seconds of numba compilation
    within them, CPU seconds of computation): the first unit of a process
    compiles (or loads the cache), and a trade-off must not bill that to
    whichever setting happens to run first; CPU seconds do not grow when other
    work shares the cores, so settings run at different times compare fairly."""
    import json

    reg = default_registry()
    kinds = experiment_kinds(reg)
    cfg = parse_config(json.loads(cfg_json), "<worker>", kinds, reg)
    clock = compile_clock()
    c0, k0, t0, p0 = clock.total, clock.cpu, time.perf_counter(), time.process_time()
    result = kinds[kind_name].execute(cfg, unit, reg)
    wall, compiled = time.perf_counter() - t0, clock.total - c0
    cpu = time.process_time() - p0 - (clock.cpu - k0)
    return result, wall - compiled, compiled, cpu


POLL_SECONDS = 1.0


def run_experiment(cfg: ExperimentConfig, store: Store, executor=None, progress: bool = True,
                   replace: bool = False, registry: Registry | None = None, figures: bool = True,
                   stages: str = "concurrent") -> Experiment:
    """Run (or resume) ``cfg`` (and the stages of a pipeline first, see
    :func:`run_stages` for ``stages``), draw its figures when ``figures``,
    and return its experiment row.

    Several processes may run the same experiment on one database: each unit
    is claimed before it is computed (:meth:`Store.claim_unit`), so the
    processes share the units; one of them finalizes (summaries, figures) and
    the others wait for it. A process killed mid-run leaves claims that the
    next run takes over (same host: at once; other hosts: after the lease)."""
    from framework.execution import SerialExecutor, progress_bar

    reg = registry or default_registry()
    kind = experiment_kinds(reg)[cfg.kind]
    run_stages(kind.stages(cfg, reg), store, executor, progress, replace, reg, figures, stages)
    kind.check(cfg, store)
    chash = cfg.config_hash()
    exp = store.find_experiment(cfg.name)
    if exp is not None and exp.config_hash != chash:
        if not replace:
            raise ExperimentConflict(
                f"experiment {cfg.name!r} is already stored with a different configuration "
                f"(hash {exp.config_hash}, now {chash}); rename it, or pass --replace to discard the old run")
        store.delete_experiment(exp.id)
    exp = store.open_experiment(cfg.name, cfg.kind, cfg.model_dump(mode="json"), chash, code_version())
    units = kind.units(cfg, store)
    executor = executor or SerialExecutor()
    cfg_json = canonical_json(cfg)
    bar = progress_bar(total=len(units), initial=len(store.done_units(exp.id)), desc=cfg.name, enabled=progress)
    claimed: dict[str, int] = {}
    try:
        with Heartbeat(store, exp.id):
            while True:
                done = store.done_units(exp.id)
                _advance(bar, len(done))
                todo = kind.schedule(cfg, [u for u in units if u.key not in done])
                if not todo:
                    break
                dispatched: deque = deque()

                def claims():
                    for u in todo:
                        uid = store.claim_unit(exp.id, u.key, u.seed)
                        if uid is not None:
                            claimed[u.key] = uid
                            dispatched.append(u)
                            yield u

                for result, seconds, compiled, cpu in executor.map(execute_unit, cfg.kind, cfg_json, claims()):
                    unit = dispatched.popleft()
                    store.complete_unit(claimed.pop(unit.key), seconds,
                                        lambda s, row: kind.persist(s, exp, row, result), compiled, cpu)
                    _advance(bar, len(store.done_units(exp.id)))
                # what is left is claimed by other processes: wait for them, and take
                # over the claims of any that die
                live, stale = store.foreign_claims(exp.id)
                if stale:
                    continue
                if live:
                    time.sleep(POLL_SECONDS)
        exp = _finalize(kind, store, exp, cfg, figures)
    except BaseException:
        store.release_claims(exp.id)
        raise
    finally:
        bar.close()
    return exp


def stage_dependencies(stages: list[ExperimentConfig], registry: Registry | None = None) -> list[set[int]]:
    """For each stage, the indices of the earlier stages it reads
    (:meth:`ExperimentKind.reads`)."""
    kinds = experiment_kinds(registry)
    index = {}
    deps = []
    for k, stage in enumerate(stages):
        reads = kinds[stage.kind].reads(stage)
        deps.append({j for name, j in index.items() if name in reads})
        index[stage.name] = k
    return deps


def stage_priorities(deps: list[set[int]]) -> list[int]:
    """The order in which the shared pool serves the units of stages side by
    side (smaller first): the stages that another stage reads, in file order,
    then the others, in file order.  A stage others wait for is cheap to
    hurry and dear to delay (the N = 6 count, 10 s of units, holds back the
    spring network's 1000); a stage nobody waits for, served last, ends the
    run with the units of whatever is left, so the stages whose units are
    many and short (the spring network, mu_min) fill the end instead of one
    long unit of an ensemble."""
    waited = set().union(*deps)
    ranked = sorted(range(len(deps)), key=lambda k: (k not in waited, k))
    order = [0] * len(deps)
    for rank, k in enumerate(ranked):
        order[k] = rank
    return order


def run_stages(stages: list[ExperimentConfig], store: Store, executor=None, progress: bool = True,
               replace: bool = False, registry: Registry | None = None, figures: bool = True,
               mode: str = "concurrent") -> None:
    """Run the stages of a pipeline.

    ``mode="concurrent"`` (with an executor that has ``shared()``: process,
    Dask): each stage starts, in a thread of its own, as soon as every
    earlier stage it reads has finished (:func:`stage_dependencies`), and all
    running stages hand their units to one shared pool, so a worker that
    finishes the last unit of one stage takes up another stage's instead of
    idling until the slowest unit of the stage is done (in the last full
    sequential run of the paper, 6-16 % of each large stage's wall time,
    about 290 s of 2161; docs/performance.md, 'Stages side by side').  Each stage is an
    ordinary run: its units, seeds and rows, and so every packing and
    summary, are those of a sequential run; only the order of rows *between*
    experiments (their ids) and the interleaving of progress bars depend on
    timing.  The pool serves the stages' units in the order of
    :func:`stage_priorities`.  When a stage fails, no further stage starts;
    those running finish, and the first error is raised.

    ``mode="sequential"``, or the serial executor: one stage after another in
    file order."""
    from framework.execution import STAGE_MODES

    if mode not in STAGE_MODES:
        raise ValueError(f"stages {mode!r}: accepted values are {', '.join(STAGE_MODES)}")
    shared = getattr(executor, "shared", None)
    if mode == "sequential" or shared is None or len(stages) < 2:
        for stage in stages:
            run_experiment(stage, store, executor, progress, replace, registry, figures)
        return
    deps = stage_dependencies(stages, registry)
    order = stage_priorities(deps)
    results: queue.Queue = queue.Queue()

    def work(k, pool):
        try:
            run_experiment(stages[k], store, pool.at(order[k]), progress, replace, registry, figures)
            results.put((k, None))
        except BaseException as exc:     # reported to the pipeline's own thread
            results.put((k, exc))

    with shared() as pool:
        started, finished, errors = set(), set(), []
        while True:
            if not errors:
                for k in range(len(stages)):
                    if k not in started and deps[k] <= finished:
                        started.add(k)
                        threading.Thread(target=work, args=(k, pool), daemon=True,
                                         name=f"families-stage-{stages[k].name}").start()
            if len(finished) + len(errors) == len(started):
                break
            try:
                k, exc = results.get(timeout=POLL_SECONDS)
            except queue.Empty:
                continue
            if exc is None:
                finished.add(k)
            else:
                errors.append(exc)
    if errors:
        raise errors[0]


def _advance(bar, n_done: int) -> None:
    if n_done > bar.n:
        bar.update(n_done - bar.n)


# one stage at a time draws its figures (matplotlib's pyplot keeps global state) and
# writes its summaries, when a pipeline runs stages side by side in threads
_FINALIZE_LOCK = threading.Lock()


def _finalize(kind, store, exp, cfg, figures):
    """Summaries and figures by one process; another one waiting for them returns
    the finished row (or takes over when the finalizing process dies)."""
    from framework.store import utcnow

    while not store.claim_finalize(exp.id):
        time.sleep(POLL_SECONDS)
        status, _, _ = store.experiment_state(exp.id)
        if status == "done":
            return store.find_experiment(cfg.name, exp.config_hash)
    try:
        with Heartbeat(store, exp.id), _FINALIZE_LOCK:
            summary = kind.finalize(store, exp, cfg)
            if figures and cfg.figures:
                from pathlib import Path

                summary = dict(summary, figures={f: str(kind.plots[f](store, exp, cfg, Path(cfg.figure_dir) /
                                                                    f"{exp.name}_{f}.png")) for f in cfg.figures})
    except BaseException:
        with store.transaction() as s:
            row = s.get(Experiment, exp.id)
            row.status, row.owner, row.heartbeat = "running", None, None
        raise
    with store.transaction() as s:
        row = s.get(Experiment, exp.id)
        # experiments.code_version stays the code that started the run; each unit
        # records the code that computed it (a run resumed by newer code is mixed)
        row.status, row.finished, row.summary, row.owner, row.heartbeat = "done", utcnow(), summary, None, None
        exp = row
    return exp


__all__ = ["ExperimentKind", "Unit", "run_experiment", "run_stages", "stage_dependencies", "stage_priorities",
           "experiment_kinds", "load", "ConfigError", "ExperimentConflict"]
