"""IMU attitude and stationarity.

Roll and pitch (a ramp, a tilted mounting) come from the `ahrs` library's Madgwick gradient-descent
filter; its yaw is not used by the planar filter (that takes the gyro's yaw rate itself, with its bias
in the state). A stationary detector (gyro and accelerometer quiet over a window) gates any use of the
accelerometer for motion, and lets the filter observe the gyro bias while the robot stands still.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

GRAVITY = 9.80665


class Attitude:
    """Madgwick AHRS over successive IMU samples; quaternions at module edges are x, y, z, w."""

    def __init__(self, gain: float = 0.033) -> None:
        from ahrs.filters import Madgwick

        self._filter = Madgwick(gain=gain)
        self._q = None  # ahrs order: w, x, y, z
        self._t = None

    def update(self, t: float, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray | None = None) -> None:
        if self._q is None:
            self._q = _tilt_quaternion(accel)
            self._t = t
            return
        dt = t - self._t
        self._t = t
        if dt <= 0:
            return
        self._filter.Dt = dt
        if mag is not None and np.linalg.norm(mag) > 0:
            self._q = self._filter.updateMARG(self._q, gyr=gyro, acc=accel, mag=mag, dt=dt)
        else:
            self._q = self._filter.updateIMU(self._q, gyr=gyro, acc=accel, dt=dt)

    @property
    def rotation(self) -> Rotation | None:
        if self._q is None:
            return None
        w, x, y, z = self._q
        return Rotation.from_quat([x, y, z, w])

    def roll_pitch(self) -> tuple[float, float] | None:
        r = self.rotation
        if r is None:
            return None
        roll, pitch, _ = r.as_euler("xyz")
        return float(roll), float(pitch)


def _tilt_quaternion(accel: np.ndarray) -> np.ndarray:
    """The attitude (w, x, y, z) whose gravity direction matches a resting accelerometer reading."""
    a = np.asarray(accel, float)
    n = np.linalg.norm(a)
    if n < 1e-9:
        return np.array([1.0, 0, 0, 0])
    roll = np.arctan2(a[1], a[2])
    pitch = np.arctan2(-a[0], np.hypot(a[1], a[2]))
    x, y, z, w = Rotation.from_euler("xyz", [roll, pitch, 0.0]).as_quat()
    return np.array([w, x, y, z])


class StationaryDetector:
    """Stationary when, over the last `window` samples, the gyro norm stays under `gyro_max` (rad/s)
    and the accelerometer norm within `accel_tol` (m/s^2) of gravity with little spread."""

    def __init__(self, window: int = 10, gyro_max: float = 0.03, accel_tol: float = 0.3) -> None:
        self.gyro = deque(maxlen=window)
        self.accel = deque(maxlen=window)
        self.gyro_max = gyro_max
        self.accel_tol = accel_tol

    def update(self, gyro: np.ndarray, accel: np.ndarray) -> bool:
        self.gyro.append(float(np.linalg.norm(gyro)))
        self.accel.append(float(np.linalg.norm(accel)))
        if len(self.gyro) < self.gyro.maxlen:
            return False
        a = np.array(self.accel)
        return (
            max(self.gyro) < self.gyro_max and abs(a.mean() - GRAVITY) < self.accel_tol and a.std() < self.accel_tol / 3
        )
