"""The command line end to end on a small experiment."""
import csv
import io
import json

import pytest

from framework.cli import main

from conftest import SMALL


def run(db, *args):
    return main(["--db", db, *args])


def test_run_query_plot_export(write_yaml, db_url, tmp_path, capsys):
    path = write_yaml(SMALL + f"figures: [q2_phi]\nfigure_dir: {tmp_path}/figs\n")
    assert run(db_url, "run", str(path), "--no-progress") == 0
    out = capsys.readouterr().out
    assert "N_s" in out and (tmp_path / "figs" / "small_q2_phi.png").stat().st_size > 1000

    assert run(db_url, "query", "families", "-e", "small", "--format", "csv") == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert sum(int(r["found"]) for r in rows) == 24

    assert run(db_url, "query", "table", "-e", "small", "--format", "csv") == 0
    table = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(table) == 1 and table[0]["n"] == "6" and float(table[0]["N_s"]) >= 1
    assert abs(float(table[0]["z_mean"]) - 11 / 3) < 0.1

    assert run(db_url, "query", "--sql", "SELECT COUNT(*) AS c FROM packings", "--format", "csv") == 0
    assert capsys.readouterr().out.split() == ["c", "24"]

    # the export formats are tested in tests/test_export.py; here: the command runs
    assert run(db_url, "export", "small", "--family", "0", "--format", "json") == 0
    assert json.loads(capsys.readouterr().out)
    xyz = tmp_path / "p.xyz"
    assert run(db_url, "export", "small", "--packing", "1", "--format", "xyz", "-o", str(xyz)) == 0
    assert int(xyz.read_text().splitlines()[0]) == 6
    capsys.readouterr()

    assert run(db_url, "plot", "q2_phi", "small", "-o", str(tmp_path / "again.png")) == 0
    assert (tmp_path / "again.png").exists()
    assert run(db_url, "experiments") == 0
    assert "small" in capsys.readouterr().out
    assert run(db_url, "plugins") == 0
    assert "frictionless" in capsys.readouterr().out


def test_query_errors_exit_2(db_url, capsys):
    assert run(db_url, "query", "nonsense", "-e", "x") == 2
    assert "summary" in capsys.readouterr().err
    assert run(db_url, "query", "--sql", "SELECT * FROM nowhere") == 2
    assert run(db_url, "plot", "q2_phi", "missing") == 2
    assert run(db_url, "compare", "a", "b") == 2


def test_output_into_a_closed_pipe_ends_quietly(tmp_path):
    """`families query ... | head -1` must end without a BrokenPipeError
    traceback: the command's stdout is a pipe whose reader closes after one
    line, and the command prints far more than a pipe buffer (64 KiB)."""
    import subprocess
    import sys

    from framework.store import Store

    url = f"sqlite:///{tmp_path / 'pipe.db'}"
    Store(url).ensure_schema()
    sql = ("WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c WHERE x < 50000) "
           "SELECT x, 'padding padding padding' FROM c")
    cmd = f"{sys.executable} -m framework.cli --db {url} query --sql \"{sql}\" | head -1"
    res = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120,
                         cwd=str(__import__("pathlib").Path(__file__).resolve().parents[1]))
    assert res.returncode == 0
    assert "Traceback" not in res.stderr and "BrokenPipe" not in res.stderr, res.stderr
    assert res.stdout.strip() != ""


def test_db_is_accepted_before_or_after_the_subcommand(tmp_path):
    """Users type both `families --db URL query ...` and `families query ... --db URL`;
    both must reach the same database (and a --db after the subcommand wins)."""
    from framework.cli import _parser

    before = _parser().parse_args(["--db", "sqlite:///a.db", "query", "--sql", "select 1"])
    after = _parser().parse_args(["query", "--sql", "select 1", "--db", "sqlite:///b.db"])
    both = _parser().parse_args(["--db", "sqlite:///a.db", "run", "x.yaml", "--db", "sqlite:///b.db"])
    neither = _parser().parse_args(["plugins"])
    assert (before.db, after.db, both.db, neither.db) == ("sqlite:///a.db", "sqlite:///b.db", "sqlite:///b.db", None)


