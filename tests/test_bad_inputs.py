"""The bad-input corpus (tests/bad_inputs/): every case is refused with exit
code 2, one message on stderr holding the expected fragments, no traceback,
and nothing written: a missing database is not created, an existing one is
left byte for byte as it was.

Each ``*.yaml`` file there is a bad experiment file whose first line is
``# expect: fragment; fragment``, run as ``families run FILE``; ``cases.yaml``
lists bad command lines.  All run in-process through ``framework.cli.main``.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import shutil
from pathlib import Path

import pytest
import yaml

from framework.cli import main

HERE = Path(__file__).resolve().parent / "bad_inputs"
FILES = sorted(p for p in HERE.glob("*.yaml") if p.name != "cases.yaml")
CASES = yaml.safe_load((HERE / "cases.yaml").read_text())


def expected(path: Path) -> list[str]:
    first = path.read_bytes().split(b"\n", 1)[0].decode("ascii")
    assert first.startswith("# expect: "), f"{path.name}: first line must be '# expect: ...'"
    return [f.strip() for f in first.removeprefix("# expect: ").split(";")]


def invoke(argv: list[str]) -> tuple[int, str]:
    """Exit code and stderr of ``families ARGV`` (argparse's exits included)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def assert_refused(code: int, err: str, fragments: list[str]):
    assert code == 2, err
    assert "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert err.count("\n") <= 12, err          # one message, not a dump


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def stored_db(tmp_path_factory):
    """A small stored database: pipeline 'pipe' = jamming 'pj' (N = 6) + stability 'ps'."""
    from framework.config import load_config
    from framework.experiments import experiment_kinds, run_experiment
    from framework.store import Store

    folder = tmp_path_factory.mktemp("stored")
    path = folder / "stored.db"
    spec = folder / "pipe.yaml"
    spec.write_text(f"""
name: pipe
kind: pipeline
stages:
  - {{name: pj, kind: jamming_ensemble, seed: 1, n: 6, trials: 3, trials_per_unit: 3,
      figure_dir: {folder}/figs}}
  - {{name: ps, kind: stability, packings: {{experiment: pj}}, estimators: [lp], figure_dir: {folder}/figs}}
""")
    store = Store(f"sqlite:///{path}")
    run_experiment(load_config(spec, experiment_kinds()), store, progress=False)
    store.engine.dispose()
    return path


def test_the_corpus_is_large_enough():
    assert len(FILES) + len(CASES) >= 50


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_bad_experiment_file_is_refused(path, tmp_path):
    db = tmp_path / "never.db"
    code, err = invoke(["--db", f"sqlite:///{db}", "run", str(path), "--no-progress"])
    assert_refused(code, err, [str(path)] + expected(path))
    assert not list(tmp_path.iterdir()), "a refused run wrote files"


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_bad_command_line_is_refused(case, tmp_path, request):
    if case.get("xfail"):
        request.applymarker(pytest.mark.xfail(reason=case["xfail"], strict=False))
    work = tmp_path / "work"
    work.mkdir()
    db = tmp_path / "case.db"
    mode = case.get("db", "missing")
    if mode == "existing":
        shutil.copy(request.getfixturevalue("stored_db"), db)
    elif mode == "empty":
        db.write_bytes(b"")
    elif mode == "garbage":
        db.write_text("not a database\n" * 100)
    before = digest(db) if db.exists() else None

    def fill(s: str) -> str:
        return s.format(db=f"sqlite:///{db}", tmp=work, inputs=HERE, good=HERE / "valid" / "small.yaml")

    url = fill(case.get("db_url", "{db}"))
    code, err = invoke(["--db", url] + [fill(a) for a in case["argv"]])
    assert_refused(code, err, [fill(f) for f in case["expect"]])
    if before is None:
        assert not db.exists(), "the database was created"
    else:
        assert digest(db) == before, "the database was modified"
    assert not list(work.iterdir()), f"files written: {list(work.iterdir())}"
    if case.get("not_created"):
        assert not Path(fill(case["not_created"])).exists()
