"""Divergence: a kidnapped robot and an injected heading error are noticed, reported and recovered."""

from __future__ import annotations

import math

import numpy as np

from cadloc.robot.config import parse_config
from cadloc.robot.health import DivergencePolicy
from cadloc.robot.localizer import Localizer
from cadloc.robot.simulate import SimConfig, simulate

FIXES = ("marker", "pose_fix", "position_fix", "scan", "rf")
KIDNAP = (20.0, 2.5, -0.3, 2.0)  # carried 2.5 m and turned by 115 degrees between two marker sightings


def _errors(loc, truth):
    ref = {round(m["t"], 6): m for m in truth}
    return {
        round(e["t"], 6): (
            math.hypot(e["x"] - ref[round(e["t"], 6)]["x"], e["y"] - ref[round(e["t"], 6)]["y"]),
            e["status"],
        )
        for e in loc.trajectory
    }


def _run(config, log, policy=None, hook=None):
    loc = Localizer(parse_config(config), divergence=policy)
    for i, m in enumerate(log):
        if hook is not None:
            hook(loc, i, m)
        loc.push(m)
    loc.flush()
    return loc


def test_a_kidnapped_robot_is_flagged_within_5_fixes_and_recovered_within_20():
    config, log, truth = simulate(7, SimConfig(duration=40, path="straight", stops=False, kidnap=KIDNAP))
    loc = _run(config, log)
    err = _errors(loc, truth)
    fix_times = sorted({round(m["t"], 6) for m in log if m["type"] in FIXES and m["t"] >= KIDNAP[0]})
    statuses = [err[t][1] for t in fix_times]
    flagged = next(i for i, s in enumerate(statuses) if s != "tracking")
    assert flagged < 5, statuses[:10]
    recovered = next(
        i for i, t in enumerate(fix_times) if i > flagged and statuses[i] == "tracking" and err[t][0] < 0.1
    )
    assert recovered < 20, (statuses[:25], [round(err[t][0], 3) for t in fix_times[:25]])
    assert all(err[t][0] < 0.1 for t in fix_times[recovered:])  # and it stays recovered
    # the report says what happened and when
    ev = [e for e in loc.events if e["t"] is not None and e["t"] >= KIDNAP[0]]
    assert [e["status"] for e in ev][:3] == ["degraded", "lost", "recovering"] and ev[-1]["status"] == "tracking"
    assert "consecutive fixes rejected" in ev[1]["reason"] and "re-initialised" in ev[2]["reason"]
    assert ev[0]["t"] <= fix_times[4]
    # without recovery the gate locks the filter out: it stays lost, metres away
    stuck = _run(config, log, DivergencePolicy(enabled=False))
    assert _errors(stuck, truth)[fix_times[-1]][0] > 1.0 and stuck.status != "tracking"


def test_a_heading_error_of_30_degrees_injected_mid_run_recovers():
    config, log, truth = simulate(8, SimConfig(duration=40))
    half = len(log) // 2

    def inject(loc, i, m):
        if i == half:
            loc.flush()
            x = loc.ekf.x
            x[2] += math.radians(30)
            loc.ekf.set_state(x, loc.ekf.P)

    loc = _run(config, log, hook=inject)
    t_inject = log[half]["t"]
    err = _errors(loc, truth)
    assert err[round(log[-1]["t"], 6)][0] < 0.1 and loc.status == "tracking"
    assert any(e["status"] in ("degraded", "lost") and e["t"] >= t_inject for e in loc.events)
    final = loc.trajectory[-1]
    ref = truth[-1]
    assert abs((final["yaw"] - ref["yaw"] + np.pi) % (2 * np.pi) - np.pi) < math.radians(3)
