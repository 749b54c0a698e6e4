"""Replicas agree: two servers on one PostgreSQL database, a robot's batches alternated between them;
the pose read from either equals a single-process replay, and two writers racing with the same batch
never interleave or duplicate the robot's history (a row lock orders them)."""

from __future__ import annotations

import os
import threading
import uuid

import httpx
import numpy as np
import pytest
import sqlalchemy as sa

from cadloc.robot.log import replay
from cadloc.robot.simulate import SimConfig, simulate

from .servers import WRITE, Server

PG = os.environ.get("CADLOC_TEST_POSTGRES_URL")
pytestmark = pytest.mark.skipif(not PG, reason="CADLOC_TEST_POSTGRES_URL is not set: replicas need PostgreSQL")


@pytest.fixture(scope="module")
def replicas(tmp_path_factory):
    schema = f"cadloc_replicas_{uuid.uuid4().hex[:10]}"
    admin = sa.create_engine(PG)
    with admin.begin() as c:
        c.execute(sa.text(f"create schema {schema}"))
    url = f"{PG}{'&' if '?' in PG else '?'}options=-csearch_path%3D{schema}"
    servers = [Server(tmp_path_factory.mktemp(f"replica{k}"), database_url=url, snapshot_every=200) for k in range(2)]
    try:
        for s in servers:
            s.start()
        for s in servers:
            s.wait()
        yield servers, url
    finally:
        for s in servers:
            s.stop()
        with admin.begin() as c:
            c.execute(sa.text(f"drop schema {schema} cascade"))
        admin.dispose()


def _pose(server, rid):
    return httpx.get(f"{server.url}/v1/robots/{rid}/pose", headers=WRITE, timeout=60).json()


def test_alternated_batches_give_the_single_process_pose_on_either(replicas):
    (a, b), _ = replicas
    config, log, _ = simulate(11, SimConfig(duration=12))
    cfg = {k: v for k, v in config.items() if k != "type"}
    assert httpx.post(f"{a.url}/v1/robots", json={**cfg, "id": "alt"}, headers=WRITE).status_code == 201
    batches = [log[k : k + 150] for k in range(0, len(log), 150)]
    for i, batch in enumerate(batches):
        server = (a, b)[i % 2]
        r = httpx.post(
            f"{server.url}/v1/robots/alt/measurements", json={"measurements": batch}, headers=WRITE, timeout=60
        )
        assert r.status_code == 200, r.text
    ref = replay(list(enumerate(log, 1)), cfg).pose()
    for server in (a, b):
        got = _pose(server, "alt")
        assert abs(got["x"] - ref["x"]) < 1e-9 and abs(got["yaw"] - ref["yaw"]) < 1e-9
        assert np.allclose(got["covariance"], ref["covariance"], atol=1e-12)


def test_racing_writers_never_interleave_a_history(replicas):
    (a, b), url = replicas
    config, log, _ = simulate(12, SimConfig(duration=8))
    cfg = {k: v for k, v in config.items() if k != "type"}
    assert httpx.post(f"{b.url}/v1/robots", json={**cfg, "id": "race"}, headers=WRITE).status_code == 201
    batches = [log[k : k + 100] for k in range(0, len(log), 100)]
    accepted = []
    for batch in batches:  # both replicas get the same batch at the same moment: exactly one takes it
        codes: dict[str, int] = {}
        barrier = threading.Barrier(2)

        def post(server, name, batch=batch, codes=codes, barrier=barrier):
            barrier.wait()
            r = httpx.post(
                f"{server.url}/v1/robots/race/measurements", json={"measurements": batch}, headers=WRITE, timeout=60
            )
            codes[name] = r.status_code

        threads = [threading.Thread(target=post, args=(s, n)) for s, n in ((a, "a"), (b, "b"))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(codes.values()) == [200, 422], codes
        accepted.append(batch)
    engine = sa.create_engine(url)
    with engine.connect() as c:
        rows = c.execute(sa.text("select seq, t from measurements where robot_id = 'race' order by seq")).all()
    engine.dispose()
    assert [s for s, _ in rows] == list(range(1, len(log) + 1))
    assert [t for _, t in rows] == [float(m["t"]) for m in log]  # each batch once, whole, in order
    ref = replay(list(enumerate(log, 1)), cfg).pose()
    for server in (a, b):
        assert abs(_pose(server, "race")["x"] - ref["x"]) < 1e-9
