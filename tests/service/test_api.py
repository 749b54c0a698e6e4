"""The HTTP API through httpx (FastAPI's TestClient): every endpoint, success and failure."""

from __future__ import annotations

import os
import uuid

import numpy as np
import pytest
from fastapi.testclient import TestClient

from cadloc.service.app import create_app
from cadloc.service.settings import Settings
from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step

BACKENDS = [
    "sqlite",
    pytest.param(
        "postgres",
        marks=pytest.mark.skipif(
            not os.environ.get("CADLOC_TEST_POSTGRES_URL"),
            reason="CADLOC_TEST_POSTGRES_URL is not set: the API suite runs on SQLite only",
        ),
    ),
]


@pytest.fixture(scope="module", params=BACKENDS)
def database_url(request):
    """None (SQLite in the data dir) or a fresh schema on the PostgreSQL server, dropped afterwards."""
    if request.param == "sqlite":
        yield None
        return
    import sqlalchemy as sa

    base = os.environ["CADLOC_TEST_POSTGRES_URL"]
    schema = f"cadloc_test_{uuid.uuid4().hex[:12]}"
    admin = sa.create_engine(base)
    with admin.begin() as c:
        c.execute(sa.text(f"create schema {schema}"))
    sep = "&" if "?" in base else "?"
    yield f"{base}{sep}options=-csearch_path%3D{schema}"
    with admin.begin() as c:
        c.execute(sa.text(f"drop schema {schema} cascade"))
    admin.dispose()


@pytest.fixture(scope="module")
def client(tmp_path_factory, database_url):
    data = tmp_path_factory.mktemp("data")
    app = create_app(Settings(data_dir=data, database_url=database_url))
    with TestClient(app) as c:
        c.data_dir = data
        c.database_url = database_url
        yield c


