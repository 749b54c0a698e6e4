"""The robot configuration (the contract's RobotConfig, v2): wheels (optional), encoders, initial pose,
markers, sensor mounts in 3-D, an optional occupancy-grid map, the ROS topic map and the localizer's
choice (EKF or AMCL) with its parameters. Metres, radians."""

from __future__ import annotations

import base64
import io
import math
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .errors import InvalidConfig

FloatArray = NDArray[np.float64]
LocalizerKind = Literal["ekf", "amcl"]
ScanMatcher = Literal["correlative", "amcl"]
MAX_ABS = 1e7  # metres: anything farther from the origin is not a cell


@dataclass(frozen=True)
class Pose2:
    """A planar pose: x, y (m) and yaw (rad, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float

    def array(self) -> FloatArray:
        return np.array([self.x, self.y, self.yaw])


@dataclass(frozen=True)
class Mount:
    """A sensor's mount in base_link (REP-103): translation (m) and roll, pitch, yaw (rad) applied as
    Rz(yaw) Ry(pitch) Rx(roll), like a ROS static transform. `rotation` takes sensor-frame vectors into
    base_link."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    @property
    def rotation(self) -> FloatArray:
        return cast(FloatArray, Rotation.from_euler("xyz", [self.roll, self.pitch, self.yaw]).as_matrix())

    @property
    def planar(self) -> bool:
        return self.roll == 0.0 and self.pitch == 0.0

    def array(self) -> FloatArray:
        """The planar part (x, y, yaw)."""
        return np.array([self.x, self.y, self.yaw])

    def to_dict(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "z": self.z, "roll": self.roll, "pitch": self.pitch, "yaw": self.yaw}


@dataclass(frozen=True)
class GridMap:
    """An occupancy grid (ROS map_server convention): `occupied` (h, w) bool with row 0 at the top of the
    image, `resolution` m per cell, `origin` the world pose (x, y, yaw) of the lower-left cell's corner."""

    occupied: NDArray[np.bool_]
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RosTopics:
    """Which bag topics feed which measurement (contract v2 "ros")."""

    odometry: str | None = None
    imu: str | None = None
    joint_states: str | None = None
    left_joint: str | None = None
    right_joint: str | None = None
    scan: str | None = None
    pose_fix: str | None = None
    imu_orientation: bool = True


@dataclass(frozen=True)
class AmclParams:
    """AMCL's parameters, named and defaulted as nav2's `amcl` node does, except the recovery rates:
    nav2 leaves augmented MCL off (0.0, 0.0); we use the values its documentation suggests (0.001, 0.1).
    Alphas: alpha1 rotation from rotation, alpha2 rotation from translation, alpha3 translation from
    translation, alpha4 translation from rotation (rad^2/rad^2, rad^2/m^2, m^2/m^2, m^2/rad^2)."""

    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2
    min_particles: int = 500
    max_particles: int = 2000
    pf_err: float = 0.05
    pf_z: float = 0.99
    laser_likelihood_max_dist: float = 2.0
    laser_max_range: float = 100.0
    laser_min_range: float = -1.0
    max_beams: int = 60
    sigma_hit: float = 0.2
    z_hit: float = 0.5
    z_rand: float = 0.5
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    resample_interval: int = 1
    recovery_alpha_fast: float = 0.1
    recovery_alpha_slow: float = 0.001
    seed: int = 0


