"""The result database: bit-exact arrays, one transaction per unit, resume, determinism."""
import json

import numpy as np
import pytest

from framework.cli import compare_rows
from framework.execution import ProcessExecutor, SerialExecutor
from framework.experiments import load, run_experiment
from framework.physics.packing import Packing, observe
from framework.store import Experiment, Store, WorkUnit, decode_array, encode_array, packing_row, row_packing

from conftest import SMALL


def add_packings(store, packings, name="x", min_contacts=3):
    """An experiment row, a unit and one packings row per Packing; returns the experiment."""
    with store.transaction() as s:
        e = Experiment(name=name, kind="k", config={}, config_hash="h", code_version="0")
        s.add(e)
        s.flush()
        u = WorkUnit(experiment_id=e.id, key="u", seed=1, status="done", seconds=0.0, host="h")
        s.add(u)
        s.flush()
        for trial, pk in enumerate(packings):
            net, obs = observe(pk, min_contacts)
            s.add(packing_row(pk, net, obs, experiment_id=e.id, unit_id=u.id, trial=trial))
    return e


def test_arrays_round_trip_bit_for_bit(rng):
    for a in (rng.random((7, 2)), np.array([np.nan, -0.0, np.inf, 5e-324]), np.arange(12, dtype=np.int64).reshape(3, 4),
              np.zeros((0, 2)), rng.random(3).astype(np.float32)):
        b = decode_array(encode_array(a))
        assert b.dtype == a.dtype and b.shape == a.shape and b.tobytes() == a.tobytes()


def test_packing_round_trip_through_database(db_url, rng):
    store = Store(db_url)
    pos = rng.random((6, 2)) * 3
    hist = {"pairs": np.array([[0, 1]]), "shifts": np.zeros((1, 2), np.int64), "u_t": np.array([1e-9 / 3])}
    pk = Packing(pos, np.ones(6), np.array([3.0, 3.0]), energy=1e-16 / 3, angles=rng.random(6), history=hist,
                 meta={"status": "jammed"})
    e = add_packings(store, [pk])
    row = store.packings(e.id)[0]
    back = row_packing(row)
    for name in ("positions", "diameters", "box", "angles"):
        assert getattr(back, name).tobytes() == getattr(pk, name).tobytes()
    assert back.energy == pk.energy
    for k in hist:
        assert back.history[k].tobytes() == hist[k].tobytes()


