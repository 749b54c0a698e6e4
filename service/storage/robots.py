"""Robots: configuration and accepted measurements in the database; each robot's filter in memory,
rebuilt after a restart from its newest snapshot and the measurements after it.

- A batch is applied and stored in one step or not at all: the filter takes the measurements one by
  one (push, then flush: the same order as any replay), the rows are written in the same database
  transaction, and anything the filter raises is a 422 naming the line; the robot's in-memory filter
  is then dropped, to be rebuilt from what is stored.
- Each robot has its own lock; writers of one robot exclude each other through the database (a row
  lock, SELECT ... FOR UPDATE on PostgreSQL; BEGIN IMMEDIATE on SQLite), so replicas agree: a
  replica whose filter is behind the stored count replays the measurements it has not seen.
- Every `snapshot_every` measurements the pickled filter is stored with a code-version stamp; a
  snapshot from other code is ignored (a replay from the start).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import pickle
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import delete, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

import cadloc.robot
from cadloc.robot.config import parse_config
from cadloc.robot.errors import InvalidMeasurement, OutOfOrder, RobotError
from cadloc.robot.localizer import Localizer

from ..db import MeasurementRow, RobotRow, Sessions, SnapshotRow, TrajectoryRow
from ..settings import Settings
from .errors import Conflict, NotFound, Unprocessable, check_count
from .pages import decode, encode, newest_first

log = logging.getLogger("cadloc.service.robots")
TRAJECTORY_LIMIT = 1000  # entries a robot's filter keeps in memory; the database keeps them all


def _code_version() -> str:
    """A stamp of the robot package's code: a snapshot taken by other code is not used."""
    h = hashlib.sha256()
    for p in sorted(Path(cadloc.robot.__file__).parent.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:32]


CODE_VERSION = _code_version()


class FilterFailure(InvalidMeasurement):
    """The filter raised on a measurement that passed validation (absurd but well-typed input)."""


def new_localizer(config_doc: dict[str, Any]) -> Localizer:
    """A filter for this RobotConfig, keeping the newest TRAJECTORY_LIMIT entries in memory."""
    return Localizer(parse_config(config_doc), trajectory_limit=TRAJECTORY_LIMIT)


def _finite_pose(pose: dict[str, Any]) -> bool:
    values = [pose["x"], pose["y"], pose["yaw"], *(v for row in pose["covariance"] for v in row)]
    return all(math.isfinite(v) for v in values)


def apply(loc: Localizer, m: dict[str, Any], line: int) -> None:
    """Feed one measurement and process it at once; raise a RobotError naming the line on failure."""
    try:
        loc.push(m, line=line)
        loc.flush()
    except RobotError:
        raise
    except Exception as exc:  # the filter's arithmetic on absurd but valid input
        raise FilterFailure(
            f"the filter could not use this {m.get('type')} measurement ({type(exc).__name__}: {exc}); "
            "nothing of the batch was stored.",
            line,
        ) from None
    if not _finite_pose(loc.pose()):
        raise FilterFailure(
            f"this {m.get('type')} measurement made the filter's state non-finite; nothing of the batch was stored.",
            line,
        )


@dataclass
class _Live:
    loc: Localizer
    seq: int
    generation: str
    snapshot_seq: int


class TimeJump(InvalidMeasurement):
    """A measurement too far ahead of the robot's clock."""


