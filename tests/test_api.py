"""framework.open: experiments by name, tables as DataFrames with JSON
decoded and arrays as numpy, pipelines through their stages; and every
Python block of docs/tutorial.md, run in order against a small quick-start
database."""
from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import framework
from framework.store import (BranchPointRow, BranchRow, Experiment, MuMinRow, Observable, PackingRow, Store,
                             StoreError, VolumeRow, WorkUnit, decode_array, encode_array, parameters_key,
                             row_packing)
from reduced_configs import REPO, quickstart_database, run_config
from tests.backends import any_db, pg_db  # noqa: F401  (fixtures: SQLite, and PostgreSQL when a server is given)

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def qs_url(tmp_path_factory):
    return quickstart_database(tmp_path_factory)


@pytest.fixture(scope="module")
def db(qs_url):
    return framework.open(qs_url)


# -- opening -------------------------------------------------------------------
def test_import_framework_stays_light():
    code = "import framework, sys; print('pandas' in sys.modules, 'sqlalchemy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
    assert framework.open is framework.api.open


def test_a_missing_database_is_an_error_and_is_not_created(tmp_path):
    missing = tmp_path / "typo.db"
    for url in (f"sqlite:///{missing}", str(missing)):
        with pytest.raises(StoreError, match="typo.db"):
            framework.open(url)
    assert not missing.exists()


def test_open_takes_a_path_or_families_db(qs_url, monkeypatch):
    path = qs_url.removeprefix("sqlite:///")
    assert "quickstart" in framework.open(path) and "quickstart" in framework.open(Path(path))
    monkeypatch.setenv("FAMILIES_DB", qs_url)
    assert framework.open().url == qs_url


def test_experiments_by_name(db):
    names = ["quickstart_n6", "quickstart_cs", "quickstart_mu_min", "quickstart_fit_n12",
             "quickstart_fit_n12_all", "quickstart_z", "quickstart"]
    table = db.experiments
    assert set(names) <= set(table["name"])
    assert set(names) <= set(db.names) and all(n in db for n in names)
    row = table.set_index("name").loc["quickstart_n6"]
    assert row["kind"] == "jamming_ensemble" and row["status"] == "done" and row["packings"] == 50
    assert db["quickstart_cs"].name == db.experiment("quickstart_cs").name == "quickstart_cs"
    with pytest.raises(KeyError) as err:
        db["quikstart"]
    assert "quikstart" in str(err.value) and "quickstart_n6" in str(err.value)
    with pytest.raises(TypeError):
        db[3]


# -- pipelines -------------------------------------------------------------------
def test_a_pipeline_exposes_its_stages(db):
    qs = db["quickstart"]
    stages = ["quickstart_n6", "quickstart_cs", "quickstart_mu_min", "quickstart_fit_n12",
              "quickstart_fit_n12_all", "quickstart_z"]
    assert qs.kind == "pipeline" and qs.stage_names == stages
    assert [s.name for s in qs.stages] == stages
    assert qs.stage("quickstart_cs").kind == "jamming_ensemble"
    with pytest.raises(KeyError, match="quickstart_n6"):
        qs.stage("n6_frictionless")
    # its tables are its stages' rows together, each labelled with its stage
    packings = qs.packings()
    assert packings.groupby("experiment").size().to_dict() == {
        "quickstart_n6": len(db["quickstart_n6"].packings()), "quickstart_cs": len(db["quickstart_cs"].packings())}
    assert {"quickstart_cs", "quickstart_z"} <= set(qs.observables()["experiment"]) <= set(stages)
    assert len(qs.fits()) == 2 and set(qs.fits()["experiment"]) == {"quickstart_fit_n12", "quickstart_fit_n12_all"}
    cs = db["quickstart_cs"].packings()
    pid = int(cs[cs["n"] == 12]["id"].iloc[0])     # ids follow the order units finished in, not N
    assert qs.packing(pid).n == 12


# -- tables ----------------------------------------------------------------------
def test_packings_match_the_stored_rows(db, qs_url):
    cs = db["quickstart_cs"]
    df = cs.packings()
    rows = Store(qs_url).packings(cs.id)
    assert list(df["id"]) == [r.id for r in rows]
    for col in ("n", "n_prime", "mu", "phi", "z", "q2", "saddle_order", "n_contacts", "status"):
        assert list(df[col]) == [getattr(r, col) for r in rows], col
    assert df["mu"].dtype == float and df["energy"].dtype == float
    assert all(isinstance(m, dict) and "window" in m for m in df["meta"])
    assert not any(c in df for c in ("positions", "contacts"))
    # selections by column value
    sel = cs.packings(n=24, mu=0.1)
    assert len(sel) and set(sel["n"]) == {24} and set(sel["mu"]) == {0.1}
    assert set(cs.packings(n=[12, 24])["n"]) == {12, 24}
    with pytest.raises(TypeError, match="positions"):
        cs.packings(positions=1)


