"""The localization pipeline over a stream of contract measurements: validation, a small reorder
buffer, odometry + gyro prediction, fixes, and the fused trajectory (one entry per measurement time).

Measurements (contract): wheel_ticks, imu, marker, pose_fix, position_fix, scan (against the configured
map), rf (the single-receiver method; the robot is the emitter). A bad measurement raises a specific
error naming its line and leaves the filter as it was.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .attitude import Attitude, StationaryDetector
from .config import RobotConfig
from .ekf import FilterNoise, PlanarEKF
from .errors import InvalidMeasurement, OutOfOrder
from .odometry import WheelOdometry

TYPES = ("wheel_ticks", "imu", "marker", "pose_fix", "position_fix", "scan", "rf")
DEFAULT_MARKER_COV = np.diag([0.02**2, 0.02**2, np.deg2rad(2.0) ** 2])
GYRO_VAR = 1e-4  # (rad/s)^2: one gyro reading's variance, for the bias while stationary
GLOBAL_SEARCH_VARIANCE = 1.0  # m^2: a position prior this vague sends the next scan to a global search


def _finite(v: Any, what: str, line: int | None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InvalidMeasurement(f"'{what}' must be a finite number, not {v!r}.", line)
    return float(v)


def _vector(v: Any, n: int, what: str, line: int | None) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise InvalidMeasurement(f"'{what}' must be a list of {n} numbers.", line)
    return np.array([_finite(x, what, line) for x in v])


def _cov(v: Any, n: int, what: str, line: int | None, default=None) -> np.ndarray:
    if v is None:
        if default is None:
            raise InvalidMeasurement(f"'{what}' is missing.", line)
        return default
    c = np.asarray(v, float) if isinstance(v, list) else np.zeros(0)
    if c.shape != (n, n) or not np.isfinite(c).all():
        raise InvalidMeasurement(f"'{what}' must be a finite {n}x{n} matrix.", line)
    c = 0.5 * (c + c.T)
    if np.linalg.eigvalsh(c).min() <= 0:
        raise InvalidMeasurement(f"'{what}' must be positive definite.", line)
    return c


@dataclass(order=True)
class _Queued:
    t: float
    seq: int
    m: dict = field(compare=False)
    line: int | None = field(compare=False, default=None)


class Localizer:
    """Feed measurements with `push` (validated at once), read `trajectory`; `flush` at the end.

    Measurements wait `buffer` seconds so that slightly late ones are still processed in time order;
    one older than what was already processed raises OutOfOrder."""

    def __init__(
        self,
        config: RobotConfig,
        noise: FilterNoise | None = None,
        gate: bool = True,
        buffer: float = 0.2,
        use_gyro: bool = True,
        filter_class=PlanarEKF,
    ) -> None:
        self.config = config
        self.ekf = filter_class(config.initial_pose.array(), config.initial_covariance, noise, gate)
        self.odometry = WheelOdometry(config)
        self.attitude = Attitude()
        self.stationary = StationaryDetector()
        self.buffer = buffer
        self.use_gyro = use_gyro
        self._queue: list[_Queued] = []
        self._seq = 0
        self._done_t = -math.inf
        self._last_imu: tuple[float, float] | None = None  # (t, gyro z)
        self._gyro_integral = 0.0
        self._gyro_dt = 0.0
        self._grid = None
        self._speed = 0.0  # m/s from the last two wheel readings, to move between them
        self._last_ticks_t: float | None = None
        self._ahead = 0.0  # distance already moved by that speed since the last reading
        self.trajectory: list[dict] = []

    # --------------------------------------------------------------------------------- intake
    def check(self, m: Any, line: int | None = None) -> None:
        """Raise what `push` would raise for this measurement, without changing anything."""
        self._validate(m, line)
        if float(m["t"]) < self._done_t:
            raise OutOfOrder(
                f"measurement at t = {float(m['t']):g} s is older than the last processed one "
                f"({self._done_t:g} s) by more than the {self.buffer:g} s buffer.",
                line,
            )

    def push(self, m: Any, line: int | None = None) -> None:
        self._validate(m, line)
        t = float(m["t"])
        if t < self._done_t:
            raise OutOfOrder(
                f"measurement at t = {t:g} s is older than the last processed one "
                f"({self._done_t:g} s) by more than the {self.buffer:g} s buffer.",
                line,
            )
        heapq.heappush(self._queue, _Queued(t, self._seq, m, line))
        self._seq += 1
        newest = max(q.t for q in self._queue)
        while self._queue and self._queue[0].t <= newest - self.buffer:
            self._process_next()

    def flush(self) -> None:
        while self._queue:
            self._process_next()

    def _validate(self, m: Any, line: int | None) -> None:
        if not isinstance(m, dict):
            raise InvalidMeasurement("a measurement must be a JSON object.", line)
        kind = m.get("type")
        if kind not in TYPES:
            raise InvalidMeasurement(f"unknown measurement type {kind!r}; known: {', '.join(TYPES)}.", line)
        _finite(m.get("t"), "t", line)
        if kind == "wheel_ticks":
            for k in ("left", "right"):
                if isinstance(m.get(k), bool) or not isinstance(m.get(k), int):
                    raise InvalidMeasurement(f"'{k}' must be an integer encoder count.", line)
        elif kind == "imu":
            _vector(m.get("gyro"), 3, "gyro", line)
            _vector(m.get("accel"), 3, "accel", line)
            if m.get("mag") is not None:
                _vector(m["mag"], 3, "mag", line)
        elif kind == "marker":
            if str(m.get("marker_id")) not in self.config.markers:
                raise InvalidMeasurement(f"marker {m.get('marker_id')!r} is not in the robot's marker map.", line)
            for k in ("x", "y", "yaw"):
                _finite(m.get(k), k, line)
            _cov(m.get("covariance"), 3, "covariance", line, DEFAULT_MARKER_COV)
        elif kind == "pose_fix":
            for k in ("x", "y", "yaw"):
                _finite(m.get(k), k, line)
            _cov(m.get("covariance"), 3, "covariance", line)
        elif kind == "position_fix":
            for k in ("x", "y"):
                _finite(m.get(k), k, line)
            _cov(m.get("covariance"), 2, "covariance", line)
        elif kind == "scan":
            if self.config.map is None:
                raise InvalidMeasurement("a scan needs a map in the robot's configuration.", line)
            for k in ("angle_min", "angle_increment", "range_max"):
                _finite(m.get(k), k, line)
            if not isinstance(m.get("ranges"), list) or not m["ranges"]:
                raise InvalidMeasurement("'ranges' must be a non-empty list.", line)
        elif kind == "rf":
            from .rf import parse_request

            parse_request(m, self._map_grid())

    # ------------------------------------------------------------------------------ processing
    def _map_grid(self):
        if self._grid is None and self.config.map is not None:
            from .grid import Grid

            self._grid = Grid(self.config.map)
        return self._grid

    def _process_next(self) -> None:
        q = heapq.heappop(self._queue)
        m, t = q.m, q.t
        kind = m["type"]
        if kind == "wheel_ticks":
            inc = self.odometry.increment(m["left"], m["right"])
            if inc is not None:
                dc, dphi = inc
                self._predict(dc - self._ahead, dphi)
                if self._last_ticks_t is not None and t > self._last_ticks_t:
                    self._speed = dc / (t - self._last_ticks_t)
            self._ahead = 0.0
            self._last_ticks_t = t
        elif kind == "imu":
            self._imu(t, m)
        else:
            self._predict(0.0, 0.0)  # bring the heading up to date with the gyro first
            self._fix(kind, m, q.line)
        self._done_t = t
        self._record(t)

    def _predict(self, dc: float, dphi: float) -> None:
        if self.use_gyro and self._last_imu is not None:
            if self._gyro_dt > 0 or dc != 0:
                self.ekf.predict(dc, dphi, self._gyro_integral, self._gyro_dt)
        elif dc != 0 or dphi != 0:
            self.ekf.predict(dc, dphi, None, 0.0)
        self._gyro_integral = 0.0
        self._gyro_dt = 0.0

    def _imu(self, t: float, m: dict) -> None:
        gyro = np.asarray(m["gyro"], float)
        accel = np.asarray(m["accel"], float)
        self.attitude.update(t, gyro, accel, None if m.get("mag") is None else np.asarray(m["mag"], float))
        if self._last_imu is not None:
            t0, w0 = self._last_imu
            dt = t - t0
            if dt > 0:
                self._gyro_integral += 0.5 * (w0 + gyro[2]) * dt
                self._gyro_dt += dt
        self._last_imu = (t, float(gyro[2]))
        if self.use_gyro:
            # between wheel readings, move on at the last wheel speed (the next reading settles the rest)
            step = self._speed * self._gyro_dt if self._last_ticks_t is not None else 0.0
            self._predict(step, 0.0)
            self._ahead += step
            if self.stationary.update(gyro, accel):
                self.ekf.update_bias(float(gyro[2]), GYRO_VAR)

    def _fix(self, kind: str, m: dict, line: int | None) -> None:
        if kind == "pose_fix":
            self.ekf.update_pose([m["x"], m["y"], m["yaw"]], np.asarray(m["covariance"], float))
        elif kind == "position_fix":
            self.ekf.update_position([m["x"], m["y"]], np.asarray(m["covariance"], float))
        elif kind == "marker":
            mk = self.config.markers[str(m["marker_id"])]
            cov = _cov(m.get("covariance"), 3, "covariance", line, DEFAULT_MARKER_COV)
            self.ekf.update_marker([m["x"], m["y"], m["yaw"]], cov, mk.array())
        elif kind == "scan":
            from .scan import global_search, match, scan_points

            sensor = self.config.sensors.get("lidar")
            pts = scan_points(
                m["angle_min"],
                m["angle_increment"],
                m["ranges"],
                m["range_max"],
                sensor.array() if sensor else (0.0, 0.0, 0.0),
            )
            try:
                if self.ekf.P[0, 0] + self.ekf.P[1, 1] > GLOBAL_SEARCH_VARIANCE:  # lost or unknown start
                    res = global_search(self._map_grid(), pts)
                    self.ekf.reset(res.pose, res.covariance + np.diag([1e-4, 1e-4, 1e-4]))
                    self.ekf.stats.count("scan_global", True)
                    return
                res = match(self._map_grid(), pts, self.ekf.x[:3])
            except ValueError:
                self.ekf.stats.count("scan", False)
                return
            self.ekf.update_pose(res.pose, res.covariance + np.diag([1e-4, 1e-4, 1e-4]), source="scan")
        elif kind == "rf":
            from .errors import RFGeometryError
            from .rf import localize, parse_request

            try:
                fix = localize(**parse_request(m, self._map_grid()))
            except RFGeometryError:
                self.ekf.stats.count("rf", False)
                return
            self.ekf.update_position(fix.position, fix.covariance, source="rf")

    def _record(self, t: float) -> None:
        x = self.ekf.x
        entry = {
            "t": t,
            "x": float(x[0]),
            "y": float(x[1]),
            "yaw": float(x[2]),
            "covariance": self.ekf.P[:3, :3].tolist(),
            "gyro_bias": float(x[3]),
        }
        if self.trajectory and self.trajectory[-1]["t"] == t:
            self.trajectory[-1] = entry
        else:
            self.trajectory.append(entry)

    @property
    def roll_pitch(self) -> tuple[float, float] | None:
        """The IMU's roll and pitch (rad) from the AHRS, if any IMU sample came."""
        return self.attitude.roll_pitch()

    def pose(self) -> dict:
        x = self.ekf.x
        return {
            "t": self._done_t if self._done_t > -math.inf else None,
            "x": float(x[0]),
            "y": float(x[1]),
            "yaw": float(x[2]),
            "covariance": self.ekf.P[:3, :3].tolist(),
        }
