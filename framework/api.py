"""Python access to a result database, for notebooks and scripts.

    >>> import framework
    >>> db = framework.open("sqlite:///families.db")      # or framework.open() for $FAMILIES_DB
    >>> db.experiments                                     # one row per stored experiment
    >>> e = db["quickstart_cs"]                            # or db.experiment("quickstart_cs")
    >>> e.packings()                                       # pandas DataFrame, one row per packing
    >>> e.observables()                                    # parameters decoded and spread into columns
    >>> e.packing(12)                                      # a framework.physics.packing.Packing

Every table comes back as a pandas DataFrame with JSON columns decoded to
Python objects (the same on SQLite and PostgreSQL), stored NULLs of float
columns as NaN and, on request, arrays as numpy arrays.  A pipeline is an
experiment whose rows belong to its stages: ``db["quickstart"].stages``
lists them, and its tables are its stages' tables put together.  Every
DataFrame has an ``experiment`` column naming the experiment that stored
the row.  The database is only read: nothing here writes, and opening a
database that does not exist raises :class:`framework.store.StoreError`.

Tables and columns are documented in ``docs/database.md``; a walk from the
quick start's database to a figure of one's own is ``docs/tutorial.md``.
"""
from __future__ import annotations

import inspect
import json
import os
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.engine import make_url

from framework.store import (DEFAULT_DB, BenchmarkRow, BranchPointRow, BranchRow, FitRow, MuMinRow,
                             Observable, PackingRow, Store, StoreError, VolumeRow, WorkUnit, decode_array,
                             decode_dict, row_packing)
from framework.store import Experiment as ExperimentRow

__all__ = ["open", "Database", "Experiment"]

# scalar columns of each table, in the order the DataFrames show them; arrays
# (bytes in the database) are decoded only when asked for
PACKING_COLUMNS = ("id", "unit_id", "trial", "status", "n", "n_prime", "mu", "phi", "energy", "pressure",
                   "n_contacts", "saddle_order", "z", "q2", "family", "meta")
PACKING_ARRAYS = ("positions", "diameters", "box", "contacts", "spectrum", "angles")
PACKING_DICTS = ("history", "contact_forces")


def _pandas():
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover - pandas is in the test extra
        raise ImportError("framework.open needs pandas: pip install 'frictional-families[pandas]'") from None
    return pd


def _json(value):
    """A JSON value as a Python object whatever the backend or the column type
    returned: already decoded (SQLAlchemy's JSON type), or JSON text (a Text
    column such as observables.parameters); non-finite numbers come back as
    floats either way."""
    if isinstance(value, (bytes, bytearray)):
        value = value.decode()
    if isinstance(value, str) and value.lstrip()[:1] in ("{", "["):
        try:
            return _json_loads(value)
        except ValueError:
            return value
    return value


def _json_loads(text: str):
    from framework import store

    return getattr(store, "json_loads", json.loads)(text)


def _open_store(url: str) -> Store:
    """A Store that reads an existing database and never creates one."""
    if "create" in inspect.signature(Store).parameters:
        return Store(url, create=False)
    # until Store(url, create=False) lands: refuse a missing SQLite file here,
    # before Store would create it
    try:
        parsed = make_url(url)
    except Exception:
        return Store(url)         # Store's own message for a malformed URL
    if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:") \
            and not Path(parsed.database).is_file():
        raise StoreError(f"database {url!r} does not exist ({str(Path(parsed.database).resolve())!r}); "
                         "run an experiment first (families run FILE.yaml) or check the path")
    return Store(url)


def open(url: str | os.PathLike | None = None) -> "Database":  # noqa: A001 - framework.open, like io.open
    """Open a result database for reading.

    ``url`` is an SQLAlchemy URL (``sqlite:///families.db``,
    ``postgresql://user@host/db``) or the path of an SQLite file; without
    one, ``$FAMILIES_DB`` or ``sqlite:///families.db``.  A database that
    does not exist raises :class:`~framework.store.StoreError`."""
    url = os.fspath(url) if url else os.environ.get("FAMILIES_DB") or DEFAULT_DB
    if "://" not in url:                  # a plain file path
        url = f"sqlite:///{url}"
    return Database(_open_store(url))