@dataclass(frozen=True)
class RobotConfig:
    id: str
    wheel_radius: float | None = None
    wheel_base: float | None = None
    ticks_per_rev: int | None = None
    initial_pose: Pose2 = field(default_factory=lambda: Pose2(0.0, 0.0, 0.0))
    markers: dict[str, Pose2] = field(default_factory=dict)
    wheel_radius_left: float | None = None
    wheel_radius_right: float | None = None
    encoder_bits: int | None = None
    initial_covariance: FloatArray = field(default_factory=lambda: np.diag([1e-4, 1e-4, 1e-4]))
    sensors: dict[str, Mount] = field(default_factory=dict)
    map: GridMap | None = None
    ros: RosTopics = field(default_factory=RosTopics)
    imu_yaw_offset: float = 0.0
    localizer: LocalizerKind = "ekf"
    scan_matcher: ScanMatcher = "correlative"
    amcl: AmclParams = field(default_factory=AmclParams)
    # whether the start is known: False with a map and no initial pose (found by a global scan match),
    # or with an IMU orientation and no initial pose (the first orientation sets the yaw)
    initial_pose_given: bool = True

    @property
    def has_wheels(self) -> bool:
        return self.wheel_radius is not None and self.wheel_base is not None

    @property
    def radius_left(self) -> float:
        return float(self.wheel_radius_left or self.wheel_radius or 0.0)

    @property
    def radius_right(self) -> float:
        return float(self.wheel_radius_right or self.wheel_radius or 0.0)

    @property
    def unknown_start(self) -> bool:
        return not self.initial_pose_given and self.map is not None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "id": self.id,
            "initial_pose": {"x": self.initial_pose.x, "y": self.initial_pose.y, "yaw": self.initial_pose.yaw},
            "markers": {k: {"x": v.x, "y": v.y, "yaw": v.yaw} for k, v in self.markers.items()},
            "initial_covariance": self.initial_covariance.tolist(),
            "sensors": {k: v.to_dict() for k, v in self.sensors.items()},
            "localizer": self.localizer,
            "scan_matcher": self.scan_matcher,
        }
        for k in (
            "wheel_radius",
            "wheel_base",
            "ticks_per_rev",
            "wheel_radius_left",
            "wheel_radius_right",
            "encoder_bits",
        ):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.imu_yaw_offset:
            d["imu_yaw_offset"] = self.imu_yaw_offset
        return d


def _num(
    d: dict[str, Any],
    key: str,
    where: str,
    positive: bool = False,
    default: float | None = None,
    bound: float = MAX_ABS,
) -> float:
    v = d.get(key)
    if v is None:
        if default is None:
            raise InvalidConfig(f"{where}: '{key}' is missing.")
        return default
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InvalidConfig(f"{where}: '{key}' must be a finite number, not {v!r}.")
    try:
        f = float(v)
    except OverflowError:
        raise InvalidConfig(
            f"{where}: '{key}' must be a finite number, not an integer of {len(str(v))} digits."
        ) from None
    if not math.isfinite(f):
        raise InvalidConfig(f"{where}: '{key}' must be a finite number, not {v!r}.")
    if positive and f <= 0:
        raise InvalidConfig(f"{where}: '{key}' must be positive, not {v!r}.")
    if abs(f) > bound:
        raise InvalidConfig(f"{where}: '{key}' must be at most {bound:g} in magnitude, not {v!r}.")
    return f


def _opt_num(d: dict[str, Any], key: str, where: str, positive: bool = False, bound: float = MAX_ABS) -> float | None:
    return None if d.get(key) is None else _num(d, key, where, positive, bound=bound)


def _int(d: dict[str, Any], key: str, where: str, lo: int, hi: int) -> int | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise InvalidConfig(f"{where}: '{key}' must be an integer from {lo} to {hi}, not {v!r}.")
    return v


def _pose2(d: Any, where: str) -> Pose2:
    if not isinstance(d, dict):
        raise InvalidConfig(f'{where} must be an object {{"x", "y", "yaw"}}.')
    return Pose2(_num(d, "x", where), _num(d, "y", where), _num(d, "yaw", where, bound=100.0))


def _mount(d: Any, where: str) -> Mount:
    if not isinstance(d, dict):
        raise InvalidConfig(
            f'{where} must be an object {{"x", "y", "yaw"}} or {{"x", "y", "z", "roll", "pitch", "yaw"}}.'
        )
    z = 0.0
    return Mount(
        _num(d, "x", where, default=z, bound=1e3),
        _num(d, "y", where, default=z, bound=1e3),
        _num(d, "z", where, default=z, bound=1e3),
        _num(d, "roll", where, default=z, bound=100.0),
        _num(d, "pitch", where, default=z, bound=100.0),
        _num(d, "yaw", where, default=z, bound=100.0),
    )


