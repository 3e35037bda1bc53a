"""Several `families run` processes on one database, and runs killed with -9.

Real subprocesses, as a lab runs them: two or three runs of the same
experiment on one SQLite file (and on PostgreSQL, see test_postgres.py) must
all exit 0 and leave exactly the rows of one clean serial run; a run killed
with SIGKILL leaves no worker processes behind, and the next run resumes to
the same rows bit for bit."""
from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from tests.backends import pg_db  # noqa: F401  (fixture)

ROOT = Path(__file__).resolve().parents[1]

CONFIG = """\
name: concurrent
kind: jamming_ensemble
seed: 7
n: 6
mu: 0
trials: {trials}
trials_per_unit: 25
contact_law: frictionless
minimizer: {{name: fire, params: {{ftol: 1.0e-5}}}}
enumerator: {{name: jamming, params: {{phi_start: 0.6, dphi: 1.0e-3, v_low: 1.0e-16, v_high: 2.0e-16}}}}
grouping: {{phi_tol: 1.0e-6, spectrum_tol: 1.0e-5}}
"""


def families(url: str, *args: str) -> list[str]:
    return [sys.executable, "-m", "framework.cli", "--db", url, *args]


def fingerprint(url: str) -> dict:
    """What must agree with a clean run: units, packings (bit for bit, in unit and
    trial order, with their family labels) and observables."""
    eng = create_engine(url)
    with eng.connect() as c:
        units = c.execute(text("SELECT key, seed, status FROM work_units ORDER BY key")).all()
        packings = c.execute(text(
            "SELECT u.key, p.trial, p.positions, p.family, p.saddle_order FROM packings p "
            "JOIN work_units u ON u.id = p.unit_id ORDER BY u.key, p.trial")).all()
        obs = c.execute(text("SELECT observable, parameters, value, error, count FROM observables "
                             "ORDER BY observable, parameters")).all()
        status = c.execute(text("SELECT status FROM experiments")).scalars().all()
    eng.dispose()
    digest = hashlib.sha256(b"".join(bytes(r[2]) for r in packings)).hexdigest()
    return {"units": [tuple(u) for u in units], "n_packings": len(packings), "positions": digest,
            "labels": [(r[0], r[1], r[3], r[4]) for r in packings], "observables": [tuple(o) for o in obs],
            "status": status}


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    folder = tmp_path_factory.mktemp("concurrent")
    path = folder / "concurrent.yaml"
    path.write_text(CONFIG.format(trials=300))
    return path


@pytest.fixture(scope="module")
def reference(config, tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('ref') / 'ref.db'}"
    res = subprocess.run(families(url, "run", str(config), "--no-progress"), cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return fingerprint(url)


def run_together(url: str, config: Path, k: int, *extra: str) -> list[subprocess.CompletedProcess]:
    procs = [subprocess.Popen(families(url, "run", str(config), "--no-progress", *extra), cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(k)]
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        out.append(subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr))
    return out


@pytest.mark.parametrize("k", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_concurrent_runs_of_one_experiment_share_the_work_on_sqlite(k, config, reference, tmp_path):
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    for res in run_together(url, config, k):
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr, res.stderr
        assert "done" in res.stdout
    assert fingerprint(url) == reference


@pytest.mark.parametrize("k", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_concurrent_runs_of_one_experiment_share_the_work_on_postgres(k, config, reference, pg_db):
    for res in run_together(pg_db, config, k):
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr, res.stderr
    assert fingerprint(pg_db) == reference


@pytest.mark.slow
def test_concurrent_runs_of_one_experiment_with_process_pools(config, reference, tmp_path):
    url = f"sqlite:///{tmp_path / 'pools.db'}"
    for res in run_together(url, config, 2, "--executor", "process", "--workers", "2"):
        assert res.returncode == 0, res.stderr
    assert fingerprint(url) == reference


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead; only its parent (gone) could reap it
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("executor", [pytest.param("serial", marks=pytest.mark.slow), "process"])
def test_kill_9_then_resume_loses_and_duplicates_nothing(executor, config, reference, tmp_path):
    """SIGKILL once a few units are stored: the workers of a process pool exit
    within seconds (they watch their parent), no row is half-written, and the
    next run takes over the dead run's claims and ends with the clean rows."""
    url = f"sqlite:///{tmp_path / 'killed.db'}"
    extra = ["--executor", "process", "--workers", "2"] if executor == "process" else []
    proc = subprocess.Popen(families(url, "run", str(config), "--no-progress", *extra), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    eng = create_engine(url)
    deadline = time.time() + 120
    done = 0
    while time.time() < deadline and done < 3 and proc.poll() is None:
        time.sleep(0.1)
        try:
            with eng.connect() as c:
                done = c.execute(text("SELECT COUNT(*) FROM work_units WHERE status = 'done'")).scalar()
        except Exception:           # the file or its tables are not there yet
            done = 0
    eng.dispose()
    assert proc.poll() is None, "the run finished before it could be killed: make the config longer"
    workers = _children(proc.pid)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10          # workers poll their parent every second
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not [w for w in workers if _alive(w)], "orphaned worker processes"
    res = subprocess.run(families(url, "run", str(config), "--no-progress"), cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert fingerprint(url) == reference
