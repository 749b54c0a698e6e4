"""A seeded simulator of a differential-drive robot for tests and benchmarks.

The real robot differs from its configuration (wheel radii and track off by fractions of a percent,
scaled by `miscalibration`), its wheels slip a little, encoders are quantised (and can wrap), the gyro
has a bias and white noise, and known markers are seen at a few Hz when near. Options (each has a test):
- `path`: "laps" (a weaving drive with stops) or "straight" (laps of a rectangle: constant-speed
  straight legs joined by arcs, the robot steered along them by a guidance that sees the truth, so the
  wheel commands differ from the nominal geometry's "straight");
- `miscalibration`: the factor on the radius and track errors (0: a perfect calibration);
- `kidnap`: (t, dx, dy, dyaw): at t the robot is carried and turned while its odometry claims an
  ordinary step;
- `lidar` with `map`: "room" (asymmetric) or "symmetric" (a room with a 180-degree symmetry, broken by
  one small box), scans ray-cast at `scan_rate`, and `dynamic_fraction` of each scan's beams hitting
  people and carts that are not on the map (moving sectors at a shorter range);
- `imu_orientation`: the IMU also publishes an absolute orientation (ENU = the world frame here).
Output: the nominal RobotConfig document, the measurement log (contract JSONL objects, time-ordered,
plain floats) and the true trajectory at every log time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .config import GridMap, encode_map_image
from .ekf import wrap1

Path = Literal["laps", "straight"]
MapKind = Literal["room", "symmetric"]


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
    miscalibration: float = 1.0
    slip: float = 0.002  # relative wheel slip noise (std)
    gyro_bias: float = 0.01  # rad/s
    gyro_noise: float = 0.002  # rad/s per sample
    accel_noise: float = 0.05  # m/s^2 per sample (a humming motor's vibration)
    marker_range: float = 3.0
    marker_noise: tuple[float, float, float] = (0.02, 0.02, math.radians(2.0))
    markers: bool = True
    encoder_bits: int | None = 16
    stops: bool = True  # stand still now and then (the gyro bias becomes observable)
    path: Path = "laps"
    speed: float = 0.4
    kidnap: tuple[float, float, float, float] | None = None
    lidar: bool = False
    map: MapKind = "room"
    scan_rate: float = 5.0
    beams: int = 180
    range_max: float = 8.0
    range_noise: float = 0.01
    dynamic_fraction: float = 0.0
    imu_orientation: bool = False
    imu_yaw_noise: float = 0.02


# the rectangle the "straight" path laps (start at its lower-left corner, heading +x)
RECT = (0.0, 0.0, 6.0, 2.5)  # x0, y0, length, width
TURN_RADIUS = 0.5


def room_map(kind: MapKind = "room", resolution: float = 0.05) -> GridMap:
    """The cell around the rectangle: walls from (-2, -2) to (8, 4.5) m, pillars, and for "symmetric" a
    180-degree symmetry about the rectangle's centre (3, 1.25) broken only by one box, at (7, 1.15)."""
    w, h = int(round(10.0 / resolution)), int(round(6.5 / resolution))
    occ = np.zeros((h, w), bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True

    def box(x0: float, y0: float, x1: float, y1: float) -> None:
        c0, c1 = round((x0 + 2.0) / resolution), round((x1 + 2.0) / resolution)  # exact mirror images
        r1, r0 = h - round((y0 + 2.0) / resolution), h - round((y1 + 2.0) / resolution)
        occ[max(r0, 0) : max(r1, 0), max(c0, 0) : max(c1, 0)] = True

    if kind == "room":
        box(1.5, 0.9, 2.0, 1.6)
        box(4.5, -1.9, 5.0, -1.2)
        box(6.8, 3.0, 7.9, 3.3)
        box(-1.9, 2.0, -1.2, 2.4)
    else:  # point-symmetric about (3, 1.25): each box has its twin at (6 - x, 2.5 - y)
        for x0, y0, x1, y1 in ((1.5, 0.9, 2.0, 1.6), (-1.9, -1.0, -1.2, -0.6), (0.5, 3.6, 1.5, 4.5)):
            box(x0, y0, x1, y1)
            box(6.0 - x1, 2.5 - y1, 6.0 - x0, 2.5 - y0)
        box(6.8, 0.9, 7.3, 1.4)  # the distinguishing feature (no twin), beyond the rectangle's right leg
    return GridMap(occ, resolution, (-2.0, -2.0, 0.0))


def _plain(v: Any) -> Any:
    return float(v)


def _straight_command(pose: np.ndarray, speed: float, s: float) -> tuple[float, float, float]:
    """Guidance along the rectangle: (v, omega, path length advanced) with a heading-hold feedback."""
    x0, y0, L, W = RECT
    r = TURN_RADIUS
    legs = [L - 2 * r, W - 2 * r, L - 2 * r, W - 2 * r]
    arc = math.pi / 2 * r
    per = sum(legs) + 4 * arc
    u = s % per
    heading = 0.0
    for i, leg in enumerate(legs):
        if u < leg:
            ref_heading = heading
            # cross-track error to the leg's line
            cx, cy = [(x0 + r, y0), (x0 + L, y0 + r), (x0 + L - r, y0 + W), (x0, y0 + W - r)][i]
            d = math.hypot(pose[0] - cx, pose[1] - cy)
            ang = math.atan2(pose[1] - cy, pose[0] - cx) - ref_heading
            cross = d * math.sin(ang)
            w = -1.5 * wrap1(pose[2] - ref_heading) - 1.0 * cross
            return speed, w, speed
        u -= leg
        if u < arc:
            return speed, speed / r - 1.5 * wrap1(pose[2] - (heading + u / r)), speed
        u -= arc
        heading += math.pi / 2
    return speed, 0.0, speed


def simulate(
    seed: int = 0, cfg: SimConfig | None = None
) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Return (config document, log list, truth list of {"t", "x", "y", "yaw"})."""
    cfg = cfg or SimConfig()
    rng = np.random.default_rng(seed)
    if cfg.path == "straight":
        spots = [(0.0, -1.0), (3.0, -1.0), (6.0, -1.0), (7.0, 1.25), (6.0, 3.5), (3.0, 3.5), (0.0, 3.5), (-1.0, 1.25)]
    else:
        spots = [(0, 2), (4, 2), (4, -2), (0, -2), (-4, 2), (-4, -2), (8, 0)]
    markers = {
        str(i): {"x": float(x), "y": float(y), "yaw": float(rng.uniform(-np.pi, np.pi))}
        for i, (x, y) in enumerate(spots)
    }
    config: dict[str, Any] = {
        "type": "config",
        "id": "sim",
        "wheel_radius": cfg.wheel_radius,
        "wheel_base": cfg.wheel_base,
        "ticks_per_rev": cfg.ticks_per_rev,
        "initial_pose": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "markers": markers if cfg.markers else {},
        "initial_covariance": np.diag([1e-6, 1e-6, 1e-6]).tolist(),
    }
    if cfg.encoder_bits:
        config["encoder_bits"] = cfg.encoder_bits
    grid = None
    if cfg.lidar:
        from .grid import Grid

        gm = room_map(cfg.map)
        grid = Grid(gm)
        config["map"] = {"image": encode_map_image(gm.occupied), "resolution": gm.resolution, "origin": list(gm.origin)}
    k_cal = cfg.miscalibration
    r_l = cfg.wheel_radius * (1 + k_cal * cfg.radius_error_left)
    r_r = cfg.wheel_radius * (1 + k_cal * cfg.radius_error_right)
    base = cfg.wheel_base * (1 + k_cal * cfg.base_error)
    dt = 1.0 / cfg.imu_rate
    n = int(round(cfg.duration * cfg.imu_rate))
    pose = np.zeros(3)
    ang_l = ang_r = 0.0  # true wheel rotation (rad)
    log: list[dict[str, Any]] = []
    truth: list[dict[str, Any]] = []
    wheel_every = int(round(cfg.imu_rate / cfg.wheel_rate))
    marker_every = int(round(cfg.imu_rate / cfg.marker_rate))
    scan_every = int(round(cfg.imu_rate / cfg.scan_rate))
    counts_mod = 2**cfg.encoder_bits if cfg.encoder_bits else None
    offset = int(rng.integers(0, counts_mod)) if counts_mod else 0  # counters start anywhere
    s_path = 0.0
    kidnapped = False
    sectors = rng.uniform(-np.pi, np.pi, 4)  # where the people and carts are, seen from the robot
    for k in range(n + 1):
        t = k * dt
        phase = t % 20.0
        if cfg.stops and phase < 2.0:
            v, w = 0.0, 0.0
        elif cfg.path == "straight":
            v, w, ds = _straight_command(pose, cfg.speed, s_path)
            s_path += ds * dt
        else:
            v = cfg.speed
            w = 0.35 * np.sin(2 * np.pi * t / 15.0) + (0.5 if phase > 16 else 0.0)
        if k:
            # the wheels turn as the nominal geometry asks for (v, w), on the real geometry, with slip
            wr = (2 * v + w * cfg.wheel_base) / (2 * cfg.wheel_radius) * (1 + cfg.slip * rng.standard_normal())
            wl = (2 * v - w * cfg.wheel_base) / (2 * cfg.wheel_radius) * (1 + cfg.slip * rng.standard_normal())
            ang_r += wr * dt
            ang_l += wl * dt
            d = (r_r * wr + r_l * wl) / 2 * dt
            dyaw = (r_r * wr - r_l * wl) / base * dt
            mid = pose[2] + dyaw / 2
            pose = np.array([pose[0] + d * math.cos(mid), pose[1] + d * math.sin(mid), wrap1(pose[2] + dyaw)])
            w_true = dyaw / dt
        else:
            w_true = 0.0
        if cfg.kidnap is not None and not kidnapped and t >= cfg.kidnap[0]:
            kidnapped = True  # carried away: the wheels and the gyro do not see it
            pose = np.array([pose[0] + cfg.kidnap[1], pose[1] + cfg.kidnap[2], wrap1(pose[2] + cfg.kidnap[3])])
        gyro = [
            float(rng.normal(0, 0.002)),
            float(rng.normal(0, 0.002)),
            float(w_true + cfg.gyro_bias + cfg.gyro_noise * rng.standard_normal()),
        ]
        an = cfg.accel_noise
        accel = [float(rng.normal(0, an)), float(rng.normal(0, an)), float(9.80665 + rng.normal(0, an))]
        imu: dict[str, Any] = {"t": round(t, 6), "type": "imu", "gyro": gyro, "accel": accel}
        if cfg.imu_orientation:
            yaw_m = pose[2] + cfg.imu_yaw_noise * rng.standard_normal()
            imu["orientation"] = [0.0, 0.0, float(math.sin(yaw_m / 2)), float(math.cos(yaw_m / 2))]
            imu["orientation_covariance"] = np.diag([1e-4, 1e-4, cfg.imu_yaw_noise**2]).tolist()
        log.append(imu)
        if k % wheel_every == 0:
            left = int(np.floor(ang_l / (2 * np.pi) * cfg.ticks_per_rev)) + offset
            right = int(np.floor(ang_r / (2 * np.pi) * cfg.ticks_per_rev)) + offset
            if counts_mod:
                left, right = left % counts_mod, right % counts_mod
            log.append({"t": round(t, 6), "type": "wheel_ticks", "left": left, "right": right})
        if cfg.markers and k % marker_every == 0 and k:
            for mid_, mk in markers.items():
                dx, dy = mk["x"] - pose[0], mk["y"] - pose[1]
                if math.hypot(dx, dy) > cfg.marker_range:
                    continue
                c, s = math.cos(pose[2]), math.sin(pose[2])
                z = np.array([c * dx + s * dy, -s * dx + c * dy, wrap1(mk["yaw"] - pose[2])])
                z = z + rng.standard_normal(3) * np.asarray(cfg.marker_noise)
                log.append(
                    {
                        "t": round(t, 6),
                        "type": "marker",
                        "marker_id": int(mid_),
                        "x": float(z[0]),
                        "y": float(z[1]),
                        "yaw": float(wrap1(z[2])),
                        "covariance": np.diag(np.square(cfg.marker_noise)).tolist(),
                    }
                )
        if grid is not None and k % scan_every == 0:
            sectors = sectors + rng.normal(0, 0.05, len(sectors))  # the people and carts move
            log.append({"t": round(t, 6), "type": "scan", **_scan(grid, pose, cfg, rng, sectors)})
        truth.append({"t": round(t, 6), "x": float(pose[0]), "y": float(pose[1]), "yaw": float(pose[2])})
    return config, log, truth


def _scan(grid: Any, pose: np.ndarray, cfg: SimConfig, rng: np.random.Generator, sectors: np.ndarray) -> dict[str, Any]:
    ang = np.linspace(-np.pi, np.pi, cfg.beams, endpoint=False)
    r = np.array([grid.cast(pose[:2], pose[2] + a, cfg.range_max) for a in ang])
    r = r + cfg.range_noise * rng.standard_normal(len(r))
    if cfg.dynamic_fraction > 0:
        # sectors of the scan blocked by unmapped people and carts, nearer than the wall behind them
        width = 2 * np.pi * cfg.dynamic_fraction / len(sectors)
        d = np.abs((ang[None, :] - sectors[:, None] + np.pi) % (2 * np.pi) - np.pi)
        blocked = (d < width / 2).any(0)
        near = rng.uniform(0.4, 0.8, len(r)) * np.minimum(np.where(np.isfinite(r), r, cfg.range_max), cfg.range_max)
        r = np.where(blocked, np.minimum(near, r), r)
    r = np.where(np.isfinite(r) & (r < cfg.range_max), r, np.inf).astype(np.float32)  # as LaserScan carries them
    return {
        "angle_min": float(np.float32(-math.pi)),
        "angle_increment": float(np.float32(2 * math.pi / cfg.beams)),
        "range_max": float(np.float32(cfg.range_max)),
        "ranges": [float(v) if math.isfinite(v) else None for v in r],
    }
