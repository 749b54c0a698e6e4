"""IMU attitude and stationarity.

Roll and pitch (a ramp, a tilted mounting) come from the `imufusion` library's AHRS (x-io's Fusion, a
revised Madgwick filter in C, east-north-up); its yaw is not used by the planar filter, which takes the
gyro's yaw rate itself with its bias in the state. A Fusion object is a C struct: `Attitude` pickles it
by its settings and quaternion, which is its whole state once the start-up ramp is skipped and the
rejection features are off (they are), so a restored filter continues bit for bit.

Stationarity belongs to the wheels as much as to the IMU: driving straight at constant speed the gyro
reads only its bias and the accelerometer reads g, so an IMU-only detector says "stationary" on a
moving robot. `StationaryDetector` asks for still wheels (no tick change, a zero twist) for a while *and*
a quiet IMU (gyro under a rate, accelerometer near g: a humming motor's vibration passes).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

GRAVITY = 9.80665
_DEG = 180.0 / math.pi
_G = 1.0 / GRAVITY


class Attitude:
    """The Fusion AHRS over successive IMU samples in base_link (rad/s, m/s^2); quaternions at module
    edges are x, y, z, w (Fusion's own order is w, x, y, z)."""

    def __init__(self, gain: float = 0.5) -> None:
        self.gain = gain
        self._ahrs: Any = None
        self._t: float | None = None
        self._period = 0.0
        # the world's up direction in base_link (the third row of R_world_base): (-sin p, sin r cos p, cos r cos p)
        self.g0 = 0.0
        self.g1 = 0.0
        self.g2 = 1.0
        self.ready = False

    def _new(self) -> Any:
        import imufusion

        a = imufusion.Ahrs()
        s = imufusion.AhrsSettings()
        s.convention = imufusion.CONVENTION_NWU  # x forward, y left, z up: REP-103's base_link
        s.gain = self.gain
        s.gyroscope_range = 0.0  # no over-range recovery, no acceleration or magnetic rejection:
        s.acceleration_rejection = 0.0  # then the quaternion is the whole state
        s.magnetic_rejection = 0.0
        s.rejection_timeout = 0
        a.set_settings(s)
        return a

    def update(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> None:
        if self._ahrs is None:
            self._ahrs = self._new()
            x, y, z, w = _tilt_quaternion(ax, ay, az)
            self._ahrs.set_quaternion(np.array([w, x, y, z]))
            self._ahrs.skip_startup()
            self._t = t
            self._refresh()
            self.ready = True
            return
        dt = t - (self._t if self._t is not None else t)
        self._t = t
        if dt <= 0.0:
            return
        if abs(dt - self._period) > 1e-9:  # a new rate, not the rounding of the stamps
            self._ahrs.set_sample_period(dt)
            self._period = dt
        a = self._ahrs
        a.update_no_magnetometer((gx * _DEG, gy * _DEG, gz * _DEG), (ax * _G, ay * _G, az * _G))
        w, x, y, z = a.get_quaternion().tolist()
        self.g0 = 2.0 * (x * z - w * y)
        self.g1 = 2.0 * (y * z + w * x)
        self.g2 = 1.0 - 2.0 * (x * x + y * y)

    def _refresh(self) -> None:
        w, x, y, z = self._ahrs.get_quaternion().tolist()
        self.g0 = 2.0 * (x * z - w * y)
        self.g1 = 2.0 * (y * z + w * x)
        self.g2 = 1.0 - 2.0 * (x * x + y * y)

    @property
    def roll(self) -> float:
        return math.atan2(self.g1, self.g2)

    @property
    def pitch(self) -> float:
        return math.atan2(-self.g0, math.hypot(self.g1, self.g2))

    @property
    def rotation(self) -> Rotation | None:
        if self._ahrs is None:
            return None
        w, x, y, z = (float(v) for v in self._ahrs.get_quaternion())
        return Rotation.from_quat([x, y, z, w])

    def roll_pitch(self) -> tuple[float, float] | None:
        return (self.roll, self.pitch) if self.ready else None

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        q = None if self._ahrs is None else [float(v) for v in self._ahrs.get_quaternion()]
        d["_ahrs"] = q
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        q = d.pop("_ahrs")
        self.__dict__.update(d)
        self._ahrs = None
        if q is not None:
            self._ahrs = self._new()
            self._ahrs.set_quaternion(np.array(q, dtype=np.float32))
            self._ahrs.skip_startup()
            if self._period:
                self._ahrs.set_sample_period(self._period)


def _tilt_quaternion(ax: float, ay: float, az: float) -> NDArray[np.float64]:
    """The attitude (x, y, z, w) whose gravity direction matches a resting accelerometer reading."""
    if math.hypot(ax, ay, az) < 1e-9:
        return np.array([0.0, 0.0, 0.0, 1.0])
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    q: NDArray[np.float64] = Rotation.from_euler("xyz", [roll, pitch, 0.0]).as_quat()
    return q


class StationaryDetector:
    """Stationary when the wheels have been still (zero tick change or zero twist) for `still_time`
    seconds up to a reading no older than `wheel_timeout`, and the IMU is quiet: the running RMS (over
    about `window` samples) of the gyro norm under `gyro_max` (rad/s, bias included) and of the
    accelerometer norm's distance to g under `accel_tol` (m/s^2), so a humming motor's vibration passes.
    Without any wheel source the robot never counts as stationary."""

    def __init__(
        self,
        window: int = 10,
        gyro_max: float = 0.05,
        accel_tol: float = 0.6,
        still_time: float = 0.3,
        wheel_timeout: float = 0.25,
        require_wheels: bool = True,
    ) -> None:
        self.require_wheels = require_wheels  # False: the IMU alone decides (the v1 detector, for comparison)
        self.window = window
        self.gyro_max2 = gyro_max * gyro_max
        self.accel_tol2 = accel_tol * accel_tol
        self.alpha = 1.0 / window
        self.still_time = still_time
        self.wheel_timeout = wheel_timeout
        self.samples = 0
        self.gyro_ms = 0.0  # running means (time constant `window` samples) of |gyro|^2 and (|accel| - g)^2
        self.accel_ms = 0.0
        self.wheel_t: float | None = None  # time of the last wheel or twist reading
        self.still_since: float | None = None  # since when the wheels have not moved

    def wheels(self, t: float, moved: bool) -> None:
        """A wheel reading at t: `moved` if any wheel turned since the previous one (or the twist is not
        zero)."""
        if moved:
            self.still_since = None
        elif self.still_since is None:
            self.still_since = self.wheel_t if self.wheel_t is not None else t
        self.wheel_t = t

    def imu(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> bool:
        """Count an IMU sample; whether the robot is stationary now."""
        k = self.alpha
        da = math.sqrt(ax * ax + ay * ay + az * az) - GRAVITY
        self.accel_ms += k * (da * da - self.accel_ms)
        self.gyro_ms += k * (gx * gx + gy * gy + gz * gz - self.gyro_ms)
        self.samples += 1
        if self.gyro_ms >= self.gyro_max2 or self.accel_ms >= self.accel_tol2:
            return False
        return self.stationary(t)

    @property
    def quiet(self) -> bool:
        return self.samples >= self.window and self.gyro_ms < self.gyro_max2 and self.accel_ms < self.accel_tol2

    def stationary(self, t: float) -> bool:
        if not self.quiet:
            return False
        if not self.require_wheels:
            return True
        return (
            self.still_since is not None
            and self.wheel_t is not None
            and t - self.wheel_t <= self.wheel_timeout
            and t - self.still_since >= self.still_time
        )
