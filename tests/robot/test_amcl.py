"""AMCL on the occupancy grid: a symmetric map with an unknown start, a kidnapped robot, and people and
carts in 30% of the beams (against the correlative matcher on the same scans); the sampling pieces."""

from __future__ import annotations

import math

import numpy as np

from cadloc.robot.amcl import Amcl, kld_limit
from cadloc.robot.config import AmclParams, parse_config
from cadloc.robot.evaluate import evaluate
from cadloc.robot.grid import Grid
from cadloc.robot.localizer import Localizer
from cadloc.robot.simulate import SimConfig, room_map, simulate

TUNED = {"alpha1": 0.05, "alpha2": 0.05, "alpha3": 0.05, "alpha4": 0.05}  # this robot's odometry is good


def _run(config, log, every_scan=None):
    loc = Localizer(parse_config(config))
    for m in log:
        loc.push(m)
        if every_scan is not None and m["type"] == "scan":
            loc.flush()
            every_scan(loc, m["t"])
    loc.flush()
    return loc


def _share_near(amcl, pose, radius=0.6):
    d = np.hypot(amcl.particles[:, 0] - pose[0], amcl.particles[:, 1] - pose[1])
    dyaw = np.abs((amcl.particles[:, 2] - pose[2] + np.pi) % (2 * np.pi) - np.pi)
    return float(amcl.weights[(d < radius) & (dyaw < 0.5)].sum())


def test_a_symmetric_map_stays_multimodal_until_the_distinguishing_box_is_seen():
    sim = SimConfig(
        duration=24, lidar=True, map="symmetric", path="straight", markers=False, stops=False, range_max=4.0
    )
    config, log, truth = simulate(2, sim)
    del config["initial_pose"], config["initial_covariance"]  # an unknown start
    config.update(localizer="amcl", amcl={**TUNED, "max_particles": 3000})
    ref = {round(m["t"], 6): m for m in truth}
    seen = []

    def watch(loc, t):
        r = ref[round(t, 6)]
        mirror = (6.0 - r["x"], 2.5 - r["y"], r["yaw"] + math.pi)  # the room's 180-degree symmetry
        true = _share_near(loc.amcl, (r["x"], r["y"], r["yaw"]), 1.0)
        seen.append((t, loc.status, true, _share_near(loc.amcl, mirror, 1.0)))

    loc = _run(config, log, watch)
    # the box at (7, 1.15) is out of the 4 m range until the robot passes x = 3 (t = 7.5 s)
    early = [s for s in seen if 2.0 <= s[0] <= 6.0]
    assert all(st == "lost" for _, st, _, _ in early)
    # both hypotheses live on: the twin keeps a weight comparable to the truth's (the scans fit both alike)
    # (a uniform cloud puts about 0.01 within 1 m and 0.5 rad of any pose)
    assert all(twin > 0.25 * true for _, _, true, twin in early), early
    assert all(twin > 0.02 and true > 0.02 for t, _, true, twin in early if t >= 4.0), early
    late = [s for s in seen if s[0] >= 16.0]
    assert all(true > 0.9 for _, _, true, _ in late) and late[-1][1] == "tracking", late
    assert late[-1][3] < 0.05  # the twin dies out
    ev = evaluate(loc.trajectory, truth, skip=16.0)
    assert ev["ate"] < 0.1


def test_amcl_recovers_a_kidnapped_robot_by_random_injection():
    sim = SimConfig(duration=70, lidar=True, path="straight", markers=False, stops=False, kidnap=(12.0, 1.5, 1.0, 1.2))
    config, log, truth = simulate(9, sim)
    config.update(localizer="amcl", amcl={**TUNED, "max_particles": 5000})
    injected = []
    loc = _run(config, log, lambda lc, t: injected.append(lc.amcl.injected))
    late = evaluate(loc.trajectory, truth, skip=60.0)
    assert late["ate"] < 0.15, late
    assert sum(injected) > 100 and loc.status == "tracking"
    assert any(e["status"] == "lost" and e["t"] > 12.0 for e in loc.events)
    # without augmented MCL (nav2's default alphas 0, 0) the cloud never leaves the wrong place
    config["amcl"] = {**TUNED, "max_particles": 5000, "recovery_alpha_fast": 0.0, "recovery_alpha_slow": 0.0}
    stuck = _run(config, log)
    assert evaluate(stuck.trajectory, truth, skip=60.0)["ate"] > 0.5


def test_people_and_carts_in_30_percent_of_the_beams_amcl_against_the_correlative_matcher():
    sim = SimConfig(duration=20, lidar=True, path="straight", markers=False, dynamic_fraction=0.3, scan_rate=2.0)
    config, log, truth = simulate(3, sim)
    blocked = []
    for m in log:
        if m["type"] == "scan":
            blocked.append(np.mean([r is not None for r in m["ranges"]]))
    ates = {}
    for name, extra in (
        ("correlative", {}),
        ("amcl", {"localizer": "amcl", "amcl": TUNED}),
        ("ekf+amcl", {"scan_matcher": "amcl", "amcl": TUNED}),
    ):
        loc = _run({**config, **extra}, log)
        ates[name] = evaluate(loc.trajectory, truth)["ate"]
    assert ates["amcl"] < 0.05 and ates["ekf+amcl"] < 0.05, ates
    assert ates["correlative"] < 0.1, ates  # both hold here; benchmarks/amcl.py has the figures


def test_kld_sampling_adapts_the_particle_count_and_resampling_is_low_variance():
    assert kld_limit(1, 0.05, 0.99) == 0 and kld_limit(2, 0.05, 0.99) > 0
    assert np.all(np.diff(kld_limit(np.arange(2, 200), 0.05, 0.99)) > 0)
    grid = Grid(room_map())
    params = AmclParams(min_particles=100, max_particles=2000, seed=1)
    tight = Amcl(grid, params, np.array([1.0, 0.5, 0.2]), np.diag([1e-4, 1e-4, 1e-4]))
    tight.resample()
    wide = Amcl(grid, params, None, np.eye(3))
    wide.resample()
    assert len(tight.particles) == 100 and len(wide.particles) == 2000  # concentrated: few; spread: many
    # low-variance resampling: a particle of weight w is drawn floor(n w) or ceil(n w) times
    a = Amcl(grid, AmclParams(min_particles=1000, max_particles=1000, seed=2), None, np.eye(3))
    w = np.random.default_rng(0).random(1000)
    a.weights = w / w.sum()
    before = a.particles.copy()
    a.resample()
    counts = np.array([np.sum(np.all(a.particles == p, axis=1)) for p in before[:200]])
    expected = 1000 * (w / w.sum())[:200]
    assert np.all(np.abs(counts - expected) < 1.0 + 1e-9)
