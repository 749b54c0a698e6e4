"""Trajectory accuracy and filter consistency against ground truth.

ATE: RMS position error at the common times (the start is known, so no alignment). RPE: RMS error of
the relative motion over a fixed interval. NEES: e^T P^-1 e of the (x, y, yaw) error, its mean against
the two-sided 95% chi-square bounds for that many samples, and the share of samples under the
per-sample 95% bound.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from .kinematics import wrap


def _by_time(entries: Iterable[dict[str, Any]]) -> dict[float, dict[str, Any]]:
    return {round(float(e["t"]), 6): e for e in entries}


def evaluate(
    trajectory: Iterable[dict[str, Any]], truth: Iterable[dict[str, Any]], interval: float = 1.0, skip: float = 0.0
) -> dict[str, Any]:
    est, ref = _by_time(trajectory), _by_time(truth)
    times = sorted(t for t in est if t in ref and t >= skip)
    if not times:
        raise ValueError("the trajectory and the ground truth share no times")
    e = np.array(
        [
            [est[t]["x"] - ref[t]["x"], est[t]["y"] - ref[t]["y"], float(wrap(est[t]["yaw"] - ref[t]["yaw"]))]
            for t in times
        ]
    )
    ate = float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, 1))))
    values = []
    for t, err in zip(times, e, strict=True):
        cov = est[t].get("covariance")
        if cov is not None:
            values.append(float(err @ np.linalg.solve(np.asarray(cov, float), err)))
    nees = np.array(values)
    # RPE over `interval`
    tt = np.array(times)
    rpe = []
    j = 0
    for i, t in enumerate(tt):
        while j < len(tt) and tt[j] < t + interval:
            j += 1
        if j >= len(tt):
            break
        a, b = times[i], times[j]
        de = _relative(est[a], est[b]) - _relative(ref[a], ref[b])
        rpe.append(np.hypot(de[0], de[1]))
    n = len(nees)
    out: dict[str, Any] = {
        "samples": len(times),
        "ate": ate,
        "final_error": float(np.hypot(*e[-1, :2])),
        "rpe": float(np.sqrt(np.mean(np.square(rpe)))) if rpe else None,
        "rpe_interval": interval,
    }
    if n:
        out["nees"] = {
            "mean": float(nees.mean()),
            "bounds_95": [float(chi2.ppf(0.025, 3 * n) / n), float(chi2.ppf(0.975, 3 * n) / n)],
            "inside_95": float(np.mean(nees <= chi2.ppf(0.95, 3))),
            "dof": 3,
        }
    return out


def _relative(a: dict[str, Any], b: dict[str, Any]) -> NDArray[np.float64]:
    c, s = np.cos(a["yaw"]), np.sin(a["yaw"])
    dx, dy = b["x"] - a["x"], b["y"] - a["y"]
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap(b["yaw"] - a["yaw"]))])
