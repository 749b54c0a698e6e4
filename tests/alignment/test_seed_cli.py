"""`cadloc assembly FILE.step` on the issue's kind of assembly: a plain rod through two brackets with a nut
on each end, all at zero clearance, reads its sequence; a nut held from above only stops it with one
line naming the nut and why, exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from . import assembly_builders as ab


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "cadloc.service.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli-assemblies")
    return {
        "rod": ab.write(ab.rod_brackets(), d / "rod_brackets.step"),
        "nut": ab.write(ab.nut_under_plate(), d / "nut_alone.step"),
    }


def test_a_rod_through_two_brackets_with_nuts_seeds(files):
    r = run("assembly", str(files["rod"]), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["base"] == "plate"
    assert doc["sequence"] == [
        {"part": "bracket_left", "onto": "plate"},
        {"part": "bracket_right", "onto": "plate"},
        {"part": "rod", "onto": ["bracket_left", "bracket_right"]},
        {"part": "nut_left", "onto": ["rod", "bracket_left"]},
        {"part": "nut_right", "onto": ["rod", "bracket_right"]},
    ]


def test_a_part_that_cannot_be_placed_is_one_line_and_exit_2(files):
    r = run("assembly", str(files["nut"]))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "'nut'" in lines[0] and "from above or the side" in lines[0], r.stderr
