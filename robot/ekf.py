"""The planar extended Kalman filter: state (x, y, yaw, b), in metres, radians and rad/s, b being the
bias of the gyro's yaw rate.

Predict moves by a body-frame displacement (dx forward, dy left, from the wheels or a twist, already
projected onto the plane) along the mid-step heading and turns by the gyro's integral minus b * dt, or
by the wheels' or the twist's own turn when there is no gyro. Its algebra is written out in scalars
(F is the identity but for five entries), so a step allocates nothing: this is what runs 100 times a
second. Updates (pose, position, marker, heading, bias) are rarer and use numpy with the Joseph form;
each passes a Mahalanobis gate per source and reports its normalised innovation (NIS), which the
localizer watches for divergence. A non-finite result is never committed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from .config import FloatArray
from .odometry import OdometryNoise

GATE_PROBABILITY = 0.999
TWO_PI = 2.0 * math.pi


def wrap1(a: float) -> float:
    """An angle into [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


@dataclass
class FilterNoise:
    """Process noise: odometry (see OdometryNoise), gyro white noise `gyro` (rad^2/s, the variance of
    the integrated rate per second), bias random walk `bias_walk` (rad^2/s^3), the initial bias
    variance, and `still_yaw` (rad^2/s), the heading noise while the robot is known to stand still."""

    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    gyro: float = 8e-6
    bias_walk: float = 3e-8
    initial_bias_var: float = 1e-4
    still_yaw: float = 1e-10


@dataclass
class GateStats:
    accepted: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)

    def count(self, source: str, ok: bool) -> None:
        d = self.accepted if ok else self.rejected
        d[source] = d.get(source, 0) + 1


_THRESHOLDS: dict[tuple[int, float], float] = {}


def threshold(dof: int, probability: float = GATE_PROBABILITY) -> float:
    key = (dof, probability)
    t = _THRESHOLDS.get(key)
    if t is None:
        t = _THRESHOLDS[key] = float(chi2.ppf(probability, dof))
    return t


