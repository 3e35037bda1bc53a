"""Every file of experiments/ runs from a fresh database at reduced size.

Each file is reduced by ``reduced_configs.reduce_config`` (trials, packings,
Monte Carlo moves, spring-network steps and fans cut; names, kinds, plugins,
figures and cross-references kept), written to a temporary folder and run
with ``families --db URL run FILE`` into one database for the module. A file
that reads another experiment's rows (a stability stage reads cs_n30, the
spring network reads n6_frictionless) gets that file run first, reduced
the same way. The test asserts exit 0, status done and the rows each kind
stores, and that every figure the file names was drawn.
"""
from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest
import yaml

from framework.cli import main
from framework.store import (BenchmarkRow, BranchPointRow, BranchRow, FitRow, MuMinRow, Observable, PackingRow,
                             Store, VolumeRow)
from reduced_configs import EXPERIMENTS, reduced, write_reduced

pytestmark = pytest.mark.slow

FILES = sorted(p.name for p in EXPERIMENTS.glob("*.yaml"))

# the rows each kind must have stored (table, at least how many)
ROWS = {
    "jamming_ensemble": [(PackingRow, 1), (Observable, 1)],
    "stability": [(MuMinRow, 1), (Observable, 1), (BenchmarkRow, 1)],
    "probability_fit": [(FitRow, 1), (Observable, 1)],
    "z_prediction": [(Observable, 1)],
    "spring_network": [(BranchRow, 1), (BranchPointRow, 1), (PackingRow, 1), (MuMinRow, 1), (VolumeRow, 1),
                       (Observable, 1)],
    "tradeoff": [(BenchmarkRow, 1)],
    "crossover": [(Observable, 1)],
    "pipeline": [],
}


def _defines() -> dict[str, str]:
    """Experiment name -> the shipped file that defines it at top level."""
    return {yaml.safe_load((EXPERIMENTS / f).read_text())["name"]: f for f in FILES}


def _reads(cfg: dict) -> set[str]:
    """Names of stored experiments a config reads (not counting its own stages)."""
    if cfg.get("kind") == "pipeline":
        own = {s["name"] for s in cfg["stages"]}
        return set().union(*(_reads(s) for s in cfg["stages"])) - own
    names = set()
    for key in ("parents", "packings", "ensemble"):
        if isinstance(cfg.get(key), dict) and "experiment" in cfg[key]:
            names.add(cfg[key]["experiment"])
    names |= {e["experiment"] for e in cfg.get("ensembles") or [] if isinstance(e, dict)}
    names |= set(cfg.get("fits") or [])
    return names


def _stages(cfg: dict) -> list[dict]:
    return cfg["stages"] if cfg.get("kind") == "pipeline" else [cfg]


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shipped")
    return f"sqlite:///{folder / 'shipped.db'}", folder


def run_file(name: str, url: str, folder: Path) -> tuple[int, str]:
    path = write_reduced(EXPERIMENTS / name, folder)
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(["--db", url, "run", str(path), "--no-progress"])
    return code, err.getvalue()


def ensure(name: str, url: str, folder: Path, seen=()) -> None:
    """Run, reduced, the shipped files whose experiments ``name`` reads and
    that are not stored yet."""
    store = Store(url)
    defines = _defines()
    for needed in sorted(_reads(reduced(name))):
        if store.find_experiment(needed) is not None:
            continue
        source = defines.get(needed)
        assert source and source not in seen, f"{name} reads {needed!r}, which no shipped file defines"
        ensure(source, url, folder, seen + (name,))
        code, err = run_file(source, url, folder)
        assert code == 0, f"{source} (needed by {name}) exited {code}: {err[-800:]}"


def test_every_shipped_file_is_covered():
    assert set(FILES) >= {"quickstart.yaml", "n6_frictionless.yaml", "n6_spring_network.yaml", "paper_fig4.yaml"}


@pytest.mark.parametrize("name", FILES)
def test_shipped_experiment_runs(name, database, monkeypatch):
    url, folder = database
    monkeypatch.chdir(folder)             # figures (figure_dir: results) land in the test's folder
    ensure(name, url, folder)
    code, err = run_file(name, url, folder)
    assert code == 0, f"{name} exited {code}: {err[-1500:]}"
    store = Store(url)
    cfg = reduced(name)
    for stage in _stages(cfg) + ([cfg] if cfg.get("kind") == "pipeline" else []):
        exp = store.find_experiment(stage["name"])
        assert exp is not None and exp.status == "done", f"{name}: {stage['name']} not done"
        with store.sessions() as s:
            for table, least in ROWS.get(stage["kind"], []):     # a kind not listed: status done suffices
                if table is BranchPointRow:
                    count = s.query(table).join(BranchRow, BranchRow.id == table.branch_id) \
                        .filter(BranchRow.experiment_id == exp.id).count()
                else:
                    count = s.query(table).filter(table.experiment_id == exp.id).count()
                assert count >= least, f"{name}: {stage['name']} stored {count} {table.__tablename__} rows"
        figures = (exp.summary or {}).get("figures", {})
        assert set(figures) == set(stage.get("figures") or []), f"{name}: {stage['name']} figures {figures}"
        for fig, path in figures.items():
            assert (folder / path).is_file() or Path(path).is_file(), f"{name}: figure {fig} not at {path}"
