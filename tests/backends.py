"""Database backends for the store tests: SQLite files always, PostgreSQL when
a server is given.

``FAMILIES_TEST_POSTGRES`` is an SQLAlchemy URL of a server's maintenance
database (``.ci/run`` starts one on the loopback interface and sets it, e.g.
``postgresql+psycopg://postgres@127.0.0.1:54329/postgres``); every test gets a
database of its own, dropped afterwards. Without it the PostgreSQL tests are
skipped and say so, except under CI (``CI`` set), where a skip would hide a
backend that users run on: there they fail.
"""
from __future__ import annotations

import os
import uuid

import pytest

PG_ENV = "FAMILIES_TEST_POSTGRES"


def postgres_admin_url() -> str:
    url = os.environ.get(PG_ENV)
    if not url:
        if os.environ.get("CI"):
            pytest.fail(f"{PG_ENV} is not set: CI must run the PostgreSQL tests (.ci/run starts a server)")
        pytest.skip(f"no PostgreSQL server: set {PG_ENV} (see .ci/run) to run the PostgreSQL store tests")
    return url


def new_postgres_database(admin_url: str | None = None, prefix: str = "ff_test"):
    """(url, drop) for a fresh, empty database on the test server (or on the
    server of ``admin_url``, a maintenance database's URL)."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    admin = make_url(admin_url or postgres_admin_url())
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    eng = create_engine(admin, isolation_level="AUTOCOMMIT")
    with eng.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    eng.dispose()
    url = admin.set(database=name).render_as_string(hide_password=False)

    def drop():
        e = create_engine(admin, isolation_level="AUTOCOMMIT")
        with e.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        e.dispose()

    return url, drop


@pytest.fixture(params=["sqlite", "postgresql"])
def any_db(request, tmp_path):
    """A fresh database URL on each backend."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'store.db'}"
        return
    url, drop = new_postgres_database()
    try:
        yield url
    finally:
        from sqlalchemy.orm import close_all_sessions

        close_all_sessions()
        drop()


@pytest.fixture
def pg_db():
    url, drop = new_postgres_database()
    try:
        yield url
    finally:
        drop()
