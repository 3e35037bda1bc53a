"""Run every benchmark of this folder and report: quick sizes by default
(``make bench``, a few minutes on one core), the documented sizes with
``--full``.

    .venv/bin/python benchmarks/run_all.py [--full] [--only NAME ...] [--db URL] [--log-dir DIR]

Each benchmark runs as its own process on one core (OMP_NUM_THREADS=1,
NUMBA_NUM_THREADS=1), one after the other, so that they do not time each
other.  What each one measures and how to read its table is in
``docs/benchmarks.md``.  The benchmarks that read a result database
(``backbone_forms``, ``mc_vs_lp``) get a small one built here first (a few
Cundall-Strack packings at N = 30 and 64, stored as ``cs_n30`` and
``cs_n64``) unless ``--db`` names one (with ``--full``: the paper's, from
``families run experiments/paper_fig4.yaml``).  ``spring_network_convergence``
re-runs the shipped spring-network experiment eight times and runs with
``--full`` only.

The full output of each benchmark goes to ``DIR/NAME.txt`` (default
``results/benchmarks``); the report prints each one's last lines, and at the
end one row per benchmark: status, seconds, log.  The exit code is 1 when
any benchmark failed, and a script of this folder that is not listed below
is reported, so that a new benchmark is not forgotten here.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

# modules of this folder that are not benchmarks
HELPERS = {"numpy_reference.py", "run_all.py", "tradeoff_table.py"}  # tradeoff_table: a report of a stored run


@dataclass
class Bench:
    name: str
    quick: list[str]                    # arguments at quick sizes
    full: list[str] = field(default_factory=list)   # arguments with --full (the script's defaults)
    database: bool = False              # reads a result database (--db is added)
    db_arg: str = "--db"                # how it is given: an option or "" for the first argument
    db_form: str = "url"                # "url" (sqlite:///...) or "path" (a file)
    full_only: bool = False
    what: str = ""


BENCHMARKS = [
    Bench("bench_jamming", ["--quick"], [], what="frictionless jamming: numba against plain numpy; kernels; compile"),
    Bench("bench_frictional_packing", ["--n", "30", "--mu", "0.1", "--trials", "3"], [],
          what="seconds per Cundall-Strack packing at jamming onset"),
    Bench("bench_cs_dynamics", ["--n", "30", "--steps", "2000", "--repeats", "3", "--check-steps", "50"], [],
          what="Cundall-Strack dynamics, particle-steps per second (beside LAMMPS if installed)"),
    Bench("bench_cs_dynamics_3d", ["--n", "128", "--steps", "2000", "--repeats", "3", "--check-steps", "100",
                                   "--lammps-skins", "0.2", "0.4"], [],
          what="Cundall-Strack dynamics of spheres, particle-steps per second (beside LAMMPS if installed)"),
    Bench("bench_mu_min", ["--n", "30", "--repeats", "3"], [], what="mu_min per network by each estimator"),
    Bench("agreement_mu_min", ["--n", "30", "--seeds", "0"], [], what="lp against socp certificates"),
    Bench("tradeoff_mu_min", ["--n", "30", "--budgets", "100", "1000", "10000", "--restarts", "2"], [],
          what="monte_carlo error against its budget, lp and socp beside"),
    Bench("bench_spring_network", ["1"], [], what="seconds per branch point, direct against springs solver"),
    Bench("bench_n6_trial", ["--trials", "100", "--repeats", "1"], [],
          what="seconds per N = 6 frictionless trial against the code before issue 15, same packings"),
    Bench("bench_spring_units", ["--units", "parent=1/m=1", "--repeats", "1"], [],
          what="spring-network units of this checkout against a baseline commit, side by side"),
    Bench("bench_stages", ["--file", "experiments/quickstart.yaml", "--repeats", "1"], [],
          what="a pipeline's stages one after another against side by side (2 workers), same results"),
    Bench("backbone_forms", ["--fitted", "cs_n30:30", "--targets", "cs_n64:64"], [], database=True,
          what="log L of the measured N' under the binomial and normal forms"),
    Bench("mc_vs_lp", ["--sets", "cs_n30:1.47:3", "--budgets", "1000x1", "10000x1"], [], database=True,
          db_form="path", what="monte_carlo against lp on stored packings, by budget"),
    Bench("store_robustness", ["--repeats", "1"], [], what="kill -9 and resume, concurrent runs on one database"),
    Bench("spring_network_convergence", [], [], database=True, db_arg="", full_only=True,
          what="V_m(mu) and slopes as the spring network's knobs are refined"),
]

# the small database of the quick run: the shipped ensembles' settings, few
# trials, the mu values the database benchmarks read
SMALL_DB = {
    "cs_n30": dict(n=30, trials=12, mu=[0.0825, 1.47]),
    "cs_n64": dict(n=64, trials=4, mu=[0.0825, 1.47]),
}
SMALL_YAML = """\
name: {name}
kind: jamming_ensemble
seed: 7
n: {n}
mu: {mu}
trials: {trials}
trials_per_unit: {trials}
contact_law:
  name: cundall_strack
  params: {{kt_ratio: 0.2857142857142857, damping: 0.0}}