class Database:
    """The experiments of one result database, by name."""

    def __init__(self, store: Store):
        self.store = store
        self.url = store.url

    def __repr__(self):
        return f"<frictional-families database {self.url}: {len(self.names)} experiments>"

    # -- experiments -----------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Names of the stored experiments, in the order they were created."""
        seen = []
        for row in self.store.experiments():
            if row.name not in seen:
                seen.append(row.name)
        return seen

    @property
    def experiments(self):
        """One row per stored experiment: id, name, kind, status, times,
        config hash, code version, work units and packings stored."""
        pd = _pandas()
        with self.store.sessions() as s:
            units = dict(s.execute(select(WorkUnit.experiment_id, _count(WorkUnit.id))
                                   .group_by(WorkUnit.experiment_id)).all())
            packings = dict(s.execute(select(PackingRow.experiment_id, _count(PackingRow.id))
                                      .group_by(PackingRow.experiment_id)).all())
        rows = [{"id": e.id, "name": e.name, "kind": e.kind, "status": e.status, "created": e.created,
                 "finished": e.finished, "config_hash": e.config_hash, "code_version": e.code_version,
                 "units": units.get(e.id, 0), "packings": packings.get(e.id, 0)}
                for e in self.store.experiments()]
        return pd.DataFrame(rows, columns=["id", "name", "kind", "status", "created", "finished", "config_hash",
                                           "code_version", "units", "packings"])

    def experiment(self, name: str) -> "Experiment":
        """The stored experiment ``name`` (the latest row of that name);
        ``KeyError`` listing the stored names when there is none."""
        if not isinstance(name, str):
            raise TypeError(f"experiments are looked up by name (a str), not {type(name).__name__}")
        row = self.store.find_experiment(name)
        if row is None:
            stored = ", ".join(self.names) or "(none: the database is empty)"
            raise KeyError(f"no stored experiment named {name!r} in {self.url}; stored: {stored}")
        return Experiment(self, row)

    __getitem__ = experiment

    def __contains__(self, name) -> bool:
        return isinstance(name, str) and self.store.find_experiment(name) is not None

    def __iter__(self):
        return iter(self.names)

    def __len__(self):
        return len(self.names)

    def sql(self, statement: str, params: dict | None = None):
        """Raw read-only SQL as a DataFrame (``Store.dataframe``; JSON stays text)."""
        return self.store.dataframe(statement, params)


def _is_float(column) -> bool:
    try:
        return column.type.python_type is float
    except NotImplementedError:
        return False


def _count(column):
    from sqlalchemy import func

    return func.count(column)


