"""Wheel odometry from cumulative encoder counts, with counter wrap-around and a motion-noise model.

D = 2 pi r ticks / N per wheel, Dc = (Dr + Dl) / 2, dphi = (Dr - Dl) / L, integrated at the arc midpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import RobotConfig


@dataclass(frozen=True)
class OdometryNoise:
    """Variance of an increment: Dc grows with distance (`k_dist` m^2 per m) and turning; dphi with
    turning (`k_turn` rad^2 per rad) and distance (`k_drift` rad^2 per m, e.g. unequal wheels)."""

    k_dist: float = 1e-4
    k_turn: float = 1e-3
    k_drift: float = 4e-4
    floor: float = 1e-10

    def covariance(self, dc: float, dphi: float) -> np.ndarray:
        """(2, 2) covariance of (Dc, dphi)."""
        return np.diag(
            [
                self.k_dist * abs(dc) + 1e-5 * abs(dphi) + self.floor,
                self.k_turn * abs(dphi) + self.k_drift * abs(dc) + self.floor,
            ]
        )


class WheelOdometry:
    """Turns cumulative (left, right) counts into (Dc, dphi) increments."""

    def __init__(self, config: RobotConfig) -> None:
        self.config = config
        self.last: tuple[int, int] | None = None
        self.modulus = 2**config.encoder_bits if config.encoder_bits else None

    def _delta(self, now: int, before: int) -> int:
        d = now - before
        if self.modulus is not None:  # a wrapped counter: the shortest way round
            d = (d + self.modulus // 2) % self.modulus - self.modulus // 2
        return d

    def increment(self, left: int, right: int) -> tuple[float, float] | None:
        """(Dc, dphi) since the previous counts (None for the first reading)."""
        if self.last is None:
            self.last = (left, right)
            return None
        dl = self._delta(left, self.last[0])
        dr = self._delta(right, self.last[1])
        self.last = (left, right)
        c = self.config
        d_left = 2 * np.pi * c.radius_left * dl / c.ticks_per_rev
        d_right = 2 * np.pi * c.radius_right * dr / c.ticks_per_rev
        return (d_right + d_left) / 2, (d_right - d_left) / c.wheel_base
