"""The measurement documents (contract v1 and v2) checked once, at the edge, into typed records.

`parse_measurement(doc, config, line)` raises InvalidMeasurement with one sentence naming the field
(and the log line) or returns a record the filter trusts. Numbers are finite and bounded where physics
bounds them (an encoder count fits in 62 bits, a gyro reads under 1000 rad/s, a time is within 1e10 s),
so no later arithmetic can overflow or hit a math domain error.

Types: wheel_ticks (cumulative counts), joint_states (cumulative wheel angles in rad, as ROS publishes
them), odometry (a body-frame twist, REP-105), imu (rates, specific force, optionally an absolute
orientation), marker, pose_fix, position_fix, scan, rf.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from .config import MAX_ABS, FloatArray, RobotConfig
from .errors import InvalidMeasurement

TYPES = ("wheel_ticks", "joint_states", "odometry", "imu", "marker", "pose_fix", "position_fix", "scan", "rf")
MAX_T = 1e10  # s: ROS epoch stamps (about 1.7e9 s) pass
MAX_TICKS = 2**62
MAX_RATE = 1e3  # rad/s
MAX_ACCEL = 1e4  # m/s^2
MAX_SPEED = 1e3  # m/s
MAX_VARIANCE = 1e12
MAX_BEAMS = 100_000
DEFAULT_MARKER_COV = np.diag([0.02**2, 0.02**2, np.deg2rad(2.0) ** 2])


class WheelTicks(NamedTuple):
    t: float
    left: int
    right: int


class JointStates(NamedTuple):
    t: float
    left: float  # rad, cumulative
    right: float


class Odometry(NamedTuple):
    t: float
    vx: float
    vy: float
    vz: float
    wz: float | None
    var: tuple[float, float, float] | None  # variances of vx, vy, wz


class Imu(NamedTuple):
    t: float
    gx: float
    gy: float
    gz: float
    ax: float
    ay: float
    az: float
    orientation: tuple[float, float, float, float] | None  # x, y, z, w (east-north-up)
    yaw_var: float | None


class Marker(NamedTuple):
    t: float
    marker_id: str
    x: float
    y: float
    yaw: float
    cov: FloatArray


class PoseFix(NamedTuple):
    t: float
    x: float
    y: float
    yaw: float
    cov: FloatArray


class PositionFix(NamedTuple):
    t: float
    x: float
    y: float
    cov: FloatArray


class Scan(NamedTuple):
    t: float
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: FloatArray


class RF(NamedTuple):
    t: float
    request: dict[str, Any]


Measurement = WheelTicks | JointStates | Odometry | Imu | Marker | PoseFix | PositionFix | Scan | RF
# the order in which measurements of one time are processed: the IMU, then wheels and twists, then fixes
RANK: dict[type, int] = {Imu: 0, WheelTicks: 1, JointStates: 1, Odometry: 1}


def _bad(v: Any, what: str, line: int | None, bound: float) -> InvalidMeasurement:
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > bound:
        return InvalidMeasurement(
            f"'{what}' must be at most {bound:g} in magnitude, not an integer of {len(str(v))} digits.", line
        )
    if isinstance(v, float) and math.isfinite(v):
        return InvalidMeasurement(f"'{what}' must be at most {bound:g} in magnitude, not {v!r}.", line)
    return InvalidMeasurement(f"'{what}' must be a finite number, not {v!r}.", line)


def num(v: Any, what: str, line: int | None, bound: float = MAX_ABS) -> float:
    """A finite number within +-bound (NaN fails both comparisons), as a float."""
    tv = type(v)
    if (tv is float or tv is int) and -bound <= v <= bound:
        return float(v)
    if tv is not float and tv is not int and isinstance(v, float | int | np.floating | np.integer):
        if not isinstance(v, bool | np.bool_):  # numpy scalars and float/int subclasses
            return num(
                v.item() if isinstance(v, np.generic) else (float(v) if isinstance(v, float) else int(v)),
                what,
                line,
                bound,
            )
    raise _bad(v, what, line, bound)


def _vec3(v: Any, what: str, line: int | None, bound: float) -> tuple[float, float, float]:
    if type(v) is not list or len(v) != 3:
        raise InvalidMeasurement(f"'{what}' must be a list of 3 numbers.", line)
    return num(v[0], what, line, bound), num(v[1], what, line, bound), num(v[2], what, line, bound)


def covariance(v: Any, n: int, what: str, line: int | None, default: FloatArray | None = None) -> FloatArray:
    """A symmetric positive definite n x n matrix with entries under 1e12."""
    if v is None:
        if default is None:
            raise InvalidMeasurement(f"'{what}' is missing.", line)
        return default
    ok = type(v) is list and len(v) == n and all(type(r) is list and len(r) == n for r in v)
    if ok:
        try:
            rows = [[num(x, what, line, MAX_VARIANCE) for x in r] for r in v]
        except InvalidMeasurement:
            ok = False
    if not ok:
        raise InvalidMeasurement(f"'{what}' must be a finite {n}x{n} matrix (entries at most 1e12).", line)
    c: FloatArray = np.array(rows, float)
    c = 0.5 * (c + c.T)
    if np.linalg.eigvalsh(c).min() <= 0:
        raise InvalidMeasurement(f"'{what}' must be positive definite.", line)
    return c


def _int(v: Any, what: str, line: int | None) -> int:
    if type(v) is not int:
        raise InvalidMeasurement(f"'{what}' must be an integer encoder count, not {v!r}.", line)
    if not -MAX_TICKS <= v <= MAX_TICKS:
        raise InvalidMeasurement(
            f"'{what}' must be an encoder count under 2^62, not an integer of {len(str(v))} digits.", line
        )
    return v


def _ros_cov6(v: Any, what: str, line: int | None, rows: tuple[int, int, int]) -> FloatArray:
    """A 6x6 covariance (ROS order) reduced to the planar rows, or a 3x3 one as it is."""
    if type(v) is list and len(v) == 6:
        full = [r for r in v if type(r) is list and len(r) == 6]
        if len(full) != 6:
            raise InvalidMeasurement(f"'{what}' must be a 6x6 (ROS order) or 3x3 matrix.", line)
        v = [[full[i][j] for j in rows] for i in rows]
    return covariance(v, 3, what, line)


def parse_measurement(m: Any, config: RobotConfig, line: int | None = None) -> Measurement:
    """Check a measurement document and return its typed record (see the module docstring)."""
    if type(m) is not dict:
        raise InvalidMeasurement("a measurement must be a JSON object.", line)
    kind = m.get("type")
    t = num(m.get("t"), "t", line, MAX_T)
    if kind == "imu":
        gx, gy, gz = _vec3(m.get("gyro"), "gyro", line, MAX_RATE)
        ax, ay, az = _vec3(m.get("accel"), "accel", line, MAX_ACCEL)
        if m.get("mag") is not None:
            _vec3(m["mag"], "mag", line, 1e9)
        q = m.get("orientation")
        if q is None:
            return Imu(t, gx, gy, gz, ax, ay, az, None, None)
        if type(q) is not list or len(q) != 4:
            raise InvalidMeasurement("'orientation' must be a quaternion [x, y, z, w].", line)
        qq = tuple(num(v, "orientation", line, 2.0) for v in q)
        n = math.sqrt(sum(v * v for v in qq))
        if abs(n - 1.0) > 1e-3:
            raise InvalidMeasurement(f"'orientation' must be a unit quaternion, not of norm {n:.6g}.", line)
        oc = m.get("orientation_covariance")
        yaw_var: float | None = None
        if oc is not None:
            if type(oc) is list and len(oc) == 9 and oc[0] == -1:  # ROS: "not provided"
                return Imu(t, gx, gy, gz, ax, ay, az, None, None)
            if type(oc) is list and len(oc) == 9:
                oc = [oc[0:3], oc[3:6], oc[6:9]]
            if type(oc) is list and oc and type(oc[0]) is list and oc[0] and oc[0][0] == -1:
                return Imu(t, gx, gy, gz, ax, ay, az, None, None)
            yaw_var = float(covariance(oc, 3, "orientation_covariance", line)[2, 2])
        return Imu(t, gx, gy, gz, ax, ay, az, (qq[0] / n, qq[1] / n, qq[2] / n, qq[3] / n), yaw_var)
    if kind == "wheel_ticks" or kind == "joint_states":
        if not config.has_wheels or (kind == "wheel_ticks" and config.ticks_per_rev is None):
            need = "'wheel_radius', 'wheel_base'" + (" and 'ticks_per_rev'" if kind == "wheel_ticks" else "")
            raise InvalidMeasurement(f"{kind} need {need} in the robot's configuration.", line)
        if kind == "wheel_ticks":
            return WheelTicks(t, _int(m.get("left"), "left", line), _int(m.get("right"), "right", line))
        return JointStates(t, num(m.get("left"), "left", line, 1e12), num(m.get("right"), "right", line, 1e12))
    if kind == "odometry":
        vx = num(m.get("vx"), "vx", line, MAX_SPEED)
        vy = num(m.get("vy", 0.0), "vy", line, MAX_SPEED)
        vz = num(m.get("vz", 0.0), "vz", line, MAX_SPEED)
        wz = None if m.get("wz") is None else num(m["wz"], "wz", line, MAX_RATE)
        var = None
        if m.get("covariance") is not None:
            c = _ros_cov6(m["covariance"], "covariance", line, (0, 1, 5))
            var = (float(c[0, 0]), float(c[1, 1]), float(c[2, 2]))
        return Odometry(t, vx, vy, vz, wz, var)
    if kind == "marker":
        mid = str(m.get("marker_id"))
        if mid not in config.markers:
            raise InvalidMeasurement(f"marker {m.get('marker_id')!r} is not in the robot's marker map.", line)
        x, y = num(m.get("x"), "x", line), num(m.get("y"), "y", line)
        yaw = num(m.get("yaw"), "yaw", line, 1e3)
        return Marker(t, mid, x, y, yaw, covariance(m.get("covariance"), 3, "covariance", line, DEFAULT_MARKER_COV))
    if kind == "pose_fix":
        x, y = num(m.get("x"), "x", line), num(m.get("y"), "y", line)
        yaw = num(m.get("yaw"), "yaw", line, 1e3)
        return PoseFix(t, x, y, yaw, _ros_cov6(m.get("covariance"), "covariance", line, (0, 1, 5)))
    if kind == "position_fix":
        x, y = num(m.get("x"), "x", line), num(m.get("y"), "y", line)
        return PositionFix(t, x, y, covariance(m.get("covariance"), 2, "covariance", line))
    if kind == "scan":
        if config.map is None:
            raise InvalidMeasurement("a scan needs a map in the robot's configuration.", line)
        a0 = num(m.get("angle_min"), "angle_min", line, 100.0)
        da = num(m.get("angle_increment"), "angle_increment", line, 10.0)
        rmax = num(m.get("range_max"), "range_max", line, 1e4)
        rmin = num(m.get("range_min", 0.0), "range_min", line, 1e4)
        r = m.get("ranges")
        if type(r) is not list or not 0 < len(r) <= MAX_BEAMS:
            raise InvalidMeasurement(f"'ranges' must be a non-empty list of at most {MAX_BEAMS} numbers.", line)
        if not all((type(v) is float or type(v) is int) or v is None for v in r):
            raise InvalidMeasurement("'ranges' must hold numbers (inf or NaN for no return).", line)
        ranges = np.array([np.nan if v is None else v for v in r], dtype=float)
        return Scan(t, a0, da, rmin, rmax, ranges)
    if kind == "rf":
        from .rf import parse_request

        parse_request(m, _grid_or_none(config))  # checks only: the cast it builds is made again when used
        return RF(t, m)
    raise InvalidMeasurement(f"unknown measurement type {kind!r}; known: {', '.join(TYPES)}.", line)


def _grid_or_none(config: RobotConfig) -> Any:
    if config.map is None:
        return None
    from .grid import Grid

    return Grid(config.map)