class RobotStore:
    def __init__(self, settings: Settings, session: Sessions, write_session: Sessions) -> None:
        self.settings = settings
        self.session = session
        self.write_session = write_session
        self._live: dict[str, _Live] = {}
        self._locks: dict[str, threading.RLock] = {}
        self._locks_lock = threading.Lock()

    def _lock(self, rid: str) -> threading.RLock:
        with self._locks_lock:
            lock = self._locks.get(rid)
            if lock is None:
                lock = self._locks[rid] = threading.RLock()
            return lock

    # ------------------------------------------------------------------------------ documents
    @staticmethod
    def _doc(row: RobotRow) -> dict[str, Any]:
        return {
            "id": row.id,
            "created": row.created,
            "measurements": row.seq,
            "t": row.clock,
            "config": json.loads(row.config),
        }

    def create(self, doc: dict[str, Any]) -> dict[str, Any]:
        """Store a RobotConfig (checked by the domain); the same id twice is a Conflict."""
        new_localizer(doc)  # the domain's checks, and a filter it can build
        rid = doc["id"]
        try:
            with self.write_session.begin() as s:
                if s.get(RobotRow, rid) is not None:
                    raise Conflict(f"A robot '{rid}' exists already.")
                row = RobotRow(id=rid, config=json.dumps(doc), generation=uuid.uuid4().hex, seq=0, clock=None)
                s.add(row)
        except IntegrityError:  # created at the same moment by another request or replica
            raise Conflict(f"A robot '{rid}' exists already.") from None
        return self._doc(row)

    def get(self, rid: str) -> dict[str, Any]:
        with self.session() as s:
            row = s.get(RobotRow, rid)
            if row is None:
                raise NotFound(f"There is no robot '{rid}'.")
            return self._doc(row)

    def page(self, limit: int, after: str | None) -> tuple[list[dict[str, Any]], str | None]:
        with self.session() as s:
            rows, nxt = newest_first(s, select(RobotRow), RobotRow.created, RobotRow.id, limit, after)
            return [{k: v for k, v in self._doc(r).items() if k != "config"} for r in rows], nxt

    # --------------------------------------------------------------------------------- filter
    def _load(self, s: Session, row: RobotRow) -> _Live:
        """The robot's filter from its newest usable snapshot, else from its configuration."""
        snap = s.get(SnapshotRow, row.id)
        if snap is not None and snap.code_version == CODE_VERSION and snap.seq <= row.seq:
            try:
                loc = pickle.loads(snap.state)
                return _Live(loc, snap.seq, row.generation, snap.seq)
            except Exception:
                log.warning("robot %s: snapshot at %d unreadable; replaying from the start", row.id, snap.seq)
        return _Live(new_localizer(json.loads(row.config)), 0, row.generation, 0)

    def _bring_up(self, s: Session, row: RobotRow) -> _Live:
        """The robot's filter after all `row.seq` stored measurements (replaying those it has not seen)."""
        live = self._live.get(row.id)
        if live is None or live.generation != row.generation or live.seq > row.seq:
            live = self._load(s, row)
        if live.seq < row.seq:
            tail = s.execute(
                select(MeasurementRow.seq, MeasurementRow.document)
                .where(MeasurementRow.robot_id == row.id, MeasurementRow.seq > live.seq, MeasurementRow.seq <= row.seq)
                .order_by(MeasurementRow.seq)
            )
            for seq, document in tail:
                try:
                    apply(live.loc, json.loads(document), seq)
                except RobotError as exc:  # accepted by other code once; keep going
                    log.warning("robot %s: replaying measurement %d: %s", row.id, seq, exc.detail)
                live.seq = seq
            live.seq = row.seq
        self._live[row.id] = live
        return live

    def _snapshot(self, s: Session, rid: str, live: _Live) -> None:
        state = pickle.dumps(live.loc, protocol=pickle.HIGHEST_PROTOCOL)
        snap = s.get(SnapshotRow, rid)
        if snap is None:
            s.add(SnapshotRow(robot_id=rid, seq=live.seq, code_version=CODE_VERSION, state=state))
        else:
            snap.seq, snap.code_version, snap.state = live.seq, CODE_VERSION, state
        live.snapshot_seq = live.seq

    @staticmethod
    def _locked(s: Session, rid: str) -> RobotRow:
        row = s.scalars(select(RobotRow).where(RobotRow.id == rid).with_for_update()).one_or_none()
        if row is None:
            raise NotFound(f"There is no robot '{rid}'.")
        return row

    def add_measurements(self, rid: str, measurements: list[dict[str, Any]]) -> dict[str, Any]:
        """Apply and store a batch (time-ordered), all or nothing."""
        check_count(len(measurements), "measurements", self.settings.max_measurements)
        ts = [float(m["t"]) for m in measurements]
        if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
            k = next(i for i in range(1, len(ts)) if ts[i] < ts[i - 1])
            raise OutOfOrder(
                f"the measurements of a batch must be in time order (t = {ts[k]:g} s after {ts[k - 1]:g} s).", k + 1
            )
        limit = self.settings.max_time_jump
        with self._lock(rid):
            try:
                with self.write_session.begin() as s:
                    row = self._locked(s, rid)
                    live = self._bring_up(s, row)
                    clock = row.clock
                    entries: dict[float, dict[str, Any]] = {}
                    for i, m in enumerate(measurements, 1):
                        t = ts[i - 1]
                        if clock is not None and t - clock > limit:
                            raise TimeJump(
                                f"t = {t:g} s is {t - clock:g} s past the robot's clock ({clock:g} s), more than the "
                                f"{limit:g} s limit (max_time_jump); if the robot's clock was reset, POST "
                                f"/v1/robots/{rid}/reset first.",
                                i,
                            )
                        apply(live.loc, m, i)
                        clock = t if clock is None else max(clock, t)
                        if live.loc.trajectory:
                            e = live.loc.trajectory[-1]
                            entries[float(e["t"])] = e
                    seq0 = row.seq
                    s.add_all(
                        MeasurementRow(robot_id=rid, seq=seq0 + k, t=ts[k - 1], document=json.dumps(m))
                        for k, m in enumerate(measurements, 1)
                    )
                    self._write_trajectory(s, rid, entries, row.clock)
                    row.seq = live.seq = seq0 + len(measurements)
                    row.clock = clock
                    if live.seq - live.snapshot_seq >= self.settings.snapshot_every:
                        self._snapshot(s, rid, live)
            except BaseException:
                self._live.pop(rid, None)  # rebuilt from what is stored, at the next use
                raise
            stats = getattr(live.loc.ekf, "stats", None)
            return {
                "accepted": len(measurements),
                "measurements": live.seq,
                "pose": live.loc.pose(),
                "gates": {
                    "accepted": dict(getattr(stats, "accepted", {})),
                    "rejected": dict(getattr(stats, "rejected", {})),
                },
            }

    @staticmethod
    def _write_trajectory(s: Session, rid: str, entries: dict[float, dict[str, Any]], old_clock: float | None) -> None:
        for t, e in entries.items():
            doc = json.dumps(e)
            if old_clock is not None and t <= old_clock:  # the same time as the last stored entry: replaced
                got = s.scalars(
                    select(TrajectoryRow).where(TrajectoryRow.robot_id == rid, TrajectoryRow.t == t)
                ).first()
                if got is not None:
                    got.document = doc
                    continue
            s.add(TrajectoryRow(robot_id=rid, t=t, document=doc))

    def pose(self, rid: str) -> dict[str, Any]:
        with self._lock(rid):
            with self.session() as s:
                row = s.get(RobotRow, rid)
                if row is None:
                    self._live.pop(rid, None)
                    raise NotFound(f"There is no robot '{rid}'.")
                return self._bring_up(s, row).loc.pose()

    def reset(self, rid: str) -> dict[str, Any]:
        """Forget the robot's measurements, trajectory and filter: it starts again from its configuration."""
        with self._lock(rid):
            with self.write_session.begin() as s:
                row = self._locked(s, rid)
                self._drop_history(s, rid)
                row.generation, row.seq, row.clock = uuid.uuid4().hex, 0, None
                config = json.loads(row.config)
            self._live.pop(rid, None)
            return new_localizer(config).pose()

    def delete(self, rid: str) -> None:
        with self._lock(rid):
            with self.write_session.begin() as s:
                row = self._locked(s, rid)
                self._drop_history(s, rid)
                s.delete(row)
            self._live.pop(rid, None)

    @staticmethod
    def _drop_history(s: Session, rid: str) -> None:
        for table in (MeasurementRow, TrajectoryRow, SnapshotRow):
            s.execute(delete(table).where(table.robot_id == rid))

    def trajectory(
        self, rid: str, since: float | None, until: float | None, limit: int, after: str | None
    ) -> tuple[list[dict[str, Any]], str | None]:
        """Stored fused poses in time order within [since, until]."""
        stmt = select(TrajectoryRow).where(TrajectoryRow.robot_id == rid)
        if since is not None:
            stmt = stmt.where(TrajectoryRow.t >= since)
        if until is not None:
            stmt = stmt.where(TrajectoryRow.t <= until)
        if after:
            [t_after] = decode(after, 1)
            if not isinstance(t_after, (int, float)):
                raise Unprocessable("'after' is not a cursor this service gave.")
            stmt = stmt.where(TrajectoryRow.t > t_after)
        with self.session() as s:
            if s.get(RobotRow, rid) is None:
                raise NotFound(f"There is no robot '{rid}'.")
            rows = list(s.scalars(stmt.order_by(TrajectoryRow.t).limit(limit + 1)))
        more = len(rows) > limit
        rows = rows[:limit]
        return [json.loads(r.document) for r in rows], (encode(rows[-1].t) if more and rows else None)
