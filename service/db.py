"""The relational store (SQLAlchemy 2): parts, assemblies and their compiled plans, corrections, robots,
their measurements, snapshots and trajectories, jobs and API keys. SQLite by default, PostgreSQL by URL. JSON documents
are stored as text (the same on both); filter snapshots as bytes."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    DateTime,
    Dialect,
    Engine,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    create_engine,
    event,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker


def _now() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp read back timezone-aware (UTC) on every backend; SQLite keeps it as naive UTC."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is not None and value.tzinfo is not None and dialect.name == "sqlite":
            value = value.astimezone(UTC).replace(tzinfo=None)
        return value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value


class Base(DeclarativeBase):
    pass


class PartRow(Base):
    __tablename__ = "parts"
    id: Mapped[str] = mapped_column(String(128), primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    name: Mapped[str] = mapped_column(String(256), index=True)
    product: Mapped[str] = mapped_column(String(256))
    filename: Mapped[str] = mapped_column(String(256))
    features: Mapped[str] = mapped_column(Text)
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now, index=True)


class AssemblyRow(Base):
    __tablename__ = "assemblies"
    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    name: Mapped[str] = mapped_column(String(256), index=True)
    document: Mapped[str] = mapped_column(Text)
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now, index=True)


class PlanRow(Base):
    """An assembly's compiled correction plan (`alignment.plan.AssemblyPlan.to_bytes`), by its content
    key; `code_version` is the code that made it (a plan of other code is compiled again, not read)."""

    __tablename__ = "assembly_plans"
    assembly_id: Mapped[str] = mapped_column(ForeignKey("assemblies.id"), primary_key=True)
    key: Mapped[str] = mapped_column(String(64), index=True)
    code_version: Mapped[str] = mapped_column(String(64))
    plan: Mapped[bytes] = mapped_column(LargeBinary)
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now)


class CorrectionRow(Base):
    __tablename__ = "corrections"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    public_id: Mapped[str] = mapped_column(String(36), unique=True)
    assembly_id: Mapped[str] = mapped_column(ForeignKey("assemblies.id"), index=True)
    request: Mapped[str] = mapped_column(Text)
    result: Mapped[str] = mapped_column(Text)
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now)


class RobotRow(Base):
    """A robot: its config, `generation` (new at creation and at each reset: caches of an older one are
    stale), `seq` (how many measurements are stored) and `clock` (the newest measurement time)."""

    __tablename__ = "robots"
    id: Mapped[str] = mapped_column(String(128), primary_key=True)
    config: Mapped[str] = mapped_column(Text)
    generation: Mapped[str] = mapped_column(String(32), default="")
    seq: Mapped[int] = mapped_column(Integer, default=0)
    clock: Mapped[float | None] = mapped_column(Float, nullable=True)
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now, index=True)


class MeasurementRow(Base):
    __tablename__ = "measurements"
    __table_args__ = (UniqueConstraint("robot_id", "seq", name="uq_measurements_robot_seq"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    robot_id: Mapped[str] = mapped_column(ForeignKey("robots.id"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    t: Mapped[float] = mapped_column(Float)
    document: Mapped[str] = mapped_column(Text)


class SnapshotRow(Base):
    """The newest filter snapshot of a robot: the pickled Localizer after `seq` measurements."""

    __tablename__ = "robot_snapshots"
    robot_id: Mapped[str] = mapped_column(ForeignKey("robots.id"), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer)
    code_version: Mapped[str] = mapped_column(String(64))
    state: Mapped[bytes] = mapped_column(LargeBinary)
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now)


class TrajectoryRow(Base):
    """One fused pose per distinct measurement time."""

    __tablename__ = "trajectory"
    __table_args__ = (
        UniqueConstraint("robot_id", "t", name="uq_trajectory_robot_t"),
        Index("ix_trajectory_robot_t", "robot_id", "t"),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    robot_id: Mapped[str] = mapped_column(ForeignKey("robots.id"))
    t: Mapped[float] = mapped_column(Float)
    document: Mapped[str] = mapped_column(Text)


class JobRow(Base):
    __tablename__ = "jobs"
    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    files: Mapped[str] = mapped_column(Text)  # [{"name", "sha256"}] in upload order
    results: Mapped[str] = mapped_column(Text, default="[]")
    errors: Mapped[str] = mapped_column(Text, default="[]")
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now, index=True)


class ApiKeyRow(Base):
    __tablename__ = "api_keys"
    hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    scope: Mapped[str] = mapped_column(String(8))
    created: Mapped[datetime] = mapped_column(UTCDateTime(), default=_now)


Sessions = sessionmaker[Session]


def make_engine(url: str) -> Engine:
    """An engine for `url`. On SQLite: WAL (readers alongside one writer), foreign keys, a 30 s busy
    wait, and transactions begun by us, so that a writer can ask for `BEGIN IMMEDIATE` (the engine's
    `immediate=True` execution option) and several processes serialise their writes."""
    if not url.startswith("sqlite"):
        return create_engine(url, pool_pre_ping=True)
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

    @event.listens_for(engine, "connect")
    def _pragmas(conn: Any, _: Any) -> None:
        conn.isolation_level = None  # pysqlite's own BEGIN handling off: the "begin" event below
        cur = conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.get_execution_options().get("immediate") else "BEGIN")

    return engine


def make_sessionmaker(url: str, migrate_schema: bool = True) -> tuple[Engine, Sessions, Sessions]:
    """The engine, a session factory, and one for writers that must exclude each other (robots):
    `BEGIN IMMEDIATE` on SQLite; on PostgreSQL they lock rows with SELECT ... FOR UPDATE."""
    engine = make_engine(url)
    if migrate_schema:
        migrate(engine)
    return (
        engine,
        sessionmaker(engine, expire_on_commit=False),
        sessionmaker(engine.execution_options(immediate=True), expire_on_commit=False),
    )


def migrate(engine: Engine) -> None:
    """Bring the schema to the newest Alembic revision (at every start; a no-op when current)."""
    from alembic import command
    from alembic.config import Config
    from sqlalchemy import inspect

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).with_name("migrations")))
    with engine.begin() as conn:
        if engine.dialect.name == "postgresql":  # replicas starting together migrate one at a time
            conn.exec_driver_sql("SELECT pg_advisory_xact_lock(7212)")
        cfg.attributes["connection"] = conn
        tables = set(inspect(conn).get_table_names())
        if "parts" in tables and "alembic_version" not in tables:
            command.stamp(cfg, "0001")  # a database made before migrations existed
        command.upgrade(cfg, "head")