def test_arrays_decode_bit_for_bit(db, qs_url):
    cs = db["quickstart_cs"]
    df = cs.packings(arrays=True, n=12)
    store = Store(qs_url)
    row = store.packings(cs.id, ids=[int(df["id"].iloc[0])])[0]
    first = df.iloc[0]
    for col in ("positions", "diameters", "box", "contacts", "spectrum", "angles"):
        assert isinstance(first[col], np.ndarray)
        assert np.array_equal(first[col], decode_array(getattr(row, col))), col
    assert first["contacts"].shape[1] == 4 and first["contacts"].dtype.kind == "i"
    assert isinstance(first["history"], dict) and set(first["history"]) == {"pairs", "shifts", "u_t"}
    packing = cs.packing(int(first["id"]))
    expected = row_packing(row)
    assert np.array_equal(packing.positions, expected.positions) and packing.mu == expected.mu
    assert packing.meta["packing_id"] == int(first["id"])
    other = int(db["quickstart_n6"].packings()["id"].iloc[0])
    with pytest.raises(KeyError, match="no packing id"):
        cs.packing(other)


def test_observables_have_their_parameters_as_columns(db):
    cs = db["quickstart_cs"]
    obs = cs.observables()
    assert all(isinstance(p, dict) for p in obs["parameters"])
    assert {"n", "mu", "m"} <= set(obs.columns)
    z = cs.observable("z_mean")
    assert sorted(set(z["n"])) == [12, 24] and z["n"].dtype.kind == "i"
    assert sorted(set(z["mu"])) == [0.001, 0.01, 0.1, 1.0, 10.0]
    assert "m" not in z.columns           # no z_mean row has an m
    pm = cs.observable("P_m")
    assert pm["m"].notna().all()
    sums = pm.groupby(["n", "mu"])["value"].sum()
    assert np.allclose(sums, 1.0)
    with pytest.raises(KeyError, match="z_mean"):
        cs.observable("z_man")


def test_fits_mu_min_benchmarks_decoded(db):
    fits = db["quickstart_fit_n12"].fits()
    assert len(fits) == 1
    fit = fits.iloc[0]
    assert fit["model"] == "power_series" and fit["n"] == 12
    assert isinstance(fit["fitted"]["delta"], float) and isinstance(fit["errors"]["delta"], float)
    assert fit["model_params"]["counting"] == "backbone" and isinstance(fit["info"], dict)

    stab = db["quickstart_mu_min"]
    mm = stab.mu_min()
    assert set(mm["estimator"]) == {"lp", "socp", "monte_carlo"}
    assert all(isinstance(p, dict) for p in mm["params"]) and mm["value"].dtype == float
    assert "forces" not in mm and isinstance(stab.mu_min(arrays=True)["forces"].iloc[0], np.ndarray)
    # every stored packing id is a packing of the stage it was read from
    assert set(mm["packing_id"]) <= set(db["quickstart_cs"].packings()["id"])
    bench = stab.benchmarks()
    assert len(bench) and all(isinstance(s, dict) and "estimator" in s for s in bench["setting"])
    assert set(stab.units().columns) >= {"key", "seed", "status", "seconds", "host"}


def test_config_and_summary_are_dicts(db):
    n6 = db["quickstart_n6"]
    assert n6.config["n"] == [6] and n6.config["minimizer"]["name"] == "fire"
    assert n6.summary["groups"][0]["n"] == 6
    assert db["quickstart"].summary["stages"][0] == "quickstart_n6"
    assert "quickstart_cs" in repr(db["quickstart"]) and db.url in repr(db)


def test_empty_tables_keep_their_columns(db):
    n6 = db["quickstart_n6"]
    for frame, cols in ((n6.volumes(), {"m", "mu", "measure", "volume", "n_branches"}),
                        (n6.branches(), {"parent_packing_id", "m", "broken", "genuine"}),
                        (n6.branch_points(), {"branch_id", "lambdas", "mu_min", "weight"}),
                        (n6.fits(), {"fitted", "errors"}), (n6.mu_min(), {"packing_id", "value"})):
        assert frame.empty and cols <= set(frame.columns) and "experiment" in frame.columns


