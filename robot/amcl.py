"""AMCL: adaptive Monte Carlo localization of a LiDAR robot on an occupancy grid (Thrun, Burgard and
Fox, Probabilistic Robotics ch. 8; the algorithm of ROS's and nav2's `amcl`).

- Motion: the odometry motion model (sample_motion_model_odometry) with nav2's alpha1..alpha4 noise.
- Sensor: the likelihood field (nav2's `likelihood_field`): each beam end point's distance d to the
  nearest obstacle (capped at `laser_likelihood_max_dist`) gives pz = z_hit exp(-d^2 / 2 sigma_hit^2) +
  z_rand / range_max, and a particle's weight is multiplied by 1 + sum(pz^3), as nav2 does.
- Resampling: KLD-sampling picks the particle count (Fox 2003, with nav2's pf_err / pf_z and its 0.5 m,
  0.5 m, 10 degree bins) between min_particles and max_particles; low-variance (systematic) resampling
  draws them; augmented MCL replaces each draw by a uniformly random free pose with probability
  max(0, 1 - w_fast / w_slow), the short- and long-term averages of the weighted mean likelihood.
- Filter updates happen only after update_min_d metres or update_min_a radians of odometry.
- Estimate: particles clustered on the 0.5 m bins (connected components); the heaviest cluster's
  weighted mean and covariance. The cloud is `unimodal` when that cluster holds 90% of the weight and is
  compact (position sd <= 0.5 m, heading sd <= 0.35 rad): only then is it a fix for the EKF.

Everything is numpy over particles and beams. Metres, radians; poses (x, y, yaw) in the map frame.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .config import AmclParams, FloatArray
from .ekf import wrap1
from .grid import Grid

BIN_XY = 0.5
BIN_YAW = math.radians(10.0)
UNIMODAL_SHARE = 0.9
UNIMODAL_SD_XY = 0.5
UNIMODAL_SD_YAW = 0.35


def _angle_diff(a: NDArray[np.float64] | float, b: NDArray[np.float64] | float) -> NDArray[np.float64]:
    return np.asarray((np.asarray(a) - b + np.pi) % (2 * np.pi) - np.pi, float)


def kld_limit(k: NDArray[np.int64] | int, err: float, z: float) -> NDArray[np.float64]:
    """KLD-sampling's particle count for k occupied bins (as nav2's pf_resample_limit computes it)."""
    k = np.asarray(k, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = 2.0 / (9.0 * (k - 1.0))
        x = 1.0 - b + np.sqrt(b) * z
        n = np.ceil((k - 1.0) / (2.0 * err) * x * x * x)
    return np.asarray(np.where(k <= 1, 0.0, n), float)


class Amcl:
    """A particle filter on `grid`; `update(odom, points)` takes the odometry-frame pose (x, y, yaw) and
    the scan's end points in base_link (n, 2); it returns None when the robot has not moved enough for
    an update, else (pose, covariance 3x3, unimodal)."""

    def __init__(self, grid: Grid, params: AmclParams, start: FloatArray | None, cov: FloatArray) -> None:
        self.grid = grid
        self.p = params
        self.rng = np.random.default_rng(params.seed)
        self._tables()
        n = params.max_particles
        if start is None:
            self.particles = self.random_poses(n)
        else:
            L = np.linalg.cholesky(np.asarray(cov, float))
            self.particles = np.asarray(start, float) + self.rng.standard_normal((n, 3)) @ L.T
            self.particles[:, 2] = _angle_diff(self.particles[:, 2], 0.0)
        self.weights = np.full(n, 1.0 / n)
        self.w_slow = 0.0
        self.w_fast = 0.0
        self._averaged = 0
        self.odom_last: FloatArray | None = None
        self.updates = 0
        self.injected = 0  # random particles injected by the last resampling

    def _tables(self) -> None:
        """The free cells and the likelihood field's pz^3 per cell (rebuilt, not pickled)."""
        grid, params = self.grid, self.p
        free_r, free_c = np.nonzero(~grid.occ)
        self._free = np.column_stack([free_r, free_c])
        d = np.minimum(grid.distance, params.laser_likelihood_max_dist)
        rmax = params.laser_max_range
        pz = params.z_hit * np.exp(-0.5 * (d / params.sigma_hit) ** 2) + params.z_rand / rmax
        self._pz3 = (pz**3).ravel()
        dmax = params.laser_likelihood_max_dist
        self._pz3_out = float(
            (params.z_hit * math.exp(-0.5 * (dmax / params.sigma_hit) ** 2) + params.z_rand / rmax) ** 3
        )

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        for k in ("_free", "_pz3", "_pz3_out"):
            d.pop(k)
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        self._tables()

    # ------------------------------------------------------------------------------- sampling
    def random_poses(self, n: int) -> FloatArray:
        """Uniformly random poses over the free cells of the map, any heading."""
        g = self.grid
        cells = self._free[self.rng.integers(0, len(self._free), n)]
        u = self.rng.random((n, 3))
        x = g.x0 + (cells[:, 1] + u[:, 0]) * g.res
        y = g.y0 + (g.h - 1 - cells[:, 0] + u[:, 1]) * g.res
        return np.column_stack([x, y, (u[:, 2] * 2.0 - 1.0) * np.pi])

    def motion(self, old: FloatArray, new: FloatArray) -> None:
        """sample_motion_model_odometry on every particle (nav2's differential model)."""
        p = self.p
        dx, dy = new[0] - old[0], new[1] - old[1]
        trans = math.hypot(dx, dy)
        rot1 = 0.0 if trans < 0.01 else float(_angle_diff(math.atan2(dy, dx), old[2]))
        rot2 = float(_angle_diff(new[2] - old[2], rot1))
        rot1_n = min(abs(float(_angle_diff(rot1, 0.0))), abs(float(_angle_diff(rot1, np.pi))))
        rot2_n = min(abs(float(_angle_diff(rot2, 0.0))), abs(float(_angle_diff(rot2, np.pi))))
        n = len(self.particles)
        e = self.rng.standard_normal((n, 3))
        r1 = _angle_diff(rot1, e[:, 0] * math.sqrt(p.alpha1 * rot1_n**2 + p.alpha2 * trans**2))
        tr = trans - e[:, 1] * math.sqrt(p.alpha3 * trans**2 + p.alpha4 * (rot1_n**2 + rot2_n**2))
        r2 = _angle_diff(rot2, e[:, 2] * math.sqrt(p.alpha1 * rot2_n**2 + p.alpha2 * trans**2))
        P = self.particles
        h = P[:, 2] + r1
        P[:, 0] += tr * np.cos(h)
        P[:, 1] += tr * np.sin(h)
        P[:, 2] = _angle_diff(P[:, 2] + r1 + r2, 0.0)

    def likelihood(self, points: FloatArray, particles: FloatArray | None = None) -> FloatArray:
        """nav2's likelihood-field factor 1 + sum(pz^3) per particle for the scan's end points."""
        P = self.particles if particles is None else particles
        if len(points) > self.p.max_beams:
            points = points[np.linspace(0, len(points) - 1, self.p.max_beams).round().astype(int)]
        g = self.grid
        c, s = np.cos(P[:, 2])[:, None], np.sin(P[:, 2])[:, None]
        wx = P[:, 0:1] + c * points[None, :, 0] - s * points[None, :, 1]
        wy = P[:, 1:2] + s * points[None, :, 0] + c * points[None, :, 1]
        col = np.floor((wx - g.x0) / g.res).astype(np.int64)
        row = g.h - 1 - np.floor((wy - g.y0) / g.res).astype(np.int64)
        inside = (row >= 0) & (row < g.h) & (col >= 0) & (col < g.w)
        idx = np.where(inside, row * g.w + col, 0)
        pz3 = np.where(inside, self._pz3[idx], self._pz3_out)
        return np.asarray(1.0 + pz3.sum(1), float)

    def resample(self) -> None:
        """KLD-sampling for the count, low-variance resampling for the draws, random injection."""
        p = self.p
        w = self.weights
        cum = np.cumsum(w)
        cum[-1] = 1.0
        # the candidate stream (a systematic draw of max_particles, in random order) sets the count
        m = p.max_particles
        cand = np.searchsorted(cum, (self.rng.random() + np.arange(m)) / m)
        cand = cand[self.rng.permutation(m)]
        keys = self._bins(self.particles[cand])
        _, first = np.unique(keys, return_index=True)
        new_bin = np.zeros(m, bool)
        new_bin[first] = True
        k = np.cumsum(new_bin)
        need = np.maximum(kld_limit(k, p.pf_err, p.pf_z), p.min_particles)
        enough = np.nonzero(np.arange(1, m + 1) >= need)[0]
        n = int(enough[0]) + 1 if len(enough) else m
        # low-variance resampling of n
        idx = np.searchsorted(cum, (self.rng.random() + np.arange(n)) / n)
        new = self.particles[idx].copy()
        w_diff = max(0.0, 1.0 - self.w_fast / self.w_slow) if self.w_slow > 0 else 0.0
        inject = self.rng.random(n) < w_diff
        self.injected = int(inject.sum())
        if self.injected:
            new[inject] = self.random_poses(self.injected)
        self.particles = new
        self.weights = np.full(n, 1.0 / n)

    def _bins(self, P: FloatArray) -> NDArray[np.int64]:
        ix = np.floor(P[:, 0] / BIN_XY).astype(np.int64)
        iy = np.floor(P[:, 1] / BIN_XY).astype(np.int64)
        it = np.floor((P[:, 2] + np.pi) / BIN_YAW).astype(np.int64)
        return np.asarray((ix * 100_003 + iy) * 64 + it, np.int64)

    # ---------------------------------------------------------------------------------- update
    def update(self, odom: FloatArray, points: FloatArray) -> tuple[FloatArray, FloatArray, bool] | None:
        p = self.p
        if self.odom_last is not None:
            d = odom - self.odom_last
            if math.hypot(d[0], d[1]) < p.update_min_d and abs(wrap1(float(d[2]))) < p.update_min_a:
                return None
            self.motion(self.odom_last, odom)
        self.odom_last = np.asarray(odom, float).copy()
        if len(points) >= 3:
            lik = self.likelihood(points)
            w = self.weights * lik
            total = float(w.sum())
            if total > 0 and math.isfinite(total):
                # the weighted mean likelihood (the book's (1/M) sum p(z|x) over a resampled set); nav2
                # divides the weight sum by the particle count, which lets KLD's count changes pose as
                # likelihood changes
                w_avg = total
                # exponential averages, warmed up as running means (rate 1/k for the k-th update) so that
                # the first likelihood, of a cloud not yet spread by the motion noise, does not dominate
                self._averaged += 1
                k = 1.0 / self._averaged
                self.w_slow += max(p.recovery_alpha_slow, k) * (w_avg - self.w_slow)
                self.w_fast += max(p.recovery_alpha_fast, k) * (w_avg - self.w_fast)
                self.weights = w / total
            else:
                self.weights = np.full(len(w), 1.0 / len(w))
        est = self.estimate()
        self.updates += 1
        if self.updates % p.resample_interval == 0:
            self.resample()
        return est

    def clusters(self) -> list[tuple[float, FloatArray, FloatArray]]:
        """(weight, mean pose, covariance) of each connected cluster of the (0.5 m, 0.5 m, 10 degree)
        bins (26-connected, the heading wrapping round), heaviest first."""
        P, w = self.particles, self.weights
        ix = np.floor(P[:, 0] / BIN_XY).astype(np.int64)
        iy = np.floor(P[:, 1] / BIN_XY).astype(np.int64)
        nt = int(round(2 * np.pi / BIN_YAW))
        it = np.floor((P[:, 2] + np.pi) / BIN_YAW).astype(np.int64) % nt
        ix -= ix.min()
        iy -= iy.min()
        occ = np.zeros((int(ix.max()) + 1, int(iy.max()) + 1, nt), bool)
        occ[ix, iy, it] = True
        labels, count = ndimage.label(occ, structure=np.ones((3, 3, 3)))
        parent = list(range(count + 1))

        def root(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        # the heading wraps: a cluster at +180 degrees touches one at -180 (up to one bin aside in x, y)
        first, last = labels[:, :, 0], labels[:, :, -1]
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                a = first[max(dx, 0) : first.shape[0] + min(dx, 0), max(dy, 0) : first.shape[1] + min(dy, 0)]
                b = last[max(-dx, 0) : last.shape[0] + min(-dx, 0), max(-dy, 0) : last.shape[1] + min(-dy, 0)]
                for la, lb in zip(a[(a > 0) & (b > 0)].tolist(), b[(a > 0) & (b > 0)].tolist(), strict=True):
                    ra, rb = root(la), root(lb)
                    if ra != rb:
                        parent[rb] = ra
        lab = np.array([root(k) for k in range(count + 1)])[labels[ix, iy, it]]
        out = []
        for k in np.unique(lab):
            sel = lab == k
            wk = float(w[sel].sum())
            if wk <= 0:
                continue
            out.append((wk, *_weighted_pose(P[sel], w[sel] / wk)))
        out.sort(key=lambda c: -c[0])
        return out

    def estimate(self) -> tuple[FloatArray, FloatArray, bool]:
        cl = self.clusters()
        if not cl:
            mean, cov = _weighted_pose(self.particles, self.weights / self.weights.sum())
            return mean, cov, False
        share, mean, cov = cl[0]
        compact = cov[0, 0] <= UNIMODAL_SD_XY**2 and cov[1, 1] <= UNIMODAL_SD_XY**2 and cov[2, 2] <= UNIMODAL_SD_YAW**2
        unimodal = share >= UNIMODAL_SHARE and compact
        if not unimodal:  # the honest spread of the whole cloud
            _, cov = _weighted_pose(self.particles, self.weights / self.weights.sum())
        return mean, cov, bool(unimodal)


def _weighted_pose(P: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted mean (circular in yaw) and covariance of poses."""
    yaw = math.atan2(float(w @ np.sin(P[:, 2])), float(w @ np.cos(P[:, 2])))
    mean = np.array([float(w @ P[:, 0]), float(w @ P[:, 1]), yaw])
    d = P - mean
    d[:, 2] = _angle_diff(d[:, 2], 0.0)
    cov = (d * w[:, None]).T @ d + np.diag([1e-6, 1e-6, 1e-6])
    return mean, 0.5 * (cov + cov.T)
