"""The robot configuration (the contract's RobotConfig): wheels, encoders, initial pose, markers,
sensor extrinsics and an optional occupancy-grid map. Metres, radians."""

from __future__ import annotations

import base64
import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InvalidConfig


@dataclass(frozen=True)
class Pose2:
    """A planar pose: x, y (m) and yaw (rad, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float

    def array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])


@dataclass(frozen=True)
class GridMap:
    """An occupancy grid (ROS map_server convention): `occupied` (h, w) bool with row 0 at the top of the
    image, `resolution` m per cell, `origin` the world pose (x, y, yaw) of the lower-left cell's corner."""

    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RobotConfig:
    id: str
    wheel_radius: float
    wheel_base: float
    ticks_per_rev: int
    initial_pose: Pose2 = field(default_factory=lambda: Pose2(0.0, 0.0, 0.0))
    markers: dict[str, Pose2] = field(default_factory=dict)
    wheel_radius_left: float | None = None
    wheel_radius_right: float | None = None
    encoder_bits: int | None = None
    initial_covariance: np.ndarray = field(default_factory=lambda: np.diag([1e-4, 1e-4, 1e-4]))
    sensors: dict[str, Pose2] = field(default_factory=dict)
    map: GridMap | None = None

    @property
    def radius_left(self) -> float:
        return self.wheel_radius_left or self.wheel_radius

    @property
    def radius_right(self) -> float:
        return self.wheel_radius_right or self.wheel_radius

    def to_dict(self) -> dict:
        d = {
            "id": self.id,
            "wheel_radius": self.wheel_radius,
            "wheel_base": self.wheel_base,
            "ticks_per_rev": self.ticks_per_rev,
            "initial_pose": {"x": self.initial_pose.x, "y": self.initial_pose.y, "yaw": self.initial_pose.yaw},
            "markers": {k: {"x": v.x, "y": v.y, "yaw": v.yaw} for k, v in self.markers.items()},
            "initial_covariance": self.initial_covariance.tolist(),
            "sensors": {k: {"x": v.x, "y": v.y, "yaw": v.yaw} for k, v in self.sensors.items()},
        }
        for k in ("wheel_radius_left", "wheel_radius_right", "encoder_bits"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d


def _num(d: dict, key: str, where: str, positive: bool = False, required: bool = True) -> float | None:
    if key not in d or d[key] is None:
        if required:
            raise InvalidConfig(f"{where}: '{key}' is missing.")
        return None
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InvalidConfig(f"{where}: '{key}' must be a finite number, not {v!r}.")
    if positive and v <= 0:
        raise InvalidConfig(f"{where}: '{key}' must be positive, not {v!r}.")
    return float(v)


def _pose2(d: Any, where: str) -> Pose2:
    if not isinstance(d, dict):
        raise InvalidConfig(f'{where} must be an object {{"x", "y", "yaw"}}.')
    return Pose2(_num(d, "x", where), _num(d, "y", where), _num(d, "yaw", where))


def parse_config(d: Any, default_id: str | None = None) -> RobotConfig:
    """The contract's RobotConfig, checked field by field."""
    if not isinstance(d, dict):
        raise InvalidConfig("The robot configuration must be a JSON object.")
    rid = d.get("id", default_id)
    if not isinstance(rid, str) or not rid:
        raise InvalidConfig("The robot configuration needs an 'id' (a non-empty string).")
    where = f"robot '{rid}'"
    ticks = d.get("ticks_per_rev")
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks <= 0:
        raise InvalidConfig(f"{where}: 'ticks_per_rev' must be a positive integer, not {ticks!r}.")
    bits = d.get("encoder_bits")
    if bits is not None and (isinstance(bits, bool) or not isinstance(bits, int) or not 2 <= bits <= 64):
        raise InvalidConfig(f"{where}: 'encoder_bits' must be an integer from 2 to 64, not {bits!r}.")
    cov = d.get("initial_covariance")
    # no initial pose: with a map the start is unknown (the first scan is matched over the whole map);
    # without one the robot starts at the origin of its odometry frame
    unknown_start = d.get("initial_pose") is None and d.get("map") is not None
    if cov is None:
        # an unknown start: anywhere on the map, any heading (the first scan is matched globally)
        cov = np.diag([1e4, 1e4, np.pi**2]) if unknown_start else np.diag([1e-4, 1e-4, 1e-4])
    else:
        cov = np.asarray(cov, dtype=float) if isinstance(cov, list) else np.zeros(0)
        if cov.shape != (3, 3) or not np.isfinite(cov).all() or np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() <= 0:
            raise InvalidConfig(f"{where}: 'initial_covariance' must be a positive definite 3x3 matrix.")
    markers = {str(k): _pose2(v, f"{where}: marker '{k}'") for k, v in (d.get("markers") or {}).items()}
    sensors = {str(k): _pose2(v, f"{where}: sensor '{k}'") for k, v in (d.get("sensors") or {}).items()}
    return RobotConfig(
        id=rid,
        wheel_radius=_num(d, "wheel_radius", where, positive=True),
        wheel_base=_num(d, "wheel_base", where, positive=True),
        ticks_per_rev=ticks,
        initial_pose=_pose2(d.get("initial_pose") or {"x": 0, "y": 0, "yaw": 0}, f"{where}: initial_pose"),
        markers=markers,
        wheel_radius_left=_num(d, "wheel_radius_left", where, positive=True, required=False),
        wheel_radius_right=_num(d, "wheel_radius_right", where, positive=True, required=False),
        encoder_bits=bits,
        initial_covariance=cov,
        sensors=sensors,
        map=_map(d["map"], where) if d.get("map") else None,
    )


def _map(d: Any, where: str) -> GridMap:
    """A ROS map_server map: a PGM or PNG image (base64), dark cells occupied (occupancy > 0.65)."""
    if not isinstance(d, dict) or "image" not in d:
        raise InvalidConfig(f"{where}: 'map' needs 'image' (base64 PGM/PNG), 'resolution' and 'origin'.")
    res = _num(d, "resolution", f"{where}: map", positive=True)
    origin = d.get("origin", [0.0, 0.0, 0.0])
    if not isinstance(origin, list) or len(origin) != 3 or not all(isinstance(v, (int, float)) for v in origin):
        raise InvalidConfig(f"{where}: map 'origin' must be [x, y, yaw].")
    try:
        from PIL import Image

        img = Image.open(io.BytesIO(base64.b64decode(d["image"], validate=True))).convert("L")
    except Exception:
        raise InvalidConfig(f"{where}: the map image is not a base64 PGM or PNG.") from None
    pixels = np.asarray(img, dtype=float) / 255.0
    return GridMap((1.0 - pixels) > 0.65, res, tuple(float(v) for v in origin))


def encode_map_image(occupied: np.ndarray) -> str:
    """Base64 PNG of an occupancy grid (occupied black), row 0 at the top: the inverse of the parser."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.where(occupied, 0, 254).astype(np.uint8)).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()