minimizer: fire
enumerator:
  name: jamming
  params: {{phi_start: 0.6, dphi: 0.001}}
"""


def one_core_env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", MKL_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def build_small_db(folder: Path) -> str:
    """The small result database of the quick run; returns its URL."""
    path = folder / "bench.db"
    url = f"sqlite:///{path}"
    for name, spec in SMALL_DB.items():
        yaml_path = folder / f"{name}.yaml"
        yaml_path.write_text(SMALL_YAML.format(name=name, **spec))
        subprocess.run([sys.executable, "-m", "framework.cli", "--db", url, "run", str(yaml_path), "--no-progress"],
                       cwd=folder, env=one_core_env(), check=True, stdout=subprocess.DEVNULL)
    return url


def command(b: Bench, full: bool, db_url: str | None) -> list[str]:
    args = list(b.full if full else b.quick)
    if b.database:
        where = db_url.removeprefix("sqlite:///") if b.db_form == "path" else db_url
        args = ([b.db_arg, where] if b.db_arg else [where]) + args
    return [sys.executable, str(HERE / f"{b.name}.py"), *args]


def tail(text: str, lines: int) -> str:
    return "\n".join(text.rstrip().splitlines()[-lines:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--full", action="store_true", help="the documented sizes (long: hours at N = 1024)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these benchmarks (names without .py)")
    ap.add_argument("--db", help="result database for the benchmarks that read one (default: a small one built here)")
    ap.add_argument("--log-dir", default=str(REPO / "results" / "benchmarks"))
    ap.add_argument("--lines", type=int, default=12, help="last lines of each output shown in the report")
    args = ap.parse_args(argv)

    known = {b.name for b in BENCHMARKS}
    unknown = sorted(p.stem for p in HERE.glob("*.py") if p.name not in HELPERS and p.stem not in known)
    if args.only:
        missing = [n for n in args.only if n not in known]
        if missing:
            ap.error(f"unknown benchmark(s) {', '.join(missing)}; known: {', '.join(sorted(known))}")
    chosen = [b for b in BENCHMARKS if (not args.only or b.name in args.only)
              and (HERE / f"{b.name}.py").exists()]
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    results = []
    with tempfile.TemporaryDirectory(prefix="families-bench-") as tmp:
        db_url = args.db
        needs_db = [b for b in chosen if b.database and (args.full or not b.full_only)]
        if needs_db and db_url is None:
            if args.full:
                print("no --db given: the database benchmarks read the paper's database "
                      "(families run experiments/paper_fig4.yaml); skipping them")
            else:
                t0 = time.perf_counter()
                print("building the small database of the database benchmarks ...", flush=True)
                db_url = build_small_db(Path(tmp))
                print(f"  {db_url} in {time.perf_counter() - t0:.0f} s", flush=True)
        for b in chosen:
            if b.full_only and not args.full:
                results.append((b.name, "skipped (--full only)", 0.0, ""))
                continue
            if b.database and db_url is None:
                results.append((b.name, "skipped (no --db)", 0.0, ""))
                continue
            cmd = command(b, args.full, db_url)
            shown = " ".join([".venv/bin/python" if c == sys.executable else c for c in cmd]).replace(str(REPO) + "/", "")
            print(f"\n=== {b.name}: {b.what}\n$ {shown}", flush=True)
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=REPO, env=one_core_env(), capture_output=True, text=True)
            seconds = time.perf_counter() - t0
            log = log_dir / f"{b.name}.txt"
            log.write_text(f"$ {shown}\n\n{proc.stdout}\n{proc.stderr}")
            status = "ok" if proc.returncode == 0 else f"FAILED (exit {proc.returncode})"
            print(textwrap.indent(tail(proc.stdout, args.lines) or "(no output)", "  "))
            if proc.returncode:
                print(textwrap.indent(tail(proc.stderr, args.lines), "  ! "))
            results.append((b.name, status, seconds, str(log)))
    print("\n| benchmark | status | seconds | full output |\n|---|---|---|---|")
    for name, status, seconds, log in results:
        print(f"| {name} | {status} | {seconds:.1f} | {log} |")
    for name in unknown:
        print(f"| {name} | not in benchmarks/run_all.py: add its quick arguments there | | |")
    return 1 if any(s.startswith("FAILED") for _, s, _, _ in results) else 0


if __name__ == "__main__":
    sys.exit(main())
