"""POST /v1/assemblies/from-step over the app: an uploaded assembly STEP becomes a stored Assembly
(instances, designed poses, inferred sequence); bad files and uninferable assemblies are refused with a
sentence, and nothing is stored then."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from cadloc.alignment.experiment import draw_observations
from cadloc.service.app import create_app
from cadloc.service.settings import Settings
from tests.alignment import assembly_builders as ab


@pytest.fixture(scope="module")
def steps(tmp_path_factory):
    import cadquery as cq

    d = tmp_path_factory.mktemp("from-step")
    one = cq.Assembly(name="lone")
    one.add(ab.plate(), name="plate")
    builds = {
        "nested": ab.bolted(nested=True),
        "side_pin": ab.side_pin(),
        "nut_alone": ab.nut_under_plate(),
        "one": one,
    }
    return {k: ab.write(a, d / f"{k}.step").read_bytes() for k, a in builds.items()}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data"), preload_cranfield=False))
    with TestClient(app) as c:
        yield c


def _post(client, filename, data, **params):
    return client.post("/v1/assemblies/from-step", files=[("files", (filename, data))], params=params)


def _counts(client):
    return len(client.get("/v1/assemblies").json()["items"]), len(client.get("/v1/parts").json()["items"])


def test_a_nested_assembly_step_becomes_an_assembly(client, steps):
    r = _post(client, "bolted.step", steps["nested"])
    assert r.status_code == 201, r.text
    doc = r.json()
    assert r.headers["location"] == f"/v1/assemblies/{doc['id']}"
    assert doc["name"] == "bolted" and doc["base"] == "plate"
    assert list(doc["parts"]) == ["plate", "bracket", "bolt", "nut", "bolt_2", "nut_2", "bolt_3", "nut_3"]
    seq = [(e["part"], e["onto"] if isinstance(e["onto"], list) else [e["onto"]]) for e in doc["sequence"]]
    assert seq == [
        ("bracket", ["plate"]),
        ("bolt", ["bracket", "plate"]),
        ("bolt_2", ["bracket", "plate"]),
        ("bolt_3", ["bracket", "plate"]),
        ("nut", ["bolt", "plate"]),
        ("nut_2", ["bolt_2", "plate"]),
        ("nut_3", ["bolt_3", "plate"]),
    ]
    assert set(doc["designed"]) == set(doc["parts"]) - {"plate"}
    # the nut's designed pose is in its bolt's frame: straight below the head, 26 mm down
    assert np.allclose(doc["designed"]["nut"]["position"], [0, 0, -0.026], atol=1e-9)
    assert client.get(f"/v1/assemblies/{doc['id']}").json()["sequence"] == doc["sequence"]
    for pid in doc["parts"].values():  # every instance is a stored part
        assert client.get(f"/v1/parts/{pid}").status_code == 200
    # the same bytes again (their parts now known) seed the same assembly
    again = _post(client, "bolted.step", steps["nested"], name="again").json()
    assert again["name"] == "again" and again["sequence"] == doc["sequence"] and again["parts"] == doc["parts"]


def test_the_seeded_assembly_corrects_noisy_poses(client, steps):
    r = _post(client, "side_pin.step", steps["side_pin"])
    assert r.status_code == 201, r.text
    doc = r.json()
    assert doc["sequence"] == [{"part": "pin", "onto": "frame"}]
    designed = doc["designed"]["pin"]
    from cadloc.cad.model import Pose

    pin = Pose(np.array(designed["position"]), np.array(designed["orientation"]))  # the frame is at the origin
    obs = draw_observations([("frame", "", Pose.identity()), ("pin", "", pin)], "frame", "table1", 3, 1)[0]
    body = {"poses": {k: v.pose.to_dict() for k, v in obs.items()}}
    c = client.post(f"/v1/assemblies/{doc['id']}/corrections", json=body)
    assert c.status_code == 200, c.text
    got = c.json()["parts"]["pin"]
    assert got["status"] in ("corrected", "low_confidence") and got["free"] == ["spin"]
    # spin free about the pin's axis (world x through (0, 0, 30 mm)): the axis and the seat are exact
    p = np.array(got["pose"]["position"])
    assert np.allclose(p, pin.position, atol=1e-6)


@pytest.mark.parametrize(
    ("which", "words"),
    [
        ("nut_alone", ["'nut'", "'plate'", "from above or the side", "give the sequence"]),
        ("one", ["holds one part", "'plate'", "POST /v1/parts"]),
        ("truncated", ["truncated"]),
        ("random", ["not a STEP file"]),
    ],
)
def test_bad_files_are_refused_with_a_sentence_and_nothing_is_stored(client, steps, which, words):
    if which == "truncated":
        data = steps["side_pin"][: len(steps["side_pin"]) // 2]
    elif which == "random":
        data = np.random.default_rng(0).bytes(5000)
    else:
        data = steps[which]
    before = _counts(client)
    r = _post(client, f"{which}.step", data)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    for w in words:
        assert w in detail, detail
    assert _counts(client) == before


def test_one_file_only_and_a_known_base(client, steps):
    two = [("files", ("a.step", steps["side_pin"])), ("files", ("b.step", steps["side_pin"]))]
    r = client.post("/v1/assemblies/from-step", files=two)
    assert r.status_code == 422 and "one assembly STEP file" in r.json()["detail"]
    r = _post(client, "side_pin.step", steps["side_pin"], base="nope")
    assert r.status_code == 422 and "'nope'" in r.json()["detail"]


def test_a_kernel_read_that_does_not_finish_is_a_4xx_and_the_service_lives(tmp_path, steps):
    app = create_app(Settings(data_dir=tmp_path, preload_cranfield=False, extract_timeout=0.01))
    with TestClient(app) as c:
        r = _post(c, "side_pin.step", steps["side_pin"])
        assert r.status_code == 422 and "did not finish" in r.json()["detail"], r.text
        assert c.get("/health").json() == {"status": "ok"}
        assert _counts(c) == (0, 0)


def test_the_openapi_documents_the_endpoint(client):
    op = client.get("/openapi.json").json()["paths"]["/v1/assemblies/from-step"]["post"]
    assert op["responses"]["201"]["content"]["application/json"]["schema"]["$ref"].endswith("/StoredAssembly")
    assert {"413", "422", "503"} <= set(op["responses"])
    body = op["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert body["properties"]["files"]["maxItems"] == 1
    assert {p["name"] for p in op["parameters"]} >= {"base", "name"}
