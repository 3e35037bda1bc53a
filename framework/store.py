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

Packings of either dimension share the ``packings`` table: d is not stored
as a column but read from the width of the stored positions (N, d), which
every other array follows (``box`` (d,), contact shifts (k, d), history
``u_t`` (k,) in 2D and (k, 3) in 3D).  The arrays carry their own shapes, so
a d column could only disagree with them, and databases written before 3D
(all 2D) read on unchanged.

A work unit commits in one transaction with all its rows.  The default is
an SQLite file; any SQLAlchemy URL (``--db`` or ``FAMILIES_DB``) works.
"""
from __future__ import annotations

import io
import json
import math
import os
import socket
import threading
import time
import zlib
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from sqlalchemy import (JSON, BigInteger, Float, ForeignKey, Integer, LargeBinary, String, Text,
                        TypeDecorator, UniqueConstraint, create_engine, event, inspect, select, text, update)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError, OperationalError, SQLAlchemyError
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, sessionmaker

from framework.jsonfloat import json_dumps, json_loads, json_restore

DEFAULT_DB = "sqlite:///families.db"


class ReadOnlyQuery(PermissionError):
    """A raw SQL statement tried to write (see :meth:`Store.sql`)."""


def _read_only_authorizer(action, *_):
    """sqlite3 authorizer for raw queries: reading actions only (SELECT, column
    reads, functions, recursive CTEs) and ending the read transaction; anything
    else, ATTACH included, is denied (``query_only`` refuses writes besides)."""
    import sqlite3

    allowed = (sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_FUNCTION, sqlite3.SQLITE_TRANSACTION,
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


class Real(TypeDecorator):
    """A float that may be inf or NaN: inf is stored as itself on every backend;
    NaN is NaN on PostgreSQL and NULL on SQLite (which cannot hold it), read back
    as NaN on both."""

    impl = Float
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is None:
            return None
        value = float(value)
        return None if (math.isnan(value) and dialect.name == "sqlite") else value

    def process_result_value(self, value, dialect):
        return math.nan if value is None else float(value)


class Base(DeclarativeBase):
    type_annotation_map = {dict: JSON}


class Experiment(Base):
    __tablename__ = "experiments"
    __table_args__ = (UniqueConstraint("name", "config_hash"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), index=True)
    kind: Mapped[str] = mapped_column(Text)
    config: Mapped[dict]
    config_hash: Mapped[str] = mapped_column(String(32))
    code_version: Mapped[str] = mapped_column(String(120))
    status: Mapped[str] = mapped_column(String(20), default="running")   # running | finalizing | done
    created: Mapped[str] = mapped_column(String(40), default=utcnow)
    finished: Mapped[str | None] = mapped_column(String(40), nullable=True)
    summary: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    # the process finalizing the run ("host:pid") and its last sign of life (epoch s)
    owner: Mapped[str | None] = mapped_column(String(300), nullable=True)
    heartbeat: Mapped[float | None] = mapped_column(Float, nullable=True)


class WorkUnit(Base):
    __tablename__ = "work_units"
    __table_args__ = (UniqueConstraint("experiment_id", "key"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    key: Mapped[str] = mapped_column(Text)
    seed: Mapped[int] = mapped_column(BigInteger)          # unit seeds are 63-bit
    status: Mapped[str] = mapped_column(String(20))        # claimed | done
    seconds: Mapped[float | None] = mapped_column(Float, nullable=True)      # computing, compilation excluded
    compile_seconds: Mapped[float | None] = mapped_column(Float, nullable=True)  # numba compilation/cache loads
    cpu_seconds: Mapped[float | None] = mapped_column(Float, nullable=True)      # CPU time, compilation excluded
    code_version: Mapped[str | None] = mapped_column(String(120), nullable=True)  # the code that computed it
    host: Mapped[str] = mapped_column(String(300))
    finished: Mapped[str | None] = mapped_column(String(40), nullable=True)
    # the process that claimed the unit ("host:pid") and its last sign of life (epoch s)
    owner: Mapped[str | None] = mapped_column(String(300), nullable=True)
    heartbeat: Mapped[float | None] = mapped_column(Float, nullable=True)


class PackingRow(Base):
    __tablename__ = "packings"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    unit_id: Mapped[int] = mapped_column(ForeignKey("work_units.id", ondelete="CASCADE"), index=True)
    trial: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(Text)
    n: Mapped[int] = mapped_column(Integer, index=True)
    n_prime: Mapped[int] = mapped_column(Integer)
    mu: Mapped[float] = mapped_column(Float, index=True)
    phi: Mapped[float] = mapped_column(Float)
    energy: Mapped[float] = mapped_column(Real, nullable=True)
    pressure: Mapped[float] = mapped_column(Real, nullable=True)
    n_contacts: Mapped[int] = mapped_column(Integer)
    saddle_order: Mapped[int] = mapped_column(Integer, index=True)
    z: Mapped[float] = mapped_column(Float)
    q2: Mapped[float] = mapped_column(Float)
    family: Mapped[int | None] = mapped_column(Integer, nullable=True)
    meta: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    positions: Mapped[bytes] = mapped_column(LargeBinary)
    diameters: Mapped[bytes] = mapped_column(LargeBinary)
    box: Mapped[bytes] = mapped_column(LargeBinary)
    contacts: Mapped[bytes] = mapped_column(LargeBinary)       # (k, 2 + d) int: i, j, shift_x, shift_y[, shift_z]
    spectrum: Mapped[bytes] = mapped_column(LargeBinary)
    angles: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    history: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    contact_forces: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)


class Observable(Base):
    __tablename__ = "observables"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    observable: Mapped[str] = mapped_column(Text)
    parameters: Mapped[str] = mapped_column(Text)   # canonical JSON, e.g. {"mu": 0.01, "n": 30}
    value: Mapped[float] = mapped_column(Real, nullable=True)
    error: Mapped[float] = mapped_column(Real, nullable=True)
    count: Mapped[int] = mapped_column(Integer)


class MuMinRow(Base):
    __tablename__ = "mu_min"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    unit_id: Mapped[int] = mapped_column(ForeignKey("work_units.id", ondelete="CASCADE"), index=True)
    packing_id: Mapped[int] = mapped_column(ForeignKey("packings.id", ondelete="CASCADE"), index=True)
    estimator: Mapped[str] = mapped_column(Text)
    params: Mapped[dict]
    value: Mapped[float] = mapped_column(Real, nullable=True)      # inf: unstable at any mu; NaN: failed
    status: Mapped[str] = mapped_column(Text)
    residual: Mapped[float] = mapped_column(Real, nullable=True)
    seconds: Mapped[float] = mapped_column(Float)
    forces: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)


class FitRow(Base):
    __tablename__ = "fits"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    model: Mapped[str] = mapped_column(Text)
    model_params: Mapped[dict]
    n: Mapped[int] = mapped_column(Integer)
    fitted: Mapped[dict]
    errors: Mapped[dict]
    log_likelihood: Mapped[float] = mapped_column(Real, nullable=True)
    chi2: Mapped[float] = mapped_column(Real, nullable=True)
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
    solver: Mapped[str] = mapped_column(Text)
    n_points: Mapped[int] = mapped_column(Integer)
    end_reason: Mapped[str] = mapped_column(Text)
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
    measure: Mapped[str] = mapped_column(Text)      # "configuration" | "parameter"
    volume: Mapped[float] = mapped_column(Real, nullable=True)
    n_branches: Mapped[int] = mapped_column(Integer)


class BenchmarkRow(Base):
    """A measured trade-off point: seconds and error against the most accurate setting."""

    __tablename__ = "benchmarks"
    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    subject: Mapped[str] = mapped_column(Text)     # what was measured, e.g. "mu_min/monte_carlo"
    setting: Mapped[dict]
    seconds: Mapped[float] = mapped_column(Float)
    error: Mapped[float] = mapped_column(Real, nullable=True)
    info: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class Store:
    """Connection to a result database.

    ``create=True`` (``families run``): the database and its tables are made on
    the first write, never before, so a run refused by a check leaves nothing
    behind. ``create=False`` (every read command): the database must exist and
    hold the tables, else :class:`StoreError`; an SQLite file is then opened
    read-only, so a write-protected file can still be queried.

    Concurrency: on SQLite every writing transaction starts with ``BEGIN
    IMMEDIATE`` (writers queue on the file lock, waiting up to
    ``SQLITE_TIMEOUT`` s, instead of failing on a lock upgrade); on PostgreSQL
    the tables are created under an advisory lock. Work units are claimed
    atomically (:meth:`claim_unit`)."""

    SQLITE_TIMEOUT = 120.0

    def __init__(self, url: str | None = None, create: bool = True):
        self.url = url or os.environ.get("FAMILIES_DB") or DEFAULT_DB
        self.create = create
        try:
            parsed = make_url(self.url)
        except ArgumentError:
            raise StoreError(f"database URL {self.url!r} is not a valid SQLAlchemy URL "
                             "(examples: sqlite:///families.db, postgresql+psycopg://user@host/db)") from None
        self.backend = parsed.get_backend_name()
        self._file = None
        connect_args = {}
        if self.backend == "sqlite" and parsed.database not in (None, "", ":memory:"):
            self._file = Path(parsed.database)
            folder = self._file.resolve().parent
            if not create:
                if not self._file.is_file():
                    raise StoreError(f"database {self.url!r}: no such file {str(self._file)!r} "
                                     "(families run creates it; check --db or FAMILIES_DB)")
                if not os.access(self._file, os.R_OK):
                    raise StoreError(f"database {self.url!r}: {str(self._file)!r} is not readable")
            elif not folder.is_dir():
                raise StoreError(f"database {self.url!r}: folder {str(folder)!r} does not exist")
            elif not os.access(folder, os.W_OK) or (self._file.exists() and not os.access(self._file, os.W_OK)):
                raise StoreError(f"database {self.url!r}: {str(self._file)!r} is not writable")
            connect_args["timeout"] = self.SQLITE_TIMEOUT
        try:
            if self._file is not None and not create:
                # read-only: a URI connection in mode=ro (immutable when even the folder
                # is write-protected: SQLite cannot then keep its WAL index beside it)
                ro = "ro" if os.access(self._file.resolve().parent, os.W_OK) else "ro&immutable=1"
                uri = f"file:{self._file.resolve()}?mode={ro}"
                import sqlite3

                self.engine: Engine = create_engine(
                    "sqlite://", creator=lambda: sqlite3.connect(uri, uri=True, timeout=self.SQLITE_TIMEOUT,
                                                                 check_same_thread=False),
                    json_serializer=json_dumps, json_deserializer=json_loads)
            else:
                kwargs = {"connect_args": connect_args} if connect_args else {}
                self.engine = create_engine(self.url, json_serializer=json_dumps,
                                            json_deserializer=json_loads, **kwargs)
            if self.backend == "sqlite":
                _sqlite_transactions(self.engine, write=create)
        except (SQLAlchemyError, ModuleNotFoundError) as exc:
            raise StoreError(f"cannot open database {self.url!r}: {_first_line(exc)}{_driver_hint(exc)}") from None
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._schema = False
        if not create:
            if not self.has_schema():
                raise StoreError(f"database {self.url!r} holds no frictional-families tables "
                                 "(families run creates them; check --db or FAMILIES_DB)")
            self._upgrade_for_reading(url)
        elif self._file is None or self._file.exists():
            self.ensure_schema()

    def has_schema(self) -> bool:
        """True when the tables exist (without creating the database file)."""
        if self._schema:
            return True
        if self._file is not None and not self._file.exists():
            return False
        try:
            with self.engine.connect() as conn:
                self._schema = inspect(conn).has_table("experiments")
        except (SQLAlchemyError, ModuleNotFoundError) as exc:
            raise StoreError(f"cannot open database {self.url!r}: {_first_line(exc)}{_driver_hint(exc)}") from None
        return self._schema

    def _upgrade_for_reading(self, url) -> None:
        """A database made by an earlier version lacks columns added since; the
        ORM cannot read it. Add them (nullable, no data touched) through a writing
        connection when the database allows it, else say what to do."""
        with self.engine.connect() as conn:
            insp = inspect(conn)
            missing = [f"{t.name}.{c.name}" for t in Base.metadata.sorted_tables if insp.has_table(t.name)
                       for c in t.columns if c.name not in {x["name"] for x in insp.get_columns(t.name)}]
        if not missing:
            return
        try:
            Store(url, create=True).engine.dispose()
        except StoreError as exc:
            raise StoreError(f"database {self.url!r} was made by an earlier version (it lacks "
                             f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}) and cannot be "
                             f"upgraded here ({exc}); open it once where it is writable, e.g. with "
                             "families run, or copy it") from None

    def ensure_schema(self) -> None:
        """Create the database and its tables if missing (safe when several
        processes race to do it)."""
        if self._schema:
            return
        if not self.create:
            raise StoreError(f"database {self.url!r} was opened read-only")
        try:
            # IMMEDIATE on SQLite: create_all reads before it writes, and two deferred
            # transactions upgrading at once fail at once instead of waiting
            with self.engine.connect().execution_options(families_write=True) as conn, conn.begin():
                if self.backend == "postgresql":
                    conn.exec_driver_sql("SELECT pg_advisory_xact_lock(7262031)")
                Base.metadata.create_all(conn)
                _add_missing_columns(conn, self.url)
        except (SQLAlchemyError, ModuleNotFoundError) as exc:
            raise StoreError(f"cannot open database {self.url!r}: {_first_line(exc)}{_driver_hint(exc)}") from None
        self._schema = True

    @contextmanager
    def transaction(self):
        """One unit of work: everything or nothing."""
        self.ensure_schema()
        with self.sessions() as session, session.begin():
            # BEGIN IMMEDIATE on SQLite (see _sqlite_transactions); plain reads elsewhere
            # stay deferred, so they never wait for a writer, this one included
            session.connection(execution_options={"families_write": True})
            yield session

    # -- experiments -----------------------------------------------------
    def find_experiment(self, name: str, config_hash: str | None = None) -> Experiment | None:
        if not self.has_schema():
            return None
        with self.sessions() as s:
            q = select(Experiment).where(Experiment.name == name)
            if config_hash:
                q = q.where(Experiment.config_hash == config_hash)
            return s.scalars(q.order_by(Experiment.id.desc())).first()

    def experiment(self, name_or_id: str | int) -> Experiment:
        """An experiment row by name (the latest of that name) or id; LookupError
        naming the stored experiments when there is none."""
        if isinstance(name_or_id, int):
            row = None
            if self.has_schema():
                with self.sessions() as s:
                    row = s.get(Experiment, name_or_id)
        else:
            row = self.find_experiment(name_or_id)
        if row is None:
            names = sorted({e.name for e in self.experiments()})
            raise LookupError(f"no stored experiment {name_or_id!r} in {self.url}; stored: "
                              f"{', '.join(names) if names else '(none)'}")
        return row

    def _experiment_id(self, experiment) -> int:
        if isinstance(experiment, Experiment):
            return experiment.id
        if isinstance(experiment, str):
            return self.experiment(experiment).id
        return int(experiment)

    def experiments(self) -> list[Experiment]:
        if not self.has_schema():
            return []
        with self.sessions() as s:
            return list(s.scalars(select(Experiment).order_by(Experiment.id)))

    def done_units(self, experiment_id: int) -> set[str]:
        if not self.has_schema():
            return set()
        with self.sessions() as s:
            return set(s.scalars(select(WorkUnit.key).where(WorkUnit.experiment_id == experiment_id,
                                                            WorkUnit.status == "done")))

    def unit_keys(self, experiment_id: int) -> dict[int, str]:
        """work_units.id -> key of an experiment's units."""
        with self.sessions() as s:
            return dict(s.execute(select(WorkUnit.id, WorkUnit.key).where(WorkUnit.experiment_id == experiment_id)).all())

    def open_experiment(self, name: str, kind: str, config: dict, config_hash: str,
                        code_version: str) -> Experiment:
        """The row of (name, config_hash), inserted unless another process did first."""
        row = self.find_experiment(name, config_hash)
        if row is not None:
            return row
        try:
            with self.transaction() as s:
                row = Experiment(name=name, kind=kind, config=config, config_hash=config_hash,
                                 code_version=code_version, status="running")
                s.add(row)
            return row
        except IntegrityError:        # a concurrent run inserted it between our read and write
            return self.find_experiment(name, config_hash)

    def delete_experiment(self, experiment_id: int) -> None:
        with self.transaction() as s:
            branch_ids = select(BranchRow.id).where(BranchRow.experiment_id == experiment_id)
            s.query(BranchPointRow).filter(BranchPointRow.branch_id.in_(branch_ids)).delete()
            for table in (MuMinRow, FitRow, Observable, VolumeRow, BenchmarkRow, BranchRow, PackingRow, WorkUnit):
                s.query(table).filter(table.experiment_id == experiment_id).delete()
            s.query(Experiment).filter(Experiment.id == experiment_id).delete()

    # -- work-unit claims (several processes on one experiment) -----------
    def claim_unit(self, experiment_id: int, key: str, seed: int) -> int | None:
        """Claim a unit for this process: the id of its work_units row, or None
        when it is done or held by a live process. A claim left by a dead
        process (see :func:`claim_is_stale`) is taken over."""
        me = owner_id()
        try:
            with self.transaction() as s:
                row = WorkUnit(experiment_id=experiment_id, key=key, seed=seed, status="claimed",
                               host=host(), owner=me, heartbeat=time.time())
                s.add(row)
                s.flush()
                return row.id
        except IntegrityError:
            pass
        with self.transaction() as s:
            row = s.scalars(select(WorkUnit).where(WorkUnit.experiment_id == experiment_id, WorkUnit.key == key)
                            .with_for_update()).first()
            if row is None or row.status == "done" or not claim_is_stale(row.owner, row.heartbeat):
                return None
            row.owner, row.heartbeat, row.host = me, time.time(), host()
            return row.id

    def complete_unit(self, unit_id: int, seconds: float, persist, compile_seconds: float | None = None,
                      cpu_seconds: float | None = None) -> bool:
        """Mark a claimed unit done and add its rows (``persist(session, unit_row)``)
        in one transaction; False (and nothing written) if the claim was lost."""
        with self.transaction() as s:
            row = s.get(WorkUnit, unit_id, with_for_update=True)
            if row is None or row.status != "claimed" or row.owner != owner_id():
                return False
            row.status, row.seconds, row.finished, row.heartbeat = "done", seconds, utcnow(), None
            row.compile_seconds, row.cpu_seconds = compile_seconds, cpu_seconds
            from framework.version import code_version

            row.code_version = code_version()
            s.flush()
            persist(s, row)
            return True

    def release_claims(self, experiment_id: int) -> None:
        """Give up this process's unfinished claims (an interrupted run)."""
        with self.transaction() as s:
            s.query(WorkUnit).filter(WorkUnit.experiment_id == experiment_id, WorkUnit.status == "claimed",
                                     WorkUnit.owner == owner_id()).delete()

    def foreign_claims(self, experiment_id: int) -> tuple[int, int]:
        """(live, stale) counts of unfinished units claimed by other processes."""
        if not self.has_schema():
            return 0, 0
        me = owner_id()
        with self.sessions() as s:
            rows = s.execute(select(WorkUnit.owner, WorkUnit.heartbeat).where(
                WorkUnit.experiment_id == experiment_id, WorkUnit.status == "claimed")).all()
        stale = sum(1 for o, h in rows if o != me and claim_is_stale(o, h))
        live = sum(1 for o, h in rows if o != me) - stale
        return live, stale

    def claim_finalize(self, experiment_id: int) -> bool:
        """Take the finalization of an experiment (summaries, figures) for this
        process; False while another live process holds it."""
        with self.transaction() as s:
            row = s.get(Experiment, experiment_id, with_for_update=True)
            if row.status == "finalizing" and row.owner != owner_id() and not claim_is_stale(row.owner, row.heartbeat):
                return False
            row.status, row.owner, row.heartbeat = "finalizing", owner_id(), time.time()
            return True

    def experiment_state(self, experiment_id: int) -> tuple[str, str | None, float | None]:
        with self.sessions() as s:
            row = s.get(Experiment, experiment_id)
            return row.status, row.owner, row.heartbeat

    def heartbeat(self, experiment_id: int) -> None:
        """This process is alive: refresh its claims' and its finalization's clocks."""
        now, me = time.time(), owner_id()
        with self.transaction() as s:
            s.execute(update(WorkUnit).where(WorkUnit.experiment_id == experiment_id, WorkUnit.owner == me,
                                             WorkUnit.status == "claimed").values(heartbeat=now))
            s.execute(update(Experiment).where(Experiment.id == experiment_id, Experiment.owner == me)
                      .values(heartbeat=now))

    def packings(self, experiment, ids=None, **where) -> list[PackingRow]:
        """Packing rows of an experiment (a row, id or name; only ``ids`` when
        given), by id."""
        experiment_id = self._experiment_id(experiment)
        with self.sessions() as s:
            q = select(PackingRow).where(PackingRow.experiment_id == experiment_id)
            if ids is not None:
                q = q.where(PackingRow.id.in_(list(ids)))
            for k, v in where.items():
                q = q.where(getattr(PackingRow, k) == v)
            return list(s.scalars(q.order_by(PackingRow.id)))

    def observables(self, experiment) -> list[Observable]:
        experiment_id = self._experiment_id(experiment)
        with self.sessions() as s:
            return list(s.scalars(select(Observable).where(Observable.experiment_id == experiment_id)
                                  .order_by(Observable.id)))

    def sql(self, statement: str, params: dict | None = None, decode: bool = False) -> tuple[list[str], list[tuple]]:
        """Run raw SQL read-only; returns (column names, rows).

        The statement runs in a read-only transaction: ``PRAGMA query_only``
        plus a reading-only authorizer on SQLite, ``SET TRANSACTION READ ONLY``
        on PostgreSQL, so a write (DROP, DELETE, UPDATE, INSERT, CREATE,
        ATTACH) raises :class:`ReadOnlyQuery` and changes nothing.

        Cells read the same on every backend: with ``decode=False`` JSON is
        text (PostgreSQL's decoded JSON is dumped back with :func:`json_dumps`)
        and arrays are bytes; with ``decode=True`` JSON text (an object or an
        array) is decoded, non-finite tokens included, and array blobs come back
        as numpy arrays (dicts of arrays for history and contact forces)."""
        if not self.has_schema():
            raise StoreError(f"database {self.url!r} holds no frictional-families tables yet")
        backend = self.engine.dialect.name
        with self.engine.connect().execution_options(families_read_only=True) as conn:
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
                cell = _decoded_cell if decode else _text_cell
                return list(res.keys()), [tuple(cell(v) for v in r) for r in res]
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

        cols, rows = self.sql(statement, params, decode=True)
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
    from framework.physics.packing import Packing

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


