"""Robots: RobotConfig (contract v1 and v2), Measurement (a union on `type`), the fused pose, the
trajectory. Metres, radians, seconds; planar poses {x, y, yaw} with yaw counter-clockwise from +x."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import Field, StringConstraints

from .common import (
    Angle,
    Coordinate,
    Finite,
    Id,
    Int64,
    Matrix2,
    Matrix3,
    Matrix6,
    NonNegative,
    Quaternion,
    Request,
    Response,
    Time,
    Vec2,
)
from .rf import RFPath, Segment

MAX_RANGES = 100_000
MAX_MAP_BASE64 = 16 * 1024 * 1024
Rate = Annotated[float, Field(allow_inf_nan=False, ge=-1e3, le=1e3)]  # rad/s, m/s: far beyond any robot
Accel = Annotated[float, Field(allow_inf_nan=False, ge=-1e4, le=1e4)]  # m/s^2 (an IMU saturates near 160)
MagField = Annotated[float, Field(allow_inf_nan=False, ge=-1e9, le=1e9)]  # any unit
WheelRadius = Annotated[float, Field(allow_inf_nan=False, gt=0, le=100.0)]  # m
WheelBase = Annotated[float, Field(allow_inf_nan=False, gt=0, le=1000.0)]  # m
Topic = Annotated[str, StringConstraints(min_length=1, max_length=256)]
Key = Annotated[str, StringConstraints(min_length=1, max_length=128)]


Gyro = Annotated[list[Rate], Field(min_length=3, max_length=3)]
AccelVec = Annotated[list[Accel], Field(min_length=3, max_length=3)]
MagVec = Annotated[list[MagField], Field(min_length=3, max_length=3)]


class Pose2(Request):
    """A planar pose: x, y (m), yaw (rad)."""

    x: Coordinate
    y: Coordinate
    yaw: Angle


class Mount(Request):
    """A sensor's mount in base_link: planar {x, y, yaw} or 3-D with z, roll, pitch (Rz(yaw) Ry(pitch) Rx(roll))."""

    x: Coordinate
    y: Coordinate
    yaw: Angle
    z: Coordinate | None = None
    roll: Angle | None = None
    pitch: Angle | None = None


class GridMapDoc(Request):
    """A ROS map_server map: a base64 PGM or PNG image (dark cells occupied), metres per cell, origin [x, y, yaw]."""

    image: Annotated[str, StringConstraints(min_length=1, max_length=MAX_MAP_BASE64)]
    resolution: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1000.0)]
    origin: Annotated[list[Coordinate], Field(min_length=3, max_length=3)] | None = None


class RosTopics(Request):
    """Where a ROS bag's topics are (contract v2)."""

    odometry: Topic | None = None
    imu: Topic | None = None
    joint_states: Topic | None = None
    left_joint: Topic | None = None
    right_joint: Topic | None = None
    scan: Topic | None = None
    pose_fix: Topic | None = None
    imu_orientation: bool | None = None


class RobotConfig(Request):
    """The contract's RobotConfig; wheel fields are needed only when wheel ticks are fed (v2)."""

    id: Id
    type: Literal["config"] | None = Field(default=None, description="as on the first line of a log; ignored")
    wheel_radius: WheelRadius | None = None
    wheel_base: WheelBase | None = None
    ticks_per_rev: Annotated[int, Field(ge=1, le=2**31)] | None = None
    initial_pose: Pose2 | None = None
    markers: Annotated[dict[Key, Pose2], Field(max_length=100_000)] | None = None
    wheel_radius_left: WheelRadius | None = None
    wheel_radius_right: WheelRadius | None = None
    encoder_bits: Annotated[int, Field(ge=2, le=64)] | None = None
    initial_covariance: Matrix3 | None = None
    sensors: Annotated[dict[Key, Mount], Field(max_length=1000)] | None = None
    map: GridMapDoc | None = None
    ros: RosTopics | None = None
    imu_yaw_offset: Angle | None = None


class _Measurement(Request):
    t: Time


class WheelTicks(_Measurement):
    """Cumulative encoder counts."""

    type: Literal["wheel_ticks"]
    left: Int64
    right: Int64


