"""The per-mu table of a stored jamming ensemble as docs/reproduction.md
prints it: packings, <z> and <m> with standard errors, <phi_J>, the
rattler and sliding fractions, and a heading with trials, jammed packings
and unit time.

    .venv/bin/python benchmarks/ensemble_table.py --db sqlite:////work/data/paper/paper.db cs_n30 cs_n64 cs_n128

Reads the store only (the ``table`` query of ``families query``,
``framework.cli.observables_table``, and the units' seconds).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.store import PackingRow, Store, WorkUnit  # noqa: E402
from framework.cli import observables_table  # noqa: E402


def table(store: Store, name: str) -> str:
    exp = store.find_experiment(name)
    if exp is None:
        raise SystemExit(f"no experiment {name!r}")
    with store.sessions() as s:
        trials = s.query(PackingRow).filter(PackingRow.experiment_id == exp.id).count()
        jammed = s.query(PackingRow).filter(PackingRow.experiment_id == exp.id, PackingRow.status == "jammed").count()
        units = s.query(WorkUnit).filter(WorkUnit.experiment_id == exp.id).all()
        seconds = sum(u.seconds or 0.0 for u in units)
        cpu = sum(u.cpu_seconds or 0.0 for u in units)
    cols, raw = observables_table(store, name)
    rows = [dict(zip(cols, r)) for r in raw]
    lines = [f"### N = {rows[0]['n']} (`{name}`): {trials} trials, {jammed} jammed, {seconds:.0f} s of unit time "
             f"({cpu:.0f} CPU s)", "",
             "| mu | packings | <z> | <m> | <phi_J> | rattler fraction | sliding fraction |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mu']:g} | {r['count']} | {r['z_mean']:.3f} ± {r['z_mean_err']:.3f} | "
                     f"{r['m_mean']:.2f} ± {r['m_mean_err']:.2f} | {r['phi_mean']:.4f} | "
                     f"{r['rattler_fraction']:.3f} | {r['sliding_fraction']:.3f} |")
    return "\n".join(lines)


def print_tables(table_of, doc: str, argv=None) -> int:
    """``--db URL NAME...``: print ``table_of(store, name)`` for each stored
    ensemble, a blank line after each (the command line of this script and of
    benchmarks/sphere_counts.py)."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("ensembles", nargs="+")
    args = ap.parse_args(argv)
    store = Store(args.db, create=False)
    for name in args.ensembles:
        print(table_of(store, name), end="\n\n")
    return 0


def main(argv=None) -> int:
    return print_tables(table, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
