"""A client generated from the live /openapi.json by a maintained generator (openapi-python-client)
drives upload -> assembly -> correction -> robot -> measurements -> pose against a real server: the
document is complete enough to program against."""

from __future__ import annotations

import importlib
import io
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cadloc.robot.log import replay
from cadloc.robot.simulate import SimConfig, simulate
from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step

from .servers import WRITE_KEY, Server

GENERATOR = Path(sys.executable).with_name("openapi-python-client")


@pytest.fixture(scope="module")
def client_package(tmp_path_factory):
    if not GENERATOR.exists() and not shutil.which("openapi-python-client"):
        pytest.skip("openapi-python-client is not installed")
    out = tmp_path_factory.mktemp("generated")
    with Server(out / "data") as server:
        cfg = out / "generator.yaml"
        cfg.write_text("post_hooks: []\nproject_name_override: cadloc_client\npackage_name_override: cadloc_client\n")
        r = subprocess.run(
            [
                str(GENERATOR),
                "generate",
                "--url",
                f"{server.url}/openapi.json",
                "--config",
                str(cfg),
                "--meta",
                "none",
                "--output-path",
                str(out / "cadloc_client"),
            ],
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert r.returncode == 0 and "Warning" not in r.stdout + r.stderr, r.stdout + r.stderr
        sys.path.insert(0, str(out))
        try:
            yield server, importlib.import_module("cadloc_client")
        finally:
            sys.path.remove(str(out))
            for name in [m for m in sys.modules if m.startswith("cadloc_client")]:
                del sys.modules[name]


def test_the_generated_client_drives_the_whole_service(client_package, tmp_path):
    server, pkg = client_package
    api = importlib.import_module("cadloc_client.api")
    models = importlib.import_module("cadloc_client.models")
    types = importlib.import_module("cadloc_client.types")
    parts_api = importlib.import_module("cadloc_client.api.parts")
    asm_api = importlib.import_module("cadloc_client.api.assemblies")
    robots_api = importlib.import_module("cadloc_client.api.robots")
    assert api and parts_api
    c = pkg.AuthenticatedClient(base_url=server.url, token=WRITE_KEY, raise_on_unexpected_status=True)

    files = [
        types.File(
            payload=io.BytesIO(
                to_step(tmp_path, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate").read_bytes()
            ),
            file_name="plate.step",
        ),
        types.File(
            payload=io.BytesIO(to_step(tmp_path, collared_pin(), name="pin").read_bytes()), file_name="pin.step"
        ),
    ]
    from cadloc_client.api.parts import get_part, upload_parts

    up = upload_parts.sync_detailed(client=c, body=models.UploadPartsStepFiles(files=files))
    assert up.status_code == 201, up.content
    ids = {p.name: p.id for p in up.parsed.parts}
    plate = get_part.sync(ids["plate"], client=c)
    assert isinstance(plate, models.Part) and len(plate.features.holes) == 2

    from cadloc_client.api.assemblies import create_assembly, create_correction, get_correction

    doc = {
        "name": "pins",
        "parts": {"plate": ids["plate"], "a": ids["pin"]},
        "base": "plate",
        "sequence": [{"part": "a", "onto": "plate"}],
    }
    made = create_assembly.sync_detailed(client=c, body=models.Assembly.from_dict(doc))
    assert made.status_code == 201, made.content
    aid = made.parsed.id
    obs = {"poses": {"a": {"position": [-0.034, 0.004, -0.006], "orientation": [0, 0, 0.1, 0.99498743710662]}}}
    corr = create_correction.sync(aid, client=c, body=models.Poses.from_dict(obs))
    assert isinstance(corr, models.Correction)
    a = corr.parts.additional_properties["a"]
    assert np.allclose(a.pose.position, [-0.03, 0, 0], atol=1e-9) and a.status.value in ("corrected", "low_confidence")
    rec = get_correction.sync(aid, corr.id, client=c)
    assert rec.id == corr.id
    bad = create_assembly.sync_detailed(
        client=c, body=models.Assembly.from_dict({**doc, "parts": {"plate": "nope", "a": ids["pin"]}})
    )
    assert bad.status_code == 422 and isinstance(bad.parsed, models.Error) and "nope" in bad.parsed.detail
    assert asm_api

    from cadloc_client.api.robots import add_measurements, create_robot, robot_pose, robot_trajectory

    config, log, _ = simulate(5, SimConfig(duration=6))
    cfg = {k: v for k, v in config.items() if k != "type"}
    r = create_robot.sync_detailed(client=c, body=models.RobotConfig.from_dict({**cfg, "id": "gen-1"}))
    assert r.status_code == 201, r.content
    for k in range(0, len(log), 250):
        got = add_measurements.sync_detailed(
            "gen-1", client=c, body=models.MeasurementBatch.from_dict({"measurements": log[k : k + 250]})
        )
        assert got.status_code == 200, got.content
    pose = robot_pose.sync("gen-1", client=c)
    ref = replay(list(enumerate(log, 1)), cfg).pose()
    assert abs(pose.x - ref["x"]) < 1e-9 and abs(pose.y - ref["y"]) < 1e-9 and abs(pose.yaw - ref["yaw"]) < 1e-9
    traj = robot_trajectory.sync("gen-1", client=c, limit=10)
    assert len(traj.items) == 10 and traj.next_
    assert robots_api