def test_3d_packing_round_trips_bit_for_bit_and_takes_d_from_its_positions(db_url, rng):
    """A sphere packing with rotation vectors, a vector history u_t (k, 3) and
    vector contact forces: every array comes back with its dtype, shape and
    bits; d is the positions' width (no column), and 2D rows beside it read
    as 2D."""
    from packing_factory import fcc_packing, harmonic_contact_forces

    store = Store(db_url)
    base = fcc_packing(1)
    cf = harmonic_contact_forces(base, seed=2)
    hist = {"pairs": cf["pairs"], "shifts": cf["shifts"], "u_t": rng.normal(size=(len(cf["pairs"]), 3)) / 3}
    pk = base.with_(angles=rng.normal(size=(4, 3)), history=hist, contact_forces=cf, energy=1e-16 / 3, mu=0.5)
    flat = Packing(rng.random((6, 2)) * 3, np.ones(6), np.array([3.0, 3.0]))
    e = add_packings(store, [pk, flat], min_contacts=2)
    rows = sorted(store.packings(e.id), key=lambda r: r.trial)
    back, back2 = row_packing(rows[0]), row_packing(rows[1])
    assert (back.d, back2.d) == (3, 2)
    for name in ("positions", "diameters", "box", "angles"):
        a, b = getattr(back, name), getattr(pk, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    for stored, orig in ((back.history, hist), (back.contact_forces, cf)):
        assert set(stored) == set(orig)
        for k in orig:
            assert stored[k].dtype == np.asarray(orig[k]).dtype and stored[k].shape == np.shape(orig[k])
            assert stored[k].tobytes() == np.asarray(orig[k]).tobytes(), k
    assert back.history["u_t"].shape == (24, 3) and back.contact_forces["f_t"].shape == (24, 3)
    assert decode_array(rows[0].contacts).shape == (24, 5)          # i, j and three shift components
    assert decode_array(rows[1].contacts).shape[1:] == (4,)
    assert (rows[0].n_prime, rows[0].n_contacts, rows[0].saddle_order) == (4, 24, 3 * 4 - 2 - 24)
    assert back.phi == pk.phi == rows[0].phi


def test_resume_skips_stored_units_and_a_failed_unit_leaves_no_rows(write_yaml, db_url, monkeypatch):
    cfg = load(write_yaml(SMALL))
    store = Store(db_url)
    from framework.kinds.jamming_ensemble import JammingEnsemble

    calls = []
    original = JammingEnsemble.persist

    def flaky(self, session, exp, unit_row, result):
        calls.append(unit_row.key)
        original(self, session, exp, unit_row, result)
        if len(calls) == 2:
            raise RuntimeError("power cut")  # mid-transaction, after rows were added

    monkeypatch.setattr(JammingEnsemble, "persist", flaky)
    with pytest.raises(RuntimeError):
        run_experiment(cfg, store, progress=False)
    exp = store.find_experiment("small")
    assert len(store.done_units(exp.id)) == 1
    assert len(store.packings(exp.id)) == 6        # the second unit's rows rolled back
    monkeypatch.setattr(JammingEnsemble, "persist", original)
    exp = run_experiment(cfg, store, progress=False)
    assert exp.status == "done"
    assert len(store.done_units(exp.id)) == 4 and len(store.packings(exp.id)) == 24
    # and the resumed run equals a run from scratch
    fresh = Store(db_url.replace("test.db", "fresh.db"))
    run_experiment(cfg, fresh, progress=False)
    a = [r.positions for r in store.packings(exp.id)]
    b = [r.positions for r in fresh.packings(fresh.find_experiment("small").id)]
    assert a == b


def test_serial_and_two_processes_give_identical_packings(write_yaml, tmp_path):
    cfg = load(write_yaml(SMALL))
    serial, parallel = Store(f"sqlite:///{tmp_path}/s.db"), Store(f"sqlite:///{tmp_path}/p.db")
    run_experiment(cfg, serial, SerialExecutor(), progress=False)
    run_experiment(cfg, parallel, ProcessExecutor(2), progress=False)
    rs = serial.packings(serial.find_experiment("small").id)
    rp = parallel.packings(parallel.find_experiment("small").id)
    assert len(rs) == len(rp) == 24
    for a, b in zip(rs, rp):
        assert (a.positions, a.box, a.contacts, a.energy) == (b.positions, b.box, b.contacts, b.energy)


def test_compare_same_config_different_seed(write_yaml, db_url):
    store = Store(db_url)
    run_experiment(load(write_yaml(SMALL)), store, progress=False)
    run_experiment(load(write_yaml(SMALL.replace("name: small", "name: other").replace("seed: 3", "seed: 9"))),
                   store, progress=False)
    rows = {(r[0], r[1]): r for r in compare_rows(store, "small", "other")}
    z = rows[("z_mean", json.dumps({"mu": 0.0, "n": 6}))]
    assert z[4] == pytest.approx(z[3] - z[2])
    assert z[5] >= 0
    # isostatic in both: the difference in <z> is within a few errors (N' varies only by rattlers)
    assert abs(z[4]) <= 5 * z[5] + 1e-12


def test_dask_executor_gives_the_serial_packings(write_yaml, tmp_path):
    pytest.importorskip("dask.distributed")
    from framework.execution import DaskExecutor

    cfg = load(write_yaml(SMALL))
    serial, dask = Store(f"sqlite:///{tmp_path}/s.db"), Store(f"sqlite:///{tmp_path}/d.db")
    run_experiment(cfg, serial, SerialExecutor(), progress=False)
    run_experiment(cfg, dask, DaskExecutor(workers=2), progress=False)
    rs = serial.packings(serial.find_experiment("small").id)
    rd = dask.packings(dask.find_experiment("small").id)
    assert [r.positions for r in rs] == [r.positions for r in rd]


def test_queries_as_dataframes(write_yaml, db_url):
    pytest.importorskip("pandas")
    store = Store(db_url)
    run_experiment(load(write_yaml(SMALL)), store, progress=False)
    df = store.dataframe("SELECT n, saddle_order, z FROM packings")
    assert list(df.columns) == ["n", "saddle_order", "z"] and len(df) == 24
    assert (df["saddle_order"] == 0).all()


def test_raw_sql_is_read_only(tmp_path, capsys):
    """`families query --sql` must not change the database: a DROP, DELETE or
    UPDATE is refused with exit 2 and one message, and the table and its rows
    are still there afterwards; a SELECT still works on the same connection
    pool (query_only is switched off again for the store's own writes)."""
    from framework.cli import main
    from framework.store import ReadOnlyQuery, Store

    url = f"sqlite:///{tmp_path / 'ro.db'}"
    store = Store(url)
    with store.transaction() as s:
        s.add(Experiment(name="e", kind="k", config={}, config_hash="h", code_version="0", status="done"))
    for statement in ("DROP TABLE experiments", "DELETE FROM experiments",
                      "UPDATE experiments SET name = 'x'", "CREATE TABLE t (a int)",
                      f"ATTACH DATABASE '{tmp_path / 'other.db'}' AS other"):
        with pytest.raises(ReadOnlyQuery):
            store.sql(statement)
        assert main(["--db", url, "query", "--sql", statement]) == 2
        assert "read-only" in capsys.readouterr().err
    assert not (tmp_path / "other.db").exists()
    cols, rows = store.sql("SELECT name FROM experiments")
    assert rows == [("e",)]
    _, rows = store.sql("WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c WHERE x < 3) "
                        "SELECT count(*), max(length(name)) FROM c, experiments")
    assert rows == [(3, 1)]
    with store.transaction() as s:   # the store itself can still write
        s.add(Experiment(name="f", kind="k", config={}, config_hash="h2", code_version="0", status="done"))
    assert len(Store(url).experiments()) == 2
