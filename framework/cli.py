"""The ``families`` command line.

    families run FILE.yaml [--db URL] [--executor serial|process|dask] [--workers N] [--set KEY=VALUE ...]
    families plugins
    families experiments [--db URL]
    families query NAME|--sql SQL [--experiment NAME] [--format table|csv|json]
    families compare A B [--observable NAME] [--format table|csv|json]
    families plot FIGURE EXPERIMENT [-o PATH]
    families export EXPERIMENT (--packing ID | --family K) [--format json|xyz] [-o PATH]

Bad input (config, plugin, database URL, option) prints one clear message
and exits with code 2 before anything is written.  Read commands (query,
compare, plot, experiments) open the database read-only and never create
one.  An experiment name may be a pipeline's: named queries then cover all
its stages (an ``experiment`` column says which), and plot and compare take
the one stage that fits or say which stages to name.

``--format json`` prints a list of objects, one per row; JSON columns
(parameters, config, summary, fitted, ...) are decoded, non-finite numbers
are the strings "Infinity", "-Infinity" and "NaN" (JSON has none; the store
spells them the same way), SQL NULL is null and binary columns are
"<N bytes>".
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

from framework.config import ConfigError
from framework.execution import STAGE_MODES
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
                 "SELECT p.n, p.mu, p.family, COUNT(*) AS found, AVG(p.phi) AS \"phi_J\", AVG(p.q2) AS q2, "
                 "MIN(p.saddle_order) AS m, MIN(p.n_prime) AS n_prime, MIN(p.id) AS example_id "
                 "FROM packings p JOIN experiments e ON e.id = p.experiment_id "
                 "WHERE e.name = :experiment AND p.family IS NOT NULL "
                 "GROUP BY p.n, p.mu, p.family ORDER BY p.n, p.mu, \"phi_J\""),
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
    r.add_argument("--stages", choices=STAGE_MODES, default=STAGE_MODES[0],
                   help="pipelines with --executor process or dask: run each stage as soon as the earlier "
                        "stages it reads are done, side by side on one pool (concurrent, the default), or one "
                        "after another in file order (sequential); the results are the same")
    r.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE",
                   help="override a value of the file before validation (repeatable): KEY a dotted path "
                        "(trials, enumerator.params.dphi, stages.1.trials), VALUE read as YAML")

    sub.add_parser("plugins", help="list installed plugins and their parameters")
    sub.add_parser("experiments", help="list experiment kinds and stored runs")

    q = sub.add_parser("query", help="named queries or raw SQL over the result database")
    q.add_argument("name", nargs="?", help=f"one of: table, {', '.join(NAMED_QUERIES)}")
    q.add_argument("--experiment", "-e", help="experiment name (named queries)")
    q.add_argument("--sql", help="raw SQL instead of a named query (read-only)")
    q.add_argument("--format", choices=["table", "csv", "json"], default="table")

    c = sub.add_parser("compare", help="set two experiments' observables side by side")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--observable", help="only this observable")
    c.add_argument("--format", choices=["table", "csv", "json"], default="table")

    pl = sub.add_parser("plot", help="draw a figure of a stored experiment")
    pl.add_argument("figure")
    pl.add_argument("experiment")
    pl.add_argument("-o", "--output", help="output file (default results/EXPERIMENT_FIGURE.png)")

    ex = sub.add_parser("export", help="export stored packings as JSON, extended XYZ (ASE, OVITO) or GSD "
                                       "(HOOMD, OVITO): one packing, a family or a whole experiment")
    ex.add_argument("experiment", help="experiment name (a pipeline: its stages that hold packings)")
    g = ex.add_mutually_exclusive_group(required=True)
    g.add_argument("--packing", type=int, help="one packing, by id")
    g.add_argument("--family", type=int, help="every packing with this family label (labels count within "
                                              "each (N, mu): narrow with --n and --mu)")
    g.add_argument("--all", action="store_true", help="every packing of the experiment")
    ex.add_argument("--n", type=int, help="only packings of N disks (with --family or --all)")
    ex.add_argument("--mu", type=float, help="only packings at this mu (with --family or --all)")
    ex.add_argument("--distinct", action="store_true",
                    help="one packing per (N, mu, family), the first stored; unjammed ones (no family) "
                         "left out (with --family or --all)")
    ex.add_argument("--format", choices=["json", "xyz", "gsd"], default="json",
                    help="json: an object (--packing) or a list; xyz and gsd: one frame per packing")
    ex.add_argument("-o", "--output", help="output file (default: stdout; gsd needs one)")
    # --db after the subcommand too (families run FILE --db URL); SUPPRESS keeps a
    # --db given before the subcommand when none is given after it
    for sp in sub.choices.values():
        sp.add_argument("--db", default=argparse.SUPPRESS, help="SQLAlchemy URL (also accepted before the subcommand)")
    return p


def _fail(msg: str) -> int:
    print(f"families: error: {msg}", file=sys.stderr)
    return USAGE_ERROR


class UsageProblem(Exception):
    """A command cannot do what it was asked (unknown experiment, ambiguous
    pipeline): one message, exit 2."""


def print_rows(cols, rows, fmt="table", out=None):
    out = out or sys.stdout
    if fmt == "json":
        json_columns = _json_columns()
        doc = [{str(c): _json_cell(v, str(c) in json_columns) for c, v in zip(cols, r)} for r in rows]
        json.dump(doc, out, indent=1, allow_nan=False, default=str)
        out.write("\n")
        return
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


def _json_columns() -> set[str]:
    """Names of the store's JSON columns (and observables.parameters, JSON text)."""
    from sqlalchemy import JSON

    from framework.store import Base

    return {c.name for t in Base.metadata.tables.values() for c in t.columns if isinstance(c.type, JSON)} | \
        {"parameters"}


