"""The result database: SQLAlchemy 2 schema, array encoding and queries.

Tables (documented in docs/database.md, stable for SQL and pandas users):

* ``experiments``  one row per run of a config (name, kind, config JSON and
  hash, code version, status, summary JSON);
* ``work_units``   one row per unit of work (key, seed, status, seconds, host);
* ``packings``     one row per stored packing with scalar observables and
  arrays as compressed binary (bit-exact round trip);
* ``observables``  named results per experiment and parameter value (value,
  error, count), the rows ``families compare`` sets side by side;
* ``mu_min``       minimum friction of a packing per estimator;
* ``fits``         fitted model parameters and goodness of fit;
* ``branches``, ``branch_points``  spring-network families (points are packings);
* ``volumes``      V_m(mu) per experiment, m, mu and measure;
* ``benchmarks``   speed/accuracy trade-off points.

A work unit commits in one transaction with all its rows.  The default is
an SQLite file; any SQLAlchemy URL (``--db`` or ``FAMILIES_DB``) works.
"""
from __future__ import annotations

import io
import json
import os
import socket
import zlib
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from sqlalchemy import (JSON, Float, ForeignKey, Integer, LargeBinary, String, UniqueConstraint,
                        create_engine, event, select, text)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, OperationalError, SQLAlchemyError
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, sessionmaker

DEFAULT_DB = "sqlite:///families.db"


class ReadOnlyQuery(PermissionError):
    """A raw SQL statement tried to write (see :meth:`Store.sql`)."""


def _read_only_authorizer(action, *_):
    """sqlite3 authorizer for raw queries: reading actions only (SELECT, column
    reads, functions, recursive CTEs); anything else, ATTACH included, is denied."""
    import sqlite3

    allowed = (sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_FUNCTION,
               getattr(sqlite3, "SQLITE_RECURSIVE", -1))
    return sqlite3.SQLITE_OK if action in allowed else sqlite3.SQLITE_DENY


class StoreError(RuntimeError):
    """The database cannot be opened or used (the CLI exits with code 2)."""


def utcnow() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# -- arrays ------------------------------------------------------------------
def encode_array(a: np.ndarray | None) -> bytes | None:
    """Compressed .npy bytes: dtype, shape and every bit preserved."""
    if a is None:
        return None
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return zlib.compress(buf.getvalue(), 6)


def decode_array(b: bytes | None) -> np.ndarray | None:
    if b is None:
        return None
    return np.load(io.BytesIO(zlib.decompress(b)), allow_pickle=False)


class Base(DeclarativeBase):
    type_annotation_map = {dict: JSON}


class Experiment(Base):
    __tablename__ = "experiments"
    __table_args__ = (UniqueConstraint("name", "config_hash"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), index=True)
    kind: Mapped[str] = mapped_column(String(100))
    config: Mapped[dict]
    config_hash: Mapped[str] = mapped_column(String(32))
    code_version: Mapped[str] = mapped_column(String(50))
    status: Mapped[str] = mapped_column(String(20), default="running")
    created: Mapped[str] = mapped_column(String(40), default=utcnow)
    finished: Mapped[str | None] = mapped_column(String(40), nullable=True)
    summary: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class WorkUnit(Base):
    __tablename__ = "work_units"
    __table_args__ = (UniqueConstraint("experiment_id", "key"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    key: Mapped[str] = mapped_column(String(200))
    seed: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(20))
    seconds: Mapped[float] = mapped_column(Float)
    host: Mapped[str] = mapped_column(String(100))
    finished: Mapped[str] = mapped_column(String(40), default=utcnow)


class PackingRow(Base):
    __tablename__ = "packings"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    unit_id: Mapped[int] = mapped_column(ForeignKey("work_units.id", ondelete="CASCADE"), index=True)
    trial: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(40))
    n: Mapped[int] = mapped_column(Integer, index=True)
    n_prime: Mapped[int] = mapped_column(Integer)
    mu: Mapped[float] = mapped_column(Float, index=True)
    phi: Mapped[float] = mapped_column(Float)
    # SQLite stores NaN as NULL: nullable, read back as NaN
    energy: Mapped[float | None] = mapped_column(Float, nullable=True)
    pressure: Mapped[float | None] = mapped_column(Float, nullable=True)
    n_contacts: Mapped[int] = mapped_column(Integer)
    saddle_order: Mapped[int] = mapped_column(Integer, index=True)
    z: Mapped[float] = mapped_column(Float)
    q2: Mapped[float] = mapped_column(Float)
    family: Mapped[int | None] = mapped_column(Integer, nullable=True)
    meta: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    positions: Mapped[bytes] = mapped_column(LargeBinary)
    diameters: Mapped[bytes] = mapped_column(LargeBinary)
    box: Mapped[bytes] = mapped_column(LargeBinary)
    contacts: Mapped[bytes] = mapped_column(LargeBinary)       # (k, 4) int: i, j, shift_x, shift_y
    spectrum: Mapped[bytes] = mapped_column(LargeBinary)
    angles: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    history: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    contact_forces: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)


