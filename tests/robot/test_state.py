"""The Localizer as the service keeps it: exact pickling, a bounded trajectory with the entries a batch
added, a side-effect-free check, and absurd but well-typed input answered with a sentence."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from cadloc.robot.config import parse_config
from cadloc.robot.errors import InvalidMeasurement, OutOfOrder, RobotError
from cadloc.robot.localizer import Localizer
from cadloc.robot.simulate import SimConfig, simulate


def _rows(traj):
    return np.array([[e["t"], e["x"], e["y"], e["yaw"], *np.ravel(e["covariance"]), e["gyro_bias"]] for e in traj])


@pytest.mark.parametrize("matcher", ["amcl", "correlative"])
def test_a_localizer_pickles_exactly_mid_run(matcher):
    config, log, _ = simulate(3, SimConfig(duration=12, lidar=True, path="straight", scan_rate=2.0))
    config.update(scan_matcher=matcher, amcl={"max_particles": 600, "min_particles": 200})
    a = Localizer(parse_config(config))
    cut = len(log) // 2 + 7
    for m in log[:cut]:
        a.push(m)
    assert a._queue  # measurements wait in the reorder buffer, the IMU's attitude is mid-way
    b = pickle.loads(pickle.dumps(a))
    for m in log[cut:]:
        a.push(m)
        b.push(m)
    a.flush()
    b.flush()
    assert np.array_equal(_rows(a.trajectory), _rows(b.trajectory))
    assert a.stats.accepted == b.stats.accepted and a.events == b.events
    if matcher == "amcl":
        assert a.stats.accepted.get("amcl", 0) > 0
        assert np.array_equal(a.amcl.particles, b.amcl.particles)
        assert a.amcl.rng.random() == b.amcl.rng.random()  # the numpy Generator's state came along


def test_the_trajectory_is_bounded_and_a_batch_takes_what_it_added():
    config, log, _ = simulate(1, SimConfig(duration=5))
    full = Localizer(parse_config(config))
    short = Localizer(parse_config(config), trajectory_limit=120)  # more than a batch adds
    taken = []
    for i in range(0, len(log), 100):
        n = short.trajectory.total
        for m in log[i : i + 100]:
            full.push(m)
            short.push(m)
        taken.extend(short.trajectory_since(n))
    full.flush()
    n = short.trajectory.total
    short.flush()
    taken.extend(short.trajectory_since(n))
    assert len(short.trajectory) == 120 and short.trajectory.total == len(full.trajectory) > 400
    assert short.trajectory[-1] == full.trajectory[-1] and short.trajectory[0] == full.trajectory[-120]
    assert len(short.trajectory._data) <= 2 * 12 * 120  # the memory is bounded too
    # every entry was taken exactly once, in order (a batch takes only its own)
    assert [e["t"] for e in taken] == [e["t"] for e in full.trajectory]
    assert all(e["status"] in ("tracking", "degraded", "lost", "recovering") for e in taken)
    assert set(short.pose()) == {"t", "x", "y", "yaw", "covariance", "status"}


def test_check_has_no_side_effects():
    config, log, _ = simulate(1, SimConfig(duration=2))
    loc = Localizer(parse_config(config))
    for m in log[:100]:
        loc.push(m)
    before = pickle.dumps(loc)
    for m in log[100:150]:
        loc.check(m)
    with pytest.raises(InvalidMeasurement):
        loc.check({"t": 1.0, "type": "imu", "gyro": [0, 0, 1e308], "accel": [0, 0, 9.8]})
    with pytest.raises(OutOfOrder):
        loc.check({"t": -5.0, "type": "imu", "gyro": [0, 0, 0], "accel": [0, 0, 9.8]})
    assert pickle.dumps(loc) == before


ABSURD = [
    ({"type": "wheel_ticks", "left": 10**400, "right": 0}, "'left' must be an encoder count under 2^62"),
    ({"type": "wheel_ticks", "left": 2**63, "right": 0}, "'left'"),
    ({"type": "imu", "gyro": [0.0, 0.0, 1e308], "accel": [0, 0, 9.8]}, "'gyro' must be at most 1000"),
    ({"type": "imu", "gyro": [0, 0, 0], "accel": [10**400, 0, 9.8]}, "'accel'"),
    ({"type": "odometry", "vx": 1e300}, "'vx'"),
    ({"type": "pose_fix", "x": 1e300, "y": 0, "yaw": 0, "covariance": np.eye(3).tolist()}, "'x'"),
    ({"type": "pose_fix", "x": 0, "y": 0, "yaw": 0, "covariance": [[1e308, 0, 0], [0, 1, 0], [0, 0, 1]]}, "covariance"),
    ({"type": "joint_states", "left": float("inf"), "right": 0.0}, "'left'"),
    ({"type": "imu", "gyro": [0, 0, 0], "accel": [0, 0, 9.8], "orientation": [0, 0, 0, 2]}, "unit quaternion"),
]


@pytest.mark.parametrize("doc, words", ABSURD)
def test_absurd_but_well_typed_input_is_a_sentence_with_its_line_and_moves_nothing(doc, words):
    config, log, _ = simulate(1, SimConfig(duration=2))
    loc = Localizer(parse_config(config))
    for m in log[:150]:
        loc.push(m)
    before = pickle.dumps(loc)
    with pytest.raises(RobotError) as e:
        loc.push({"t": 1.0, **doc}, line=77)
    assert e.value.detail.startswith("line 77:") and words in e.value.detail, e.value.detail
    assert pickle.dumps(loc) == before
    t = log[150]["t"]
    with pytest.raises(RobotError, match="'t'"):
        loc.push({"t": 1e308, "type": "imu", "gyro": [0, 0, 0], "accel": [0, 0, 9.8]})
    for m in log[150:]:  # and it carries on
        loc.push(m)
    loc.flush()
    assert math.isfinite(loc.pose()["x"]) and loc.pose()["t"] >= t


def test_a_huge_but_legal_tick_jump_is_a_finite_step():
    loc = Localizer(parse_config({"id": "r", "wheel_radius": 0.05, "wheel_base": 0.3, "ticks_per_rev": 1000}))
    loc.push({"t": 0.0, "type": "wheel_ticks", "left": 0, "right": 0})
    loc.push({"t": 0.1, "type": "wheel_ticks", "left": 2**61, "right": -(2**61)})
    loc.flush()
    p = loc.pose()
    assert all(math.isfinite(v) for v in (p["x"], p["y"], p["yaw"])) and np.isfinite(p["covariance"]).all()


def test_a_scan_with_no_returns_and_a_huge_time_gap_are_harmless():
    config, log, _ = simulate(3, SimConfig(duration=2, lidar=True))
    loc = Localizer(parse_config(config))
    for m in log:
        loc.push(m)
    loc.push(
        {"t": 2.5, "type": "scan", "angle_min": 0.0, "angle_increment": 0.1, "range_max": 5.0, "ranges": [None] * 60}
    )
    loc.push({"t": 9e9, "type": "wheel_ticks", "left": 5, "right": 7})
    loc.flush()
    assert loc.stats.rejected["scan_empty"] == 1
    p = loc.pose()
    assert (
        p["t"] == 9e9
        and all(math.isfinite(v) for v in (p["x"], p["y"], p["yaw"]))
        and np.isfinite(p["covariance"]).all()
    )
