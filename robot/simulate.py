"""A seeded simulator of a differential-drive robot for tests and benchmarks.

The real robot differs from its configuration (wheel radii and track off by fractions of a percent),
its wheels slip a little, encoders are quantised (and can wrap), the gyro has a bias and white noise,
and known markers are seen at a few Hz when near. Output: the nominal RobotConfig document, the
measurement log (contract JSONL objects, time-ordered) and the true trajectory at every log time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import unicycle_step, wrap


@dataclass(frozen=True)
class SimConfig:
    duration: float = 60.0
    imu_rate: float = 100.0
    wheel_rate: float = 20.0
    marker_rate: float = 2.0
    wheel_radius: float = 0.05
    wheel_base: float = 0.30
    ticks_per_rev: int = 2048
    radius_error_left: float = 0.004  # the real left wheel is 0.4 % larger than configured
    radius_error_right: float = -0.003
    base_error: float = 0.01  # the real track is 1 % wider
    slip: float = 0.002  # relative wheel slip noise (std)
    gyro_bias: float = 0.01  # rad/s
    gyro_noise: float = 0.002  # rad/s per sample
    marker_range: float = 3.0
    marker_noise: tuple = (0.02, 0.02, np.deg2rad(2.0))
    encoder_bits: int | None = 16
    stops: bool = True  # stand still now and then (the gyro bias becomes observable)


def simulate(seed: int = 0, cfg: SimConfig = SimConfig()):
    """Return (config document, log list, truth list of {"t", "x", "y", "yaw"})."""
    rng = np.random.default_rng(seed)
    markers = {
        str(i): {"x": float(x), "y": float(y), "yaw": float(rng.uniform(-np.pi, np.pi))}
        for i, (x, y) in enumerate([(0, 2), (4, 2), (4, -2), (0, -2), (-4, 2), (-4, -2), (8, 0)])
    }
    config = {
        "type": "config",
        "id": "sim",
        "wheel_radius": cfg.wheel_radius,
        "wheel_base": cfg.wheel_base,
        "ticks_per_rev": cfg.ticks_per_rev,
        "initial_pose": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "markers": markers,
        "initial_covariance": np.diag([1e-6, 1e-6, 1e-6]).tolist(),
    }
    if cfg.encoder_bits:
        config["encoder_bits"] = cfg.encoder_bits
    r_l = cfg.wheel_radius * (1 + cfg.radius_error_left)
    r_r = cfg.wheel_radius * (1 + cfg.radius_error_right)
    base = cfg.wheel_base * (1 + cfg.base_error)
    dt = 1.0 / cfg.imu_rate
    n = int(cfg.duration * cfg.imu_rate)
    pose = np.zeros(3)
    ang_l = ang_r = 0.0  # true wheel rotation (rad)
    log, truth = [], []
    wheel_every = int(round(cfg.imu_rate / cfg.wheel_rate))
    marker_every = int(round(cfg.imu_rate / cfg.marker_rate))
    counts_mod = 2**cfg.encoder_bits if cfg.encoder_bits else None
    offset = int(rng.integers(0, counts_mod)) if counts_mod else 0  # counters start anywhere
    for k in range(n + 1):
        t = k * dt
        phase = t % 20.0
        if cfg.stops and phase < 2.0:
            v, w = 0.0, 0.0
        else:
            v = 0.4
            w = 0.35 * np.sin(2 * np.pi * t / 15.0) + (0.5 if phase > 16 else 0.0)
        if k:
            # wheels turn for the commanded motion on the real geometry, with slip
            wr = (2 * v + w * base) / (2 * r_r) * (1 + cfg.slip * rng.standard_normal())
            wl = (2 * v - w * base) / (2 * r_l) * (1 + cfg.slip * rng.standard_normal())
            ang_r += wr * dt
            ang_l += wl * dt
            d = (r_r * wr + r_l * wl) / 2 * dt
            dyaw = (r_r * wr - r_l * wl) / base * dt
            pose = unicycle_step(pose, d, dyaw)
            w_true = dyaw / dt
        else:
            w_true = 0.0
        gyro = [
            rng.normal(0, 0.002),
            rng.normal(0, 0.002),
            w_true + cfg.gyro_bias + cfg.gyro_noise * rng.standard_normal(),
        ]
        accel = [rng.normal(0, 0.05), rng.normal(0, 0.05), 9.80665 + rng.normal(0, 0.05)]
        log.append({"t": round(t, 6), "type": "imu", "gyro": gyro, "accel": accel})
        if k % wheel_every == 0:
            left = int(np.floor(ang_l / (2 * np.pi) * cfg.ticks_per_rev)) + offset
            right = int(np.floor(ang_r / (2 * np.pi) * cfg.ticks_per_rev)) + offset
            if counts_mod:
                left, right = left % counts_mod, right % counts_mod
            log.append({"t": round(t, 6), "type": "wheel_ticks", "left": left, "right": right})
        if k % marker_every == 0 and k:
            for mid, mk in markers.items():
                dx, dy = mk["x"] - pose[0], mk["y"] - pose[1]
                if np.hypot(dx, dy) > cfg.marker_range:
                    continue
                c, s = np.cos(pose[2]), np.sin(pose[2])
                z = np.array([c * dx + s * dy, -s * dx + c * dy, wrap(mk["yaw"] - pose[2])])
                z = z + rng.standard_normal(3) * np.asarray(cfg.marker_noise)
                log.append(
                    {
                        "t": round(t, 6),
                        "type": "marker",
                        "marker_id": int(mid),
                        "x": float(z[0]),
                        "y": float(z[1]),
                        "yaw": float(wrap(z[2])),
                        "covariance": np.diag(np.square(cfg.marker_noise)).tolist(),
                    }
                )
        truth.append({"t": round(t, 6), "x": float(pose[0]), "y": float(pose[1]), "yaw": float(pose[2])})
    return config, log, truth
