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
    assert set(traj[-1]) >= {"t", "x", "y", "yaw", "covariance"} and len(traj[-1]["covariance"]) == 3
    ev = run("robot", "evaluate", str(sim / "log.jsonl"), "--truth", str(sim / "truth.jsonl"), "--json")
    assert ev.returncode == 0, ev.stderr
    res = json.loads(ev.stdout)
    assert res["ate"] < 0.06 and 0.5 < res["nees"]["mean"] < 5
    table = run("robot", "evaluate", str(sim / "log.jsonl"), "--truth", str(sim / "truth.jsonl"))
    assert "ATE" in table.stdout and "NEES" in table.stdout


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
