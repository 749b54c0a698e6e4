"""Robots: their configuration and accepted measurements in the database, their filters in memory,
rebuilt by replaying the stored measurements after a restart."""

from __future__ import annotations

import json
import threading

from sqlalchemy import select

from cadloc.robot.config import parse_config
from cadloc.robot.errors import OutOfOrder
from cadloc.robot.localizer import Localizer

from ..db import MeasurementRow, RobotRow
from ..settings import Settings
from .errors import Conflict, NotFound, check_count


class RobotStore:
    def __init__(self, settings: Settings, session) -> None:
        self.settings = settings
        self.session = session
        self._robots: dict[str, Localizer] = {}
        self._lock = threading.RLock()

    def create(self, doc: dict) -> dict:
        cfg = parse_config(doc)
        with self.session.begin() as s:
            if s.get(RobotRow, cfg.id) is not None:
                raise Conflict(f"A robot '{cfg.id}' exists already.")
            s.add(RobotRow(id=cfg.id, config=json.dumps(doc)))
        with self._lock:
            self._robots[cfg.id] = Localizer(cfg)
        return {"id": cfg.id, **cfg.to_dict()}

    def _robot(self, rid: str) -> Localizer:
        with self._lock:
            loc = self._robots.get(rid)
            if loc is not None:
                return loc
            with self.session() as s:
                r = s.get(RobotRow, rid)
                if r is None:
                    raise NotFound(f"There is no robot '{rid}'.")
                rows = s.scalars(
                    select(MeasurementRow).where(MeasurementRow.robot_id == rid).order_by(MeasurementRow.id)
                ).all()
                loc = Localizer(parse_config(json.loads(r.config)))
                for m in rows:  # a restart resumes where it was: replay what was accepted
                    loc.push(json.loads(m.document))
                loc.flush()
            self._robots[rid] = loc
            return loc

    def add_measurements(self, rid: str, measurements: list) -> dict:
        check_count(len(measurements), "measurements", self.settings.max_measurements)
        with self._lock:
            loc = self._robot(rid)
            for i, m in enumerate(measurements):
                loc.check(m, line=i + 1)  # all or nothing: the state moves only for a good batch
            ts = [float(m["t"]) for m in measurements]
            if ts != sorted(ts):
                raise OutOfOrder("The measurements of a batch must be in time order.")
            with self.session.begin() as s:
                for m in measurements:
                    s.add(MeasurementRow(robot_id=rid, document=json.dumps(m)))
            for m in measurements:
                loc.push(m)
            loc.flush()
            return {
                "accepted": len(measurements),
                "gates": {"accepted": loc.ekf.stats.accepted, "rejected": loc.ekf.stats.rejected},
            }

    def pose(self, rid: str) -> dict:
        with self._lock:
            return self._robot(rid).pose()