@pytest.fixture(scope="module")
def step_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("steps")
    return {
        "plate": to_step(d, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate").read_bytes(),
        "pin": to_step(d, collared_pin(), name="pin").read_bytes(),
    }


def test_health_and_docs(client):
    assert client.get("/health").json() == {"status": "ok"}
    spec = client.get("/openapi.json").json()
    assert "/v1/assemblies/{assembly_id}/corrections" in spec["paths"]


def test_the_cranfield_assembly_is_preloaded_and_corrects(client):
    from cadloc.alignment.experiment import draw_observations
    from cadloc.cad.cranfield import cranfield_layout

    asm = client.app.state.cranfield
    got = client.get(f"/v1/assemblies/{asm['id']}").json()
    assert got["name"] == "cranfield" and len(got["parts"]) == 10
    instances, _ = cranfield_layout()
    obs = draw_observations(instances, "plate_bottom", "table1", 2, 1)[0]
    poses = {"poses": {n: o.pose.to_dict() for n, o in obs.items()}}
    r = client.post(f"/v1/assemblies/{asm['id']}/corrections", json=poses)
    assert r.status_code == 200, r.text
    parts = r.json()["parts"]
    truth = {n: p for n, _, p in instances}
    for name in ("separator", "plate_top", "square_peg_left"):
        assert np.allclose(parts[name]["pose"]["position"], truth[name].position, atol=1e-9)


def test_upload_is_content_addressed_and_parts_read_back(client, step_files):
    r = client.post(
        "/v1/parts", files=[("files", ("plate.step", step_files["plate"])), ("files", ("pin.step", step_files["pin"]))]
    )
    assert r.status_code == 201, r.text
    parts = r.json()["parts"]
    assert len(parts) == 2 and all(p["features"]["units"] == "m" for p in parts)
    again = client.post("/v1/parts", files=[("files", ("other-name.stp", step_files["plate"]))]).json()["parts"]
    assert again[0]["id"] == parts[0]["id"]
    assert client.get(f"/v1/parts/{parts[1]['id']}").json()["features"]["pegs"]


@pytest.mark.parametrize(
    "content, status, words",
    [
        (b"", 422, "empty"),
        (b"\x00\xff" * 300, 422, "not a step file"),
        (b"ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION((''),'2;1');\n", 422, "truncated"),
    ],
)
def test_bad_uploads_are_4xx_with_a_sentence(client, content, status, words):
    r = client.post("/v1/parts", files=[("files", ("bad.step", content))])
    assert r.status_code == status and words in r.json()["detail"].lower(), r.text
    assert client.get("/health").status_code == 200


def test_assembly_validation_and_corrections(client, step_files):
    ids = {
        p["name"]: p["id"]
        for p in client.post(
            "/v1/parts",
            files=[("files", ("plate.step", step_files["plate"])), ("files", ("pin.step", step_files["pin"]))],
        ).json()["parts"]
    }
    doc = {
        "name": "pins",
        "parts": {"plate": ids["plate"], "a": ids["pin"]},
        "base": "plate",
        "sequence": [{"part": "a", "onto": "plate"}],
    }
    r = client.post("/v1/assemblies", json=doc)
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    obs = {"poses": {"a": {"position": [-0.034, 0.004, -0.006], "orientation": [0, 0, 0.1, 0.99498743710662]}}}
    c = client.post(f"/v1/assemblies/{aid}/corrections", json=obs)
    assert c.status_code == 200 and np.allclose(c.json()["parts"]["a"]["pose"]["position"], [-0.03, 0, 0], atol=1e-9)
    cyclic = {
        **doc,
        "parts": {**doc["parts"], "b": ids["pin"]},
        "sequence": [{"part": "a", "onto": "b"}, {"part": "b", "onto": "a"}],
    }
    for bad, words in (
        (cyclic, "cycle"),
        ({**doc, "parts": {"plate": "nope", "a": ids["pin"]}}, "nope"),
        ({"parts": {}}, "base: Field required"),
    ):
        r = client.post("/v1/assemblies", json=bad)
        assert r.status_code == 422 and words in r.json()["detail"], r.text
    nan = {"poses": {"a": {"position": [float("nan"), 0, 0], "orientation": [0, 0, 0, 1]}}}
    r = client.post(
        f"/v1/assemblies/{aid}/corrections",
        content=__import__("json").dumps(nan),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 422 and "finite" in r.json()["detail"], r.text
    assert client.get("/v1/assemblies/nope").status_code == 404
    assert client.post("/v1/assemblies/nope/corrections", json=obs).status_code == 404
    assert client.get("/v1/parts/nope").status_code == 404


def test_robots_measurements_pose_and_restart(client, tmp_path):
    from cadloc.robot.simulate import SimConfig, simulate

    config, log, truth = simulate(4, SimConfig(duration=8))
    cfg = {k: v for k, v in config.items() if k != "type"}
    cfg["id"] = "agv-1"
    assert client.post("/v1/robots", json=cfg).status_code == 201
    assert client.post("/v1/robots", json=cfg).status_code == 409
    r = client.post("/v1/robots/agv-1/measurements", json={"measurements": log[:500]})
    assert r.status_code == 200, r.text
    bad = log[500:520] + [{"t": 99.0, "type": "warp"}]
    r = client.post("/v1/robots/agv-1/measurements", json={"measurements": bad})
    assert r.status_code == 422 and "line 21" in r.json()["detail"]
    before = client.get("/v1/robots/agv-1/pose").json()
    assert client.post("/v1/robots/agv-1/measurements", json={"measurements": log[500:]}).status_code == 200
    pose = client.get("/v1/robots/agv-1/pose").json()
    assert pose["t"] > before["t"] and np.hypot(pose["x"] - truth[-1]["x"], pose["y"] - truth[-1]["y"]) < 0.1
    assert np.array(pose["covariance"]).shape == (3, 3)
    # a restart resumes where it was: a new app on the same data rebuilds the filter
    app2 = create_app(Settings(data_dir=client.data_dir, database_url=client.database_url, preload_cranfield=False))
    with TestClient(app2) as c2:
        p2 = c2.get("/v1/robots/agv-1/pose").json()
        assert abs(p2["x"] - pose["x"]) < 1e-9 and abs(p2["yaw"] - pose["yaw"]) < 1e-9
    assert client.get("/v1/robots/ghost/pose").status_code == 404
    assert client.post("/v1/robots", json={**cfg, "id": "z", "wheel_base": 0}).status_code == 422


def test_rf_localize(client):
    walls = [[[-5.0, 4.0], [20.0, 4.0]]]
    b = np.arctan2(8.0, 10.0)
    d = 4.0 / np.sin(b)
    p = d * np.array([np.cos(b), np.sin(b)])
    dr = float(np.linalg.norm(np.array([10.0, 0.0]) - p) + d - 10.0)
    r = client.post(
        "/v1/rf/localize",
        json={
            "receiver": [0, 0],
            "los_bearing": 0.0,
            "paths": [{"bearing": float(b), "path_difference": dr}],
            "reflectors": walls,
        },
    )
    assert r.status_code == 200 and np.allclose(r.json()["position"], [10, 0], atol=1e-6)
    r = client.post("/v1/rf/localize", json={"receiver": [0, 0], "los_bearing": 0.0, "paths": [], "reflectors": walls})
    assert r.status_code == 422 and "paths" in r.json()["detail"]


def test_batches_give_one_result_or_error_per_file(client, step_files):
    import time

    r = client.post(
        "/v1/batches",
        files=[
            ("files", ("plate.step", step_files["plate"])),
            ("files", ("junk.step", b"not a step file at all")),
            ("files", ("pin.step", step_files["pin"])),
        ],
    )
    assert r.status_code == 202
    jid = r.json()["job"]
    for _ in range(240):
        job = client.get(f"/v1/jobs/{jid}").json()
        if job["status"] in ("done", "failed"):
            break
        time.sleep(0.5)
    assert job["status"] == "done"
    assert sorted(x["file"] for x in job["results"]) == ["pin.step", "plate.step"]
    assert [e["file"] for e in job["errors"]] == ["junk.step"] and "not a STEP file" in job["errors"][0]["detail"]
    assert client.get("/v1/jobs/nope").status_code == 404


def test_api_keys_scopes(tmp_path):
    from cadloc.service.keys import create_key, key_hash

    settings = Settings(data_dir=tmp_path, preload_cranfield=False)
    app = create_app(settings)
    with TestClient(app) as c:
        assert c.get("/v1/parts/x").status_code == 404  # no keys: open
        write = create_key(app.state.store, "write")
        read = create_key(app.state.store, "read")
        assert c.get("/v1/parts/x").status_code == 401
        assert c.get("/v1/parts/x", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/v1/parts/x", headers={"Authorization": f"Bearer {read}"}).status_code == 404
        r = c.post("/v1/robots", json={"id": "q"}, headers={"Authorization": f"Bearer {read}"})
        assert r.status_code == 403 and "read" in r.json()["detail"]
        # (contract v2: wheel fields are optional, so a zero track is what makes this config invalid)
        r = c.post("/v1/robots", json={"id": "q", "wheel_base": 0}, headers={"Authorization": f"Bearer {write}"})
        assert r.status_code == 422  # authorised, then validated
        assert c.get("/health").status_code == 200
    # keys provisioned as hashes through the environment
    env_key = "cl_provisioned"
    app2 = create_app(Settings(data_dir=tmp_path / "b", preload_cranfield=False, api_keys=f"read:{key_hash(env_key)}"))
    with TestClient(app2) as c:
        assert c.get("/v1/parts/x", headers={"Authorization": f"Bearer {env_key}"}).status_code == 404
        assert c.get("/v1/parts/x").status_code == 401


def test_limits_are_413_with_a_sentence(tmp_path):
    app = create_app(
        Settings(data_dir=tmp_path, preload_cranfield=False, max_json_bytes=2000, max_instances=3, max_upload_bytes=100)
    )
    with TestClient(app) as c:
        r = c.post("/v1/assemblies", json={"name": "x" * 3000})
        assert r.status_code == 413 and "byte limit" in r.json()["detail"]
        r = c.post("/v1/assemblies", json={"parts": {f"i{k}": "p" for k in range(5)}, "base": "i0", "sequence": []})
        assert r.status_code == 413 and "5 instances" in r.json()["detail"]
        r = c.post("/v1/parts", files=[("files", ("big.step", b"x" * 500))])
        assert r.status_code == 413 and "upload limit" in r.json()["detail"]


def test_migrations_are_applied_at_start(client):
    import sqlalchemy as sa

    engine = client.app.state.store.engine
    with engine.connect() as c:
        assert c.execute(sa.text("select version_num from alembic_version")).scalar() == "0003"
        tables = set(sa.inspect(c).get_table_names())
    assert {
        "parts",
        "assemblies",
        "corrections",
        "robots",
        "measurements",
        "jobs",
        "api_keys",
        "trajectory",
        "robot_snapshots",
        "assembly_plans",
    } <= tables


def test_correction_history_is_kept(client):
    aid = client.app.state.cranfield["id"]
    obs = {"poses": {"shaft": {"position": [-0.01, 0.012, -0.008], "orientation": [0, 0, 0, 1]}}}
    assert client.post(f"/v1/assemblies/{aid}/corrections", json=obs).status_code == 200
    hist = client.get(f"/v1/assemblies/{aid}/corrections").json()["corrections"]
    assert hist and set(hist[0]) >= {"request", "result"} and "poses" in hist[0]["request"]
    assert client.get("/v1/assemblies/nope/corrections").status_code == 404


def test_a_job_left_running_by_a_stop_resumes(tmp_path, step_files):
    import json as _json
    import time

    from cadloc.service.db import JobRow

    first = create_app(Settings(data_dir=tmp_path, preload_cranfield=False))
    store = first.state.store
    sha = store.blobs.put(step_files["pin"])
    with store.session.begin() as s:  # as a stop mid-job leaves it
        s.add(
            JobRow(
                id="left-over",
                status="running",
                files=_json.dumps([{"name": "pin.step", "sha256": sha}]),
                results="[]",
                errors="[]",
            )
        )
    first.state.jobs.shutdown()
    second = create_app(Settings(data_dir=tmp_path, preload_cranfield=False))
    with TestClient(second) as c:
        for _ in range(240):
            job = c.get("/v1/jobs/left-over").json()
            if job["status"] == "done":
                break
            time.sleep(0.5)
        assert job["status"] == "done" and job["results"][0]["file"] == "pin.step"


def test_lists_are_newest_first_paginated_and_filtered(client, step_files):
    parts = client.post(
        "/v1/parts", files=[("files", ("plate.step", step_files["plate"])), ("files", ("pin.step", step_files["pin"]))]
    ).json()["parts"]
    pin = next(p for p in parts if p["name"] == "pin")
    got = client.get("/v1/parts", params={"name": "pin"}).json()
    assert [p["id"] for p in got["items"]] == [pin["id"]] and got["next"] is None
    assert client.get("/v1/parts", params={"sha256": pin["sha256"]}).json()["items"][0]["id"] == pin["id"]
    assert client.get("/v1/parts", params={"name": "no such part"}).json() == {"items": [], "next": None}
    # page through every part, one at a time: newest first, each once
    seen, after = [], None
    while True:
        page = client.get("/v1/parts", params={"limit": 1, **({"after": after} if after else {})}).json()
        seen += page["items"]
        after = page["next"]
        if after is None:
            break
    assert len(seen) == len({p["id"] for p in seen}) >= 9
    created = [p["created"] for p in seen]
    assert created == sorted(created, reverse=True)
    # the preloaded assembly is found by name, and its id is what the app preloaded
    found = client.get("/v1/assemblies", params={"name": "cranfield"}).json()["items"]
    assert found[0]["id"] == client.app.state.cranfield["id"] and found[0]["instances"] == 10
    for path in ("/v1/robots", "/v1/jobs", "/v1/assemblies"):
        body = client.get(path, params={"limit": 2}).json()
        assert set(body) == {"items", "next"}, path


def _same_result(a, b, tol: float = 1e-12, key: str = "") -> bool:
    """Two JSON results equal in every string, count and status, and in every number within `tol`
    (an orientation up to its sign: q and -q are one rotation)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_result(a[k], b[k], tol, k) for k in a)
    if key == "orientation":
        qa, qb = np.asarray(a, float), np.asarray(b, float)
        return qa.shape == qb.shape and min(np.abs(qa - qb).max(), np.abs(qa + qb).max()) <= tol
    if isinstance(a, list):
        return (
            isinstance(b, list)
            and len(a) == len(b)
            and all(_same_result(x, y, tol, key) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(b, (int, float)) and not isinstance(b, bool) and abs(a - b) <= tol
    return a == b


def test_same_result_tells_rounding_from_a_different_answer():
    r = {"shaft": {"status": "corrected", "pose": {"position": [0.0, 0.02], "orientation": [0.0, 0.6, 0.0, 0.8]}}}
    flipped = {
        "shaft": {"status": "corrected", "pose": {"position": [0.0, 0.02 + 1e-16], "orientation": [0, -0.6, 0, -0.8]}}
    }
    assert _same_result(r, flipped)
    moved = {"shaft": {"status": "corrected", "pose": {"position": [0.0, 0.021], "orientation": [0.0, 0.6, 0.0, 0.8]}}}
    other = {"shaft": {"status": "infeasible", "pose": {"position": [0.0, 0.02], "orientation": [0.0, 0.6, 0.0, 0.8]}}}
    assert not _same_result(r, moved) and not _same_result(r, other)
    assert not _same_result(
        r, {"shaft": {**r["shaft"], "pose": {"position": [0.0, 0.02], "orientation": [0.6, 0, 0, 0.8]}}}
    )


def test_corrections_have_ids_a_location_and_take_a_list(client):
    aid = client.app.state.cranfield["id"]
    from cadloc.alignment.experiment import draw_observations
    from cadloc.cad.cranfield import cranfield_layout

    instances, _ = cranfield_layout()
    draws = draw_observations(instances, "plate_bottom", "table1", 5, 3)
    bodies = [{"poses": {n: o.pose.to_dict() for n, o in d.items()}} for d in draws]
    one = client.post(f"/v1/assemblies/{aid}/corrections", json=bodies[0])
    assert one.status_code == 200
    cid = one.json()["id"]
    assert one.headers["location"] == f"/v1/assemblies/{aid}/corrections/{cid}"
    rec = client.get(one.headers["location"]).json()
    assert rec["id"] == cid and rec["request"] == bodies[0] and rec["result"]["parts"] == one.json()["parts"]
    assert rec["created"].endswith(("+00:00", "Z"))
    many = client.post(f"/v1/assemblies/{aid}/corrections", json=bodies)
    assert many.status_code == 200 and len(many.json()) == 3
    ids = [c["id"] for c in many.json()]
    assert len(set(ids + [cid])) == 4
    # the list's results are what each observation gives alone (to rounding: the two requests may reach
    # workers whose tables were first compiled from other observations, see docs/correction.md)
    assert _same_result(many.json()[0]["parts"], one.json()["parts"])
    hist = client.get(f"/v1/assemblies/{aid}/corrections", params={"limit": 4}).json()["corrections"]
    assert [h["id"] for h in hist] == ids[::-1] + [cid]
    assert client.get(f"/v1/assemblies/{aid}/corrections/nope").status_code == 404
    assert "no correction" in client.get(f"/v1/assemblies/{aid}/corrections/nope").json()["detail"]


def test_readiness_reports_the_database_and_the_pools(client):
    r = client.get("/ready")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ready" and body["database"]["ok"]
    assert body["kernel_pool"]["workers"] == 2 and body["correction_pool"]["capacity"] >= 2


def test_full_pools_answer_503_with_retry_after(tmp_path, step_files):
    app = create_app(
        Settings(
            data_dir=tmp_path,
            preload_cranfield=False,
            kernel_workers=1,
            kernel_queue=0,
            correction_workers=1,
            correction_queue=0,
            max_pending_jobs=1,
        )
    )
    with TestClient(app) as c:
        with app.state.kernel.admit():  # the one kernel slot is taken
            r = c.post("/v1/parts", files=[("files", ("pin.step", step_files["pin"]))])
            assert r.status_code == 503 and r.headers["retry-after"] == "10" and "busy" in r.json()["detail"]
            assert c.get("/ready").json()["kernel_pool"] == {"workers": 1, "capacity": 1, "admitted": 1}
        ids = {
            p["name"]: p["id"]
            for p in c.post(
                "/v1/parts",
                files=[("files", ("pin.step", step_files["pin"])), ("files", ("plate.step", step_files["plate"]))],
            ).json()["parts"]
        }
        aid = c.post(
            "/v1/assemblies",
            json={
                "parts": {"plate": ids["plate"], "a": ids["pin"]},
                "base": "plate",
                "sequence": [{"part": "a", "onto": "plate"}],
            },
        ).json()["id"]
        obs = {"poses": {"a": {"position": [-0.03, 0, 0], "orientation": [0, 0, 0, 1]}}}
        with app.state.corrections.admit():
            r = c.post(f"/v1/assemblies/{aid}/corrections", json=obs)
            assert r.status_code == 503 and r.headers["retry-after"] == "2"
        assert c.post(f"/v1/assemblies/{aid}/corrections", json=obs).status_code == 200
        from cadloc.service.db import JobRow

        with app.state.store.session.begin() as s:  # one job waiting: the limit
            s.add(JobRow(id="waiting", status="queued", files="[]", results="[]", errors="[]"))
        r = c.post("/v1/batches", files=[("files", ("pin.step", step_files["pin"]))])
        assert r.status_code == 503 and "queued or running" in r.json()["detail"]


def test_a_failed_batch_file_is_not_kept(client, step_files):
    import time

    junk = b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1=FOO();\nENDSEC;\nEND-ISO-10303-21;\n"
    jid = client.post(
        "/v1/batches", files=[("files", ("junk.step", junk)), ("files", ("pin.step", step_files["pin"]))]
    ).json()["job"]
    for _ in range(240):
        job = client.get(f"/v1/jobs/{jid}").json()
        if job["status"] in ("done", "failed"):
            break
        time.sleep(0.25)
    assert job["status"] == "done" and [e["file"] for e in job["errors"]] == ["junk.step"]
    sha = job["errors"][0]["sha256"]
    assert not (client.data_dir / "blobs" / f"{sha}.step").exists()
    assert (client.data_dir / "blobs" / f"{job['results'][0]['parts'][0]['sha256']}.step").exists()
    assert any(j["id"] == jid for j in client.get("/v1/jobs", params={"status": "done"}).json()["items"])
