"""Contract v2 semantics: twist odometry, an IMU orientation as a yaw source, 3-D sensor mounts (an IMU
on its side, a LiDAR upside down), a slope, and optional wheel fields."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.robot.config import parse_config
from cadloc.robot.errors import InvalidConfig, InvalidMeasurement
from cadloc.robot.evaluate import evaluate
from cadloc.robot.localizer import Localizer
from cadloc.robot.simulate import SimConfig, simulate

G = 9.80665
WHEELS = {"wheel_radius": 0.05, "wheel_base": 0.3, "ticks_per_rev": 1000}


def _run(config, log):
    loc = Localizer(parse_config(config))
    for m in log:
        loc.push(m)
    loc.flush()
    return loc


def test_twist_odometry_is_held_until_the_next_one_and_turns_by_wz_without_an_imu():
    # no wheel fields at all: a robot that publishes nav_msgs/Odometry twists at 10 Hz on a circle
    v, w = 0.5, 0.25
    log = [{"t": k * 0.1, "type": "odometry", "vx": v, "vy": 0.0, "wz": w} for k in range(101)]
    loc = _run({"id": "t"}, log)
    end = loc.trajectory[-1]
    yaw = w * 10.0
    assert end["t"] == 10.0 and end["yaw"] == pytest.approx(math.remainder(yaw, 2 * math.pi), abs=1e-9)
    assert end["x"] == pytest.approx(v / w * math.sin(yaw), abs=1e-3) and end["y"] == pytest.approx(
        v / w * (1 - math.cos(yaw)), abs=1e-3
    )
    # a sideways twist (vy, an omnidirectional base) moves sideways
    side = _run({"id": "t"}, [{"t": k * 0.1, "type": "odometry", "vx": 0.0, "vy": 0.2} for k in range(11)])
    assert side.trajectory[-1]["y"] == pytest.approx(0.2, abs=1e-12) and abs(side.trajectory[-1]["x"]) < 1e-12


def test_with_an_imu_the_twist_heading_comes_from_the_gyro():
    log = []
    for k in range(201):
        t = k * 0.05
        log.append({"t": t, "type": "imu", "gyro": [0.0, 0.0, 0.3], "accel": [0.0, 0.0, G]})
        if k % 2 == 0:
            log.append({"t": t, "type": "odometry", "vx": 0.4, "wz": 0.0})  # a twist whose wz is wrong
    loc = _run({"id": "t"}, log)
    assert loc.trajectory[-1]["yaw"] == pytest.approx(math.remainder(0.3 * 10, 2 * math.pi), abs=1e-6)


def test_an_imu_orientation_is_a_yaw_source_and_sets_the_start_without_an_initial_pose():
    sim = SimConfig(duration=60, markers=False, imu_orientation=True, gyro_bias=0.02)
    config, log, truth = simulate(11, sim)
    with_yaw = _run(config, log)
    plain = _run(
        config, [{k: v for k, v in m.items() if k not in ("orientation", "orientation_covariance")} for m in log]
    )
    e1, e0 = evaluate(with_yaw.trajectory, truth), evaluate(plain.trajectory, truth)
    assert with_yaw.stats.accepted["imu_yaw"] > 5000 and e1["ate"] < 0.5 * e0["ate"], (e1["ate"], e0["ate"])
    # "not provided" (orientation_covariance[0] == -1) and imu_orientation false leave it out
    marked = [{**m, "orientation_covariance": [-1.0] + [0.0] * 8} if m["type"] == "imu" else m for m in log[:300]]
    assert "imu_yaw" not in _run(config, marked).stats.accepted
    assert "imu_yaw" not in _run({**config, "ros": {"imu_orientation": False}}, log[:300]).stats.accepted
    # no initial pose (and no map): the world frame is ENU, the first orientation sets the yaw
    q = Rotation.from_euler("z", 1.2).as_quat().tolist()
    parked = [
        {"t": k * 0.01, "type": "imu", "gyro": [0, 0, 0], "accel": [0, 0, G], "orientation": q} for k in range(50)
    ]
    loc = _run({"id": "p"}, parked)
    assert loc.pose()["yaw"] == pytest.approx(1.2, abs=1e-9) and loc.pose()["x"] == 0.0
    # with an initial pose, imu_yaw_offset maps the IMU's yaw into the world frame
    off = _run(
        {
            "id": "p",
            "initial_pose": {"x": 0, "y": 0, "yaw": 0.2},
            "imu_yaw_offset": -1.0,
            "initial_covariance": np.diag([1e-4, 1e-4, 1.0]).tolist(),
        },
        parked,
    )
    assert off.pose()["yaw"] == pytest.approx(0.2, abs=0.01)


def _turning_imu(mount: Rotation, w: float = 0.4, n: int = 300):
    """A robot turning on the spot at w, its IMU mounted with `mount` (sensor -> base_link)."""
    body_gyro, body_acc = np.array([0.0, 0.0, w]), np.array([0.0, 0.0, G])
    gyro, acc = mount.inv().apply(body_gyro).tolist(), mount.inv().apply(body_acc).tolist()
    log = [{"t": k * 0.01, "type": "imu", "gyro": gyro, "accel": acc} for k in range(n)]
    log += [
        {
            "t": k * 0.05,
            "type": "wheel_ticks",
            "left": -round(k * 0.05 * w * 0.15 / 0.05 / (2 * math.pi) * 1000),
            "right": round(k * 0.05 * w * 0.15 / 0.05 / (2 * math.pi) * 1000),
        }
        for k in range(n // 5)
    ]
    return sorted(log, key=lambda m: m["t"])


def test_an_imu_on_its_side_gives_the_heading_through_its_mount():
    mount = Rotation.from_euler("xyz", [math.pi / 2, 0.0, math.pi / 2])  # on its side, turned a quarter
    log = _turning_imu(mount)
    sensors = {"imu": {"x": 0.1, "y": 0.0, "z": 0.2, "roll": math.pi / 2, "pitch": 0.0, "yaw": math.pi / 2}}
    good = _run({"id": "s", **WHEELS, "sensors": sensors}, log)
    assert good.pose()["yaw"] == pytest.approx(0.4 * 2.99, abs=1e-3)
    r, p = good.roll_pitch
    assert abs(r) < 1e-3 and abs(p) < 1e-3  # base_link is level: the mount was taken out
    wrong = _run({"id": "s", **WHEELS}, log)  # the same IMU taken as mounted level: base_link seems rolled over
    assert abs(abs(wrong.roll_pitch[0]) - math.pi / 2) < 0.01


def test_driving_up_a_slope_projects_the_distance_by_the_pitch():
    pitch = math.radians(-10.0)  # nose up (REP-103: positive pitch is nose down)
    att = Rotation.from_euler("xyz", [0.0, pitch, 0.0])
    acc = att.inv().apply([0.0, 0.0, G]).tolist()
    ticks_per_m = 1000 / (2 * math.pi * 0.05)
    log = [{"t": k * 0.01, "type": "imu", "gyro": [0.0, 0.0, 0.0], "accel": acc} for k in range(1001)]
    log += [
        {
            "t": k * 0.05,
            "type": "wheel_ticks",
            "left": round(0.5 * k * 0.05 * ticks_per_m),
            "right": round(0.5 * k * 0.05 * ticks_per_m),
        }
        for k in range(201)
    ]
    loc = _run({"id": "ramp", **WHEELS}, sorted(log, key=lambda m: (m["t"], m["type"] != "imu")))
    travelled = 0.5 * 10.0
    assert loc.pose()["x"] == pytest.approx(travelled * math.cos(pitch), abs=0.01)
    assert abs(loc.roll_pitch[1] - pitch) < math.radians(0.5)


def test_a_lidar_mounted_upside_down_sees_the_world_mirrored_back():
    from cadloc.robot.config import Mount
    from cadloc.robot.scan import scan_points

    flipped = Mount(0.2, 0.0, 0.3, math.pi, 0.0, 0.0)  # rolled over: its beams sweep clockwise
    pts = scan_points(0.0, math.pi / 2, [1.0, 2.0], 10.0, flipped)
    assert np.allclose(pts, [[1.2, 0.0], [0.2, -2.0]])


def test_wheel_fields_are_needed_only_for_wheels():
    cfg = parse_config({"id": "no-wheels"})
    assert not cfg.has_wheels
    with pytest.raises(InvalidMeasurement, match="wheel_ticks need 'wheel_radius', 'wheel_base' and 'ticks_per_rev'"):
        Localizer(cfg).push({"t": 0.0, "type": "wheel_ticks", "left": 0, "right": 0})
    with pytest.raises(InvalidMeasurement, match="joint_states need"):
        Localizer(cfg).push({"t": 0.0, "type": "joint_states", "left": 0.0, "right": 0.0})
    with pytest.raises(InvalidConfig, match="left_joint"):
        parse_config({"id": "x", "ros": {"joint_states": "/joint_states"}})
    with pytest.raises(InvalidConfig, match="unknown ros field"):
        parse_config({"id": "x", "ros": {"imu_topic": "/imu"}})
    with pytest.raises(InvalidConfig, match="AMCL localizer needs a 'map'"):
        parse_config({"id": "x", "localizer": "amcl"})
    m = parse_config({"id": "x", "sensors": {"imu": {"x": 0, "y": 0, "z": 0.1, "roll": 0.1, "pitch": 0.2, "yaw": 0.3}}})
    assert np.allclose(m.sensors["imu"].rotation, Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix())
