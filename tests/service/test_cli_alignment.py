"""`cadloc correct`, `cadloc assembly` and `cadloc experiment cranfield` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "cadloc.service.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    d = tmp_path_factory.mktemp("cell")
    to_step(d, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate")
    to_step(d, collared_pin(), name="pin")
    asm = {
        "name": "pins",
        "parts": {"plate": "plate.step", "a": "pin.step", "b": "pin.step"},
        "base": "plate",
        "sequence": [{"part": "a", "onto": "plate"}, {"part": "b", "onto": "plate"}],
    }
    (d / "asm.json").write_text(json.dumps(asm))

    def obs(ax, bx):
        q = [0.0, 0.0, np.sin(0.2), np.cos(0.2)]
        return {
            "poses": {
                "a": {"position": [ax, 0.004, -0.006], "orientation": q},
                "b": {"position": [bx, -0.003, 0.005], "orientation": q},
            }
        }

    (d / "poses.json").write_text(json.dumps([obs(-0.035, 0.026), obs(-0.026, 0.033)]))
    return d


def test_correct_a_list_of_observations(cell):
    r = run(
        "correct",
        "--assembly",
        str(cell / "asm.json"),
        "--poses",
        str(cell / "poses.json"),
        "--parts",
        str(cell),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    docs = json.loads(r.stdout)
    assert len(docs) == 2
    for doc in docs:
        a, b = doc["parts"]["a"], doc["parts"]["b"]
        assert np.allclose(a["pose"]["position"], [-0.03, 0, 0], atol=1e-9)
        assert np.allclose(b["pose"]["position"], [0.03, 0, 0], atol=1e-9)
        assert a["free"] == ["spin"] and a["status"] == "corrected"
        assert {c["kind"] for c in a["constraints"]} >= {"plane", "hole"}
    table = run(
        "correct", "--assembly", str(cell / "asm.json"), "--poses", str(cell / "poses.json"), "--parts", str(cell)
    )
    assert table.returncode == 0 and "corrected" in table.stdout and "moved mm" in table.stdout


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda a, p: a.update(sequence=[{"part": "a", "onto": "b"}, {"part": "b", "onto": "a"}]), "cycle"),
        (lambda a, p: p[0]["poses"]["a"].update(position=[float("nan"), 0, 0]), "NaN"),
        (lambda a, p: p[0]["poses"]["a"].update(orientation=[0, 0, 0, 3]), "norm"),
        (lambda a, p: a["parts"].update(b="nothing.step"), "nothing.step"),
        (lambda a, p: p[0]["poses"].update(robot={"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}), "robot"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cell, tmp_path, change, words):
    asm = json.loads((cell / "asm.json").read_text())
    poses = json.loads((cell / "poses.json").read_text())
    change(asm, poses)
    (tmp_path / "a.json").write_text(json.dumps(asm))
    (tmp_path / "p.json").write_text(json.dumps(poses))
    r = run(
        "correct", "--assembly", str(tmp_path / "a.json"), "--poses", str(tmp_path / "p.json"), "--parts", str(cell)
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and words in r.stderr


def test_assembly_seeded_from_a_step(cranfield_step):
    r = run("assembly", str(cranfield_step["assembly"]), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["base"] == "plate_bottom" and len(doc["sequence"]) == 9 and len(doc["designed"]) == 9


def test_experiment_cranfield_json_and_plots(tmp_path):
    r = run(
        "experiment", "cranfield", "--runs", "2", "--seed", "3", "--json", "--plots", str(tmp_path), "--workers", "1"
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["runs"] == 2 and doc["method"] == "ours" and len(doc["parts"]) == 9
    assert doc["overall"]["correct_rate"] == 1.0
    assert (tmp_path / "pendulum.png").stat().st_size > 10000
    bad = run("experiment", "cranfield", "--noise", "loud")
    assert bad.returncode == 2 and "Unknown noise level 'loud'" in bad.stderr
