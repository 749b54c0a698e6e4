"""`cadloc view`: the same glTF scenes written offline from a STEP file, or from a Correction with the
Poses and the Assembly it came from; bad input is one line and exit code 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cadloc.cad.model import Pose
from cadloc.service.cli import main
from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step
from tests.service.test_scenes import glb_json, load, local


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    to_step(d, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate")
    to_step(d, collared_pin(), name="pin")
    assembly = {
        "name": "pins",
        "parts": {"plate": "plate.step", "a": "pin.step", "b": "pin.step"},
        "base": "plate",
        "sequence": [{"part": "a", "onto": "plate"}, {"part": "b", "onto": "plate"}],
    }
    poses = [
        {"poses": {"a": {"position": [-0.033, 0.002, 0.004], "orientation": [0, 0, 0.1, 0.99498743710662]}}},
        {"poses": {"b": {"position": [0.031, -0.002, 0.003], "orientation": [0.05, 0, 0, 0.99874921777]}}},
    ]
    (d / "assembly.json").write_text(json.dumps(assembly))
    (d / "poses.json").write_text(json.dumps(poses))
    return d


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_view_a_step_file_writes_its_part_scene(files, capsys, tmp_path):
    out = tmp_path / "plate.glb"
    code, _, err = run(capsys, "view", files / "plate.step", "--out", out)
    assert code == 0 and f"wrote {out}" in err
    scene = load(out.read_bytes())
    holes = [n for n in scene.graph.nodes if n.startswith("plate/hole")]
    assert len(holes) == 2 and "plate/features" in scene.graph.nodes


def test_view_a_correction_matches_it_to_1e_9(files, capsys, tmp_path):
    code, out, err = run(
        capsys,
        "correct",
        "--assembly",
        files / "assembly.json",
        "--poses",
        files / "poses.json",
        "--parts",
        files,
        "--json",
    )
    assert code == 0, err
    corrections = json.loads(out)
    (tmp_path / "c.json").write_text(out)
    for index in (1,):  # the second of the file's corrections and poses
        glb = tmp_path / f"scene{index}.glb"
        code, _, err = run(
            capsys,
            "view",
            "--correction",
            tmp_path / "c.json",
            "--poses",
            files / "poses.json",
            "--assembly",
            files / "assembly.json",
            "--parts",
            files,
            "--index",
            index,
            "--out",
            glb,
        )
        assert code == 0, err
        data = glb.read_bytes()
        doc = glb_json(data)
        [root] = doc["scenes"][0]["nodes"]
        assert doc["nodes"][root]["name"] == "world"
        observed = json.loads((files / "poses.json").read_text())[index]["poses"]
        beside = {doc["nodes"][i]["name"] for i in doc["nodes"][root]["children"]}
        assert {"plate", "a", "b"} <= beside
        assert {n for n in beside if n.endswith("/observed")} == {f"{n}/observed" for n in observed}
        scene = load(data)
        for name, pc in corrections[index]["parts"].items():
            if pc["pose"] is not None:
                assert np.allclose(local(scene, name), Pose.from_dict(pc["pose"]).matrix(), atol=1e-9, rtol=0)
        for name, p in observed.items():
            got = local(scene, f"{name}/observed")
            want = Pose(p["position"], np.array(p["orientation"]) / np.linalg.norm(p["orientation"])).matrix()
            assert np.allclose(got, want, atol=1e-9, rtol=0)


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--correction", "c.json"], "needs --correction, --poses and --assembly"),
        (["--correction", "c.json", "--poses", "P", "--assembly", "A", "--index", "5"], "out of range"),
        (["--correction", "c.json", "--poses", "P", "--assembly", "A"], "pick one with --index"),
        (["PLATE", "--correction", "c.json"], "not both"),
        (["nothere.step"], "no such STEP file"),
        (["PLATE", "--out", "/no/such/dir/x.glb"], "does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(files, capsys, tmp_path, extra, words):
    (tmp_path / "c.json").write_text(json.dumps([{"parts": {}}, {"parts": {}}]))
    subs = {"c.json": tmp_path / "c.json", "P": files / "poses.json", "A": files / "assembly.json"}
    subs["PLATE"] = files / "plate.step"
    argv = ["view", *[subs.get(a, a) for a in extra]]
    if "--out" not in extra:
        argv += ["--out", tmp_path / "x.glb"]
    code, _, err = run(capsys, *argv)
    assert code == 2 and words in err and err.count("\n") == 1, err
