"""Pipeline stages side by side (framework.experiments.run_stages): which
stage waits for which, that independent stages really are dispatched while
another is in flight, that a failure stops what depends on it, and that the
results are those of a sequential run."""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from framework.execution import ProcessExecutor, _Pool
from framework.experiments import experiment_kinds, load, run_experiment, stage_dependencies, stage_priorities
from framework.plugins import default_registry
from framework.store import Store

ROOT = Path(__file__).resolve().parents[1]

PIPE = """
name: pipe
kind: pipeline
stages:
  - {name: first, kind: jamming_ensemble, seed: 5, n: 6, trials: 12, trials_per_unit: 3}
  - {name: second, kind: jamming_ensemble, seed: 6, n: 6, trials: 12, trials_per_unit: 3}
  - name: reads_first
    kind: stability
    packings: {experiment: first, limit: 4}
    estimators: [lp]
"""


def test_the_paper_pipeline_waits_only_for_what_each_stage_reads():
    reg = default_registry()
    cfg = load(ROOT / "experiments" / "paper.yaml", reg)
    stages = experiment_kinds(reg)["pipeline"].stages(cfg, reg)
    names = [s.name for s in stages]
    deps = {names[k]: {names[j] for j in d} for k, d in enumerate(stage_dependencies(stages, reg))}
    ensembles = {"cs_n30", "cs_n64", "cs_n128"}
    assert deps["n6_frictionless"] == set()
    assert deps["n6_spring_network"] == {"n6_frictionless"}
    assert all(deps[e] == set() for e in ensembles)
    for fit in ("fig4a_unity_delta1", "fit_n30_unity", "fit_n30_exponential_backbone"):
        assert deps[fit] == {"cs_n30"}
    assert deps["fig4_z_prediction"] == ensembles | {"fit_n30_exponential_backbone", "fit_n30_unity_backbone",
                                                     "fit_n30_exponential", "fit_n30_unity"}
    assert deps["mu_min_n30"] == {"cs_n30"}
    assert deps["disk_mu_star"] == ensembles


def test_the_stages_others_read_are_served_first_in_the_paper():
    """The N = 6 count (which the spring network reads) and the ensembles
    (which the fits read) before the spring network and mu_min, which no
    stage reads; file order within each group."""
    reg = default_registry()
    cfg = load(ROOT / "experiments" / "paper.yaml", reg)
    stages = experiment_kinds(reg)["pipeline"].stages(cfg, reg)
    names = [s.name for s in stages]
    order = stage_priorities(stage_dependencies(stages, reg))
    assert sorted(order) == list(range(len(stages)))
    rank = dict(zip(names, order))
    assert rank["n6_frictionless"] == 0
    assert rank["n6_frictionless"] < rank["cs_n30"] < rank["cs_n64"] < rank["cs_n128"] < rank["n6_spring_network"]
    assert rank["fit_n30_unity"] < rank["n6_spring_network"] < rank["mu_min_n30"] < rank["disk_mu_star"]
    assert max(rank.values()) == rank[names[-1]]


def test_the_shared_pool_hands_out_by_priority_then_in_order():
    """One slot, held by a unit that waits until every other unit is queued:
    then the queued units run priority 0 first, each priority in the order
    it was submitted, whatever order the maps submitted in."""
    ran, release = [], threading.Event()

    def unit(kind, cfg_json, u):
        if u == "hold":
            release.wait(timeout=60)
        ran.append(u)
        return u

    with ThreadPoolExecutor(max_workers=4) as threads:
        pool = _Pool(threads.submit, window=8, slots=1)
        held = pool._send(0, unit, ("k", "{}", "hold"))
        late = [pool._send(1, unit, ("k", "{}", f"late{i}")) for i in range(3)]
        early = [pool._send(0, unit, ("k", "{}", f"early{i}")) for i in range(3)]
        release.set()
        assert [f.result(timeout=60) for f in [held] + early + late]
    assert ran == ["hold", "early0", "early1", "early2", "late0", "late1", "late2"]


def test_a_cancelled_waiting_unit_never_runs():
    ran, release = [], threading.Event()

    def unit(kind, cfg_json, u):
        if u == "hold":
            release.wait(timeout=60)
        ran.append(u)

    with ThreadPoolExecutor(max_workers=2) as threads:
        pool = _Pool(threads.submit, window=8, slots=1)
        held = pool._send(0, unit, ("k", "{}", "hold"))
        dropped, kept = pool._send(0, unit, ("k", "{}", "dropped")), pool._send(0, unit, ("k", "{}", "kept"))
        assert dropped.cancel()
        release.set()
        held.result(timeout=60), kept.result(timeout=60)
    assert ran == ["hold", "kept"]


