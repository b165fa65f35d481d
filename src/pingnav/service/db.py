"""The service's state in a SQL database (SQLAlchemy 2.0), its schema kept by Alembic.

Tables: ``users`` (a token's SHA-256, never the token), ``maps`` (uploaded map files),
``sessions`` (a walk: user, map, route ends, policy, status, how far it got),
``session_events`` (the session's log in order: every instruction given, kind
``instruction``; every estimate with what the policy said at its ticks, ``estimate``; the
app's events, ``event``: what a resumed session replays) and ``profiles`` (a user's
personalized model as ``.npz`` bytes with its counters, replaced in one transaction after
every model update). :func:`open_db` upgrades the schema to the newest migration.
"""

from __future__ import annotations

import time
import uuid
from pathlib import Path

from sqlalchemy import (
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    create_engine,
    event,
)
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def new_id() -> str:
    """A fresh random id (32 hex digits)."""
    return uuid.uuid4().hex


class Base(DeclarativeBase):
    pass


class User(Base):
    __tablename__ = "users"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True, index=True)
    created_s: Mapped[float] = mapped_column(Float, default=time.time)


class MapRow(Base):
    __tablename__ = "maps"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    owner_id: Mapped[str] = mapped_column(ForeignKey("users.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    files_json: Mapped[str] = mapped_column(Text)
    """The uploaded files: a JSON object, file name -> text."""
    created_s: Mapped[float] = mapped_column(Float, default=time.time)


class SessionRow(Base):
    __tablename__ = "sessions"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    user_id: Mapped[str] = mapped_column(ForeignKey("users.id"), index=True)
    map_id: Mapped[str] = mapped_column(String(32))
    """``default`` (the embedded building) or a row of ``maps``."""
    start: Mapped[str] = mapped_column(String(200))
    goal: Mapped[str] = mapped_column(String(200))
    policy: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(16), default="created")
    """``created``, ``walking`` or ``ended``."""
    route_json: Mapped[str] = mapped_column(Text)
    last_t_s: Mapped[float] = mapped_column(Float, default=0.0)
    """Time of the latest estimate recorded [s of the walk]."""
    walked_s: Mapped[float] = mapped_column(Float, default=0.0)
    """Walking time already counted into the user's profile [s]."""
    created_s: Mapped[float] = mapped_column(Float, default=time.time)


class EventRow(Base):
    __tablename__ = "session_events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"), index=True)
    t_s: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(16))
    """``instruction``, ``estimate`` or ``event``."""
    payload_json: Mapped[str] = mapped_column(Text)


class Profile(Base):
    __tablename__ = "profiles"
    user_id: Mapped[str] = mapped_column(ForeignKey("users.id"), primary_key=True)
    model_npz: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    """The personalized model (:meth:`~pingnav.personalization.schemes.Scheme.arrays`:
    combiner, new-user model, optimizer state, counters) as ``.npz`` bytes."""
    walks: Mapped[int] = mapped_column(Integer, default=0)
    walk_s: Mapped[float] = mapped_column(Float, default=0.0)
    updates: Mapped[int] = mapped_column(Integer, default=0)
    rejected: Mapped[int] = mapped_column(Integer, default=0)
    history_json: Mapped[str] = mapped_column(Text, default="[]")
    """One object per model update: t_walk_s, accepted, loss_before, loss_after."""
    updated_s: Mapped[float] = mapped_column(Float, default=time.time)


def open_db(url: str) -> sessionmaker[Session]:
    """An engine on ``url`` with the schema upgraded to the newest migration; returns the
    session factory."""
    engine = create_engine(url, future=True)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_pragmas)
    upgrade(engine)
    return sessionmaker(engine, expire_on_commit=False)


def _sqlite_pragmas(dbapi_conn: object, _record: object) -> None:
    cur = dbapi_conn.cursor()  # type: ignore[attr-defined]
    cur.execute("PRAGMA journal_mode=WAL")  # readers do not wait for the writer
    # a committed transaction is in the WAL file (the OS's page cache) when commit returns,
    # so it survives the process being killed; the WAL is synced to the disk at
    # checkpoints, so a power loss may take back the last transactions. FULL would sync
    # at every commit: on a shared disk 5-150 ms each, which the answers would wait for
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Run the Alembic migrations of the package up to ``revision`` on ``engine``."""
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, revision)