# -- read commands, pipelines, --format json, --set, refusals attributed to the file -------------
PIPE = """
name: pipe
kind: pipeline
stages:
  - {name: pj, kind: jamming_ensemble, seed: 2, n: 6, trials: 4, trials_per_unit: 2}
  - {name: ps, kind: stability, packings: {experiment: pj}, estimators: [lp]}
"""


@pytest.fixture(scope="module")
def pipe_db(tmp_path_factory):
    """A stored pipeline: jamming 'pj' (N = 6, 6 trials by --set) then stability 'ps' on it."""
    folder = tmp_path_factory.mktemp("pipe")
    (folder / "pipe.yaml").write_text(PIPE)
    url = f"sqlite:///{folder / 'pipe.db'}"
    assert main(["run", str(folder / "pipe.yaml"), "--db", url, "--no-progress", "--set", "stages.0.trials=6",
                 "--set", "stages.0.mu=-0.0"]) == 0
    return url


def test_set_overrides_are_stored_in_the_config(pipe_db):
    from framework.store import Store

    store = Store(pipe_db, create=False)
    pj = store.find_experiment("pj")
    assert pj.config["trials"] == 6 and pj.config["mu"] == [0.0]
    assert sorted(store.done_units(pj.id)) == ["n=6/mu=0.0/u=0", "n=6/mu=0.0/u=1", "n=6/mu=0.0/u=2"]


