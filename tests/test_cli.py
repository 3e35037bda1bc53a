"""The command line end to end on a small experiment."""
import csv
import io
import json

import numpy as np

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

    assert run(db_url, "export", "small", "--family", "0", "--format", "json") == 0
    doc = json.loads(capsys.readouterr().out)
    pos, d, box = np.array(doc["positions"]), np.array(doc["diameters"]), np.array(doc["box"])
    # anyone can check a stored packing: every listed contact overlaps
    for i, j, a, b in doc["contacts"]:
        dr = pos[j] - pos[i]
        dr -= box * np.round(dr / box)
        dr += np.array([a, b]) * box
        assert np.hypot(*dr) < 0.5 * (d[i] + d[j])
    assert len(doc["contacts"]) >= doc["n_contacts"]  # rattler contacts are listed too

    xyz = tmp_path / "p.xyz"
    assert run(db_url, "export", "small", "--packing", "1", "--format", "xyz", "-o", str(xyz)) == 0
    lines = xyz.read_text().splitlines()
    assert int(lines[0]) == 6 and "Lattice=" in lines[1] and len(lines) == 8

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
