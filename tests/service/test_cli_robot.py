"""`cadloc robot replay / evaluate / simulate` and `cadloc experiment rf` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "cadloc.service.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    r = run("robot", "simulate", "--out", str(d), "--seed", "2", "--duration", "20")
    assert r.returncode == 0, r.stderr
    return d


def test_replay_json_and_evaluate(sim):
    r = run("robot", "replay", str(sim / "log.jsonl"), "--json")
    assert r.returncode == 0, r.stderr
    traj = json.loads(r.stdout)["trajectory"]
    ts = [e["t"] for e in traj]
    assert ts == sorted(set(ts)) and len(traj) > 1000
    assert set(traj[-1]) >= {"t", "x", "y", "yaw", "covariance", "status"} and len(traj[-1]["covariance"]) == 3
    assert {e["status"] for e in traj} == {"tracking"} and json.loads(r.stdout)["events"] == []
    ev = run("robot", "evaluate", str(sim / "log.jsonl"), "--truth", str(sim / "truth.jsonl"), "--json")
    assert ev.returncode == 0, ev.stderr
    res = json.loads(ev.stdout)
    assert res["ate"] < 0.06 and 0.5 < res["nees"]["mean"] < 5
    table = run("robot", "evaluate", str(sim / "log.jsonl"), "--truth", str(sim / "truth.jsonl"))
    assert "ATE" in table.stdout and "NEES" in table.stdout
    replay_table = run("robot", "replay", str(sim / "log.jsonl"))
    assert "tracking" in replay_table.stdout and "accepted: marker" in replay_table.stdout


def test_a_kidnap_is_reported_with_its_times(tmp_path):
    r = run(
        "robot",
        "simulate",
        "--out",
        str(tmp_path),
        "--duration",
        "30",
        "--path",
        "straight",
        "--no-stops",
        "--kidnap",
        "15",
        "2.5",
        "-0.3",
        "2.0",
        "--seed",
        "7",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(run("robot", "replay", str(tmp_path / "log.jsonl"), "--json").stdout)
    assert [e["status"] for e in out["events"]][:3] == ["degraded", "lost", "recovering"]
    assert all(e["t"] >= 15 for e in out["events"]) and out["status"] == "tracking"
    table = run("robot", "replay", str(tmp_path / "log.jsonl")).stdout
    assert "lost (divergence: 5 consecutive fixes rejected)" in table


@pytest.mark.parametrize("fmt", ["mcap"])  # tests/robot/test_bags.py has the others
def test_replay_a_bag_and_write_the_trajectory_as_a_rosbag2(tmp_path, fmt):
    r = run(
        "robot",
        "simulate",
        "--out",
        str(tmp_path),
        "--duration",
        "4",
        "--path",
        "straight",
        "--lidar",
        "--no-markers",
        "--bag",
        fmt,
    )
    assert r.returncode == 0, r.stderr
    bag = tmp_path / ("log.bag" if fmt == "ros1" else "bag")
    out = tmp_path / "fused"
    r = run("robot", "replay", str(bag), "--config", str(tmp_path / "config.json"), "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    traj = json.loads(r.stdout)["trajectory"]
    from cadloc.robot.bags import read_trajectory_bag

    back = read_trajectory_bag(out)
    assert len(back) == len(traj) > 300 and abs(back[-1]["x"] - traj[-1]["x"]) < 1e-12
    assert traj[-1]["x"] > 0.5 and {e["status"] for e in traj} == {"tracking"}
    ev = run(
        "robot",
        "evaluate",
        str(bag),
        "--config",
        str(tmp_path / "config.json"),
        "--truth",
        str(tmp_path / "truth.jsonl"),
        "--json",
    )
    assert ev.returncode == 0 and json.loads(ev.stdout)["ate"] < 0.05, ev.stderr
    again = run("robot", "replay", str(bag), "--config", str(tmp_path / "config.json"), "--out", str(out))
    assert again.returncode == 2 and "not an empty folder" in again.stderr
    nobag = run("robot", "replay", str(bag))
    assert nobag.returncode == 2 and "--config" in nobag.stderr and len(nobag.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "line, words",
    [
        ('{"t": 1.0, "type": "teleport"}', "unknown measurement type"),
        ('{"t": 1.0, "type": "pose_fix", "x": NaN, "y": 0, "yaw": 0, "covariance": [[1,0,0],[0,1,0],[0,0,1]]}', "'x'"),
        ('{"t": 1.0, "type": "marker", "marker_id": 99, "x": 1, "y": 0, "yaw": 0}', "marker 99"),
        ("not json", "not valid JSON"),
    ],
)
def test_bad_log_lines_are_named(sim, tmp_path, line, words):
    lines = (sim / "log.jsonl").read_text().splitlines()[:50]
    lines.insert(20, line)
    (tmp_path / "bad.jsonl").write_text("\n".join(lines) + "\n")
    r = run("robot", "replay", str(tmp_path / "bad.jsonl"))
    assert r.returncode == 2 and "line 21" in r.stderr and words in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_zero_wheel_base_config(tmp_path):
    (tmp_path / "log.jsonl").write_text(
        json.dumps({"type": "config", "id": "x", "wheel_radius": 0.05, "wheel_base": 0, "ticks_per_rev": 100}) + "\n"
    )
    r = run("robot", "replay", str(tmp_path / "log.jsonl"))
    assert r.returncode == 2 and "wheel_base" in r.stderr


def test_experiment_rf(tmp_path):
    r = run("experiment", "rf", "--runs", "150", "--json", "--plot", str(tmp_path / "rf.png"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert len(res["points"]) == 28 and res["points"][0]["max_abs"] < 1e-9
    assert (tmp_path / "rf.png").stat().st_size > 10000
