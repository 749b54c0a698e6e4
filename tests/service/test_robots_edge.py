"""Robots at the service edge: a batch is applied and stored in one step or not at all; a restart
replays only the tail after a snapshot; each robot has its own lock; the trajectory is queryable
from the database; delete and reset; clocks that jump."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from cadloc.robot.localizer import Localizer
from cadloc.robot.log import replay
from cadloc.robot.simulate import SimConfig, simulate
from cadloc.service.app import create_app
from cadloc.service.settings import Settings
from cadloc.service.storage import robots as robot_store


def _app(data, **kw):
    return create_app(Settings(data_dir=data, preload_cranfield=False, **kw))


@pytest.fixture(scope="module")
def sim():
    config, log, truth = simulate(3, SimConfig(duration=20))
    cfg = {k: v for k, v in config.items() if k != "type"}
    return cfg, log


def _reference(cfg, batches):
    """The pose a single process gets from the same accepted measurements (the CLI's replay)."""
    lines = [(i, m) for i, m in enumerate((m for b in batches for m in b), 1)]
    return replay(lines, cfg).pose()


def _close(a, b, tol=1e-9):
    return all(abs(a[k] - b[k]) < tol for k in ("x", "y", "yaw")) and np.allclose(
        a["covariance"], b["covariance"], atol=tol
    )


def test_a_batch_the_filter_cannot_use_moves_nothing_then_a_restart_is_right(tmp_path, sim, monkeypatch):
    cfg, log = sim
    good = [log[:400], log[400:800]]
    with TestClient(_app(tmp_path, snapshot_every=300)) as c:
        assert c.post("/v1/robots", json={**cfg, "id": "r1"}).status_code == 201
        assert c.post("/v1/robots/r1/measurements", json={"measurements": good[0]}).status_code == 200
        before = c.get("/v1/robots/r1/pose").json()
        traj_before = c.get("/v1/robots/r1/trajectory").json()["items"]
        # the filter raises on the third measurement of a batch that passes every check
        poisoned = log[400:405]
        real_push = Localizer.push

        def push(self, m, line=None):
            if m is poisoned_marker[0]:
                raise OverflowError("math range error")
            return real_push(self, m, line)

        poisoned_marker = [None]
        monkeypatch.setattr(Localizer, "push", push)
        original_apply = robot_store.apply

        def apply(loc, m, line):
            if line == 3:
                poisoned_marker[0] = m
            return original_apply(loc, m, line)

        monkeypatch.setattr(robot_store, "apply", apply)
        r = c.post("/v1/robots/r1/measurements", json={"measurements": poisoned})
        assert r.status_code == 422 and r.json()["detail"].startswith("line 3: the filter could not use"), r.text
        monkeypatch.undo()
        # the poisoning batches of the issue: a tick count of 400 digits; a gyro of 1e308 then wheel readings
        t0 = log[399]["t"]
        ticks = f'{{"measurements": [{{"t": {t0 + 0.01}, "type": "wheel_ticks", "left": 1{"0" * 400}, "right": 0}}]}}'
        r = c.post("/v1/robots/r1/measurements", content=ticks, headers={"content-type": "application/json"})
        assert r.status_code == 422 and "line 1" in r.json()["detail"], r.text
        gyro = [
            {"t": t0 + 0.01, "type": "imu", "gyro": [0, 0, 1e308], "accel": [0, 0, 9.8]},
            {"t": t0 + 0.02, "type": "wheel_ticks", "left": 10, "right": 12},
        ]
        r = c.post("/v1/robots/r1/measurements", json={"measurements": gyro})
        assert r.status_code == 422 and "gyro" in r.json()["detail"], r.text
        assert c.get("/v1/robots/r1").json()["measurements"] == 400
        assert c.get("/v1/robots/r1/pose").json() == before
        assert c.get("/v1/robots/r1/trajectory").json()["items"] == traj_before
        # a good batch after it, then a restart: the pose is the single-process replay's
        assert c.post("/v1/robots/r1/measurements", json={"measurements": good[1]}).status_code == 200
        live = c.get("/v1/robots/r1/pose").json()
    ref = _reference(cfg, good)
    assert _close(live, ref)
    app2 = _app(tmp_path, snapshot_every=300)
    with TestClient(app2) as c2:
        assert _close(c2.get("/v1/robots/r1/pose").json(), ref)
        loaded = app2.state.store.robots._live["r1"]
        assert loaded.snapshot_seq >= 400  # started from a snapshot, replayed the tail only


def test_a_snapshot_from_other_code_is_not_used(tmp_path, sim, monkeypatch):
    cfg, log = sim
    with TestClient(_app(tmp_path, snapshot_every=100)) as c:
        c.post("/v1/robots", json={**cfg, "id": "r2"})
        assert c.post("/v1/robots/r2/measurements", json={"measurements": log[:500]}).status_code == 200
    monkeypatch.setattr(robot_store, "CODE_VERSION", "other code")
    app = _app(tmp_path)
    with TestClient(app) as c:
        assert _close(c.get("/v1/robots/r2/pose").json(), _reference(cfg, [log[:500]]))
        assert app.state.store.robots._live["r2"].snapshot_seq == 0  # replayed from the start


def test_each_robot_has_its_own_lock(tmp_path, sim):
    """While one robot's lock is held (as during a long rebuild), another robot's GET answers, and the
    held robot's GET waits for its own lock only."""
    cfg, log = sim
    app = _app(tmp_path)
    with TestClient(app) as c:
        for rid in ("slow", "fast"):
            c.post("/v1/robots", json={**cfg, "id": rid})
            c.post(f"/v1/robots/{rid}/measurements", json={"measurements": log[:50]})
        held = app.state.store.robots._lock("slow")
        done: dict[str, int] = {}

        def get(rid: str) -> threading.Thread:
            th = threading.Thread(target=lambda: done.update({rid: c.get(f"/v1/robots/{rid}/pose").status_code}))
            th.start()
            return th

        with held:
            slow = get("slow")
            get("fast").join(timeout=30)
            assert done.get("fast") == 200  # not blocked by the other robot's lock
            slow.join(timeout=0.5)
            assert slow.is_alive() and "slow" not in done  # waits for its own
        slow.join(timeout=30)
        assert done == {"fast": 200, "slow": 200}


def test_trajectory_pages_delete_reset_and_clock_jumps(tmp_path, sim):
    cfg, log = sim
    with TestClient(_app(tmp_path, max_time_jump=5.0)) as c:
        c.post("/v1/robots", json={**cfg, "id": "r3"})
        c.post("/v1/robots/r3/measurements", json={"measurements": log[:600]})
        items, after = [], None
        while True:
            page = c.get(
                "/v1/robots/r3/trajectory", params={"limit": 100, **({"after": after} if after else {})}
            ).json()
            items += page["items"]
            after = page["next"]
            if after is None:
                break
        ts = [e["t"] for e in items]
        assert ts == sorted(set(ts)) and ts[0] == log[0]["t"] and ts[-1] == log[599]["t"]
        window = c.get("/v1/robots/r3/trajectory", params={"since": 2.0, "until": 3.0}).json()["items"]
        assert window and all(2.0 <= e["t"] <= 3.0 for e in window)
        assert window == [e for e in items if 2.0 <= e["t"] <= 3.0]
        # a clock that jumps: refused with the limit and the way out named
        late = {**log[600], "t": log[599]["t"] + 60}
        r = c.post("/v1/robots/r3/measurements", json={"measurements": [late]})
        assert (
            r.status_code == 422 and "5 s limit (max_time_jump)" in r.json()["detail"] and "reset" in r.json()["detail"]
        )
        # reset: the history goes, the robot starts again from its config, and takes the new clock
        r = c.post("/v1/robots/r3/reset")
        assert r.status_code == 200 and r.json()["t"] is None
        assert c.get("/v1/robots/r3").json()["measurements"] == 0
        assert c.get("/v1/robots/r3/trajectory").json()["items"] == []
        assert c.post("/v1/robots/r3/measurements", json={"measurements": [late]}).status_code == 200
        # delete
        assert c.delete("/v1/robots/r3").status_code == 204
        assert c.get("/v1/robots/r3/pose").status_code == 404
        assert c.get("/v1/robots/r3/trajectory").status_code == 404
        assert c.post("/v1/robots", json={**cfg, "id": "r3"}).status_code == 201  # the id is free again
        assert c.get("/v1/robots/r3/pose").json()["t"] is None


def test_stored_measurements_are_numbered_in_order(tmp_path, sim):
    cfg, log = sim
    app = _app(tmp_path)
    with TestClient(app) as c:
        c.post("/v1/robots", json={**cfg, "id": "r4"})
        for k in range(0, 300, 100):
            c.post("/v1/robots/r4/measurements", json={"measurements": log[k : k + 100]})
    import sqlalchemy as sa

    with app.state.store.engine.connect() as conn:
        rows = conn.execute(sa.text("select seq, document from measurements where robot_id='r4' order by seq")).all()
    assert [s for s, _ in rows] == list(range(1, 301))
    assert [json.loads(d)["t"] for _, d in rows] == [float(m["t"]) for m in log[:300]]
