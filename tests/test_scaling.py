"""Scale-out as docs/scaling.md describes it: a dask.distributed scheduler and
worker processes started from the command line (as on other machines), a
`families run --executor dask --scheduler ADDRESS`, and one shared database;
the packings are bit for bit those of a serial run."""
from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.backends import any_db  # noqa: F401  (fixture)
from tests.test_concurrency import CONFIG, fingerprint

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`dask scheduler` plus `dask worker` x2 (one thread each), as separate processes."""
    pytest.importorskip("dask.distributed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = tmp_path_factory.mktemp("dask")
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], cwd=ROOT, stdout=open(log / "scheduler.log", "w"),
                              stderr=subprocess.STDOUT)]
    procs += [subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                "--no-dashboard", "--name", f"w{k}"], cwd=ROOT,
                               stdout=open(log / f"worker{k}.log", "w"), stderr=subprocess.STDOUT)
              for k in range(2)]
    from dask.distributed import Client

    deadline = time.time() + 60
    try:
        while True:
            try:
                with Client(address, timeout=5) as c:
                    if len(c.scheduler_info()["workers"]) == 2:
                        break
            except OSError:
                pass
            if time.time() > deadline:
                raise RuntimeError("dask cluster did not come up: " + (log / "scheduler.log").read_text()[-2000:])
            time.sleep(0.5)
        yield address
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_a_dask_cluster_and_a_shared_database_give_the_serial_packings(cluster, any_db, tmp_path):
    cfg = tmp_path / "scaled.yaml"
    cfg.write_text(CONFIG.format(trials=150))
    ref = f"sqlite:///{tmp_path / 'serial.db'}"
    for url, extra in ((ref, []), (any_db, ["--executor", "dask", "--scheduler", cluster])):
        res = subprocess.run([sys.executable, "-m", "framework.cli", "--db", url, "run", str(cfg), "--no-progress",
                              *extra], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
    assert fingerprint(any_db) == fingerprint(ref)