def _ros(d: Any, where: str) -> RosTopics:
    if d is None:
        return RosTopics()
    if not isinstance(d, dict):
        raise InvalidConfig(f"{where}: 'ros' must be an object mapping topics.")
    kw: dict[str, Any] = {}
    for k in ("odometry", "imu", "joint_states", "left_joint", "right_joint", "scan", "pose_fix"):
        v = d.get(k)
        if v is not None and (not isinstance(v, str) or not 0 < len(v) <= 256):
            raise InvalidConfig(f"{where}: ros '{k}' must be a topic or joint name (a string), not {v!r}.")
        kw[k] = v
    o = d.get("imu_orientation", True)
    if not isinstance(o, bool):
        raise InvalidConfig(f"{where}: ros 'imu_orientation' must be true or false.")
    unknown = set(d) - set(kw) - {"imu_orientation"}
    if unknown:
        raise InvalidConfig(f"{where}: unknown ros field(s) {', '.join(sorted(unknown))}.")
    if (kw["joint_states"] is not None) and (kw["left_joint"] is None or kw["right_joint"] is None):
        raise InvalidConfig(f"{where}: ros 'joint_states' needs 'left_joint' and 'right_joint' (the joint names).")
    return RosTopics(**kw, imu_orientation=o)


def _amcl(d: Any, where: str) -> AmclParams:
    if d is None:
        return AmclParams()
    if not isinstance(d, dict):
        raise InvalidConfig(f"{where}: 'amcl' must be an object of AMCL parameters.")
    base = AmclParams()
    kw: dict[str, Any] = {}
    for k in d:
        if not hasattr(base, k):
            raise InvalidConfig(f"{where}: unknown AMCL parameter '{k}'.")
        if isinstance(getattr(base, k), int):
            n = _int(d, k, f"{where}: amcl", 0 if k == "seed" else 1, 2**31 if k == "seed" else 100_000)
            kw[k] = n
        else:
            kw[k] = _num(d, k, f"{where}: amcl", bound=1e6)
            if kw[k] < 0 and k != "laser_min_range":
                raise InvalidConfig(f"{where}: AMCL '{k}' must not be negative.")
    p = AmclParams(**{**base.__dict__, **kw})
    if p.min_particles > p.max_particles:
        raise InvalidConfig(f"{where}: AMCL 'min_particles' must not exceed 'max_particles'.")
    if not 0 < p.pf_err < 1 or not 0 < p.pf_z < 1 or p.sigma_hit <= 0:
        raise InvalidConfig(f"{where}: AMCL 'pf_err' and 'pf_z' must lie in (0, 1), and 'sigma_hit' be positive.")
    return p