def _json_cell(v, is_json: bool):
    from framework.jsonfloat import NONFINITE_STRINGS, json_safe

    if isinstance(v, (bytes, memoryview)):
        return f"<{len(v)} bytes>"
    if is_json and isinstance(v, str) and v[:1] in "{[":
        try:
            v = json.loads(v)
        except ValueError:
            return v
    if isinstance(v, str) and v in NONFINITE_STRINGS:
        return v
    return json_safe(v)


# -- experiments by name (a pipeline stands for its stages) --------------------------
def find_experiment(store, name: str):
    """The stored experiment ``name``, or UsageProblem listing the stored names."""
    exp = store.find_experiment(name)
    if exp is None:
        names = sorted({e.name for e in store.experiments()})
        shown = ", ".join(names[:40]) + (f", ... ({len(names)} in all)" if len(names) > 40 else "")
        raise UsageProblem(f"no stored experiment named {name!r} in {store.url}; stored: {shown or '(none)'}")
    return exp


def stage_rows(store, exp) -> list:
    """The experiments ``exp`` stands for: its stages if it is a pipeline
    (those stored, in order), else itself."""
    if exp.kind != "pipeline":
        return [exp]
    names = (exp.summary or {}).get("stages") or \
        [s.get("name") for s in (exp.config or {}).get("stages", []) if isinstance(s, dict)]
    rows = [store.find_experiment(n) for n in names]
    return [r for r in rows if r is not None]


def _one_stage(store, name: str, fits, what: str, prefer=None):
    """The one experiment ``name`` means for a command that takes one: itself,
    or the only stage of a pipeline for which ``fits(row)`` (of several, the
    only one for which ``prefer(row)``); UsageProblem naming the stages to
    choose from otherwise."""
    exp = find_experiment(store, name)
    if exp.kind != "pipeline":
        return exp
    stages = stage_rows(store, exp)
    good = [r for r in stages if fits(r)]
    if len(good) > 1 and prefer is not None and len([r for r in good if prefer(r)]) == 1:
        good = [r for r in good if prefer(r)]
    if len(good) == 1:
        return good[0]
    pick = good or stages
    raise UsageProblem(f"{name!r} is a pipeline and {len(good) or 'none'} of its stages {what}; name one stage: "
                       f"{', '.join(r.name for r in pick) or '(no stage is stored)'}")


def _read_store(args):
    """The database of a read command: opened read-only, never created."""
    from framework.store import Store

    return Store(args.db, create=False)


def _source_of(exc: ConfigError, args, cfg, store) -> ConfigError:
    """A ConfigError raised while running (a check against the database)
    attributed to the file, and to the pipeline stage it came from."""
    if exc.source.startswith(str(args.file)):
        return exc
    label = f"{args.file} (with --set {', '.join(args.overrides)})" if args.overrides else str(args.file)
    if cfg.kind != "pipeline":
        return exc.in_file(label)
    from framework.experiments import experiment_kinds

    stages = experiment_kinds()[cfg.kind].stages(cfg)
    names = [s.name for s in stages]
    stage = exc.experiment if exc.experiment in names else (exc.source if exc.source in names else None)
    if stage is None:       # the first stage not finished is the one that refused
        stage = next((s.name for s in stages if (row := store.find_experiment(s.name, s.config_hash())) is None
                      or row.status != "done"), None)
    return exc.in_file(label, stage)