def test_named_queries_on_a_pipeline_cover_its_stages(pipe_db, capsys):
    assert main(["query", "summary", "-e", "pipe", "--db", pipe_db, "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert list(rows[0])[0] == "experiment" and {r["experiment"] for r in rows} == {"pj", "ps"}
    assert main(["query", "units", "-e", "pipe", "--db", pipe_db, "--format", "json"]) == 0
    units = json.loads(capsys.readouterr().out)
    assert [u["experiment"] for u in units] == ["pj"] * 3 + ["ps"] and all(u["status"] == "done" for u in units)
    assert main(["query", "table", "-e", "pipe", "--db", pipe_db, "--format", "json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert {r["experiment"] for r in table} == {"pj", "ps"} and any("N_s" in r for r in table)
    # a stage by its own name: no experiment column
    assert main(["query", "families", "-e", "pj", "--db", pipe_db, "--format", "csv"]) == 0
    assert capsys.readouterr().out.startswith("n,mu,family")


def test_json_output_decodes_json_columns_and_spells_non_finite_numbers(pipe_db, capsys):
    assert main(["query", "summary", "-e", "ps", "--db", pipe_db, "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows and all(isinstance(r["parameters"], dict) for r in rows)
    sql = ("SELECT 1e999 AS inf, -1e999 AS minus_inf, NULL AS nil, config, positions FROM experiments e "
           "JOIN packings p ON p.experiment_id = e.id LIMIT 1")
    assert main(["query", "--sql", sql, "--db", pipe_db, "--format", "json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert (row["inf"], row["minus_inf"], row["nil"]) == ("Infinity", "-Infinity", None)
    assert row["config"]["name"] == "pj" and row["positions"].endswith(" bytes>")


def test_compare_and_plot_take_a_pipeline_when_one_stage_fits(pipe_db, tmp_path, capsys):
    assert main(["plot", "q2_phi", "pipe", "-o", str(tmp_path / "f.png"), "--db", pipe_db]) == 0
    assert (tmp_path / "f.png").stat().st_size > 1000
    capsys.readouterr()
    assert main(["compare", "pipe", "pj", "--observable", "N_s", "--db", pipe_db, "--format", "json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["observable"] == "N_s" and row["difference"] == 0.0
    assert main(["compare", "pipe", "pj", "--db", pipe_db, "--format", "csv"]) == 0   # pj is the stage that meets pj
    assert capsys.readouterr().out.startswith("observable,parameters,pj (a),pj (b),difference,error")
    assert main(["compare", "pipe", "pipe", "--db", pipe_db]) == 2
    assert "name one stage: pj, ps" in capsys.readouterr().err


def test_read_commands_neither_create_nor_change_a_database(pipe_db, tmp_path, capsys):
    import hashlib
    import os

    missing = tmp_path / "typo.db"
    for argv in (["query", "summary", "-e", "x"], ["query", "--sql", "SELECT 1"], ["compare", "a", "b"],
                 ["plot", "q2_phi", "x"], ["experiments"]):
        assert main(["--db", f"sqlite:///{missing}", *argv]) == 2, argv
        assert "no such file" in capsys.readouterr().err
        assert not missing.exists()
    path = pipe_db.removeprefix("sqlite:///")
    before = hashlib.sha256(open(path, "rb").read()).hexdigest()
    os.chmod(path, 0o444)
    try:
        assert main(["--db", pipe_db, "query", "packings", "-e", "pj"]) == 0
        assert main(["--db", pipe_db, "experiments"]) == 0
    finally:
        os.chmod(path, 0o644)
    assert hashlib.sha256(open(path, "rb").read()).hexdigest() == before


def test_workers_zero_is_refused_before_the_database_exists(write_yaml, tmp_path, capsys):
    db = tmp_path / "w.db"
    assert main(["--db", f"sqlite:///{db}", "run", str(write_yaml(SMALL)), "--workers", "0"]) == 2
    assert "--workers must be a whole number >= 1 (got 0)" in capsys.readouterr().err
    assert not db.exists()


def test_a_refusal_found_against_the_database_names_the_file_and_the_stage(pipe_db, write_yaml, capsys):
    path = write_yaml(PIPE.replace("name: pipe", "name: pipe2").replace("name: pj", "name: pj2")
                      .replace("{experiment: pj}", "{experiment: pj, n: 30}").replace("name: ps", "name: ps2"))
    assert main(["run", str(path), "--db", pipe_db, "--no-progress", "--set", "stages.0.trials=2"]) == 2
    err = capsys.readouterr().err
    assert f"{path} (with --set stages.0.trials=2) (stage 'ps2')" in err and "<config>" not in err
    assert "packings: the query selects no packing of 'pj'" in err


def test_stability_keeps_infinite_and_failed_results_apart(tmp_path, write_yaml, capsys):
    """N = 4 packings: some backbones are disconnected (the estimators refuse
    them: status 'invalid: ...', value NULL), and the run completes."""
    from framework.store import MuMinRow, Store

    url = f"sqlite:///{tmp_path / 's.db'}"
    jam = write_yaml("name: n4\nkind: jamming_ensemble\nseed: 1\nn: 4\nmu: 0.1\ncontact_law: cundall_strack\n"
                     "trials: 6\ntrials_per_unit: 6\n", "n4.yaml")
    stab = write_yaml("name: st4\nkind: stability\npackings: {experiment: n4, status: null}\nestimators: [lp]\n",
                      "st4.yaml")
    assert main(["--db", url, "run", str(jam), "--no-progress"]) == 0
    assert main(["--db", url, "run", str(stab), "--no-progress"]) == 0
    store = Store(url, create=False)
    exp = store.find_experiment("st4")
    with store.sessions() as s:
        rows = s.query(MuMinRow).filter(MuMinRow.experiment_id == exp.id).all()
    failed = [r for r in rows if r.status.startswith(("invalid", "failed"))]
    assert failed and all(r.value != r.value for r in failed)          # NULL, read back as NaN
    (entry,) = exp.summary["estimators"].values()
    assert entry["mu_min_count"] == len(rows) == entry["packings"]
    assert entry["mu_min_failed"] == len(failed) and entry["mu_min_finite"] == len(rows) - len(failed)
    obs = {o.observable.split("/")[0]: o for o in store.observables(exp.id)}
    assert "mu_min_failed" in obs and obs["mu_min_mean"].count <= entry["mu_min_finite"]


def test_reference_errors_are_over_finite_pairs_with_the_rest_counted():
    import math

    from framework.kinds.stability import Stability, finite_summary

    inf, nan = math.inf, math.nan
    rows = {1: (0.1,), 2: (inf,), 3: (inf,), 4: (nan,), 5: (0.3,)}
    ref = {1: (0.1,), 2: (inf,), 3: (0.2,), 4: (0.2,), 5: (0.2,)}
    out = Stability._against_reference(rows, ref)
    assert out["error_count"] == 2 and out["error_mean"] == pytest.approx(0.05) and out["error_max"] == pytest.approx(0.1)
    assert (out["both_infinite"], out["one_infinite"], out["failed"], out["compared"]) == (1, 1, 1, 5)
    assert finite_summary([0.1, inf, None, nan]) == {"count": 4, "finite": 1, "infinite": 1, "failed": 2}