def _sqlite_transactions(engine: Engine, write: bool) -> None:
    """SQLite: foreign keys and WAL on every connection, and transactions begun
    by us rather than by the driver: :meth:`Store.transaction` begins IMMEDIATE,
    so concurrent writers queue on the lock instead of failing on an upgrade
    (SQLAlchemy's recipe for pysqlite); reads begin deferred and, in WAL mode,
    never wait for a writer."""

    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn, _record):
        dbapi_conn.isolation_level = None         # no implicit BEGIN from the driver
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA foreign_keys=ON")
        if write:
            cur.execute("PRAGMA journal_mode=WAL")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn):
        immediate = write and conn.get_execution_options().get("families_write", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def _add_missing_columns(conn, url: str) -> None:
    """Bring a database made by an earlier version up to this schema: columns
    added since (all nullable) are added; anything else is refused."""
    insp = inspect(conn)
    for table in Base.metadata.sorted_tables:
        have = {c["name"] for c in insp.get_columns(table.name)}
        for col in table.columns:
            if col.name in have:
                continue
            if not col.nullable:
                raise StoreError(f"database {url!r}: table {table.name} lacks column {col.name}, which this "
                                 "version cannot add; use a new database (--db) for this version")
            ddl = col.type.compile(dialect=conn.dialect)
            conn.exec_driver_sql(f'ALTER TABLE {table.name} ADD COLUMN "{col.name}" {ddl}')


def _first_line(exc) -> str:
    orig = getattr(exc, "orig", None)
    return (str(orig if orig is not None else exc).strip().splitlines() or [""])[0]


def _driver_hint(exc) -> str:
    if isinstance(exc, ModuleNotFoundError) or "No module named" in str(exc):
        return " (PostgreSQL needs the driver: pip install 'frictional-families[postgres]' " \
               "and a URL postgresql+psycopg://user@host/db)"
    return ""


def _text_cell(v):
    if isinstance(v, (dict, list)):            # PostgreSQL's driver decodes JSON; SQLite's does not
        return json_dumps(v)
    if isinstance(v, memoryview):
        return bytes(v)
    return v


def _decoded_cell(v):
    if isinstance(v, (dict, list)):
        return json_restore(v)
    if isinstance(v, str) and v[:1] in "{[":
        try:
            return json_loads(v)
        except ValueError:
            return v
    if isinstance(v, (bytes, memoryview)):
        b = bytes(v)
        try:
            raw = zlib.decompress(b)
        except zlib.error:
            return b
        if raw[:6] == b"\x93NUMPY":
            return np.load(io.BytesIO(raw), allow_pickle=False)
        if raw[:2] == b"PK":
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        return b
    return v


# -- who holds a claim ------------------------------------------------------------
HEARTBEAT_SECONDS = 10.0
# a claim from another host is stale after this long without a heartbeat
LEASE_SECONDS = float(os.environ.get("FAMILIES_CLAIM_LEASE", "120"))


def owner_id() -> str:
    return f"{host()}:{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def claim_is_stale(owner: str | None, heartbeat: float | None) -> bool:
    """A claim is stale when its process is dead: on this host, when its pid is
    gone; from another host, when it has not refreshed it for ``LEASE_SECONDS``."""
    if not owner:
        return True
    h, _, pid = owner.rpartition(":")
    if h == host() and pid.isdigit():
        return not _pid_alive(int(pid))
    return heartbeat is None or time.time() - heartbeat > LEASE_SECONDS


class Heartbeat:
    """A daemon thread refreshing this process's claims every
    ``HEARTBEAT_SECONDS`` while a run works (``with Heartbeat(store, exp_id):``)."""

    def __init__(self, store: "Store", experiment_id: int, every: float = HEARTBEAT_SECONDS):
        self.store, self.experiment_id, self.every = store, experiment_id, every
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="families-heartbeat", daemon=True)

    def _run(self):
        while not self._stop.wait(self.every):
            try:
                self.store.heartbeat(self.experiment_id)
            except SQLAlchemyError:      # a busy database: try again at the next beat
                pass

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def host() -> str:
    return socket.gethostname()


def parameters_key(**params) -> str:
    return json.dumps(params, sort_keys=True)


__all__ = ["Store", "StoreError", "ReadOnlyQuery", "Heartbeat", "Real", "json_dumps", "json_loads", "owner_id",
           "claim_is_stale", "Experiment", "WorkUnit", "PackingRow", "Observable", "MuMinRow",
           "FitRow", "BranchRow", "BranchPointRow", "VolumeRow", "BenchmarkRow", "encode_array", "decode_array", "packing_row", "row_packing", "parameters_key", "OperationalError", "host"]