class Imu(_Measurement):
    """Rates (rad/s), specific force (m/s^2), optional magnetometer (any unit) and absolute attitude (v2)."""

    type: Literal["imu"]
    gyro: Gyro
    accel: AccelVec
    mag: MagVec | None = None
    orientation: Quaternion | None = None
    orientation_covariance: Matrix3 | None = Field(
        default=None, description="3x3 (rad^2); a first entry of -1 marks 'not provided' (ROS)"
    )


class Marker(_Measurement):
    """A marker's pose in the robot frame."""

    type: Literal["marker"]
    marker_id: Int64 | Key
    x: Coordinate
    y: Coordinate
    yaw: Angle
    covariance: Matrix3 | None = None


class PoseFix(_Measurement):
    type: Literal["pose_fix"]
    x: Coordinate
    y: Coordinate
    yaw: Angle
    covariance: Matrix3


class PositionFix(_Measurement):
    type: Literal["position_fix"]
    x: Coordinate
    y: Coordinate
    covariance: Matrix2


class Scan(_Measurement):
    """A planar LiDAR scan against the configured map (ranges in m, angles in rad)."""

    type: Literal["scan"]
    angle_min: Angle
    angle_increment: Angle
    range_max: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1e6)]
    ranges: Annotated[list[NonNegative], Field(min_length=1, max_length=MAX_RANGES)]


class RFMeasurement(_Measurement):
    """The single-receiver RF method's request, the robot being the emitter."""

    type: Literal["rf"]
    receiver: Vec2
    los_bearing: Angle
    paths: Annotated[list[RFPath], Field(min_length=1, max_length=1000)]
    reflectors: Annotated[list[Segment], Field(max_length=100_000)] | None = None
    angle_sigma: Annotated[float, Field(allow_inf_nan=False, gt=0, le=10.0)] | None = None
    delay_sigma: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1.0)] | None = None
    path_difference_sigma: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1e6)] | None = None


class Odometry(_Measurement):
    """Body-frame velocities at t, held until the next odometry message (v2; nav_msgs/Odometry twist)."""

    type: Literal["odometry"]
    vx: Rate
    vy: Rate
    vz: Rate | None = None
    wz: Rate | None = None
    covariance: Matrix6 | Matrix3 | None = None


Measurement = Annotated[
    WheelTicks | Imu | Marker | PoseFix | PositionFix | Scan | RFMeasurement | Odometry,
    Field(discriminator="type"),
]


class MeasurementBatch(Request):
    """Measurements in time order; the whole batch is applied and stored, or none of it."""

    measurements: Annotated[list[Measurement], Field(min_length=1)]


Status = Literal["tracking", "degraded", "lost", "recovering"]


class RobotPose(Response):
    """The fused planar pose at `t` (null before any measurement) with its 3x3 covariance over (x, y, yaw)."""

    t: Finite | None
    x: Finite
    y: Finite
    yaw: Finite
    covariance: list[list[Finite]]
    status: Status | None = None


class Gates(Response):
    """Fixes the filter's gate took and refused so far, by source (marker, scan, rf, ...)."""

    accepted: dict[str, int]
    rejected: dict[str, int]


class Accepted(Response):
    accepted: int = Field(description="measurements taken from this batch")
    measurements: int = Field(description="measurements stored for the robot")
    pose: RobotPose
    gates: Gates


class Robot(Response):
    id: Id
    created: datetime | None = None
    measurements: int
    t: Finite | None = Field(description="the robot's clock: the newest measurement time, s")
    config: RobotConfig


class RobotSummary(Response):
    id: Id
    created: datetime | None = None
    measurements: int
    t: Finite | None


class RobotList(Response):
    items: list[RobotSummary]
    next: str | None


class TrajectoryEntry(Response):
    t: Finite
    x: Finite
    y: Finite
    yaw: Finite
    covariance: list[list[Finite]]
    status: Status | None = None
    gyro_bias: Finite | None = Field(default=None, description="rad/s, the filter's gyro bias estimate")


class Trajectory(Response):
    """Fused poses in time order, one per distinct measurement time."""

    items: list[TrajectoryEntry]
    next: str | None


__all__ = ["Measurement", "MeasurementBatch", "RobotConfig", "RobotPose"]
