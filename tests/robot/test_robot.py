"""Kinematics, odometry, attitude, the EKF over a simulated robot with wrong calibration, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cadloc.robot.attitude import Attitude
from cadloc.robot.config import parse_config
from cadloc.robot.errors import InvalidConfig, InvalidMeasurement, OutOfOrder
from cadloc.robot.evaluate import evaluate
from cadloc.robot.kinematics import body_speeds, unicycle_step, wheel_speeds
from cadloc.robot.localizer import Localizer
from cadloc.robot.odometry import WheelOdometry
from cadloc.robot.simulate import simulate

CONFIG = {
    "id": "r1",
    "wheel_radius": 0.05,
    "wheel_base": 0.3,
    "ticks_per_rev": 1000,
    "markers": {"7": {"x": 2.0, "y": 1.0, "yaw": math.pi}},
}


def test_wheel_speeds_follow_the_formula_and_invert():
    vr, vl = wheel_speeds(0.5, 0.2, 0.05, 0.3)
    assert vr == pytest.approx((2 * 0.5 + 0.2 * 0.3) / (2 * 0.05)) and vl == pytest.approx((1.0 - 0.06) / 0.1)
    assert body_speeds(vr, vl, 0.05, 0.3) == pytest.approx((0.5, 0.2))
    # a quarter circle of radius 1 in many small midpoint steps ends at (1, 1)
    p = np.zeros(3)
    for _ in range(1000):
        p = unicycle_step(p, math.pi / 2 / 1000, math.pi / 2 / 1000)
    assert np.allclose(p, [1, 1, math.pi / 2], atol=1e-6)


def test_odometry_increments_and_counter_wrap():
    cfg = parse_config({**CONFIG, "encoder_bits": 12})
    odo = WheelOdometry(cfg)
    assert odo.increment(4000, 4000) is None
    dc, dphi = odo.increment((4000 + 1000) % 4096, (4000 + 1200) % 4096)  # both counters wrap
    d_l, d_r = 2 * math.pi * 0.05, 2 * math.pi * 0.05 * 1.2
    assert dc == pytest.approx((d_r + d_l) / 2) and dphi == pytest.approx((d_r - d_l) / 0.3)


def _run(log, config, keep=None, **kw):
    loc = Localizer(parse_config(config), **kw)
    for m in log:
        if keep is None or m["type"] in keep:
            loc.push(m)
    loc.flush()
    return loc


def test_fusion_beats_odometry_and_is_consistent_with_a_wrong_calibration():
    config, log, truth = simulate(5)
    fused = _run(log, config)
    odo = _run(log, config, keep=("wheel_ticks",), use_gyro=False)
    ev_f, ev_o = evaluate(fused.trajectory, truth), evaluate(odo.trajectory, truth)
    assert ev_f["ate"] < ev_o["ate"] / 10, (ev_f["ate"], ev_o["ate"])
    assert ev_f["ate"] < 0.06
    assert 1.0 < ev_f["nees"]["mean"] < 4.5 and ev_f["nees"]["inside_95"] > 0.9
    assert fused.ekf.stats.accepted.get("marker", 0) > 50
    assert abs(fused.ekf.x[3] - 0.01) < 0.004  # the gyro bias, learnt standing still and from markers
    # the trajectory: one entry per distinct time, in time order
    ts = [e["t"] for e in fused.trajectory]
    assert ts == sorted(set(ts)) and len(ts) == len({m["t"] for m in log})


def test_an_outlier_fix_is_gated_and_counted():
    config, log, _ = simulate(1, __import__("cadloc.robot.simulate", fromlist=["SimConfig"]).SimConfig(duration=10))
    bad = {"t": 5.0, "type": "pose_fix", "x": 30.0, "y": -4.0, "yaw": 0.0, "covariance": np.diag([1e-4] * 3).tolist()}
    loc = _run(sorted(log + [bad], key=lambda m: m["t"]), config)
    assert loc.ekf.stats.rejected.get("pose_fix") == 1
    assert abs(loc.ekf.x[0]) < 10


@pytest.mark.parametrize(
    "m, err, words",
    [
        ({"t": 1.0, "type": "gps"}, InvalidMeasurement, "unknown measurement type 'gps'"),
        (
            {"t": 1.0, "type": "pose_fix", "x": float("nan"), "y": 0, "yaw": 0, "covariance": np.eye(3).tolist()},
            InvalidMeasurement,
            "'x'",
        ),
        ({"t": 1.0, "type": "marker", "marker_id": 3, "x": 1, "y": 0, "yaw": 0}, InvalidMeasurement, "marker 3"),
        ({"t": 1.0, "type": "imu", "gyro": [0, 0, float("inf")], "accel": [0, 0, 9.8]}, InvalidMeasurement, "gyro"),
        (
            {"t": 1.0, "type": "scan", "angle_min": 0, "angle_increment": 0.1, "range_max": 5, "ranges": [1.0]},
            InvalidMeasurement,
            "map",
        ),
    ],
)
def test_bad_measurements_name_the_line_and_keep_the_state(m, err, words):
    loc = Localizer(parse_config(CONFIG))
    loc.push({"t": 0.5, "type": "pose_fix", "x": 1.0, "y": 2.0, "yaw": 0.1, "covariance": np.eye(3).tolist()})
    loc.flush()
    before = loc.ekf.x.copy(), loc.ekf.P.copy()
    with pytest.raises(err) as e:
        loc.push(m, line=12)
    assert words in e.value.detail and e.value.detail.startswith("line 12:")
    assert np.array_equal(loc.ekf.x, before[0]) and np.array_equal(loc.ekf.P, before[1])


def test_time_going_backwards_beyond_the_buffer():
    loc = Localizer(parse_config(CONFIG), buffer=0.2)
    for t in (0.0, 0.5, 1.0):
        loc.push({"t": t, "type": "wheel_ticks", "left": 0, "right": 0})
    loc.push({"t": 0.9, "type": "wheel_ticks", "left": 0, "right": 0})  # late, within the buffer: fine
    with pytest.raises(OutOfOrder, match="older than the last processed"):
        loc.push({"t": 0.2, "type": "wheel_ticks", "left": 0, "right": 0}, line=9)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"wheel_base": 0}, "'wheel_base' must be positive"),
        ({"ticks_per_rev": 0}, "ticks_per_rev"),
        ({"wheel_radius": float("nan")}, "'wheel_radius' must be a finite number"),
        ({"initial_covariance": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}, "positive definite"),
    ],
)
def test_bad_configs(change, words):
    with pytest.raises(InvalidConfig, match=words):
        parse_config({**CONFIG, **change})


def test_attitude_finds_a_tilt():
    roll, pitch = math.radians(8), math.radians(-5)
    from scipy.spatial.transform import Rotation

    g = Rotation.from_euler("xyz", [roll, pitch, 0]).inv().apply([0, 0, 9.80665])  # gravity in the body
    att = Attitude()
    for k in range(400):
        att.update(k * 0.01, 0.0, 0.0, 0.0, *g)
    r, p = att.roll_pitch()
    assert abs(r - roll) < math.radians(0.5) and abs(p - pitch) < math.radians(0.5)


def test_the_imu_hot_path_is_the_general_motion_step():
    # _imu's inlined step (held wheel speed, tilt, gyro) must equal _advance + _move exactly
    from cadloc.robot.simulate import SimConfig

    config, log, _ = simulate(0, SimConfig(duration=20))
    fast, slow = Localizer(parse_config(config)), Localizer(parse_config(config))
    slow.amcl = False  # not None: the hot path is skipped (and the odometry frame integrated)
    for m in log:
        fast.push(m)
        slow.push(m)
    fast.flush()
    slow.flush()
    assert list(fast.trajectory) == list(slow.trajectory)


def test_late_measurements_within_the_buffer_are_processed_in_time_order():
    # (no markers: two sightings of one time keep their arrival order, which the shuffle would change)
    sim = __import__("cadloc.robot.simulate", fromlist=["SimConfig"]).SimConfig(duration=6, markers=False)
    config, log, _ = simulate(2, sim)
    shuffled = list(log)
    rng = np.random.default_rng(0)
    for i in range(0, len(shuffled) - 8, 8):  # swap neighbours: each arrives up to a few samples late
        j = i + int(rng.integers(1, 8))
        shuffled[i], shuffled[j] = shuffled[j], shuffled[i]
    a, b = _run(log, config), _run(shuffled, config)
    assert list(a.trajectory) == list(b.trajectory)