class PlanarEKF:
    """x = (x, y, yaw, b) with covariance P (4 x 4), held as Python floats.

    `predict` moves the state; `update` (any linearised measurement), `update_scalar` (one state
    component) return whether the state changed; `last_nis` / `last_dof` hold the latest innovation's
    NIS and dimension, gated or not."""

    def __init__(self, pose: FloatArray, cov3: FloatArray, noise: FilterNoise | None = None, gate: bool = True) -> None:
        self.noise = noise or FilterNoise()
        self._walk = self.noise.bias_walk
        self.gate = gate
        self.stats = GateStats()
        self.last_nis = 0.0
        self.last_dof = 0
        P = np.zeros((4, 4))
        P[:3, :3] = cov3
        P[3, 3] = self.noise.initial_bias_var
        self._set(np.array([float(pose[0]), float(pose[1]), float(pose[2]), 0.0]), P)

    # ------------------------------------------------------------------------------ state access
    def _set(self, x: FloatArray, P: FloatArray) -> None:
        self.sx, self.sy, self.syaw, self.sb = (float(v) for v in x)
        (
            (self.p00, self.p01, self.p02, self.p03),
            (_, self.p11, self.p12, self.p13),
            (_, _, self.p22, self.p23),
            (_, _, _, self.p33),
        ) = P.tolist()

    @property
    def x(self) -> FloatArray:
        return np.array([self.sx, self.sy, self.syaw, self.sb])

    @property
    def P(self) -> FloatArray:
        return np.array(
            [
                [self.p00, self.p01, self.p02, self.p03],
                [self.p01, self.p11, self.p12, self.p13],
                [self.p02, self.p12, self.p22, self.p23],
                [self.p03, self.p13, self.p23, self.p33],
            ]
        )

    def set_state(self, x: FloatArray, P: FloatArray) -> bool:
        """Replace the state and covariance (symmetrised); refused (False) when not finite."""
        x = np.asarray(x, float).copy()
        P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
        if not (np.isfinite(x).all() and np.isfinite(P).all()):
            return False
        x[2] = wrap1(float(x[2]))
        self._set(x, P)
        return True

    def row(self) -> tuple[float, float, float, float, float, float, float, float, float, float]:
        """(x, y, yaw, b, P00, P01, P02, P11, P12, P22): what a trajectory entry records."""
        return self.sx, self.sy, self.syaw, self.sb, self.p00, self.p01, self.p02, self.p11, self.p12, self.p22

    # ----------------------------------------------------------------------------------- predict
    def predict(
        self,
        dx: float,
        dy: float,
        dyaw: float,
        var_dx: float,
        var_dy: float,
        var_yaw: float,
        gyro_dt: float,
        walk_dt: float,
    ) -> None:
        """Move by (dx, dy) in the body frame along the mid-step heading and turn by dyaw - b gyro_dt
        (gyro_dt = 0 when the turn is not from the gyro); (var_dx, var_dy, var_yaw) is the noise of the
        three increments, walk_dt the time over which the bias walks."""
        b = self.sb
        h = -gyro_dt  # d(turn)/db
        turn = dyaw + b * h
        mid = self.syaw + 0.5 * turn
        c = math.cos(mid)
        s = math.sin(mid)
        nx = self.sx + c * dx - s * dy
        ny = self.sy + s * dx + c * dy
        a0 = -s * dx - c * dy  # d(x, y)/d(yaw)
        a1 = c * dx - s * dy
        hb = 0.5 * h
        f03, f13 = a0 * hb, a1 * hb  # d(x, y)/db through the mid-step heading
        p00, p01, p02, p03 = self.p00, self.p01, self.p02, self.p03
        p11, p12, p13 = self.p11, self.p12, self.p13
        p22, p23, p33 = self.p22, self.p23, self.p33
        # A = F P
        a00 = p00 + a0 * p02 + f03 * p03
        a01 = p01 + a0 * p12 + f03 * p13
        a02 = p02 + a0 * p22 + f03 * p23
        a03 = p03 + a0 * p23 + f03 * p33
        a11 = p11 + a1 * p12 + f13 * p13
        a12 = p12 + a1 * p22 + f13 * p23
        a13 = p13 + a1 * p23 + f13 * p33
        a22 = p22 + h * p23
        a23 = p23 + h * p33
        # Q = G diag(var_dx, var_dy, var_yaw) G^T, G = d(x, y, yaw)/d(dx, dy, turn)
        ha0, ha1 = 0.5 * a0, 0.5 * a1
        q00 = c * c * var_dx + s * s * var_dy + ha0 * ha0 * var_yaw
        q01 = c * s * (var_dx - var_dy) + ha0 * ha1 * var_yaw
        q11 = s * s * var_dx + c * c * var_dy + ha1 * ha1 * var_yaw
        # P' = A F^T + Q
        n00 = a00 + a02 * a0 + a03 * f03 + q00
        n01 = a01 + a02 * a1 + a03 * f13 + q01
        n02 = a02 + a03 * h + ha0 * var_yaw
        n11 = a11 + a12 * a1 + a13 * f13 + q11
        n12 = a12 + a13 * h + ha1 * var_yaw
        n22 = a22 + a23 * h + var_yaw
        n03 = a03
        n13 = a13
        n23 = a23
        n33 = p33 + self._walk * walk_dt
        # a non-finite step (absurd input that slipped past the bounds) is not committed
        if not math.isfinite(nx + ny + turn + n00 + n11 + n22 + n02 + n12 + n01 + n03 + n13 + n23):
            return
        self.sx, self.sy = nx, ny
        self.syaw = (self.syaw + turn + math.pi) % TWO_PI - math.pi
        self.p00, self.p01, self.p02, self.p03 = n00, n01, n02, n03
        self.p11, self.p12, self.p13 = n11, n12, n13
        self.p22, self.p23, self.p33 = n22, n23, n33

    # ------------------------------------------------------------------------------------ update
    def update(
        self,
        source: str,
        z: FloatArray,
        h: FloatArray,
        H: FloatArray,
        R: FloatArray,
        angle_rows: tuple[int, ...] = (),
        gate: bool | None = None,
    ) -> bool:
        """A linearised update z ~ h + H dx with noise R; gated (unless gate=False) at chi-square 0.999."""
        nu = np.asarray(z, float) - h
        for i in angle_rows:
            nu[i] = wrap1(float(nu[i]))
        P = self.P
        S = H @ P @ H.T + R
        try:
            Si = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self.stats.count(source, False)
            return False
        nis = float(nu @ Si @ nu)
        self.last_nis, self.last_dof = nis, len(nu)
        if (self.gate if gate is None else gate) and not nis <= threshold(len(nu)):
            self.stats.count(source, False)
            return False
        K = P @ H.T @ Si
        new = self.x + K @ nu
        A = np.eye(4) - K @ H
        ok = self.set_state(new, A @ P @ A.T + K @ R @ K.T)
        if ok:
            self._repair()
        self.stats.count(source, ok)
        return ok

    def update_scalar(
        self, source: str, i: int, z: float, var: float, angle: bool = False, gate: bool | None = None
    ) -> bool:
        """State component i observed directly, z ~ x[i] + N(0, var): the scalar form, no allocation."""
        P = (
            (self.p00, self.p01, self.p02, self.p03),
            (self.p01, self.p11, self.p12, self.p13),
            (self.p02, self.p12, self.p22, self.p23),
            (self.p03, self.p13, self.p23, self.p33),
        )
        col = P[i]
        xs = (self.sx, self.sy, self.syaw, self.sb)
        nu = z - xs[i]
        if angle:
            nu = wrap1(nu)
        S = col[i] + var
        if not S > 0:
            self.stats.count(source, False)
            return False
        nis = nu * nu / S
        self.last_nis, self.last_dof = nis, 1
        if (self.gate if gate is None else gate) and not nis <= threshold(1):
            self.stats.count(source, False)
            return False
        k0, k1, k2, k3 = col[0] / S, col[1] / S, col[2] / S, col[3] / S
        nx, ny, nyaw, nb = xs[0] + k0 * nu, xs[1] + k1 * nu, xs[2] + k2 * nu, xs[3] + k3 * nu
        c0, c1, c2, c3 = col
        # P - K S K^T = P - col col^T / S
        vals = (
            self.p00 - k0 * c0,
            self.p01 - k0 * c1,
            self.p02 - k0 * c2,
            self.p03 - k0 * c3,
            self.p11 - k1 * c1,
            self.p12 - k1 * c2,
            self.p13 - k1 * c3,
            self.p22 - k2 * c2,
            self.p23 - k2 * c3,
            self.p33 - k3 * c3,
        )
        if not math.isfinite(nx + ny + nyaw + nb + sum(vals)):
            self.stats.count(source, False)
            return False
        self.sx, self.sy, self.syaw, self.sb = nx, ny, wrap1(nyaw), nb
        (self.p00, self.p01, self.p02, self.p03, self.p11, self.p12, self.p13, self.p22, self.p23, self.p33) = vals
        if self.p00 <= 0 or self.p11 <= 0 or self.p22 <= 0 or self.p33 <= 0:
            self._repair()
        self.stats.count(source, True)
        return True

    def _repair(self) -> None:
        """Keep P positive definite: clamp its eigenvalues if round-off broke it."""
        P = self.P
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            w, v = np.linalg.eigh(P)
            self._set(self.x, (v * np.maximum(w, 1e-15)) @ v.T)

    # --------------------------------------------------------------------------- the usual fixes
    def update_pose(self, z: FloatArray, R: FloatArray, source: str = "pose_fix", gate: bool | None = None) -> bool:
        H = np.zeros((3, 4))
        H[:, :3] = np.eye(3)
        return self.update(source, np.asarray(z, float), self.x[:3], H, R, angle_rows=(2,), gate=gate)

    def update_position(self, z: FloatArray, R: FloatArray, source: str = "position_fix") -> bool:
        H = np.zeros((2, 4))
        H[:, :2] = np.eye(2)
        return self.update(source, np.asarray(z, float), self.x[:2], H, R)

    def update_marker(self, z: FloatArray, R: FloatArray, marker: FloatArray, source: str = "marker") -> bool:
        """z: the marker's pose (x, y, yaw) seen in the robot frame; marker: its pose in the world."""
        x, y, yaw = self.sx, self.sy, self.syaw
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = float(marker[0]) - x, float(marker[1]) - y
        h = np.array([c * dx + s * dy, -s * dx + c * dy, wrap1(float(marker[2]) - yaw)])
        H = np.array([[-c, -s, -s * dx + c * dy, 0.0], [s, -c, -c * dx - s * dy, 0.0], [0.0, 0.0, -1.0, 0.0]])
        return self.update(source, np.asarray(z, float), h, H, R, angle_rows=(2,))

    def update_bias(self, rate: float, var: float) -> bool:
        """Standing still, the gyro reads its bias."""
        return self.update_scalar("stationary", 3, rate, var)

    def update_heading(self, yaw: float, var: float, source: str = "imu_yaw") -> bool:
        return self.update_scalar(source, 2, yaw, var, angle=True)

    def reset(self, pose: FloatArray, cov3: FloatArray) -> bool:
        """Re-initialise the pose (a global fix), keeping the gyro bias and its variance."""
        P = np.zeros((4, 4))
        P[:3, :3] = cov3
        P[3, 3] = self.p33
        return self.set_state(np.array([pose[0], pose[1], pose[2], self.sb], float), P)

    def inflate(self, position_var: float, yaw_var: float) -> None:
        """Widen the pose covariance (divergence recovery): fixes pass the gate again."""
        P = self.P
        P[0, 0] += position_var
        P[1, 1] += position_var
        P[2, 2] += yaw_var
        self.set_state(self.x, P)
