"""Wheel-aware stationarity: a robot driving straight is not standing still, a parked one is (motors
humming), and the gyro bias it learns standing still is the true one."""

from __future__ import annotations

from cadloc.robot.attitude import StationaryDetector
from cadloc.robot.config import parse_config
from cadloc.robot.evaluate import evaluate
from cadloc.robot.localizer import Localizer
from cadloc.robot.simulate import SimConfig, simulate


def _run(config, log, **kw):
    loc = Localizer(parse_config(config), **kw)
    for m in log:
        loc.push(m)
    loc.flush()
    return loc


def test_a_miscalibrated_robot_driving_straight_is_never_stationary():
    # constant speed on straight legs, radii and track off by up to 3 %: the gyro reads little more than its
    # bias and the accelerometer reads g, which an IMU-only detector takes for standing still
    config, log, truth = simulate(4, SimConfig(duration=40, path="straight", stops=False, miscalibration=3.0))
    loc = _run(config, log)
    assert loc.stats.accepted.get("stationary", 0) == 0
    assert abs(loc.ekf.x[3] - 0.01) < 0.002
    imu_only = _run(config, log, stationarity=StationaryDetector(require_wheels=False))
    assert imu_only.stats.accepted.get("stationary", 0) > 500  # the v1 detector fires on the straight legs
    assert evaluate(loc.trajectory, truth)["ate"] < evaluate(imu_only.trajectory, truth)["ate"]


def test_a_parked_robot_with_its_motors_humming_is_stationary():
    sim = SimConfig(duration=10, path="straight", speed=0.0, stops=False, accel_noise=0.3, gyro_noise=0.004)
    config, log, _ = simulate(5, sim)
    loc = _run(config, log)
    imu_samples = sum(m["type"] == "imu" for m in log)
    assert loc.stats.accepted["stationary"] > 0.85 * imu_samples
    assert abs(loc.ekf.x[3] - 0.01) < 0.001
    assert abs(loc.ekf.x[2]) < 0.005  # standing still the heading does not turn with the bias


def test_the_gyro_bias_converges_on_a_drive_with_stops_and_markers():
    config, log, truth = simulate(6, SimConfig(duration=60))
    loc = _run(config, log)
    assert abs(loc.ekf.x[3] - 0.01) < 0.001  # within 10 % of the truth
    ev = evaluate(loc.trajectory, truth)
    assert ev["ate"] < 0.05 and 0.5 < ev["nees"]["mean"] < 4.5
