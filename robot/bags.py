"""ROS bags in and out, through the `rosbags` library (no ROS installation needed).

In: a ROS 1 `.bag` (compressed chunks included) or a rosbag2 (a folder, or its `.db3` / `.mcap` file),
read with rosbags' AnyReader. The config's `ros` map names the topics:
- `imu`: sensor_msgs/Imu -> imu (rates, specific force; the orientation too unless its covariance's
  first element is -1, the ROS "not provided" mark, or `imu_orientation` is false);
- `joint_states`: sensor_msgs/JointState -> joint_states (the wheel positions in rad of the joints
  named `left_joint` and `right_joint`);
- `odometry`: nav_msgs/Odometry -> odometry (its twist: body-frame velocities, REP-105, with the
  twist covariance, 6x6 in ROS order);
- `scan`: sensor_msgs/LaserScan -> scan;
- `pose_fix`: geometry_msgs/PoseWithCovarianceStamped -> pose_fix.
Each message's time is its `header.stamp`; the measurements come out in stamp order as contract
documents, so a bag and a JSONL log go through the same checks and the same filter. `/tf_static`
transforms from base_link to the IMU's and the LiDAR's frames give their mounts where the config has none.

Out: the fused trajectory as a rosbag2 folder: nav_msgs/Odometry on /cadloc/odometry, frame `map`,
child `base_link`, the pose covariance's x, y, yaw rows and columns (0, 1, 5) from the filter, the
others (z, roll, pitch, not estimated by a planar filter) 1e6; every status change as a
std_msgs/String on /cadloc/status.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import Mount, RosTopics
from .errors import InvalidConfig, LogNotFound

NOT_ESTIMATED = 1e6
ODOMETRY_TOPIC = "/cadloc/odometry"
STATUS_TOPIC = "/cadloc/status"


def is_bag(path: str | Path) -> bool:
    p = Path(path)
    return p.is_dir() or p.suffix in (".bag", ".db3", ".mcap")


def _bag_path(path: str | Path) -> Path:
    p = Path(path)
    if not p.exists():
        raise LogNotFound(f"{p}: no such bag")
    if p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        return p.parent  # a rosbag2 storage file: the bag is its folder
    return p


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _cov6(c: Any) -> list[list[float]]:
    return np.asarray(c, float).reshape(6, 6).tolist()


def read_bag(path: str | Path, ros: RosTopics) -> tuple[list[tuple[int, dict[str, Any]]], dict[str, Mount]]:
    """(index, measurement document) in stamp order, and the mounts found in /tf_static."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    topics = {
        t: kind
        for t, kind in (
            (ros.imu, "imu"),
            (ros.joint_states, "joint_states"),
            (ros.odometry, "odometry"),
            (ros.scan, "scan"),
            (ros.pose_fix, "pose_fix"),
        )
        if t
    }
    if not topics:
        raise InvalidConfig('A bag needs the config\'s "ros" map to name at least one topic.')
    docs: list[tuple[float, int, dict[str, Any]]] = []
    statics: dict[str, tuple[str, Any]] = {}
    frames: dict[str, str] = {}
    try:
        reader = AnyReader([_bag_path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except LogNotFound:
        raise
    except Exception as exc:
        raise InvalidConfig(f"{path}: not a readable ROS bag ({exc}).") from None
    try:
        present = {c.topic for c in reader.connections}
        missing = sorted(t for t in topics if t not in present)
        if missing:
            raise InvalidConfig(
                f"{path}: the bag has no topic {', '.join(missing)} (it has {', '.join(sorted(present))})."
            )
        conns = [c for c in reader.connections if c.topic in topics or c.topic == "/tf_static"]
        for n, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/tf_static":
                for tr in msg.transforms:
                    statics[tr.child_frame_id] = (tr.header.frame_id, tr.transform)
                continue
            kind = topics[conn.topic]
            doc = _convert(kind, msg, ros)
            if doc is None:
                continue
            frames.setdefault(kind, msg.header.frame_id)
            docs.append((doc["t"], n, doc))
    finally:
        reader.close()
    docs.sort(key=lambda d: (d[0], d[1]))
    mounts: dict[str, Mount] = {}
    for name, kind in (("imu", "imu"), ("lidar", "scan")):
        frame = frames.get(kind)
        if frame and frame in statics and statics[frame][0] in ("base_link", "base_footprint"):
            mounts[name] = _mount(statics[frame][1])
    return [(i + 1, d) for i, (_, _, d) in enumerate(docs)], mounts


def _mount(tf: Any) -> Mount:
    from scipy.spatial.transform import Rotation

    q = tf.rotation
    roll, pitch, yaw = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_euler("xyz")
    tr = tf.translation
    return Mount(float(tr.x), float(tr.y), float(tr.z), float(roll), float(pitch), float(yaw))


def _convert(kind: str, msg: Any, ros: RosTopics) -> dict[str, Any] | None:
    t = _stamp(msg.header)
    if kind == "imu":
        av, la, q = msg.angular_velocity, msg.linear_acceleration, msg.orientation
        doc: dict[str, Any] = {"t": t, "type": "imu", "gyro": [av.x, av.y, av.z], "accel": [la.x, la.y, la.z]}
        oc = np.asarray(msg.orientation_covariance, float)
        if ros.imu_orientation and oc[0] != -1 and (q.x, q.y, q.z, q.w) != (0.0, 0.0, 0.0, 0.0):
            doc["orientation"] = [q.x, q.y, q.z, q.w]
            if oc.any():
                doc["orientation_covariance"] = oc.reshape(3, 3).tolist()
        return doc
    if kind == "joint_states":
        names = list(msg.name)
        if ros.left_joint not in names or ros.right_joint not in names:
            return None  # another controller's joints
        pos = np.asarray(msg.position, float)
        return {
            "t": t,
            "type": "joint_states",
            "left": float(pos[names.index(ros.left_joint)]),
            "right": float(pos[names.index(ros.right_joint)]),
        }
    if kind == "odometry":
        tw = msg.twist.twist
        doc = {"t": t, "type": "odometry", "vx": tw.linear.x, "vy": tw.linear.y, "vz": tw.linear.z, "wz": tw.angular.z}
        c = np.asarray(msg.twist.covariance, float)
        if c.any():
            doc["covariance"] = _cov6(c)
        return doc
    if kind == "scan":
        r = np.asarray(msg.ranges, float)
        return {
            "t": t,
            "type": "scan",
            "angle_min": float(msg.angle_min),
            "angle_increment": float(msg.angle_increment),
            "range_min": float(msg.range_min),
            "range_max": float(msg.range_max),
            "ranges": [float(v) if math.isfinite(v) else None for v in r],
        }
    p = msg.pose.pose
    return {
        "t": t,
        "type": "pose_fix",
        "x": p.position.x,
        "y": p.position.y,
        "yaw": _yaw(p.orientation),
        "covariance": _cov6(msg.pose.covariance),
    }


def _time(typestore: Any, t: float) -> Any:
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return typestore.types["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=nsec)


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def write_trajectory_bag(
    out: str | Path, trajectory: Sequence[dict[str, Any]], events: Sequence[dict[str, Any]] = ()
) -> int:
    """The trajectory as a rosbag2 folder (see the module docstring); returns the messages written."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InvalidConfig(f"{out}: exists and is not an empty folder; the bag needs a new one.")
    if out.exists():
        out.rmdir()
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Odometry = T["nav_msgs/msg/Odometry"]
    count = 0
    with Writer(out, version=9) as w:
        conn = w.add_connection(ODOMETRY_TOPIC, Odometry.__msgtype__, typestore=ts)
        for e in trajectory:
            cov = np.diag([0.0, 0.0, NOT_ESTIMATED, NOT_ESTIMATED, NOT_ESTIMATED, 0.0])
            c3 = np.asarray(e["covariance"], float)
            ix = [0, 1, 5]
            cov[np.ix_(ix, ix)] = c3
            yaw = float(e["yaw"])
            msg = Odometry(
                header=T["std_msgs/msg/Header"](stamp=_time(ts, float(e["t"])), frame_id="map"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=float(e["x"]), y=float(e["y"]), z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](
                            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
                        ),
                    ),
                    covariance=cov.ravel(),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    ),
                    covariance=np.diag([NOT_ESTIMATED] * 6).ravel(),
                ),
            )
            w.write(conn, _ns(float(e["t"])), ts.serialize_cdr(msg, Odometry.__msgtype__))
            count += 1
        if events:
            String = T["std_msgs/msg/String"]
            sc = w.add_connection(STATUS_TOPIC, String.__msgtype__, typestore=ts)
            for ev in events:
                t = ev.get("t") or 0.0
                w.write(
                    sc,
                    _ns(float(t)),
                    ts.serialize_cdr(String(data=f"{ev['status']}: {ev['reason']}"), String.__msgtype__),
                )
                count += 1
    return count


def read_trajectory_bag(path: str | Path) -> list[dict[str, Any]]:
    """The /cadloc/odometry messages of a bag written by `write_trajectory_bag`, as pose dicts."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = []
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        conns = [c for c in reader.connections if c.topic == ODOMETRY_TOPIC]
        for conn, _, raw in reader.messages(connections=conns):
            m: Any = reader.deserialize(raw, conn.msgtype)
            c = np.asarray(m.pose.covariance, float).reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
            out.append(
                {
                    "t": _stamp(m.header),
                    "x": m.pose.pose.position.x,
                    "y": m.pose.pose.position.y,
                    "yaw": _yaw(m.pose.pose.orientation),
                    "covariance": c.tolist(),
                    "frame_id": m.header.frame_id,
                    "child_frame_id": m.child_frame_id,
                }
            )
    return out


def ticks_to_joint_states(log: Sequence[dict[str, Any]], config: dict[str, Any]) -> list[dict[str, Any]]:
    """The log with each wheel_ticks turned into joint_states: cumulative wheel angles (rad), the
    counter's wrap undone, as a ROS driver publishes them (and as a bag carries them)."""
    modulus = 2 ** config["encoder_bits"] if config.get("encoder_bits") else None
    rad_per_tick = 2 * math.pi / config["ticks_per_rev"] if config.get("ticks_per_rev") else 0.0
    unwrapped: list[int] | None = None
    last: tuple[int, int] | None = None
    out = []
    for m in log:
        if m.get("type") != "wheel_ticks":
            out.append(m)
            continue
        now = (int(m["left"]), int(m["right"]))
        if unwrapped is None or last is None:
            unwrapped = list(now)
        else:
            for i in range(2):
                d = now[i] - last[i]
                if modulus:
                    d = (d + modulus // 2) % modulus - modulus // 2
                unwrapped[i] += d
        last = now
        out.append(
            {
                "t": m["t"],
                "type": "joint_states",
                "left": unwrapped[0] * rad_per_tick,
                "right": unwrapped[1] * rad_per_tick,
            }
        )
    return out


def write_measurement_bag(
    path: str | Path,
    log: Sequence[dict[str, Any]],
    config: dict[str, Any],
    storage: str = "sqlite3",
    compression: str | None = None,
    mounts: dict[str, Mount] | None = None,
) -> dict[str, Any]:
    """Write contract measurements as a bag (what a ROS robot would record); returns the `ros` map
    that reads it back. storage: "sqlite3" or "mcap" (rosbag2) or "ros1" (a .bag file, compressed with
    "bz2" or "lz4" when asked). Wheel ticks become joint states (cumulative wheel angles, unwrapped),
    scans LaserScan, IMU samples Imu, pose fixes PoseWithCovarianceStamped, twists Odometry; markers and
    RF have no ROS message and are left out. `mounts` ("imu", "lidar") go to /tf_static as transforms
    from base_link to the sensors' frames."""
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    ros = {
        "imu": "/imu/data",
        "joint_states": "/joint_states",
        "left_joint": "wheel_left_joint",
        "right_joint": "wheel_right_joint",
        "scan": "/scan",
        "pose_fix": "/pose_fix",
        "odometry": "/odom",
    }
    kinds = {
        "imu": "sensor_msgs/msg/Imu",
        "joint_states": "sensor_msgs/msg/JointState",
        "scan": "sensor_msgs/msg/LaserScan",
        "pose_fix": "geometry_msgs/msg/PoseWithCovarianceStamped",
        "odometry": "nav_msgs/msg/Odometry",
    }
    frames = {"imu": "imu_link", "joint_states": "base_link", "scan": "laser", "pose_fix": "map", "odometry": "odom"}
    log = ticks_to_joint_states(log, config)
    seq = 0

    def header(t: float, frame: str) -> Any:
        nonlocal seq
        seq += 1
        stamp = _time(ts, t)
        if ros1:
            return T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(v: Sequence[float]) -> Any:
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def message(m: dict[str, Any]) -> tuple[str, Any] | None:
        t = float(m["t"])
        kind = m["type"]
        if kind == "imu":
            q = m.get("orientation") or [0.0, 0.0, 0.0, 1.0]
            if not m.get("orientation"):
                oc = np.array([-1.0] + [0.0] * 8)  # ROS: no orientation
            elif m.get("orientation_covariance"):
                oc = np.asarray(m["orientation_covariance"], float).ravel()
            else:
                oc = np.zeros(9)
            return "imu", T["sensor_msgs/msg/Imu"](
                header=header(t, frames["imu"]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                orientation_covariance=oc,
                angular_velocity=vec(m["gyro"]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vec(m["accel"]),
                linear_acceleration_covariance=np.zeros(9),
            )
        if kind == "joint_states":
            return "joint_states", T["sensor_msgs/msg/JointState"](
                header=header(t, frames["joint_states"]),
                name=[ros["left_joint"], ros["right_joint"]],
                position=np.array([float(m["left"]), float(m["right"])]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
        if kind == "scan":
            r = np.array([np.inf if v is None else v for v in m["ranges"]], dtype=np.float32)
            return "scan", T["sensor_msgs/msg/LaserScan"](
                header=header(t, frames["scan"]),
                angle_min=m["angle_min"],
                angle_max=m["angle_min"] + m["angle_increment"] * (len(r) - 1),
                angle_increment=m["angle_increment"],
                time_increment=0.0,
                scan_time=0.0,
                range_min=float(m.get("range_min", 0.0)),
                range_max=m["range_max"],
                ranges=r,
                intensities=np.zeros(0, np.float32),
            )
        if kind == "pose_fix":
            c6 = np.zeros((6, 6))
            c6[np.ix_([0, 1, 5], [0, 1, 5])] = np.asarray(m["covariance"], float)
            yaw = float(m["yaw"])
            return "pose_fix", T["geometry_msgs/msg/PoseWithCovarianceStamped"](
                header=header(t, frames["pose_fix"]),
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=float(m["x"]), y=float(m["y"]), z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](
                            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
                        ),
                    ),
                    covariance=c6.ravel(),
                ),
            )
        if kind == "odometry":
            c = np.asarray(m["covariance"], float).ravel() if m.get("covariance") else np.zeros(36)
            return "odometry", T["nav_msgs/msg/Odometry"](
                header=header(t, frames["odometry"]),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=vec([m["vx"], m.get("vy", 0.0), m.get("vz", 0.0)]),
                        angular=vec([0.0, 0.0, m.get("wz") or 0.0]),
                    ),
                    covariance=c,
                ),
            )
        return None

    path = Path(path)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        w1 = Writer1(path)
        if compression:
            w1.set_compression(Writer1.CompressionFormat[compression.upper()])
        writer: Any = w1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    conns: dict[str, Any] = {}
    with writer:
        if mounts:
            from scipy.spatial.transform import Rotation

            tfs = []
            for name, mt in mounts.items():
                q = Rotation.from_euler("xyz", [mt.roll, mt.pitch, mt.yaw]).as_quat()
                tfs.append(
                    T["geometry_msgs/msg/TransformStamped"](
                        header=header(float(log[0]["t"]) if log else 0.0, "base_link"),
                        child_frame_id=frames["imu" if name == "imu" else "scan"],
                        transform=T["geometry_msgs/msg/Transform"](
                            translation=vec([mt.x, mt.y, mt.z]),
                            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                        ),
                    )
                )
            tf = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
            writer.write(
                tf,
                _ns(float(log[0]["t"]) if log else 0.0),
                serialize(T["tf2_msgs/msg/TFMessage"](transforms=tfs), "tf2_msgs/msg/TFMessage"),
            )
        for m in log:
            got = message(m)
            if got is None:
                continue
            kind, msg = got
            if kind not in conns:
                conns[kind] = writer.add_connection(ros[kind], kinds[kind], typestore=ts)
            writer.write(conns[kind], _ns(float(m["t"])), serialize(msg, kinds[kind]))
    return {
        k: v for k, v in ros.items() if k in conns or k in ("left_joint", "right_joint") and "joint_states" in conns
    }