def cmd_run(args) -> int:
    from framework.config import load_config
    from framework.execution import make_executor
    from framework.experiments import experiment_kinds, run_experiment
    from framework.store import Store

    kinds = experiment_kinds()
    # validation first: nothing is written on bad input
    cfg = load_config(args.file, kinds, overrides=args.overrides)
    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers must be a whole number >= 1 (got {args.workers})")
    if args.scheduler and args.executor != "dask":
        return _fail(f"--scheduler is for --executor dask (got --executor {args.executor})")
    executor = make_executor(args.executor, args.workers, args.scheduler)
    store = Store(args.db)
    try:
        exp = run_experiment(cfg, store, executor, progress=not args.no_progress, replace=args.replace,
                             stages=args.stages)
    except ConfigError as exc:
        raise _source_of(exc, args, cfg, store) from None
    names = [s.name for s in kinds[cfg.kind].stages(cfg)] + [exp.name]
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

    print("experiment kinds:")
    for name, k in sorted(experiment_kinds().items()):
        figs = f" [figures: {', '.join(k.plots)}]" if k.plots else ""
        print(f"  {name}: {k.description}{figs}")
    try:
        store = _read_store(args)
    except StoreError as exc:
        if args.db or os.environ.get("FAMILIES_DB"):
            raise                       # a database was named: it must be there
        print(f"\nno stored runs: {exc}")
        return 0
    cols, rows = store.sql(
        "SELECT e.id, e.name, e.kind, e.status, e.created, e.config_hash, "
        "(SELECT COUNT(*) FROM work_units u WHERE u.experiment_id = e.id) AS units, "
        "(SELECT COUNT(*) FROM packings p WHERE p.experiment_id = e.id) AS packings "
        "FROM experiments e ORDER BY e.id")
    print(f"\nstored runs in {store.url}:")
    print_rows(cols, rows)
    return 0


def _query_listing() -> str:
    return "table: observables, one row per parameter set; " + \
        "; ".join(f"{k}: {v[0]}" for k, v in NAMED_QUERIES.items())


def cmd_query(args) -> int:
    if args.sql and args.name:
        return _fail(f"give a named query ({args.name!r}) or --sql, not both")
    if not args.sql and args.name is None:
        return _fail(f"name a query or pass --sql; named queries are {_query_listing()}")
    if not args.sql and args.name != "table" and args.name not in NAMED_QUERIES:
        return _fail(f"unknown query {args.name!r}; named queries are {_query_listing()}; or pass --sql")
    if not args.sql and not args.experiment:
        return _fail(f"query {args.name!r} needs --experiment NAME")
    store = _read_store(args)
    if args.sql:
        try:
            cols, rows = store.sql(args.sql)
        except ReadOnlyQuery as exc:
            return _fail(f"{exc} (families query only reads; the tables are documented in docs/database.md)")
        except Exception as exc:  # SQL errors are the user's input
            return _fail(f"query failed: {exc.__class__.__name__}: {str(exc).splitlines()[0]}")
        print_rows(cols, rows, args.format)
        return 0
    exp = find_experiment(store, args.experiment)
    stages = stage_rows(store, exp)
    cols, rows = [], []
    for stage in stages:
        if args.name == "table":
            c, r = observables_table(store, stage.name)
        else:
            c, r = store.sql(NAMED_QUERIES[args.name][1], {"experiment": stage.name})
        cols, rows = _union(cols, rows, c, r)
        if exp.kind == "pipeline":
            rows[len(rows) - len(r):] = [(stage.name,) + tuple(x) for x in rows[len(rows) - len(r):]]
    if exp.kind == "pipeline":
        cols = ["experiment"] + cols
    print_rows(cols, rows, args.format)
    return 0


