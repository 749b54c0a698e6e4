"""LiDAR scans against an occupancy-grid map: a correlative scan matcher on the likelihood field.

Around a prior pose (or, with `global_search`, over the whole free map) the matcher scores a grid of
candidate poses by the summed likelihood field at the scan's end points, refines the best, and returns
the pose with a covariance from the spread of the candidates' probabilities (Olson's correlative
matching). The scan is in the robot frame (or a sensor frame with its extrinsics), angles from +x.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import FloatArray, Mount
from .grid import Grid
from .kinematics import wrap


@dataclass(frozen=True)
class ScanMatch:
    pose: FloatArray  # (x, y, yaw)
    covariance: FloatArray  # (3, 3)
    score: float  # mean likelihood of the end points, 0..1


def scan_points(
    angle_min: float,
    angle_increment: float,
    ranges: Any,
    range_max: float,
    sensor: Mount | tuple[float, float, float] | None = None,
    range_min: float = 0.0,
) -> FloatArray:
    """End points (n, 2) in base_link of the valid returns (finite, within [range_min, range_max), > 0).
    `sensor` is the LiDAR's mount: planar (x, y, yaw) or a full 3-D Mount, whose rotation takes the
    beam (in the sensor's x-y plane) into base_link before it is projected onto the plane."""
    r = np.asarray(ranges, float)
    a = angle_min + angle_increment * np.arange(len(r))
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r > 0) & (r < range_max) & (r >= range_min)
    r, a = r[ok], a[ok]
    if isinstance(sensor, Mount) and not sensor.planar:
        p = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(len(r))]) @ sensor.rotation.T
        return np.asarray(p[:, :2] + [sensor.x, sensor.y], float)
    if isinstance(sensor, Mount):
        sx, sy, syaw = sensor.x, sensor.y, sensor.yaw
    elif sensor is None:
        sx, sy, syaw = 0.0, 0.0, 0.0
    else:
        sx, sy, syaw = sensor
    pts = np.column_stack([r * np.cos(a + syaw), r * np.sin(a + syaw)])
    return np.asarray(pts + [sx, sy], float)


def _transform(pts: FloatArray, poses: FloatArray) -> FloatArray:
    """(k, n, 2) world end points for k poses."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = c[:, None] * pts[None, :, 0] - s[:, None] * pts[None, :, 1] + poses[:, None, 0]
    y = s[:, None] * pts[None, :, 0] + c[:, None] * pts[None, :, 1] + poses[:, None, 1]
    return np.stack([x, y], -1)


MAX_POINTS = 120  # the matcher scores at most this many end points (evenly spaced along the scan)


def match(
    grid: Grid,
    pts: FloatArray,
    prior: FloatArray,
    window: tuple[float, float] = (0.3, 0.3),
    sigma: float = 0.05,
    step: float | None = None,
    yaw_step: float = float(np.deg2rad(1.0)),
) -> ScanMatch:
    """Correlative search in +-window (m, rad) about the prior, then a finer one about the best."""
    if len(pts) < 5:
        raise ValueError("too few valid returns in the scan")
    if len(pts) > MAX_POINTS:
        pts = pts[np.linspace(0, len(pts) - 1, MAX_POINTS).round().astype(int)]
    step = step or grid.res
    best = np.asarray(prior, float)
    for scale in (1.0, 0.25):
        lin: FloatArray = np.arange(-window[0], window[0] + 1e-12, step) * scale
        ang: FloatArray = np.arange(-window[1], window[1] + 1e-12, yaw_step * 2) * scale
        g = np.stack(np.meshgrid(lin, lin, ang, indexing="ij"), -1).reshape(-1, 3) + best
        scores = _scores(grid, pts, g, sigma)
        best = g[np.argmax(scores)]
    # covariance from the probabilities over a local grid at the final resolution
    lin = np.arange(-3, 4, dtype=float) * step * 0.5
    ang = np.arange(-3, 4, dtype=float) * yaw_step * 0.5
    g = np.stack(np.meshgrid(lin, lin, ang, indexing="ij"), -1).reshape(-1, 3) + best
    s = _scores(grid, pts, g, sigma)
    k = len(pts) * 2.0  # sharpness: one unit of mean score per point
    p = np.exp(k * (s - s.max()))
    p = p / p.sum()
    mean = best.copy()
    d = g - best
    d[:, 2] = wrap(d[:, 2])  # angles
    cov = (d * p[:, None]).T @ d + np.diag([(step / 2) ** 2 / 3, (step / 2) ** 2 / 3, (yaw_step / 2) ** 2 / 3])
    best_score = float(_scores(grid, pts, best[None], sigma)[0])
    mean[2] = wrap(mean[2])
    return ScanMatch(mean, 0.5 * (cov + cov.T), best_score)


def global_search(grid: Grid, pts: FloatArray, yaw_steps: int = 72, stride: int = 2, sigma: float = 0.05) -> ScanMatch:
    """Where a scan fits best anywhere in the free map (an unknown start), refined locally."""
    rows, cols = np.nonzero(~grid.occ[::stride, ::stride])
    xy = np.column_stack(
        [grid.x0 + (cols * stride + 0.5) * grid.res, grid.y0 + (grid.h - 1 - rows * stride + 0.5) * grid.res]
    )
    free = grid.distance[rows * stride, cols * stride] > grid.res
    xy = xy[free]
    best, best_s = np.zeros(3), -1.0
    sub = pts[:: max(1, len(pts) // 60)]
    for yaw in np.linspace(-np.pi, np.pi, yaw_steps, endpoint=False):
        poses = np.column_stack([xy, np.full(len(xy), yaw)])
        s = _scores(grid, sub, poses, 2 * sigma)
        i = int(np.argmax(s))
        if s[i] > best_s:
            best, best_s = poses[i], s[i]
    return match(grid, pts, best, window=(stride * grid.res * 2, np.pi / yaw_steps * 2), sigma=sigma)


def _scores(grid: Grid, pts: FloatArray, poses: FloatArray, sigma: float, chunk: int = 4096) -> FloatArray:
    out = np.empty(len(poses))
    for i in range(0, len(poses), chunk):
        w = _transform(pts, poses[i : i + chunk])
        out[i : i + chunk] = grid.field(w.reshape(-1, 2), sigma).reshape(w.shape[:2]).mean(1)
    return out
