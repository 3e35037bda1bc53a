"""The ``families`` command line.

    families run FILE.yaml [--db URL] [--executor serial|process|dask] [--workers N]
    families plugins
    families experiments [--db URL]
    families query NAME|--sql SQL [--experiment NAME] [--format table|csv]
    families compare A B [--observable NAME]
    families plot FIGURE EXPERIMENT [-o PATH]
    families export EXPERIMENT (--packing ID | --family K) [--format json|xyz] [-o PATH]

Bad input (config, plugin, database URL) prints one clear message and exits
with code 2 before anything is written.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

from framework.config import ConfigError
from framework.plugins import UnknownPlugin
from framework.store import ReadOnlyQuery, StoreError

USAGE_ERROR = 2

NAMED_QUERIES = {
    "summary": ("observables of an experiment",
                "SELECT o.observable, o.parameters, o.value, o.error, o.count FROM observables o "
                "JOIN experiments e ON e.id = o.experiment_id WHERE e.name = :experiment ORDER BY o.id"),
    "packings": ("scalar columns of every packing",
                 "SELECT p.id, p.n, p.mu, p.status, p.phi, p.energy, p.pressure, p.n_prime, p.n_contacts, "
                 "p.saddle_order AS m, p.z, p.q2, p.family FROM packings p JOIN experiments e "
                 "ON e.id = p.experiment_id WHERE e.name = :experiment ORDER BY p.id"),
    "families": ("distinct packings: how often each was found, phi_J, q2, m",
                 "SELECT p.n, p.mu, p.family, COUNT(*) AS found, AVG(p.phi) AS phi_J, AVG(p.q2) AS q2, "
                 "MIN(p.saddle_order) AS m, MIN(p.n_prime) AS n_prime, MIN(p.id) AS example_id "
                 "FROM packings p JOIN experiments e ON e.id = p.experiment_id "
                 "WHERE e.name = :experiment AND p.family IS NOT NULL "
                 "GROUP BY p.n, p.mu, p.family ORDER BY p.n, p.mu, phi_J"),
    "units": ("work units: key, seed, status, seconds, host",
              "SELECT u.key, u.seed, u.status, u.seconds, u.host FROM work_units u JOIN experiments e "
              "ON e.id = u.experiment_id WHERE e.name = :experiment ORDER BY u.id"),
    "mu_min": ("minimum friction per packing and estimator",
               "SELECT m.packing_id, m.estimator, m.value, m.status, m.residual, m.seconds FROM mu_min m "
               "JOIN experiments e ON e.id = m.experiment_id WHERE e.name = :experiment ORDER BY m.id"),
    "fits": ("fitted probability models",
             "SELECT f.model, f.n, f.fitted, f.errors, f.log_likelihood, f.chi2, f.dof FROM fits f "
             "JOIN experiments e ON e.id = f.experiment_id WHERE e.name = :experiment ORDER BY f.id"),
}


def observables_table(store, experiment: str):
    """Observables pivoted: one row per parameter set, one column per observable
    (value and, for means, its error); computed in Python so it works on any database."""
    exp = store.find_experiment(experiment)
    if exp is None:
        raise LookupError(f"no stored experiment named {experiment!r}")
    rows, names = {}, []
    for o in store.observables(exp.id):
        if o.observable == "P_m":
            continue
        params = json.loads(o.parameters)
        key = tuple(sorted(params.items()))
        row = rows.setdefault(key, dict(params, count=o.count))
        row[o.observable] = o.value
        if o.error:
            row[f"{o.observable}_err"] = o.error
        for k in (o.observable, f"{o.observable}_err") if o.error else (o.observable,):
            if k not in names:
                names.append(k)
    keys = []
    for r in rows.values():
        for k in r:
            if k not in keys and k not in names:
                keys.append(k)
    cols = keys + names
    return cols, [tuple(r.get(c) for c in cols) for r in rows.values()]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="families", description="statistics of frictional granular packings")
    p.add_argument("--db", help="SQLAlchemy URL (default: $FAMILIES_DB or sqlite:///families.db)")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run (or resume) an experiment declared in YAML")
    r.add_argument("file")
    r.add_argument("--executor", choices=["serial", "process", "dask"], default="serial")
    r.add_argument("--workers", type=int, default=None, help="worker processes (process/dask)")
    r.add_argument("--scheduler", default=None, help="Dask scheduler address (dask executor)")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--replace", action="store_true", help="discard a stored run of the same name")

    sub.add_parser("plugins", help="list installed plugins and their parameters")
    sub.add_parser("experiments", help="list experiment kinds and stored runs")

    q = sub.add_parser("query", help="named queries or raw SQL over the result database")
    q.add_argument("name", nargs="?", help=f"one of: table, {', '.join(NAMED_QUERIES)}")
    q.add_argument("--experiment", "-e", help="experiment name (named queries)")
    q.add_argument("--sql", help="raw SQL instead of a named query")
    q.add_argument("--format", choices=["table", "csv"], default="table")

    c = sub.add_parser("compare", help="set two experiments' observables side by side")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--observable", help="only this observable")
    c.add_argument("--format", choices=["table", "csv"], default="table")

    pl = sub.add_parser("plot", help="draw a figure of a stored experiment")
    pl.add_argument("figure")
    pl.add_argument("experiment")
    pl.add_argument("-o", "--output", help="output file (default results/EXPERIMENT_FIGURE.png)")

    ex = sub.add_parser("export", help="export a stored packing as JSON or extended XYZ")
    ex.add_argument("experiment")
    g = ex.add_mutually_exclusive_group(required=True)
    g.add_argument("--packing", type=int, help="packing id")
    g.add_argument("--family", type=int, help="first packing of this family label")
    ex.add_argument("--format", choices=["json", "xyz"], default="json")
    ex.add_argument("-o", "--output", help="output file (default: stdout)")
    # --db after the subcommand too (families run FILE --db URL); SUPPRESS keeps a
    # --db given before the subcommand when none is given after it
    for sp in sub.choices.values():
        sp.add_argument("--db", default=argparse.SUPPRESS, help="SQLAlchemy URL (also accepted before the subcommand)")
    return p


def _fail(msg: str) -> int:
    print(f"families: error: {msg}", file=sys.stderr)
    return USAGE_ERROR


def print_rows(cols, rows, fmt="table", out=None):
    out = out or sys.stdout
    if fmt == "csv":
        w = csv.writer(out)
        w.writerow(cols)
        w.writerows(rows)
        return
    cells = [[_cell(v) for v in r] for r in rows]
    widths = [max([len(str(c))] + [len(r[k]) for r in cells]) for k, c in enumerate(cols)]
    print("  ".join(str(c).ljust(w) for c, w in zip(cols, widths)), file=out)
    print("  ".join("-" * w for w in widths), file=out)
    for r in cells:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths)), file=out)


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    if isinstance(v, (bytes, memoryview)):
        return f"<{len(v)} bytes>"
    return str(v)


def cmd_run(args) -> int:
    from framework.execution import make_executor
    from framework.experiments import experiment_kinds, load, run_experiment
    from framework.store import Store

    cfg = load(args.file)                 # validation first: nothing is written on bad input
    store = Store(args.db)
    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers must be >= 1 (got {args.workers})")
    exp = run_experiment(cfg, store, make_executor(args.executor, args.workers, args.scheduler),
                         progress=not args.no_progress, replace=args.replace)
    names = [s.name for s in experiment_kinds()[cfg.kind].stages(cfg)] + [exp.name]
    for name in names:
        row = store.find_experiment(name)
        print(f"experiment {row.name!r} ({row.kind}) done; database {store.url}")
        _print_summary(store, row)
        for fig, path in (row.summary or {}).get("figures", {}).items():
            print(f"figure {fig}: {path}")
    return 0


def _print_summary(store, exp):
    obs = store.observables(exp.id)
    if obs:
        print_rows(["observable", "parameters", "value", "error", "count"],
                   [(o.observable, o.parameters, o.value, o.error, o.count) for o in obs
                    if o.observable != "P_m"])


def cmd_plugins(args) -> int:
    from framework.plugins import default_registry

    reg = default_registry()
    for name, err in reg.load_errors.items():
        print(f"broken entry point {name}: {err}")
    for kind, plugins in reg.all().items():
        print(f"{kind}:")
        for name, cls in sorted(plugins.items()):
            print(f"  {name}  ({cls.__module__}.{cls.__qualname__})")
            for field, info in cls.Params.model_fields.items():
                default = info.get_default(call_default_factory=True)
                desc = f"  -- {info.description}" if info.description else ""
                print(f"      {field} = {default!r}{desc}")
    return 0


def cmd_experiments(args) -> int:
    from framework.experiments import experiment_kinds
    from framework.store import Store

    print("experiment kinds:")
    for name, k in sorted(experiment_kinds().items()):
        figs = f" [figures: {', '.join(k.plots)}]" if k.plots else ""
        print(f"  {name}: {k.description}{figs}")
    store = Store(args.db)
    cols, rows = store.sql(
        "SELECT e.id, e.name, e.kind, e.status, e.created, e.config_hash, "
        "(SELECT COUNT(*) FROM work_units u WHERE u.experiment_id = e.id) AS units, "
        "(SELECT COUNT(*) FROM packings p WHERE p.experiment_id = e.id) AS packings "
        "FROM experiments e ORDER BY e.id")
    print(f"\nstored runs in {store.url}:")
    print_rows(cols, rows)
    return 0


def cmd_query(args) -> int:
    from framework.store import Store

    if args.name == "table" and not args.sql:
        if not args.experiment:
            return _fail("query 'table' needs --experiment NAME")
        try:
            cols, rows = observables_table(Store(args.db), args.experiment)
        except LookupError as exc:
            return _fail(str(exc))
        print_rows(cols, rows, args.format)
        return 0
    if args.sql:
        statement, params = args.sql, {}
    elif args.name in NAMED_QUERIES:
        if not args.experiment:
            return _fail(f"query {args.name!r} needs --experiment NAME")
        statement, params = NAMED_QUERIES[args.name][1], {"experiment": args.experiment}
    else:
        listing = "table: observables, one row per parameter set; " + \
            "; ".join(f"{k}: {v[0]}" for k, v in NAMED_QUERIES.items())
        return _fail(f"unknown query {args.name!r}; named queries are {listing}; or pass --sql")
    store = Store(args.db)
    try:
        cols, rows = store.sql(statement, params)
    except ReadOnlyQuery as exc:
        return _fail(f"{exc} (families query only reads; the tables are documented in docs/database.md)")
    except Exception as exc:  # SQL errors are the user's input
        return _fail(f"query failed: {exc.__class__.__name__}: {str(exc).splitlines()[0]}")
    print_rows(cols, rows, args.format)
    return 0


def compare_rows(store, a: str, b: str, observable: str | None = None):
    """Observables of experiments ``a`` and ``b`` at shared parameter values:
    (observable, parameters, value_a, value_b, b - a, error of the difference)."""
    ea, eb = store.find_experiment(a), store.find_experiment(b)
    for name, e in ((a, ea), (b, eb)):
        if e is None:
            raise LookupError(f"no stored experiment named {name!r}")
    oa = {(o.observable, o.parameters): o for o in store.observables(ea.id)}
    ob = {(o.observable, o.parameters): o for o in store.observables(eb.id)}
    rows = []
    for key in oa:
        if key in ob and (observable is None or key[0] == observable):
            x, y = oa[key], ob[key]
            rows.append((key[0], key[1], x.value, y.value, y.value - x.value, (x.error ** 2 + y.error ** 2) ** 0.5))
    return rows


def cmd_compare(args) -> int:
    from framework.store import Store

    try:
        rows = compare_rows(Store(args.db), args.a, args.b, args.observable)
    except LookupError as exc:
        return _fail(str(exc))
    print_rows(["observable", "parameters", args.a, args.b, "difference", "error"], rows, args.format)
    return 0


def cmd_plot(args) -> int:
    from framework.experiments import experiment_kinds
    from framework.plugins import default_registry
    from framework.config import parse_config
    from framework.store import Store

    store = Store(args.db)
    exp = store.find_experiment(args.experiment)
    if exp is None:
        return _fail(f"no stored experiment named {args.experiment!r}")
    kinds = experiment_kinds()
    kind = kinds[exp.kind]
    if args.figure not in kind.plots:
        return _fail(f"experiment kind {exp.kind!r} has no figure {args.figure!r}; "
                     f"available: {', '.join(kind.plots) or '(none)'}")
    cfg = parse_config(exp.config, f"<stored config of {exp.name}>", kinds, default_registry())
    out = Path(args.output or Path(cfg.figure_dir) / f"{exp.name}_{args.figure}.png")
    print(kind.plots[args.figure](store, exp, cfg, out))
    return 0


def cmd_export(args) -> int:
    from framework.export import to_json, to_xyz
    from framework.store import PackingRow, Store, row_packing
    from sqlalchemy import select

    store = Store(args.db)
    exp = store.find_experiment(args.experiment)
    if exp is None:
        return _fail(f"no stored experiment named {args.experiment!r}")
    with store.sessions() as s:
        q = select(PackingRow).where(PackingRow.experiment_id == exp.id)
        q = q.where(PackingRow.id == args.packing) if args.packing is not None else \
            q.where(PackingRow.family == args.family).order_by(PackingRow.id)
        row = s.scalars(q).first()
    if row is None:
        what = f"packing id {args.packing}" if args.packing is not None else f"family {args.family}"
        return _fail(f"experiment {args.experiment!r} has no {what}")
    text = (to_json if args.format == "json" else to_xyz)(row_packing(row), row)
    if args.output:
        Path(args.output).write_text(text)
        print(args.output)
    else:
        sys.stdout.write(text)
    return 0


COMMANDS = {"run": cmd_run, "plugins": cmd_plugins, "experiments": cmd_experiments, "query": cmd_query,
            "compare": cmd_compare, "plot": cmd_plot, "export": cmd_export}


def main(argv: list[str] | None = None) -> int:
    from framework.experiments import ExperimentConflict

    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ConfigError, StoreError, UnknownPlugin, ExperimentConflict) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        print("families: interrupted; finished units are stored, run again to resume", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``families query ... | head``): stop quietly, as cat does;
        # point stdout at /dev/null so the interpreter's final flush cannot raise again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
