"""Divergence detection and recovery: the filter's `status` and what happened when.

A Mahalanobis gate alone locks an overconfident filter out: every fix fails it and nothing corrects it.
The monitor watches the fixes (marker, pose, position, scan, RF, AMCL):
- `degraded`: `degraded_after` (3) or more consecutive fixes rejected;
- `lost`: an unknown start, or divergence declared: `lost_after` (5) consecutive rejections, or the
  innovations outside their band over a window (more than half of the last `window` fixes with a NIS
  beyond the 95% point, where 5% are expected);
- `recovering`: after a re-initialisation or a re-admitted fix, until `recover_after` (3) consistent
  fixes are accepted again; then `tracking`.
On divergence the localizer re-initialises from the largest mutually consistent set of recent rejected
full-pose fixes (each carried to the present by the odometry since), else inflates the covariance so
that fixes are admitted again (and a scan against the map then triggers a global search).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import FloatArray
from .ekf import threshold, wrap1
from .trajectory import STATUSES, Status


@dataclass(frozen=True)
class DivergencePolicy:
    enabled: bool = True  # False: status is still reported, but nothing is re-initialised or inflated
    degraded_after: int = 3
    lost_after: int = 5
    recover_after: int = 3
    window: int = 10
    window_share: float = 0.5
    min_consistent: int = 3
    hypotheses: int = 8
    inflate_position: float = 4.0  # m^2 added to x and y when no consistent set is found
    inflate_yaw: float = (math.pi / 2) ** 2


@dataclass(frozen=True)
class Hypothesis:
    """A rejected fix's robot pose (x, y, yaw) and covariance, with the filter's own pose at its time."""

    t: float
    pose: FloatArray
    cov: FloatArray
    filter_pose: FloatArray


def compose(a: FloatArray, b: FloatArray) -> FloatArray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap1(float(a[2] + b[2]))])


def between(a: FloatArray, b: FloatArray) -> FloatArray:
    """a^-1 (+) b: b seen from a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap1(float(b[2] - a[2]))])


class HealthMonitor:
    def __init__(self, policy: DivergencePolicy | None = None, lost: bool = False) -> None:
        self.policy = policy or DivergencePolicy()
        self.status: Status = "lost" if lost else "tracking"
        self.code = STATUSES.index(self.status)  # the status as trajectory rows store it
        self.rejected_run = 0
        self.accepted_run = 0
        self.outside: deque[bool] = deque(maxlen=self.policy.window)
        self.hypotheses: deque[Hypothesis] = deque(maxlen=self.policy.hypotheses)
        self.events: list[dict[str, Any]] = []
        if lost:
            self.events.append({"t": None, "status": "lost", "reason": "unknown start: no initial pose"})

    def _to(self, t: float, status: Status, reason: str) -> None:
        if status != self.status:
            self.status = status
            self.code = STATUSES.index(status)
            self.events.append({"t": t, "status": status, "reason": reason})

    def fix(self, t: float, accepted: bool, nis: float, dof: int, hypothesis: Hypothesis | None) -> bool:
        """Count one fix; True when divergence is declared now (the caller then recovers)."""
        p = self.policy
        if dof:
            self.outside.append(nis > threshold(dof, 0.95))
        if accepted:
            self.rejected_run = 0
            self.hypotheses.clear()
            self.accepted_run += 1
            if self.status == "degraded":
                self._to(t, "tracking", "a fix was accepted again")
            elif self.status == "lost":
                self.accepted_run = 1
                self._to(t, "recovering", "a fix was admitted after the covariance was inflated")
            elif self.status == "recovering" and self.accepted_run >= p.recover_after:
                self._to(t, "tracking", f"{p.recover_after} consistent fixes accepted")
            if self.status != "recovering" and self._band_exceeded():
                self.outside.clear()
                self._to(t, "lost", f"divergence: over half the last {p.window} innovations outside their 95% band")
                return True
            return False
        self.accepted_run = 0
        self.rejected_run += 1
        if hypothesis is not None:
            self.hypotheses.append(hypothesis)
        if self.status == "tracking" and self.rejected_run >= p.degraded_after:
            self._to(t, "degraded", f"{self.rejected_run} consecutive fixes rejected")
        if self.rejected_run >= p.lost_after and self.rejected_run % p.lost_after == 0:
            self._to(t, "lost", f"divergence: {self.rejected_run} consecutive fixes rejected")
            return True
        return False

    def _band_exceeded(self) -> bool:
        o = self.outside
        return len(o) == o.maxlen and sum(o) > self.policy.window_share * len(o)

    def consistent(self, now_pose: FloatArray) -> tuple[FloatArray, FloatArray, int] | None:
        """The fused pose and covariance of the largest mutually consistent set of stored hypotheses,
        each carried to now by the filter's motion since its time; None if fewer than min_consistent."""
        hs = list(self.hypotheses)
        if len(hs) < self.policy.min_consistent:
            return None
        poses, covs = [], []
        for h in hs:
            moved = between(h.filter_pose, now_pose)
            grow = 0.02 + 0.05 * math.hypot(moved[0], moved[1])
            poses.append(compose(h.pose, moved))
            covs.append(h.cov + np.diag([grow**2, grow**2, (0.02 + 0.05 * abs(moved[2])) ** 2]))
        gate = threshold(3, 0.99)
        best: list[int] = []
        for i in range(len(hs)):
            group = [i]
            for j in range(len(hs)):
                if j == i:
                    continue
                d = poses[j] - poses[i]
                d[2] = wrap1(float(d[2]))
                if float(d @ np.linalg.solve(covs[i] + covs[j], d)) <= gate:
                    group.append(j)
            if len(group) > len(best):
                best = group
        if len(best) < self.policy.min_consistent:
            return None
        infos = [np.linalg.inv(covs[k]) for k in best]
        info = sum(infos[1:], infos[0])
        cov = np.linalg.inv(info)
        ref = poses[best[0]]
        acc = np.zeros(3)
        for k, w in zip(best, infos, strict=True):
            d = poses[k] - ref
            d[2] = wrap1(float(d[2]))
            acc += w @ d
        mean = ref + cov @ acc
        mean[2] = wrap1(float(mean[2]))
        return mean, cov * len(best), len(best)  # inflated: the fixes share the odometry's error

    def reinitialised(self, t: float, n: int) -> None:
        self.hypotheses.clear()
        self.rejected_run = 0
        self.accepted_run = 0
        self.outside.clear()
        self._to(t, "recovering", f"re-initialised from {n} consistent fixes")

    def global_fix(self, t: float, how: str) -> None:
        self.hypotheses.clear()
        self.rejected_run = 0
        self.accepted_run = 0
        self.outside.clear()
        if self.status != "recovering":
            self._to(t, "recovering", how)

    def set(self, t: float, status: Status, reason: str) -> None:
        self._to(t, status, reason)