class Observable(Base):
    __tablename__ = "observables"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    observable: Mapped[str] = mapped_column(String(100))
    parameters: Mapped[str] = mapped_column(String(200))   # canonical JSON, e.g. {"mu": 0.01, "n": 30}
    value: Mapped[float] = mapped_column(Float)
    error: Mapped[float] = mapped_column(Float)
    count: Mapped[int] = mapped_column(Integer)


class MuMinRow(Base):
    __tablename__ = "mu_min"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    unit_id: Mapped[int] = mapped_column(ForeignKey("work_units.id", ondelete="CASCADE"), index=True)
    packing_id: Mapped[int] = mapped_column(ForeignKey("packings.id", ondelete="CASCADE"), index=True)
    estimator: Mapped[str] = mapped_column(String(100))
    params: Mapped[dict]
    value: Mapped[float] = mapped_column(Float)
    status: Mapped[str] = mapped_column(String(40))
    residual: Mapped[float] = mapped_column(Float)
    seconds: Mapped[float] = mapped_column(Float)
    forces: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)


class FitRow(Base):
    __tablename__ = "fits"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    model: Mapped[str] = mapped_column(String(100))
    model_params: Mapped[dict]
    n: Mapped[int] = mapped_column(Integer)
    fitted: Mapped[dict]
    errors: Mapped[dict]
    log_likelihood: Mapped[float] = mapped_column(Float)
    chi2: Mapped[float] = mapped_column(Float)
    dof: Mapped[int] = mapped_column(Integer)
    info: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class BranchRow(Base):
    """An m-dimensional branch (m = 1 line, m = 2 sheet) of a spring-network family."""

    __tablename__ = "branches"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    unit_id: Mapped[int] = mapped_column(ForeignKey("work_units.id", ondelete="CASCADE"), index=True)
    parent_packing_id: Mapped[int] = mapped_column(Integer, index=True)   # packings.id of the m = 0 parent
    m: Mapped[int] = mapped_column(Integer, index=True)
    broken: Mapped[list] = mapped_column(JSON)            # [[i, j, shift_x, shift_y], ...] broken contacts
    solver: Mapped[str] = mapped_column(String(50))
    n_points: Mapped[int] = mapped_column(Integer)
    end_reason: Mapped[str] = mapped_column(String(100))
    measure: Mapped[float | None] = mapped_column(Float, nullable=True)   # arc length / area in configuration space
    genuine: Mapped[bool] = mapped_column(default=True)   # False when broken contacts make rattlers (lower order)
    info: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class BranchPointRow(Base):
    """One grid point of a branch; its packing is a row of ``packings``."""

    __tablename__ = "branch_points"
    id: Mapped[int] = mapped_column(primary_key=True)
    branch_id: Mapped[int] = mapped_column(ForeignKey("branches.id", ondelete="CASCADE"), index=True)
    packing_id: Mapped[int] = mapped_column(ForeignKey("packings.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    lambdas: Mapped[list] = mapped_column(JSON)           # r/s of each broken contact
    arclength: Mapped[list | None] = mapped_column(JSON, nullable=True)  # continuation coordinates
    mu_min: Mapped[float | None] = mapped_column(Float, nullable=True)
    weight: Mapped[float | None] = mapped_column(Float, nullable=True)   # configuration-space measure element


class VolumeRow(Base):
    """V_m(mu): configuration-space measure of order-m points with mu_min <= mu."""

    __tablename__ = "volumes"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    m: Mapped[int] = mapped_column(Integer)
    mu: Mapped[float] = mapped_column(Float)
    measure: Mapped[str] = mapped_column(String(30))      # "configuration" | "parameter"
    volume: Mapped[float] = mapped_column(Float)
    n_branches: Mapped[int] = mapped_column(Integer)


class BenchmarkRow(Base):
    """A measured trade-off point: seconds and error against the most accurate setting."""

    __tablename__ = "benchmarks"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    subject: Mapped[str] = mapped_column(String(100))     # what was measured, e.g. "mu_min/monte_carlo"
    setting: Mapped[dict]
    seconds: Mapped[float] = mapped_column(Float)
    error: Mapped[float | None] = mapped_column(Float, nullable=True)
    info: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class Store:
    """Connection to a result database (created on first use)."""

    def __init__(self, url: str | None = None):
        self.url = url or os.environ.get("FAMILIES_DB") or DEFAULT_DB
        try:
            parsed = make_url(self.url)
        except ArgumentError:
            raise StoreError(f"database URL {self.url!r} is not a valid SQLAlchemy URL "
                             "(examples: sqlite:///families.db, postgresql://user@host/db)") from None
        if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
            folder = Path(parsed.database).resolve().parent
            if not folder.is_dir():
                raise StoreError(f"database {self.url!r}: folder {str(folder)!r} does not exist")
            if not os.access(folder, os.W_OK) or (Path(parsed.database).exists()
                                                 and not os.access(parsed.database, os.W_OK)):
                raise StoreError(f"database {self.url!r}: {parsed.database!r} is not writable")
        try:
            self.engine: Engine = create_engine(self.url, future=True)
            if parsed.get_backend_name() == "sqlite":
                event.listen(self.engine, "connect", _sqlite_pragmas)
            Base.metadata.create_all(self.engine)
        except (SQLAlchemyError, ModuleNotFoundError) as exc:
            raise StoreError(f"cannot open database {self.url!r}: {exc}") from None
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)

    @contextmanager
    def transaction(self):
        """One unit of work: everything or nothing."""
        with self.sessions() as session, session.begin():
            yield session

    # -- experiments -----------------------------------------------------
    def find_experiment(self, name: str, config_hash: str | None = None) -> Experiment | None:
        with self.sessions() as s:
            q = select(Experiment).where(Experiment.name == name)
            if config_hash:
                q = q.where(Experiment.config_hash == config_hash)
            return s.scalars(q.order_by(Experiment.id.desc())).first()

    def experiments(self) -> list[Experiment]:
        with self.sessions() as s:
            return list(s.scalars(select(Experiment).order_by(Experiment.id)))

    def done_units(self, experiment_id: int) -> set[str]:
        with self.sessions() as s:
            return set(s.scalars(select(WorkUnit.key).where(WorkUnit.experiment_id == experiment_id,
                                                            WorkUnit.status == "done")))

    def delete_experiment(self, experiment_id: int) -> None:
        with self.transaction() as s:
            branch_ids = select(BranchRow.id).where(BranchRow.experiment_id == experiment_id)
            s.query(BranchPointRow).filter(BranchPointRow.branch_id.in_(branch_ids)).delete()
            for table in (MuMinRow, FitRow, Observable, VolumeRow, BenchmarkRow, BranchRow, PackingRow, WorkUnit):
                s.query(table).filter(table.experiment_id == experiment_id).delete()
            s.query(Experiment).filter(Experiment.id == experiment_id).delete()

    def packings(self, experiment_id: int, ids=None, **where) -> list[PackingRow]:
        """Packing rows of an experiment (only ``ids`` when given), by id."""
        with self.sessions() as s:
            q = select(PackingRow).where(PackingRow.experiment_id == experiment_id)
            if ids is not None:
                q = q.where(PackingRow.id.in_(list(ids)))
            for k, v in where.items():
                q = q.where(getattr(PackingRow, k) == v)
            return list(s.scalars(q.order_by(PackingRow.id)))

    def observables(self, experiment_id: int) -> list[Observable]:
        with self.sessions() as s:
            return list(s.scalars(select(Observable).where(Observable.experiment_id == experiment_id)
                                  .order_by(Observable.id)))

    def sql(self, statement: str, params: dict | None = None) -> tuple[list[str], list[tuple]]:
        """Run raw SQL read-only; returns (column names, rows).

        The statement runs in a read-only transaction: ``PRAGMA query_only``
        on SQLite, ``SET TRANSACTION READ ONLY`` on PostgreSQL, so a write
        (DROP, DELETE, UPDATE, INSERT, CREATE) raises :class:`ReadOnlyQuery`
        and changes nothing.  (Statements the store itself writes go through
        the ORM sessions, never through here.)"""
        backend = self.engine.dialect.name
        with self.engine.connect() as conn:
            if backend == "sqlite":
                conn.exec_driver_sql("PRAGMA query_only = ON")
                # query_only does not stop ATTACH from creating a file: an authorizer
                # lets through reading statements only
                conn.connection.driver_connection.set_authorizer(_read_only_authorizer)
            elif backend == "postgresql":
                conn.exec_driver_sql("SET TRANSACTION READ ONLY")
            try:
                res = conn.execute(text(statement), params or {})
                if not res.returns_rows:
                    return [], []
                return list(res.keys()), [tuple(r) for r in res]
            except SQLAlchemyError as exc:
                message = str(exc.orig if getattr(exc, "orig", None) is not None else exc).lower()
                if any(w in message for w in ("readonly", "read-only", "read only", "not authorized")):
                    raise ReadOnlyQuery(f"raw SQL is read-only; refused: {statement.strip()[:80]!r}") from None
                raise
            finally:
                conn.rollback()
                if backend == "sqlite":
                    conn.connection.driver_connection.set_authorizer(None)
                    conn.exec_driver_sql("PRAGMA query_only = OFF")

    def dataframe(self, statement: str, params: dict | None = None):
        import pandas as pd

        cols, rows = self.sql(statement, params)
        return pd.DataFrame(rows, columns=cols)


def packing_row(packing, net, obs, **fields) -> PackingRow:
    """A packings row from a Packing, its ContactNetwork and Observables."""
    contacts = np.concatenate([net.pairs, net.shifts], axis=1).astype(np.int64)
    cf = packing.contact_forces
    return PackingRow(
        status=str(packing.meta.get("status", "")), n=obs.n, n_prime=obs.n_prime, mu=float(packing.mu),
        phi=obs.phi, energy=float(packing.energy), pressure=float(packing.pressure),
        n_contacts=obs.n_contacts, saddle_order=obs.saddle_order, z=obs.z, q2=obs.q2,
        meta={k: v for k, v in packing.meta.items()}, positions=encode_array(packing.positions),
        diameters=encode_array(packing.diameters), box=encode_array(packing.box),
        contacts=encode_array(contacts), spectrum=encode_array(obs.spectrum),
        angles=encode_array(packing.angles),
        history=_encode_dict(packing.history), contact_forces=_encode_dict(cf), **fields)


def row_packing(row: PackingRow):
    """The Packing stored in a row, arrays bit for bit."""
    from framework.packing import Packing

    return Packing(decode_array(row.positions), decode_array(row.diameters), decode_array(row.box),
                   energy=_nan(row.energy), pressure=_nan(row.pressure), mu=row.mu, angles=decode_array(row.angles),
                   history=_decode_dict(row.history), contact_forces=_decode_dict(row.contact_forces),
                   meta=dict(row.meta or {}, packing_id=row.id))


def _nan(x):
    return float("nan") if x is None else x


def _encode_dict(d: dict | None) -> bytes | None:
    """A dict of arrays as one compressed .npz blob."""
    if d is None:
        return None
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in d.items()})
    return zlib.compress(buf.getvalue(), 6)


def decode_dict(b: bytes | None) -> dict | None:
    """A dict of arrays stored by ``packing_row`` (history, contact_forces)."""
    return _decode_dict(b)


def _decode_dict(b: bytes | None) -> dict | None:
    if b is None:
        return None
    with np.load(io.BytesIO(zlib.decompress(b)), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _sqlite_pragmas(dbapi_conn, _record):
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA journal_mode=WAL")
    cur.close()


def host() -> str:
    return socket.gethostname()


def parameters_key(**params) -> str:
    return json.dumps(params, sort_keys=True)


__all__ = ["Store", "StoreError", "Experiment", "WorkUnit", "PackingRow", "Observable", "MuMinRow",
           "FitRow", "BranchRow", "BranchPointRow", "VolumeRow", "BenchmarkRow", "encode_array", "decode_array", "packing_row", "row_packing", "parameters_key", "OperationalError", "host"]