class _ThreadExecutor:
    """An executor whose ``shared()`` pool runs units in threads of this
    process, with a hook called at every submission."""

    def __init__(self, on_submit):
        self.on_submit = on_submit

    @contextmanager
    def shared(self):
        with ThreadPoolExecutor(max_workers=2) as pool:
            def submit(fn, kind, cfg_json, unit):
                return pool.submit(self.on_submit(fn, cfg_json), kind, cfg_json, unit)
            yield _Pool(submit, 4, slots=2)


def test_an_independent_stage_is_dispatched_while_another_is_in_flight(db_url, write_yaml):
    """The first unit of ``first`` to run does not return until a unit of
    ``second`` has been handed to the pool: run one after another, that
    never happens and the wait times out.  (Only one unit waits: ``first``
    is read by another stage, so its units go out before ``second``'s, and
    with both slots held by waiting units nothing of ``second`` could start.)
    ``reads_first`` is dispatched only once ``first`` is stored."""
    second_seen = threading.Event()
    store = Store(db_url)
    problems = []
    waiter = threading.Lock()

    def on_submit(fn, cfg_json):
        name = __import__("json").loads(cfg_json)["name"]
        if name == "second":
            second_seen.set()
        if name == "reads_first" and store.find_experiment("first").status != "done":
            problems.append("reads_first dispatched before first was done")

        def run(*args):
            if name == "first" and waiter.acquire(blocking=False) and not second_seen.wait(timeout=60):
                problems.append("no unit of 'second' was dispatched while 'first' was in flight")
            return fn(*args)
        return run

    run_experiment(load(write_yaml(PIPE)), store, _ThreadExecutor(on_submit), progress=False, figures=False)
    assert problems == []
    assert all(store.find_experiment(n).status == "done" for n in ("first", "second", "reads_first", "pipe"))


def test_a_failing_stage_stops_what_reads_it_and_lets_the_others_finish(db_url, write_yaml, monkeypatch):
    from framework.kinds import jamming_ensemble

    real = jamming_ensemble.JammingEnsemble.execute

    def execute(self, cfg, unit, registry):
        if cfg.name == "first":
            raise RuntimeError("unit of first failed")
        return real(self, cfg, unit, registry)

    monkeypatch.setattr(jamming_ensemble.JammingEnsemble, "execute", execute)
    store = Store(db_url)
    with pytest.raises(RuntimeError, match="unit of first failed"):
        run_experiment(load(write_yaml(PIPE)), store, _ThreadExecutor(lambda fn, _: fn), progress=False,
                       figures=False)
    assert store.find_experiment("second").status == "done"
    assert store.find_experiment("reads_first") is None
    assert store.find_experiment("first").status != "done"
    from framework.store import WorkUnit
    with store.sessions() as s:                                   # its claims were released
        claimed = s.query(WorkUnit).filter(WorkUnit.experiment_id == store.find_experiment("first").id,
                                           WorkUnit.status == "claimed").count()
    assert claimed == 0


def _results(url):
    store = Store(url)
    out = {}
    for name in ("first", "second"):
        exp = store.find_experiment(name)
        keys = store.unit_keys(exp.id)
        for r in store.packings(exp.id):
            out[(name, keys[r.unit_id], r.trial)] = (r.positions, r.box, r.energy, r.family, r.z)
    exp = store.find_experiment("reads_first")
    with store.sessions() as s:
        from framework.store import MuMinRow, PackingRow
        rows = s.query(MuMinRow.value, PackingRow.unit_id, PackingRow.trial).join(
            PackingRow, PackingRow.id == MuMinRow.packing_id).filter(MuMinRow.experiment_id == exp.id).all()
    first = store.unit_keys(store.find_experiment("first").id)
    mu = sorted((first[u], t, v) for v, u, t in rows)
    return out, mu


def test_stages_side_by_side_store_what_a_sequential_run_stores(tmp_path, write_yaml):
    """Real worker processes: the same packings bit for bit and the same
    mu_min, whether the stages run side by side or one after another."""
    cfg = load(write_yaml(PIPE))
    urls = {}
    for mode in ("sequential", "concurrent"):
        urls[mode] = f"sqlite:///{tmp_path / (mode + '.db')}"
        run_experiment(cfg, Store(urls[mode]), ProcessExecutor(2), progress=False, figures=False, stages=mode)
    seq, con = _results(urls["sequential"]), _results(urls["concurrent"])
    assert seq[0].keys() == con[0].keys() and len(seq[0]) == 24
    for key, a in seq[0].items():
        b = con[0][key]
        assert all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y for x, y in zip(a, b)), key
    assert seq[1] == con[1] and len(seq[1]) == 4


def test_an_unknown_stage_mode_is_refused(db_url, write_yaml):
    with pytest.raises(ValueError, match="accepted values are concurrent, sequential"):
        run_experiment(load(write_yaml(PIPE)), Store(db_url), ProcessExecutor(1), progress=False, stages="both")
