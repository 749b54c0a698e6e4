"""Unicycle and differential-drive kinematics (metres, radians, seconds)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def wheel_speeds(v: float, omega: float, wheel_radius: float, wheel_base: float) -> tuple[float, float]:
    """Wheel angular speeds (right, left) in rad/s for body speed v (m/s) and turn rate omega (rad/s):
    Vr = (2v + omega L) / 2R, Vl = (2v - omega L) / 2R."""
    return ((2 * v + omega * wheel_base) / (2 * wheel_radius), (2 * v - omega * wheel_base) / (2 * wheel_radius))


def body_speeds(w_right: float, w_left: float, wheel_radius: float, wheel_base: float) -> tuple[float, float]:
    """(v, omega) from the wheels' angular speeds: the inverse of `wheel_speeds`."""
    return (wheel_radius * (w_right + w_left) / 2, wheel_radius * (w_right - w_left) / wheel_base)


def unicycle_step(pose: NDArray[np.float64], distance: float, dyaw: float) -> NDArray[np.float64]:
    """Move (x, y, yaw) by `distance` along the arc midpoint heading and turn by `dyaw`."""
    x, y, yaw = pose
    mid = yaw + dyaw / 2
    return np.array([x + distance * np.cos(mid), y + distance * np.sin(mid), float(wrap(yaw + dyaw))])


def wrap(a: float | NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle(s) into [-pi, pi)."""
    return np.asarray((np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi, float)
