"""The store on SQLite and on a real PostgreSQL server: what is written comes
back the same on both (64-bit seeds, long names, inf and NaN, JSON decoded,
column names as written), raw SQL is read-only, a run and its resume give the
packings of a serial run, and reading never creates a database."""
from __future__ import annotations

import math
import os
import stat

import numpy as np
import pytest

from framework.store import (Experiment, MuMinRow, Observable, ReadOnlyQuery, Store, StoreError, WorkUnit,
                             claim_is_stale, owner_id)
from tests.backends import any_db, pg_db  # noqa: F401  (fixtures)

SMALL = """\
name: small
kind: jamming_ensemble
seed: 3
n: 6
mu: [0, 0.1]
trials: 20
trials_per_unit: 10
contact_law: cundall_strack
grouping: {phi_tol: 1.0e-6, spectrum_tol: 1.0e-5}
"""


def _experiment(store, **kw):
    return store.open_experiment(kw.get("name", "e"), "jamming_ensemble",
                                 kw.get("config", {"mu": [0.0, math.inf]}), kw.get("hash", "h"), "test")


def test_values_round_trip_on_every_backend(any_db):
    """Seeds up to 2^63 - 1 (unit seeds are 63-bit), names longer than any
    VARCHAR limit, inf in JSON and in float columns, NaN as NaN."""
    store = Store(any_db)
    exp = _experiment(store, config={"mu": [0.0, math.inf], "x": -math.inf, "nan": math.nan})
    long_name = "P_m/" + "x" * 500
    with store.transaction() as s:
        s.add(WorkUnit(experiment_id=exp.id, key="k" * 400, seed=2 ** 63 - 1, status="done", seconds=1.0,
                       host="h" * 250))
        s.add(Observable(experiment_id=exp.id, observable=long_name, parameters='{"mu": "Infinity"}',
                         value=math.inf, error=math.nan, count=3))
    again = Store(any_db, create=False)
    row = again.find_experiment("e")
    assert row.config["mu"] == [0.0, math.inf] and row.config["x"] == -math.inf and math.isnan(row.config["nan"])
    with again.sessions() as s:
        unit = s.query(WorkUnit).one()
    assert unit.seed == 2 ** 63 - 1 and len(unit.key) == 400
    o = again.observables(row.id)[0]
    assert o.observable == long_name and o.value == math.inf and math.isnan(o.error)


def test_raw_sql_reads_the_same_on_every_backend(any_db):
    """JSON comes back as text (decode=False, what the CLI prints) or decoded
    (decode=True, what DataFrames get) alike on both backends; a quoted alias
    keeps its case; writes are refused and change nothing."""
    store = Store(any_db)
    exp = _experiment(store)
    cols, rows = store.sql('SELECT config, name AS "phi_J" FROM experiments')
    assert cols == ["config", "phi_J"]
    assert isinstance(rows[0][0], str) and '"Infinity"' in rows[0][0]
    _, rows = store.sql("SELECT config FROM experiments", decode=True)
    assert rows[0][0] == {"mu": [0.0, math.inf]}
    for statement in ("DROP TABLE packings", "DELETE FROM experiments", "UPDATE experiments SET name = 'x'",
                      "INSERT INTO fits (experiment_id) VALUES (1)", "CREATE TABLE t (x INTEGER)"):
        with pytest.raises(ReadOnlyQuery):
            store.sql(statement)
    assert store.find_experiment("e").id == exp.id


def test_estimator_failures_and_unbounded_values_are_stored_as_such(any_db):
    store = Store(any_db)
    exp = _experiment(store)
    with store.transaction() as s:
        u = WorkUnit(experiment_id=exp.id, key="u", seed=1, status="done", seconds=0.0, host="h")
        s.add(u)
        s.flush()
        from framework.store import PackingRow, encode_array

        z = encode_array(np.zeros(1))
        p = PackingRow(experiment_id=exp.id, unit_id=u.id, trial=0, status="jammed", n=4, n_prime=4, mu=1.0,
                       phi=0.8, energy=math.nan, pressure=1.0, n_contacts=5, saddle_order=0, z=2.5, q2=0.0,
                       positions=z, diameters=z, box=z, contacts=z, spectrum=z)
        s.add(p)
        s.flush()
        s.add(MuMinRow(experiment_id=exp.id, unit_id=u.id, packing_id=p.id, estimator="lp", params={},
                       value=math.nan, status="failed", residual=math.nan, seconds=0.1))
        s.add(MuMinRow(experiment_id=exp.id, unit_id=u.id, packing_id=p.id, estimator="lp", params={},
                       value=math.inf, status="unstable", residual=0.0, seconds=0.1))
    with store.sessions() as s:
        values = [r.value for r in s.query(MuMinRow).order_by(MuMinRow.id)]
        energy = s.query(PackingRow).one().energy
    assert math.isnan(values[0]) and values[1] == math.inf and math.isnan(energy)