class Experiment:
    """One stored experiment: its config, summary and rows as DataFrames."""

    def __init__(self, db: Database, row: ExperimentRow):
        self.db, self._row = db, row
        self.id, self.name, self.kind = row.id, row.name, row.kind
        self.status, self.created, self.finished = row.status, row.created, row.finished
        self.config_hash, self.code_version = row.config_hash, row.code_version

    def __repr__(self):
        extra = f", stages {self.stage_names}" if self.stage_names else ""
        return f"<experiment {self.name!r} ({self.kind}, {self.status}{extra})>"

    @property
    def config(self) -> dict:
        """The validated config the experiment ran with (defaults filled in)."""
        return _json(self._row.config) or {}

    @property
    def summary(self) -> dict:
        """What ``finalize`` wrote (per-group summaries, figure paths, ...)."""
        return _json(self._row.summary) or {}

    @property
    def figures(self) -> dict[str, str]:
        """Figures drawn when the experiment ran: name -> path."""
        return dict(self.summary.get("figures") or {})

    # -- pipelines -------------------------------------------------------
    @property
    def stage_names(self) -> list[str]:
        """Names of a pipeline's stages, in order ([] for other kinds)."""
        if self.kind != "pipeline":
            return []
        names = [s["name"] if isinstance(s, dict) else s for s in self.config.get("stages", [])]
        return [n for n in names if isinstance(n, str)] or list(self.summary.get("stages", []))

    @property
    def stages(self) -> list["Experiment"]:
        """A pipeline's stored stages, in order ([] for other kinds)."""
        return [self.db.experiment(n) for n in self.stage_names if n in self.db]

    def stage(self, name: str) -> "Experiment":
        """One stage of a pipeline by name."""
        if name not in self.stage_names:
            raise KeyError(f"pipeline {self.name!r} has no stage {name!r}; stages: {', '.join(self.stage_names)}")
        return self.db.experiment(name)

    def _ids(self) -> dict[int, str]:
        """experiments.id -> name of the experiments whose rows this one shows."""
        if self.kind == "pipeline":
            return {s.id: s.name for s in self.stages}
        return {self.id: self.name}

    # -- tables ----------------------------------------------------------
    def _frame(self, table, columns, where=(), order=None, json_columns=()):
        pd = _pandas()
        ids = self._ids()
        cols = [getattr(table, c) for c in columns]
        if hasattr(table, "experiment_id"):
            q = select(table.experiment_id, *cols).where(table.experiment_id.in_(list(ids)))
        else:   # branch_points: through their branch
            q = select(BranchRow.experiment_id, *cols).join(BranchRow, BranchRow.id == table.branch_id) \
                .where(BranchRow.experiment_id.in_(list(ids)))
        for clause in where:
            q = q.where(clause)
        q = q.order_by(*(order or [table.id]))
        with self.db.store.sessions() as s:
            rows = s.execute(q).all()
        out = pd.DataFrame([(ids[r[0]], *r[1:]) for r in rows], columns=["experiment", *columns])
        for c in json_columns:
            out[c] = [_json(v) for v in out[c]]
        for c in columns:     # float columns stay float with NULL as NaN, even when all are NULL
            if _is_float(getattr(table, c)):
                out[c] = pd.to_numeric(out[c], errors="coerce").astype(float)
        return out

    def packings(self, arrays: bool = False, **where):
        """One row per stored packing: the scalar columns of ``packings``
        (``meta`` as a dict).  ``arrays=True`` adds the arrays as numpy
        arrays (positions, diameters, box, contacts, spectrum, angles) and
        history / contact_forces as dicts of arrays.  Keyword arguments
        select rows by column value, e.g. ``packings(n=24, mu=0.1)``."""
        columns = list(PACKING_COLUMNS) + (list(PACKING_ARRAYS + PACKING_DICTS) if arrays else [])
        clauses = []
        for k, v in where.items():
            if k not in PACKING_COLUMNS or k == "meta":
                raise TypeError(f"packings(): cannot select on {k!r}; columns: {', '.join(PACKING_COLUMNS[:-1])}")
            col = getattr(PackingRow, k)
            if isinstance(v, (list, tuple, set)):
                clauses.append(col.in_(list(v)))
            elif v is None:
                clauses.append(col.is_(None))
            else:
                clauses.append(col == (float(v) if k == "mu" else v))
        df = self._frame(PackingRow, columns, clauses, json_columns=("meta",))
        if arrays:
            for c in PACKING_ARRAYS:
                df[c] = [decode_array(b) for b in df[c]]
            for c in PACKING_DICTS:
                df[c] = [decode_dict(b) for b in df[c]]
        df["family"] = df["family"].astype("Int64")
        return df

    def packing(self, packing_id: int):
        """The stored packing ``packing_id`` as a :class:`framework.physics.packing.Packing`
        (arrays bit for bit; ``meta['packing_id']`` is the id)."""
        with self.db.store.sessions() as s:
            row = s.get(PackingRow, int(packing_id))
        if row is None or row.experiment_id not in self._ids():
            raise KeyError(f"experiment {self.name!r} has no packing id {packing_id}")
        return row_packing(row)

    def observables(self):
        """Named results per parameter set: observable, parameters (dict),
        value, error, count, and each parameter (n, mu, m, ...) as a column
        of its own, ready for ``df[df.observable == "z_mean"].plot(x="mu", y="value")``."""
        pd = _pandas()
        df = self._frame(Observable, ["id", "observable", "parameters", "value", "error", "count"],
                         json_columns=("parameters",))
        keys = []
        for p in df["parameters"]:
            for k in (p or {}) if isinstance(p, dict) else ():
                if k not in keys:
                    keys.append(k)
        for k in keys:
            col = k if k not in df.columns else f"param_{k}"
            values = [p.get(k) if isinstance(p, dict) else None for p in df["parameters"]]
            series = pd.Series(values, index=df.index, dtype=object)
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) or v is None for v in values):
                series = pd.to_numeric(series, errors="coerce")
                if all(isinstance(v, int) for v in values):
                    series = series.astype("int64")
            df[col] = series
        return df

    def observable(self, name: str):
        """The rows of one observable (see :meth:`observables`); ``KeyError``
        listing the stored names when there is none."""
        df = self.observables()
        out = df[df["observable"] == name].reset_index(drop=True)
        if out.empty:
            raise KeyError(f"experiment {self.name!r} has no observable {name!r}; "
                           f"stored: {', '.join(dict.fromkeys(df['observable'])) or '(none)'}")
        return out.dropna(axis=1, how="all")

    def fits(self):
        """Fitted probability models: model, model_params, n, fitted, errors
        (dicts of parameter -> value), log_likelihood, chi2, dof, info."""
        return self._frame(FitRow, ["id", "model", "model_params", "n", "fitted", "errors", "log_likelihood",
                                    "chi2", "dof", "info"],
                           json_columns=("model_params", "fitted", "errors", "info"))

    def mu_min(self, arrays: bool = False):
        """Minimum friction per packing and estimator: packing_id, estimator,
        params (dict), value (NaN where none was found), status, residual,
        seconds; ``arrays=True`` adds the certificate ``forces`` (numpy)."""
        cols = ["id", "unit_id", "packing_id", "estimator", "params", "value", "status", "residual", "seconds"]
        df = self._frame(MuMinRow, cols + (["forces"] if arrays else []), json_columns=("params",))
        if arrays:
            df["forces"] = [decode_array(b) for b in df["forces"]]
        return df

    def volumes(self):
        """V_m(mu) of a spring-network experiment: m, mu, measure, volume, n_branches."""
        return self._frame(VolumeRow, ["id", "m", "mu", "measure", "volume", "n_branches"],
                           order=[VolumeRow.measure, VolumeRow.m, VolumeRow.mu])

    def branches(self):
        """Spring-network branches: parent_packing_id, m, broken (list of
        [i, j, shift_x, shift_y]), solver, n_points, end_reason, measure,
        genuine, info (dict)."""
        return self._frame(BranchRow, ["id", "unit_id", "parent_packing_id", "m", "broken", "solver", "n_points",
                                       "end_reason", "measure", "genuine", "info"], json_columns=("broken", "info"))

    def branch_points(self, branch_id: int | None = None):
        """Grid points of the branches (of one branch when ``branch_id``):
        branch_id, packing_id, index, lambdas, arclength, mu_min, weight."""
        where = [BranchPointRow.branch_id == int(branch_id)] if branch_id is not None else []
        return self._frame(BranchPointRow, ["id", "branch_id", "packing_id", "index", "lambdas", "arclength",
                                            "mu_min", "weight"], where,
                           order=[BranchPointRow.branch_id, BranchPointRow.index],
                           json_columns=("lambdas", "arclength"))

    def benchmarks(self):
        """Speed/accuracy trade-off points: subject, setting (dict), seconds, error, info."""
        return self._frame(BenchmarkRow, ["id", "subject", "setting", "seconds", "error", "info"],
                           json_columns=("setting", "info"))

    def units(self):
        """Work units: key, seed, status, seconds (and compile_seconds,
        cpu_seconds where the schema has them), host, finished."""
        cols = [c for c in ("id", "key", "seed", "status", "seconds", "compile_seconds", "cpu_seconds", "host",
                            "finished") if hasattr(WorkUnit, c)]
        return self._frame(WorkUnit, cols)

    # -- figures ---------------------------------------------------------
    def plot(self, figure: str, path: str | os.PathLike | None = None) -> Path:
        """Draw one of the kind's named figures (as ``families plot``) and
        return its path (default ``results/EXPERIMENT_FIGURE.png``)."""
        from framework.config import parse_config
        from framework.experiments import experiment_kinds
        from framework.plugins import default_registry

        kinds = experiment_kinds()
        kind = kinds[self.kind]
        if figure not in kind.plots:
            raise KeyError(f"experiment kind {self.kind!r} has no figure {figure!r}; "
                           f"available: {', '.join(kind.plots) or '(none)'}")
        cfg = parse_config(self.config, f"<stored config of {self.name}>", kinds, default_registry())
        out = Path(path) if path is not None else Path(cfg.figure_dir) / f"{self.name}_{figure}.png"
        return Path(kind.plots[figure](self.db.store, self._row, cfg, out))