def parse_config(d: Any, default_id: str | None = None) -> RobotConfig:
    """The contract's RobotConfig (v2), checked field by field; each error is one sentence naming it."""
    if not isinstance(d, dict):
        raise InvalidConfig("The robot configuration must be a JSON object.")
    rid = d.get("id", default_id)
    if not isinstance(rid, str) or not rid:
        raise InvalidConfig("The robot configuration needs an 'id' (a non-empty string).")
    where = f"robot '{rid}'"
    ticks = _int(d, "ticks_per_rev", where, 1, 2**40)
    bits = _int(d, "encoder_bits", where, 2, 64)
    cov_doc = d.get("initial_covariance")
    given = d.get("initial_pose") is not None
    unknown_start = not given and d.get("map") is not None
    if cov_doc is None:
        # an unknown start: anywhere on the map, any heading (the first scan is matched globally)
        cov: FloatArray = np.diag([1e4, 1e4, np.pi**2]) if unknown_start else np.diag([1e-4, 1e-4, 1e-4])
    else:
        try:
            cov = np.asarray(cov_doc, dtype=float) if isinstance(cov_doc, list) else np.zeros((0, 0))
        except (ValueError, TypeError, OverflowError):
            cov = np.zeros((0, 0))
        if (
            cov.shape != (3, 3)
            or not np.isfinite(cov).all()
            or np.abs(cov).max() > 1e12
            or np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() <= 0
        ):
            raise InvalidConfig(f"{where}: 'initial_covariance' must be a positive definite 3x3 matrix.")
        cov = 0.5 * (cov + cov.T)
    markers_doc = d.get("markers") or {}
    sensors_doc = d.get("sensors") or {}
    if not isinstance(markers_doc, dict):
        raise InvalidConfig(f'{where}: \'markers\' must be an object {{"<id>": {{"x", "y", "yaw"}}}}.')
    if not isinstance(sensors_doc, dict):
        raise InvalidConfig(f"{where}: 'sensors' must be an object {{\"<name>\": mount}}.")
    markers = {str(k): _pose2(v, f"{where}: marker '{k}'") for k, v in markers_doc.items()}
    sensors = {str(k): _mount(v, f"{where}: sensor '{k}'") for k, v in sensors_doc.items()}
    kind = d.get("localizer", "ekf")
    if kind not in ("ekf", "amcl"):
        raise InvalidConfig(f'{where}: \'localizer\' must be "ekf" or "amcl", not {kind!r}.')
    matcher = d.get("scan_matcher", "correlative")
    if matcher not in ("correlative", "amcl"):
        raise InvalidConfig(f'{where}: \'scan_matcher\' must be "correlative" or "amcl", not {matcher!r}.')
    grid = _map(d["map"], where) if d.get("map") else None
    if kind == "amcl" and grid is None:
        raise InvalidConfig(f"{where}: the AMCL localizer needs a 'map'.")
    radius = _opt_num(d, "wheel_radius", where, positive=True, bound=100.0)
    base = _opt_num(d, "wheel_base", where, positive=True, bound=100.0)
    return RobotConfig(
        id=rid,
        wheel_radius=radius,
        wheel_base=base,
        ticks_per_rev=ticks,
        initial_pose=_pose2(d.get("initial_pose") or {"x": 0, "y": 0, "yaw": 0}, f"{where}: initial_pose"),
        markers=markers,
        wheel_radius_left=_opt_num(d, "wheel_radius_left", where, positive=True, bound=100.0),
        wheel_radius_right=_opt_num(d, "wheel_radius_right", where, positive=True, bound=100.0),
        encoder_bits=bits,
        initial_covariance=cov,
        sensors=sensors,
        map=grid,
        ros=_ros(d.get("ros"), where),
        imu_yaw_offset=_num(d, "imu_yaw_offset", where, default=0.0, bound=100.0),
        localizer=cast(LocalizerKind, kind),
        scan_matcher=cast(ScanMatcher, matcher),
        amcl=_amcl(d.get("amcl"), where),
        initial_pose_given=given,
    )


MAX_MAP_PIXELS = 25_000_000


def _map(d: Any, where: str) -> GridMap:
    """A ROS map_server map: a PGM or PNG image (base64), dark cells occupied (occupancy > 0.65)."""
    if not isinstance(d, dict) or "image" not in d:
        raise InvalidConfig(f"{where}: 'map' needs 'image' (base64 PGM/PNG), 'resolution' and 'origin'.")
    res = _num(d, "resolution", f"{where}: map", positive=True, bound=1e3)
    origin = d.get("origin", [0.0, 0.0, 0.0])
    if not isinstance(origin, list) or len(origin) != 3:
        raise InvalidConfig(f"{where}: map 'origin' must be [x, y, yaw].")
    o = tuple(_num({"v": v}, "v", f"{where}: map origin") for v in origin)
    try:
        from PIL import Image

        raw = Image.open(io.BytesIO(base64.b64decode(d["image"], validate=True)))
        if raw.width * raw.height > MAX_MAP_PIXELS:
            raise InvalidConfig(f"{where}: the map has more than {MAX_MAP_PIXELS} pixels.")
        img = raw.convert("L")
    except InvalidConfig:
        raise
    except Exception:
        raise InvalidConfig(f"{where}: the map image is not a base64 PGM or PNG.") from None
    pixels = np.asarray(img, dtype=float) / 255.0
    return GridMap((1.0 - pixels) > 0.65, res, (o[0], o[1], o[2]))


def encode_map_image(occupied: NDArray[np.bool_]) -> str:
    """Base64 PNG of an occupancy grid (occupied black), row 0 at the top: the inverse of the parser."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.where(occupied, 0, 254).astype(np.uint8)).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()
