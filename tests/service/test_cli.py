"""The `cadloc` command line as a user runs it: exit codes, one-line errors, the JSON document."""

import json
import subprocess
import sys

import pytest

from tests.cad.builders import plate_with_holes, to_step


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "cadloc.service.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


@pytest.fixture(scope="module")
def step_file(tmp_path_factory):
    return to_step(tmp_path_factory.mktemp("cli"), plate_with_holes(), name="plate")


def test_features_table(step_file):
    r = run("features", str(step_file))
    assert r.returncode == 0, r.stderr
    assert "plate" in r.stdout and "hole" in r.stdout and "dia mm" in r.stdout
    assert "10.000" in r.stdout  # the D10 through hole, in millimetres for a person


def test_features_json(step_file):
    r = run("features", str(step_file), "--json", "--mesh")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    (part,) = doc["parts"]
    assert part["units"] == "m" and len(part["holes"]) == 4 and part["mesh"]["triangles"]
    assert sorted(round(h["radius"] * 1e3, 6) for h in part["holes"]) == [3.0, 4.0, 4.0, 5.0]


@pytest.mark.parametrize(
    "content, words",
    [
        (b"", "empty"),
        (b"\x00\xff" * 500, "not a STEP file"),
        (b"ISO-10303-21;\nHEADER;\n", "truncated"),
    ],
)
def test_bad_files_give_one_line_and_exit_2(tmp_path, content, words):
    bad = tmp_path / "bad.stp"
    bad.write_bytes(content)
    r = run("features", str(bad))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and str(bad) in r.stderr and words in r.stderr
    assert "Traceback" not in r.stderr


def test_missing_file_exit_2(tmp_path):
    r = run("features", str(tmp_path / "nope.step"))
    assert r.returncode == 2 and "nope.step" in r.stderr and r.stderr.count("\n") == 1


def test_cranfield_export_then_features(tmp_path):
    r = run("cranfield", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cranfield_assembly.step").is_file()
    assert "ISO-10303-21" not in r.stdout and "Write  Done" not in r.stdout  # kernel chatter kept off stdout
    r = run("features", str(tmp_path / "cranfield_assembly.step"), "--json")
    names = [p["name"] for p in json.loads(r.stdout)["parts"]]
    assert names[0] == "plate_bottom" and "pendulum_head" in names and len(names) == 10


def test_features_json_of_a_real_file_has_url_safe_ids_and_its_products_name():
    from pathlib import Path

    from cadloc.cad.features import PART_ID_PATTERN

    nist = Path(__file__).resolve().parents[1] / "data" / "nist" / "nist_ctc_01_asme1_rd.stp"
    r = run("features", str(nist), "--json")
    assert r.returncode == 0, r.stderr
    (part,) = json.loads(r.stdout)["parts"]
    assert PART_ID_PATTERN.match(part["id"]) and part["id"].endswith(":0.0")
    assert part["name"] == part["product"] == "nist_ctc_01_asme1_rd"
    assert sorted(round(h["radius"] * 2e3, 2) for h in part["holes"]) == [20.0] * 2 + [25.0] * 4 + [35.0] * 4