# -- spring-network tables and non-finite numbers, from rows written by hand ------
@pytest.fixture
def handmade(any_db):
    """One experiment with every spring-network table filled by hand, an infinite
    and a failed (NaN) mu_min: what the API reads back, cell by cell, on
    SQLite and on PostgreSQL."""
    store = Store(any_db)
    blob = encode_array(np.zeros(2))
    with store.transaction() as s:
        e = Experiment(name="hand", kind="spring_network", config={"parents": {"experiment": "x"}},
                       config_hash="h", code_version="test", status="done", summary={"note": [1, 2.5]})
        s.add(e)
        s.flush()
        u = WorkUnit(experiment_id=e.id, key="parent=1/m=1", seed=2 ** 62 + 1, status="done", seconds=1.0, host="t")
        s.add(u)
        s.flush()
        p = PackingRow(experiment_id=e.id, unit_id=u.id, trial=0, status="branch", n=6, n_prime=6, mu=0.0,
                       phi=0.8, energy=None, pressure=None, n_contacts=10, saddle_order=1, z=10 / 3, q2=0.0,
                       meta={"lambda": [1.0]}, positions=encode_array(np.ones((6, 2))), diameters=blob, box=blob,
                       contacts=encode_array(np.zeros((0, 4), dtype=np.int64)), spectrum=blob)
        s.add(p)
        s.flush()
        b = BranchRow(experiment_id=e.id, unit_id=u.id, parent_packing_id=p.id, m=1, broken=[[0, 1, 0, -1]],
                      solver="direct", n_points=1, end_reason="lambda_max", measure=0.5, genuine=True,
                      info={"V": {"configuration": [0.0, 0.1]}})
        s.add(b)
        s.flush()
        s.add(BranchPointRow(branch_id=b.id, packing_id=p.id, index=0, lambdas=[1.25], arclength=[0.0],
                             mu_min=0.03, weight=0.5))
        for value in (math.inf, math.nan, 0.03):
            s.add(MuMinRow(experiment_id=e.id, unit_id=u.id, packing_id=p.id, estimator="lp", params={"atol": 1e-12},
                           value=value, status="x", residual=0.0, seconds=0.1, forces=None))
        s.add(VolumeRow(experiment_id=e.id, m=1, mu=0.01, measure="configuration", volume=0.25, n_branches=1))
        s.add(Observable(experiment_id=e.id, observable="branches", parameters=parameters_key(m=1, mu=math.inf),
                         value=3.0, error=0.0, count=1))
    return framework.open(any_db)["hand"]


def test_spring_network_tables_and_non_finite_values(handmade):
    e = handmade
    br = e.branches().iloc[0]
    assert br["broken"] == [[0, 1, 0, -1]] and br["info"] == {"V": {"configuration": [0.0, 0.1]}}
    assert bool(br["genuine"]) and br["measure"] == 0.5
    pt = e.branch_points().iloc[0]
    assert pt["lambdas"] == [1.25] and pt["arclength"] == [0.0] and pt["mu_min"] == 0.03
    assert len(e.branch_points(branch_id=int(br["id"]))) == 1 and e.branch_points(branch_id=-1).empty
    vol = e.volumes().iloc[0]
    assert (vol["m"], vol["mu"], vol["measure"], vol["volume"]) == (1, 0.01, "configuration", 0.25)
    values = list(e.mu_min()["value"])
    assert values[0] == math.inf and math.isnan(values[1]) and values[2] == 0.03
    assert e.units()["seed"].iloc[0] == 2 ** 62 + 1
    packings = e.packings()
    assert math.isnan(packings["energy"].iloc[0]) and packings["family"].isna().all()
    assert packings["meta"].iloc[0] == {"lambda": [1.0]}
    assert e.observables()["mu"].iloc[0] == math.inf
    assert e.summary == {"note": [1, 2.5]} and e.stages == []


def test_the_same_frames_on_sqlite_and_postgresql(pg_db, tmp_path):
    """One small frictional run stored on each backend: the API gives the same
    DataFrames, JSON columns decoded the same way."""
    cfg = {"name": "both", "kind": "jamming_ensemble", "seed": 5, "n": 6, "mu": [0.0, 0.1], "trials": 6,
           "trials_per_unit": 3, "contact_law": "cundall_strack"}
    lite = f"sqlite:///{tmp_path / 'lite.db'}"
    run_config(cfg, lite)
    run_config(cfg, pg_db)
    a, b = framework.open(lite)["both"], framework.open(pg_db)["both"]
    assert a.config == b.config and a.summary == b.summary
    pa, pb = a.packings(arrays=True), b.packings(arrays=True)
    assert list(pa.columns) == list(pb.columns)
    for col in pa.columns:
        for x, y in zip(pa[col], pb[col]):
            if isinstance(x, np.ndarray):
                assert np.array_equal(x, y), col
            elif isinstance(x, dict) and x and isinstance(next(iter(x.values())), np.ndarray):
                assert x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x), col
            else:
                assert x == y or (x != x and y != y), col
    oa, ob = a.observables(), b.observables()
    assert list(oa["parameters"]) == list(ob["parameters"]) and np.allclose(oa["value"], ob["value"], equal_nan=True)
    assert a.units()["seed"].tolist() == b.units()["seed"].tolist()


# -- the tutorial ----------------------------------------------------------------
def tutorial_blocks() -> list[str]:
    text = (REPO / "docs" / "tutorial.md").read_text()
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


def test_tutorial_runs(qs_url, tmp_path, monkeypatch):
    """Every python block of docs/tutorial.md, in order, in one namespace, on
    the quick start's stages (reduced); the figures it saves are non-empty."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks = tutorial_blocks()
    assert len(blocks) >= 8
    text = "\n".join(blocks)
    assert 'framework.open("sqlite:///families.db")' in text
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for k, block in enumerate(blocks):
        code = block.replace('"sqlite:///families.db"', repr(qs_url))
        exec(compile(code, f"docs/tutorial.md python block {k + 1}", "exec"), namespace)
    plt.close("all")
    for name in re.findall(r'savefig\("([^"]+)"', text):
        assert (tmp_path / name).stat().st_size > 5000, name
