"""ROS bags: rosbag2 (sqlite3, mcap) and ROS 1 (compressed chunks) written with rosbags from the simulator
replay to the JSONL log's trajectory; the trajectory goes back out as a rosbag2 with covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.robot.bags import read_trajectory_bag, ticks_to_joint_states, write_measurement_bag, write_trajectory_bag
from cadloc.robot.config import Mount
from cadloc.robot.errors import InvalidConfig
from cadloc.robot.log import replay, replay_bag
from cadloc.robot.simulate import SimConfig, simulate


@pytest.fixture(scope="module")
def sim():
    config, log, truth = simulate(1, SimConfig(duration=7, lidar=True, markers=False, path="straight", scan_rate=1.0))
    fixes = [
        {
            "t": t,
            "type": "pose_fix",
            "x": truth[int(t * 100)]["x"] + 0.01,
            "y": truth[int(t * 100)]["y"],
            "yaw": truth[int(t * 100)]["yaw"],
            "covariance": np.diag([1e-3, 1e-3, 1e-3]).tolist(),
        }
        for t in (2.0, 4.0, 6.0)
    ]
    log = sorted(log + fixes, key=lambda m: m["t"])
    return config, log


def _rows(traj):
    return np.array([[e["t"], e["x"], e["y"], e["yaw"], *np.ravel(e["covariance"])] for e in traj])


@pytest.mark.parametrize(
    "storage, compression, name",
    [("sqlite3", None, "b2"), ("mcap", None, "b3"), ("ros1", "lz4", "b1.bag"), ("ros1", "bz2", "b1z.bag")],
)
def test_a_bag_replays_to_the_jsonl_trajectory(sim, tmp_path, storage, compression, name):
    config, log = sim
    ros = write_measurement_bag(tmp_path / name, log, config, storage, compression)
    doc = {**{k: v for k, v in config.items() if k != "type"}, "ros": ros}
    from_bag = replay_bag(tmp_path / name, doc)
    # the JSONL log of the same measurements: the wheel angles a ROS driver publishes
    jsonl = replay(list(enumerate(ticks_to_joint_states(log, config), 1)), config)
    a, b = _rows(jsonl.trajectory), _rows(from_bag.trajectory)
    assert a.shape == b.shape and np.abs(a - b).max() < 1e-9
    assert from_bag.stats.accepted["scan"] >= 6 and from_bag.stats.accepted["pose_fix"] == 3
    # and the encoder counts themselves give the same to the rounding of tick * 2 pi / N
    ticks = _rows(replay(list(enumerate(log, 1)), config).trajectory)
    assert np.abs(ticks - b).max() < 1e-5
    if storage == "mcap":  # a rosbag2's storage file names the bag too
        assert np.array_equal(_rows(replay_bag(next((tmp_path / name).glob("*.mcap")), doc).trajectory), b)


def test_the_trajectory_goes_out_as_a_rosbag2(sim, tmp_path):
    config, log = sim
    loc = replay(list(enumerate(log, 1)), config)
    n = write_trajectory_bag(tmp_path / "out", loc.trajectory, loc.events)
    back = read_trajectory_bag(tmp_path / "out")
    assert n == len(back) == len(loc.trajectory)
    assert {(e["frame_id"], e["child_frame_id"]) for e in back} == {("map", "base_link")}
    for e, f in zip(back, loc.trajectory, strict=True):
        assert abs(e["t"] - f["t"]) < 1e-9 and abs(e["x"] - f["x"]) < 1e-12
        assert abs(math.remainder(e["yaw"] - f["yaw"], 2 * math.pi)) < 1e-12
        assert np.allclose(e["covariance"], f["covariance"], rtol=0, atol=1e-15)
    with pytest.raises(InvalidConfig, match="not an empty folder"):
        write_trajectory_bag(tmp_path / "out", loc.trajectory)


def test_a_mount_from_tf_static_and_joint_states_over_odometry(tmp_path):
    mount = Mount(0.1, 0.0, 0.2, math.pi / 2, 0.0, 0.0)  # the IMU on its side
    R = Rotation.from_euler("xyz", [mount.roll, mount.pitch, mount.yaw])
    config = {"id": "r", "wheel_radius": 0.05, "wheel_base": 0.3, "ticks_per_rev": 1000}
    log = []
    for k in range(301):
        t = k * 0.01
        log.append(
            {
                "t": t,
                "type": "imu",
                "gyro": R.inv().apply([0, 0, 0.2]).tolist(),
                "accel": R.inv().apply([0, 0, 9.80665]).tolist(),
            }
        )
        if k % 5 == 0:
            log.append(
                {
                    "t": t,
                    "type": "joint_states",
                    "left": 4.0 * t - 0.2 * t * 0.15 / 0.05,
                    "right": 4.0 * t + 0.2 * t * 0.15 / 0.05,
                }
            )
            log.append({"t": t, "type": "odometry", "vx": -3.0, "wz": 1.0})  # ignored: the joint states drive
    ros = write_measurement_bag(tmp_path / "m", log, config, "sqlite3", mounts={"imu": mount})
    loc = replay_bag(tmp_path / "m", {**config, "ros": ros})
    r, p = loc.roll_pitch
    assert abs(r) < 1e-3 and abs(p) < 1e-3  # the IMU's frame came from /tf_static
    assert loc.pose()["yaw"] == pytest.approx(0.2 * 3.0, abs=1e-3) and loc.pose()["x"] > 0.5
    with pytest.raises(InvalidConfig, match="has no topic /nowhere"):
        replay_bag(tmp_path / "m", {**config, "ros": {**ros, "scan": "/nowhere"}})
    with pytest.raises(InvalidConfig, match="not a readable ROS bag"):
        (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n garbage")
        replay_bag(tmp_path / "junk.bag", {**config, "ros": ros})