def _union(cols: list, rows: list, new_cols, new_rows):
    """Rows of two tables under the union of their columns (None where absent)."""
    new_cols = list(new_cols)
    if cols == new_cols or not cols:
        return new_cols, rows + [tuple(r) for r in new_rows]
    merged = cols + [c for c in new_cols if c not in cols]
    old = [tuple(r) + (None,) * (len(merged) - len(cols)) for r in rows]
    index = {c: k for k, c in enumerate(new_cols)}
    new = [tuple(r[index[c]] if c in index else None for c in merged) for r in new_rows]
    return merged, old + new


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
    store = _read_store(args)

    def keys(rows) -> set:
        return {(o.observable, o.parameters) for r in rows for o in store.observables(r.id)
                if args.observable is None or o.observable == args.observable}

    # a pipeline stands for the one stage whose observables meet the other side's
    other = keys(stage_rows(store, find_experiment(store, args.b)))
    a = _one_stage(store, args.a, lambda r: bool(keys([r]) & other), f"share observables with {args.b!r}")
    mine = keys([a])
    b = _one_stage(store, args.b, lambda r: bool(keys([r]) & mine), f"share observables with {a.name!r}")
    rows = compare_rows(store, a.name, b.name, args.observable)
    names = [a.name, b.name] if a.name != b.name else [f"{a.name} (a)", f"{b.name} (b)"]
    print_rows(["observable", "parameters", *names, "difference", "error"], rows, args.format)
    return 0


def cmd_plot(args) -> int:
    from framework.config import parse_config
    from framework.experiments import experiment_kinds
    from framework.plugins import default_registry

    store = _read_store(args)
    kinds = experiment_kinds()
    # a pipeline stands for its stage that draws the figure (or the one that lists it in `figures`)
    exp = _one_stage(store, args.experiment, lambda r: args.figure in getattr(kinds.get(r.kind), "plots", {}),
                     f"draw figure {args.figure!r}",
                     prefer=lambda r: args.figure in (r.config or {}).get("figures", []))
    kind = kinds[exp.kind]
    if args.figure not in kind.plots:
        return _fail(f"experiment kind {exp.kind!r} has no figure {args.figure!r}; "
                     f"available: {', '.join(kind.plots) or '(none)'}")
    cfg = parse_config(exp.config, f"<stored config of {exp.name}>", kinds, default_registry())
    out = Path(args.output or Path(cfg.figure_dir) / f"{exp.name}_{args.figure}.png")
    if not out.parent.is_dir() and args.output:
        return _fail(f"-o {args.output}: folder {str(out.parent)!r} does not exist")
    print(kind.plots[args.figure](store, exp, cfg, out))
    return 0


def cmd_export(args) -> int:
    from framework import export

    if args.packing is not None and (args.n is not None or args.mu is not None or args.distinct):
        return _fail("--n, --mu and --distinct choose among packings: use them with --family or --all")
    if args.format == "gsd" and not args.output:
        return _fail("--format gsd writes a binary file: give -o PATH")
    if args.output and not Path(args.output).resolve().parent.is_dir():
        return _fail(f"-o {args.output}: folder {str(Path(args.output).resolve().parent)!r} does not exist")
    store = _read_store(args)
    exp = find_experiment(store, args.experiment)
    selected = [(e, export.select_rows(store, e, packing=args.packing, family=args.family, n=args.n, mu=args.mu,
                                       distinct=args.distinct)) for e in stage_rows(store, exp)]
    selected = [(e, rows) for e, rows in selected if rows]
    if not selected:
        what = f"packing id {args.packing}" if args.packing is not None else \
            f"family {args.family}" if args.family is not None else "packings"
        where = "".join(f" at {k} = {v:g}" for k, v in (("N", args.n), ("mu", args.mu)) if v is not None)
        return _fail(f"experiment {args.experiment!r} has no {what}{where}"
                     + (" in any of its stages" if exp.kind == "pipeline" else ""))
    if exp.kind == "pipeline":
        print(f"families: {exp.name!r} is a pipeline; exporting from its stages "
              f"{', '.join(e.name for e, _ in selected)}", file=sys.stderr)
    recs = (rec for e, rows in selected for rec in export.records(rows, e))
    if args.format == "gsd":
        count = export.write_gsd(recs, args.output)
    else:
        out = open(args.output, "w") if args.output else sys.stdout
        try:
            if args.format == "json":
                count = export.write_json(recs, out, as_list=args.packing is None)
            else:
                count = export.write_xyz(recs, out)
        finally:
            if args.output:
                out.close()
    if args.output:
        print(f"{args.output}: {count} packing(s), {args.format}")
    return 0


COMMANDS = {"run": cmd_run, "plugins": cmd_plugins, "experiments": cmd_experiments, "query": cmd_query,
            "compare": cmd_compare, "plot": cmd_plot, "export": cmd_export}


def main(argv: list[str] | None = None) -> int:
    from framework.experiments import ExperimentConflict

    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ConfigError, StoreError, UnknownPlugin, ExperimentConflict, UsageProblem) as exc:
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