def test_concurrent_experiment_rows_and_claims(any_db):
    """Two stores (as two processes would) open the same experiment: one row; a
    unit claimed by one is refused to the other until the claim is stale."""
    a, b = Store(any_db), Store(any_db)
    ea, eb = _experiment(a), _experiment(b)
    assert ea.id == eb.id
    uid = a.claim_unit(ea.id, "u0", 5)
    assert uid is not None
    assert a.claim_unit(ea.id, "u0", 5) is None          # already claimed, by this very process
    with a.transaction() as s:                             # a claim whose process died on this host
        s.get(WorkUnit, uid).owner = owner_id().rsplit(":", 1)[0] + ":999999999"
    assert claim_is_stale(owner_id().rsplit(":", 1)[0] + ":999999999", 0.0)
    assert b.claim_unit(ea.id, "u0", 5) == uid            # taken over
    assert b.complete_unit(uid, 1.0, lambda s, row: None)
    assert b.claim_unit(ea.id, "u0", 5) is None            # done
    assert a.done_units(ea.id) == {"u0"}
    assert a.claim_finalize(ea.id) and b.claim_finalize(ea.id)  # one process: re-entrant


def test_reading_never_creates_a_database(tmp_path):
    missing = tmp_path / "typo.db"
    with pytest.raises(StoreError, match="no such file"):
        Store(f"sqlite:///{missing}", create=False)
    assert not missing.exists()
    lazy = Store(f"sqlite:///{missing}")                   # a run's store: nothing until the first write
    assert lazy.find_experiment("x") is None and lazy.experiments() == []
    assert not missing.exists()
    lazy.ensure_schema()
    assert missing.exists()
    empty = tmp_path / "empty.db"
    empty.touch()
    with pytest.raises(StoreError, match="no frictional-families tables"):
        Store(f"sqlite:///{empty}", create=False)


def test_a_write_protected_database_can_be_queried(tmp_path):
    """Read-only file and folder: queries work (the file is opened mode=ro,
    immutable when the folder is protected too, so SQLite needs no -shm file);
    the run store refuses it with a message (checked unless running as root,
    whom permissions do not stop)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    url = f"sqlite:///{folder / 'r.db'}"
    store = Store(url)
    _experiment(store)
    store.engine.dispose()
    for f in folder.iterdir():
        if f.name.endswith(("-wal", "-shm")):
            f.unlink()
    (folder / "r.db").chmod(stat.S_IRUSR)
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        ro = Store(url, create=False)
        assert ro.sql("SELECT name FROM experiments")[1] == [("e",)]
        assert ro.find_experiment("e") is not None
        if os.geteuid() != 0:
            with pytest.raises(StoreError, match="not writable"):
                Store(url)
    finally:
        folder.chmod(stat.S_IRWXU)


def test_a_run_and_its_resume_give_the_serial_packings_on_postgres(pg_db, tmp_path):
    """The same config on SQLite and on PostgreSQL: the same packings bit for
    bit, the same observables; a second run resumes (nothing recomputed)."""
    from framework.experiments import load, run_experiment

    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    cfg = load(path)
    lite = Store(f"sqlite:///{tmp_path / 'lite.db'}")
    pg = Store(pg_db)
    run_experiment(cfg, lite, progress=False)
    run_experiment(cfg, pg, progress=False)
    again = run_experiment(cfg, pg, progress=False)
    assert again.status == "done"

    def content(store):
        e = store.find_experiment("small")
        ps = store.packings(e.id)
        obs = sorted((o.observable, o.parameters, o.value, o.count) for o in store.observables(e.id))
        return [(p.trial, p.mu, p.positions, p.family, p.saddle_order) for p in ps], obs

    assert content(lite) == content(pg)
    with pg.sessions() as s:
        assert s.query(WorkUnit).count() == 4 and s.query(Experiment).count() == 1


def test_named_queries_name_their_columns_as_written_on_every_backend(any_db):
    """PostgreSQL folds unquoted names to lower case (phi_J -> phi_j): the named
    queries quote the mixed-case ones, so both backends give the same columns."""
    from framework.cli import NAMED_QUERIES

    store = Store(any_db)
    store.ensure_schema()
    cols, _ = store.sql(NAMED_QUERIES["families"][1], {"experiment": "x"})
    assert "phi_J" in cols
    for name, (_, statement) in NAMED_QUERIES.items():
        cols, rows = store.sql(statement, {"experiment": "x"})
        assert rows == [] and cols == [c for c in cols if c], name
