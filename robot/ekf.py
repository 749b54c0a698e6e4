"""The planar extended Kalman filter: state (x, y, yaw, gyro bias), in metres, radians, rad/s.

Predict: distance from the wheels; heading change from the gyro's yaw rate minus the bias when a gyro
is present (the wheels' own heading drifts with unequal radii), else from the wheels. Update: pose fixes
(x, y, yaw), position fixes (x, y), known markers seen in the robot frame, and, while standing still, the
gyro reading as a direct observation of its bias. Every update passes a Mahalanobis gate per source
(rejections counted); the covariance is kept symmetric positive definite (Joseph form), and a state with
NaN is never committed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from .kinematics import wrap
from .odometry import OdometryNoise

GATE_PROBABILITY = 0.999


@dataclass
class FilterNoise:
    """Process noise: odometry (see OdometryNoise), gyro white noise `gyro` (rad/s/sqrt(Hz) as a rate
    variance density, rad^2/s), bias random walk `bias_walk` (rad^2/s^3)."""

    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    gyro: float = 8e-6
    bias_walk: float = 3e-8
    initial_bias_var: float = 1e-4


@dataclass
class GateStats:
    accepted: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)

    def count(self, source: str, ok: bool) -> None:
        d = self.accepted if ok else self.rejected
        d[source] = d.get(source, 0) + 1


class PlanarEKF:
    """x = (x, y, yaw, b). `predict_odometry` and `update_*` return whether the state changed."""

    def __init__(self, pose: np.ndarray, cov3: np.ndarray, noise: FilterNoise | None = None, gate: bool = True):
        self.noise = noise or FilterNoise()
        self.x = np.array([*pose, 0.0], float)
        self.P = np.zeros((4, 4))
        self.P[:3, :3] = cov3
        self.P[3, 3] = self.noise.initial_bias_var
        self.gate = gate
        self.stats = GateStats()

    # ---------------------------------------------------------------------------------- predict
    def predict(self, dc: float, dyaw_wheels: float, gyro_integral: float | None, gyro_dt: float) -> None:
        """Move by `dc` (m) along the arc; turn by the gyro's integral minus bias * gyro_dt when given,
        else by the wheels' `dyaw_wheels`."""
        new, F, Q = self.motion(dc, dyaw_wheels, gyro_integral, gyro_dt)
        # F P F^T + Q (Q positive semi-definite) stays positive definite: the full check is for updates
        self._commit(new, F @ self.P @ F.T + Q, check=False)

    def motion(self, dc: float, dyaw_wheels: float, gyro_integral: float | None, gyro_dt: float):
        """The motion model at the current state: the new state, its Jacobian F and the process noise Q."""
        x, y, yaw, b = self.x
        on = self.noise.odometry
        var_dc = on.k_dist * abs(dc) + 1e-5 * abs(dyaw_wheels) + on.floor
        if gyro_integral is not None:
            dyaw = gyro_integral - b * gyro_dt
            var_yaw = self.noise.gyro * gyro_dt + 1e-12
            dyaw_db = -gyro_dt
        else:
            dyaw = dyaw_wheels
            var_yaw = on.k_turn * abs(dyaw_wheels) + on.k_drift * abs(dc) + on.floor
            dyaw_db = 0.0
        mid = yaw + dyaw / 2
        c, s = math.cos(mid), math.sin(mid)
        yaw_new = (yaw + dyaw + math.pi) % (2 * math.pi) - math.pi
        new = np.array([x + dc * c, y + dc * s, yaw_new, b])
        hs, hc = dc * s / 2, dc * c / 2
        F = np.array(
            [
                [1.0, 0.0, -dc * s, -hs * dyaw_db],
                [0.0, 1.0, dc * c, hc * dyaw_db],
                [0.0, 0.0, 1.0, dyaw_db],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        # Q = G diag(var_dc, var_yaw) G^T with G = d(state)/d(dc, dyaw), written out
        qxx = c * c * var_dc + hs * hs * var_yaw
        qxy = c * s * var_dc - hs * hc * var_yaw
        qyy = s * s * var_dc + hc * hc * var_yaw
        Q = np.array(
            [
                [qxx, qxy, -hs * var_yaw, 0.0],
                [qxy, qyy, hc * var_yaw, 0.0],
                [-hs * var_yaw, hc * var_yaw, var_yaw, 0.0],
                [0.0, 0.0, 0.0, self.noise.bias_walk * max(gyro_dt, 0.0)],
            ]
        )
        return new, F, Q

    # ----------------------------------------------------------------------------------- update
    def _update(
        self, source: str, z: np.ndarray, h: np.ndarray, H: np.ndarray, R: np.ndarray, angle_rows: tuple[int, ...] = ()
    ) -> bool:
        nu = z - h
        for i in angle_rows:
            nu[i] = wrap(nu[i])
        S = H @ self.P @ H.T + R
        try:
            Si = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self.stats.count(source, False)
            return False
        if self.gate and float(nu @ Si @ nu) > _threshold(len(z)):
            self.stats.count(source, False)
            return False
        K = self.P @ H.T @ Si
        new = self.x + K @ nu
        new[2] = wrap(new[2])
        A = np.eye(4) - K @ H
        P = A @ self.P @ A.T + K @ R @ K.T
        ok = self._commit(new, P)
        self.stats.count(source, ok)
        return ok

    def update_pose(self, z: np.ndarray, R: np.ndarray, source: str = "pose_fix") -> bool:
        H = np.zeros((3, 4))
        H[:, :3] = np.eye(3)
        return self._update(source, np.asarray(z, float), self.x[:3].copy(), H, R, angle_rows=(2,))

    def update_position(self, z: np.ndarray, R: np.ndarray, source: str = "position_fix") -> bool:
        H = np.zeros((2, 4))
        H[:, :2] = np.eye(2)
        return self._update(source, np.asarray(z, float), self.x[:2].copy(), H, R)

    def update_marker(self, z: np.ndarray, R: np.ndarray, marker: np.ndarray, source: str = "marker") -> bool:
        """z: the marker's pose (x, y, yaw) seen in the robot frame; marker: its pose in the world."""
        x, y, yaw, _ = self.x
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = marker[0] - x, marker[1] - y
        h = np.array([c * dx + s * dy, -s * dx + c * dy, wrap(marker[2] - yaw)])
        H = np.array([[-c, -s, -s * dx + c * dy, 0.0], [s, -c, -c * dx - s * dy, 0.0], [0.0, 0.0, -1.0, 0.0]])
        return self._update(source, np.asarray(z, float), h, H, R, angle_rows=(2,))

    def update_bias(self, gyro_z: float, var: float) -> bool:
        """Standing still, the gyro reads its bias."""
        H = np.array([[0.0, 0.0, 0.0, 1.0]])
        return self._update("stationary", np.array([gyro_z]), self.x[3:4].copy(), H, np.array([[var]]))

    def reset(self, pose: np.ndarray, cov3: np.ndarray) -> None:
        """Re-initialise the pose (a global fix), keeping the gyro bias and its variance."""
        P = np.zeros((4, 4))
        P[:3, :3] = cov3
        P[3, 3] = self.P[3, 3]
        self._commit(np.array([*pose, self.x[3]], float), P)

    def _commit(self, x: np.ndarray, P: np.ndarray, check: bool = True) -> bool:
        P = 0.5 * (P + P.T)
        if not (np.isfinite(x).all() and np.isfinite(P).all()):
            return False
        if check:
            try:
                np.linalg.cholesky(P)
            except np.linalg.LinAlgError:  # lost definiteness to round-off: clamp the eigenvalues
                w, v = np.linalg.eigh(P)
                P = (v * np.maximum(w, 1e-15)) @ v.T
        self.x, self.P = x, P
        return True


_THRESHOLDS: dict[int, float] = {}


def _threshold(dof: int) -> float:
    t = _THRESHOLDS.get(dof)
    if t is None:
        t = _THRESHOLDS[dof] = float(chi2.ppf(GATE_PROBABILITY, dof))
    return t
