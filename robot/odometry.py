"""Wheel odometry from cumulative encoder counts (with counter wrap-around) or cumulative wheel angles
(ROS joint states, rad), and its motion-noise model.

D = r * dtheta per wheel (dtheta = 2 pi ticks / N for counts), Dc = (Dr + Dl) / 2, dphi = (Dr - Dl) / L.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import RobotConfig


@dataclass(frozen=True)
class OdometryNoise:
    """Variance of an increment: Dc grows with distance (`k_dist` m^2 per m) and turning; dphi with
    turning (`k_turn` rad^2 per rad) and distance (`k_drift` rad^2 per m, e.g. unequal wheels).
    `twist_speed` (m^2/s^2) and `twist_rate` (rad^2/s^2) are a twist's variances when it gives none."""

    k_dist: float = 1e-4
    k_turn: float = 1e-3
    k_drift: float = 4e-4
    floor: float = 1e-10
    twist_speed: float = 1e-4
    twist_rate: float = 1e-4

    def distance_var(self, dc: float, dphi: float) -> float:
        return self.k_dist * abs(dc) + 1e-5 * abs(dphi) + self.floor

    def turn_var(self, dc: float, dphi: float) -> float:
        return self.k_turn * abs(dphi) + self.k_drift * abs(dc) + self.floor


class WheelOdometry:
    """Turns cumulative (left, right) counts or angles into (Dc, dphi) increments."""

    def __init__(self, config: RobotConfig) -> None:
        self.radius_left = config.radius_left
        self.radius_right = config.radius_right
        self.base = config.wheel_base or 1.0
        self.rad_per_tick = 2 * math.pi / config.ticks_per_rev if config.ticks_per_rev else 0.0
        self.modulus = 2**config.encoder_bits if config.encoder_bits else None
        self.last_ticks: tuple[int, int] | None = None
        self.last_angles: tuple[float, float] | None = None

    def _delta(self, now: int, before: int) -> int:
        d = now - before
        if self.modulus is not None:  # a wrapped counter: the shortest way round
            d = (d + self.modulus // 2) % self.modulus - self.modulus // 2
        return d

    def ticks(self, left: int, right: int) -> tuple[float, float] | None:
        """(Dc, dphi) since the previous counts (None for the first reading)."""
        if self.last_ticks is None:
            self.last_ticks = (left, right)
            return None
        dl = self._delta(left, self.last_ticks[0])
        dr = self._delta(right, self.last_ticks[1])
        self.last_ticks = (left, right)
        return self._increment(dl * self.rad_per_tick, dr * self.rad_per_tick)

    def angles(self, left: float, right: float) -> tuple[float, float] | None:
        """(Dc, dphi) since the previous wheel angles (rad)."""
        if self.last_angles is None:
            self.last_angles = (left, right)
            return None
        dl, dr = left - self.last_angles[0], right - self.last_angles[1]
        self.last_angles = (left, right)
        return self._increment(dl, dr)

    def _increment(self, dl: float, dr: float) -> tuple[float, float]:
        d_left = self.radius_left * dl
        d_right = self.radius_right * dr
        return (d_right + d_left) / 2, (d_right - d_left) / self.base

    # kept for callers of the v1 name
    increment = ticks
