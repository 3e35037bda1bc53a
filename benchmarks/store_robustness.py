"""How the result store holds up: kill -9 and resume, and concurrent runs.

    .venv/bin/python benchmarks/store_robustness.py [--repeats 5] [--postgres URL]

* kill -9: a `families run` (serial, and with a process pool of 2) is killed
  with SIGKILL once a random number of its units are stored; the worker
  processes it leaves are counted after 5 s; the run is resumed; the rows
  are compared with one clean serial run (units, packings bit for bit with
  their family labels, observables).
* concurrency: pairs and triples of the same `families run` started together
  on one SQLite file (and on PostgreSQL with --postgres, the URL of a
  maintenance database on a server: each try gets a database of its own);
  every process must exit 0 and the rows must be those of the clean run.

Prints one line per try and a summary table. The config is a small N = 6
frictionless ensemble of 12 units (tests/test_concurrency.py uses the same).
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sqlalchemy import create_engine, text

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.backends import new_postgres_database  # noqa: E402
from tests.test_concurrency import CONFIG, fingerprint  # noqa: E402  (one definition of "the same rows")


def families(url, *args):
    return [sys.executable, "-m", "framework.cli", "--db", url, *args]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except (ProcessLookupError, OSError):
        return False


def done_units(url: str) -> int:
    eng = create_engine(url)
    try:
        with eng.connect() as c:
            return c.execute(text("SELECT COUNT(*) FROM work_units WHERE status = 'done'")).scalar()
    except Exception:
        return 0
    finally:
        eng.dispose()


def kill_and_resume(url, cfg, executor, at):
    extra = ["--executor", "process", "--workers", "2"] if executor == "process" else []
    p = subprocess.Popen(families(url, "run", str(cfg), "--no-progress", *extra), cwd=REPO,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while p.poll() is None and done_units(url) < at:
        time.sleep(0.05)
    if p.poll() is not None:
        return None
    stored = done_units(url)
    kids = [int(x) for x in subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True,
                                           text=True).stdout.split()]
    p.send_signal(signal.SIGKILL)
    p.wait()
    time.sleep(5)
    orphans = sum(alive(k) for k in kids)
    res = subprocess.run(families(url, "run", str(cfg), "--no-progress"), cwd=REPO, capture_output=True, text=True)
    return stored, orphans, res.returncode


def together(url, cfg, k):
    procs = [subprocess.Popen(families(url, "run", str(cfg), "--no-progress"), cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(k)]
    codes, tracebacks = [], 0
    for p in procs:
        _, err = p.communicate(timeout=600)
        codes.append(p.returncode)
        tracebacks += "Traceback" in err
    return codes, tracebacks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--postgres", default=os.environ.get("FAMILIES_TEST_POSTGRES"))
    args = ap.parse_args(argv)
    rng = random.Random(1)
    tmp = Path(tempfile.mkdtemp(prefix="families-robust-"))
    cfg = tmp / "c.yaml"
    cfg.write_text(CONFIG.format(trials=300))
    ref_url = f"sqlite:///{tmp / 'ref.db'}"
    subprocess.run(families(ref_url, "run", str(cfg), "--no-progress"), cwd=REPO, check=True,
                   capture_output=True)
    ref = fingerprint(ref_url)
    n_units = len(ref["units"])
    table = []
    for executor in ("serial", "process"):
        ok = orphans_total = tries = 0
        for r in range(args.repeats):
            url = f"sqlite:///{tmp / f'kill_{executor}_{r}.db'}"
            out = kill_and_resume(url, cfg, executor, rng.randint(1, n_units - 2))
            if out is None:
                continue
            stored, orphans, code = out
            same = code == 0 and fingerprint(url) == ref
            tries += 1
            ok += same
            orphans_total += orphans
            print(f"kill -9 {executor}: killed at {stored}/{n_units} units, orphans {orphans}, resumed exit {code}, "
                  f"rows {'identical' if same else 'DIFFERENT'}", flush=True)
        table.append((f"kill -9 + resume, {executor}", tries, ok, f"orphans {orphans_total}"))
    backends = [("SQLite", None)] + ([("PostgreSQL", args.postgres)] if args.postgres else [])
    for backend, admin in backends:
        for k in (2, 3):
            ok = tb = 0
            for r in range(args.repeats):
                if admin:
                    url, drop = new_postgres_database(admin, prefix="ff_robust")
                else:
                    url, drop = f"sqlite:///{tmp / f'together_{k}_{r}.db'}", (lambda: None)
                try:
                    codes, tracebacks = together(url, cfg, k)
                    same = all(c == 0 for c in codes) and fingerprint(url) == ref
                finally:
                    drop()
                ok += same
                tb += tracebacks
                print(f"{k} runs together on {backend}: exit codes {codes}, "
                      f"rows {'identical' if same else 'DIFFERENT'}", flush=True)
            table.append((f"{k} concurrent runs, {backend}", args.repeats, ok, f"tracebacks {tb}"))
    print("\n| case | tries | exit 0 and the clean run's rows | other |\n|---|---:|---:|---|")
    for row in table:
        print("| " + " | ".join(str(x) for x in row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
