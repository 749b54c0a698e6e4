"""The viewer's HTTP endpoints through FastAPI's TestClient: the scenes of a stored part and a stored
correction (as the store holds them), keys, and the bounds of POST /v1/experiments."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from fastapi.testclient import TestClient

from cadloc.service.app import create_app
from cadloc.service.scenes import GLB_MEDIA_TYPE
from cadloc.service.settings import Settings
from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step
from tests.service.test_scenes import glb_json, load, local

KEY = "cl_viewer-test-key"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    spec = f"write:{hashlib.sha256(KEY.encode()).hexdigest()}"
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data"), preload_cranfield=False, api_keys=spec))
    with TestClient(app, headers={"Authorization": f"Bearer {KEY}"}) as c:
        yield c


@pytest.fixture(scope="module")
def stored(client, tmp_path_factory):
    d = tmp_path_factory.mktemp("steps")
    files = [
        ("files", ("plate.step", to_step(d, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate").read_bytes())),
        ("files", ("pin.step", to_step(d, collared_pin(), name="pin").read_bytes())),
    ]
    ids = {p["name"]: p["id"] for p in client.post("/v1/parts", files=files).json()["parts"]}
    doc = {
        "name": "pins",
        "parts": {"plate": ids["plate"], "a": ids["pin"], "b": ids["pin"]},
        "base": "plate",
        "sequence": [{"part": "a", "onto": "plate"}, {"part": "b", "onto": "plate"}],
    }
    aid = client.post("/v1/assemblies", json=doc).json()["id"]
    poses = {"poses": {"a": {"position": [-0.034, 0.004, -0.006], "orientation": [0, 0, 0.1, 0.99498743710662]}}}
    result = client.post(f"/v1/assemblies/{aid}/corrections", json=poses).json()
    [item] = client.get(f"/v1/assemblies/{aid}/corrections").json()["corrections"]
    assert isinstance(item["id"], str) and item["id"] == result["id"]  # the scene is addressed by that id
    return {"ids": ids, "aid": aid, "cid": str(item["id"]), "poses": poses, "result": result}


def test_the_part_scene_of_a_stored_part(client, stored):
    pid = stored["ids"]["plate"]
    r = client.get(f"/v1/parts/{pid}/scene.glb")
    assert r.status_code == 200 and r.headers["content-type"] == GLB_MEDIA_TYPE
    part = client.get(f"/v1/parts/{pid}").json()["features"]
    names = set(load(r.content).graph.nodes)
    assert {"plate", "plate/features"} | {f"plate/{h['id']}" for h in part["holes"]} <= names
    assert len(part["holes"]) == 2
    # a client that takes only octet streams (as generated clients do) gets the same bytes as one
    raw = client.get(f"/v1/parts/{pid}/scene.glb", headers={"Accept": "application/octet-stream"})
    assert raw.headers["content-type"] == "application/octet-stream" and raw.content == r.content


def test_the_scene_of_a_stored_correction(client, stored):
    aid, cid, result = stored["aid"], stored["cid"], stored["result"]
    r = client.get(f"/v1/assemblies/{aid}/corrections/{cid}/scene.glb")
    assert r.status_code == 200 and r.headers["content-type"] == GLB_MEDIA_TYPE
    doc = glb_json(r.content)
    [root] = doc["scenes"][0]["nodes"]
    beside = {doc["nodes"][i]["name"] for i in doc["nodes"][root]["children"]}
    assert {"plate", "a", "b", "a/observed"} <= beside and "b/observed" not in beside  # b was not observed
    scene = load(r.content)
    for name, pc in result["parts"].items():
        if pc["pose"] is None:
            assert np.allclose(local(scene, name), np.eye(4))
            continue
        m = np.eye(4)
        from scipy.spatial.transform import Rotation

        m[:3, :3] = Rotation.from_quat(pc["pose"]["orientation"]).as_matrix()
        m[:3, 3] = pc["pose"]["position"]
        assert np.allclose(local(scene, name), m, atol=1e-9, rtol=0), name
    assert np.allclose(local(scene, "a/observed")[:3, 3], stored["poses"]["poses"]["a"]["position"], atol=1e-12)


@pytest.mark.parametrize(
    "path, words",
    [
        ("/v1/parts/nope:0/scene.glb", "no part"),
        ("/v1/assemblies/nope/corrections/1/scene.glb", "no assembly"),
    ],
)
def test_unknown_ids_are_404_with_a_sentence(client, path, words):
    r = client.get(path)
    assert r.status_code == 404 and words in r.json()["detail"].lower(), r.text


def test_an_unknown_correction_is_404(client, stored):
    r = client.get(f"/v1/assemblies/{stored['aid']}/corrections/999999/scene.glb")
    assert r.status_code == 404 and "no correction '999999'" in r.json()["detail"], r.text


def test_scenes_need_a_key_and_the_page_does_not(client, stored):
    bare = TestClient(client.app)
    r = bare.get(f"/v1/parts/{stored['ids']['pin']}/scene.glb")
    assert r.status_code == 401 and r.json()["detail"]
    assert bare.get("/viewer").status_code == 200
    assert bare.get("/viewer/static/viewer.js").status_code == 200
    assert bare.post("/v1/experiments", json={"runs": 1}).status_code == 401
    assert bare.get("/v1/experiments").status_code == 401


def test_experiments_are_bounded_before_any_work(client):
    r = client.post("/v1/experiments", json={"runs": 1_000_000})
    assert r.status_code == 413, r.text
    assert "placements, more than the limit" in r.json()["detail"] and "at most 100 runs" in r.json()["detail"]
    r = client.post("/v1/experiments", json={"runs": 2, "noise": "loud"})
    assert r.status_code == 422 and "Unknown noise level 'loud'" in r.json()["detail"], r.text
    for body in ({"runs": 0}, {"runs": "many"}, {"runs": 2, "colour": "red"}, {"runs": 2, "method": "magic"}):
        r = client.post("/v1/experiments", json=body)
        assert r.status_code == 422 and r.json()["detail"], (body, r.text)
    # without the preloaded Cranfield parts there is nothing to run on: said, and nothing is stored
    r = client.post("/v1/experiments", json={"runs": 2})
    assert r.status_code == 409 and "Cranfield assembly is not loaded" in r.json()["detail"], r.text
    assert client.get("/v1/experiments").json() == {"items": []}
    assert client.get("/v1/experiments/" + "0" * 32).status_code == 404
    assert client.get("/v1/experiments/not-an-id").status_code == 422
    assert client.get("/v1/experiments/" + "0" * 32 + "/figures/shaft.png").status_code == 404
