"""The correction path of the service: workers started and warmed with the server, the preloaded plan's
hypothesis tables compiled once and stored, each correction stored and encoded by its worker (the
answer is the response model's JSON, the record committed before it), refusals from the worker."""

from __future__ import annotations

import os
import time

import httpx
import pytest
import sqlalchemy as sa

from cadloc.alignment.plan import AssemblyPlan, correct_planned
from cadloc.cad.features import ExtractOptions, extract_step_bytes
from cadloc.service import workers
from cadloc.service.db import CorrectionRow, PlanRow
from cadloc.service.pools import CorrectionPool
from cadloc.service.schemas.assemblies import Correction
from cadloc.service.settings import Settings
from cadloc.service.storage import Store, cranfield_warm_up
from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step
from tests.service.servers import WRITE, Server, descendants


def _extract(data: bytes, filename: str):
    return extract_step_bytes(data, filename, ExtractOptions(mesh=True))


def _plan(store: Store, aid: str) -> AssemblyPlan:
    with store.session() as s:
        row = s.get(PlanRow, aid)
        assert row is not None
        return AssemblyPlan.from_bytes(row.plan)


@pytest.fixture(scope="module")
def cranfield(tmp_path_factory):
    """A store with the Cranfield demo preloaded, and its assembly id."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("cranfield"), preload_cranfield=False)
    store = Store(settings)
    return settings, store, store.preload_cranfield(_extract)["id"]


def test_the_preloaded_plan_is_stored_with_the_tables_its_warm_up_reaches(cranfield):
    _, store, aid = cranfield
    plan = _plan(store, aid)
    assert plan.tables  # compiled at preload, not at each worker's first correction
    held = len(plan.tables)
    for obs in cranfield_warm_up():
        correct_planned(plan, obs)
    assert len(plan.tables) == held  # nothing left to compile for the layout and its Table-1 draws


def test_a_current_plan_without_tables_is_warmed_at_the_next_start(cranfield):
    settings, store, aid = cranfield
    bare = store.assemblies.compile(store.assemblies.assembly(aid))  # as an older service stored it
    assert not bare.tables
    with store.write_session.begin() as s:
        s.execute(sa.update(PlanRow).where(PlanRow.assembly_id == aid).values(plan=bare.to_bytes()))
    again = Store(settings)  # the next start
    assert again.preload_cranfield(_extract)["id"] == aid
    assert len(_plan(again, aid).tables) == len(_plan(store, aid).tables) > 0


def test_tables_a_worker_compiles_are_stored_back_for_the_next_one(cranfield):
    settings, store, aid = cranfield
    bare = store.assemblies.compile(store.assemblies.assembly(aid))  # a plan that met no configuration
    with store.write_session.begin() as s:
        s.execute(sa.update(PlanRow).where(PlanRow.assembly_id == aid).values(plan=bare.to_bytes()))
    body = {"poses": {n: o.pose.to_dict() for n, o in cranfield_warm_up()[0].items()}}
    workers._PLANS.clear()
    workers.correct_and_store(settings.url(), aid, [body])
    held = workers.load_plan(settings.url(), aid).tables
    assert held and set(_plan(store, aid).tables) == set(held)
    workers._PLANS.clear()  # a worker started later
    ids, _ = workers.correct_and_store(settings.url(), aid, [body])
    assert set(workers.load_plan(settings.url(), aid).tables) == set(held)  # read, none compiled
    assert len(ids) == 1
    # a stored plan of other content is never overwritten
    with store.write_session.begin() as s:
        s.execute(sa.update(PlanRow).where(PlanRow.assembly_id == aid).values(key="other", plan=bare.to_bytes()))
    workers.store_tables(settings.url(), aid, workers.load_plan(settings.url(), aid))
    assert not _plan(store, aid).tables
    store.assemblies.warm_up(aid, cranfield_warm_up())  # as the next start would


def test_a_worker_reads_the_warm_plans_in_its_initializer(cranfield, monkeypatch):
    settings, _, aid = cranfield
    workers._PLANS.clear()
    workers.init_worker(0, settings.url(), (aid, "no-such-assembly"))  # an unknown one is only logged
    assert f"{settings.url()}#{aid}" in workers._PLANS
    monkeypatch.setattr(workers, "load_plan", _refuse)
    workers.init_worker(0, settings.url(), ())  # nothing to read
    workers.init_worker(0, None, (aid,))  # no database: nothing read


def test_a_pool_starts_its_workers_and_none_outlives_its_shutdown(cranfield):
    settings, _, aid = cranfield
    pool = CorrectionPool(settings.url(), workers=2, queue=0, nice=0)
    pids = pool.start((aid,))
    assert len(pids) == 2 and pool.processes() == 2 and pool.state()["processes"] == 2
    pool.shutdown()
    assert pool.processes() == 0 and not any(os.path.exists(f"/proc/{p}/stat") and _alive(p) for p in pids)
    assert pool.start((aid,)) == []  # a start after (or racing) a shutdown starts nothing
    assert pool.processes() == 0


def _alive(pid: int) -> bool:
    with open(f"/proc/{pid}/stat") as fh:
        return fh.read().rsplit(")", 1)[1].split()[0] != "Z"


def _refuse(*args, **kwargs):
    raise AssertionError("a plan was read")


def test_the_demo_server_starts_its_workers_before_any_correction(tmp_path):
    with Server(tmp_path / "data", preload=True, correction_workers=2) as srv:
        assert srv.proc is not None
        deadline = time.time() + 180
        state = httpx.get(f"{srv.url}/ready", timeout=10).json()["correction_pool"]
        while state.get("processes", 0) < 2 and time.time() < deadline:
            time.sleep(0.5)
            state = httpx.get(f"{srv.url}/ready", timeout=10).json()["correction_pool"]
        assert state["processes"] == 2 and state["admitted"] == 0  # started, with no request
        assert len(descendants(srv.proc.pid)) >= 3  # the forkserver and its two workers
        aid = httpx.get(f"{srv.url}/v1/assemblies", params={"name": "cranfield"}, headers=WRITE).json()["items"][0]
        body = {"poses": {n: o.pose.to_dict() for n, o in cranfield_warm_up()[1].items()}}
        r = httpx.post(f"{srv.url}/v1/assemblies/{aid['id']}/corrections", json=body, headers=WRITE, timeout=120)
        assert r.status_code == 200 and set(r.json()["parts"]) == set(body["poses"])
        assert httpx.get(f"{srv.url}/ready", timeout=10).json()["correction_pool"]["processes"] == 2


@pytest.fixture(scope="module")
def pins(tmp_path_factory):
    """A plain server (no preload) with a plate and two pins on it, and the assembly's id."""
    d = tmp_path_factory.mktemp("pins")
    files = [
        ("files", ("plate.step", to_step(d, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate").read_bytes())),
        ("files", ("pin.step", to_step(d, collared_pin(), name="pin").read_bytes())),
    ]
    with Server(d / "data") as srv:
        with httpx.Client(base_url=srv.url, headers=WRITE, timeout=120) as c:
            ids = {p["name"]: p["id"] for p in c.post("/v1/parts", files=files).json()["parts"]}
            aid = c.post(
                "/v1/assemblies",
                json={
                    "parts": {"plate": ids["plate"], "a": ids["pin"], "b": ids["pin"]},
                    "base": "plate",
                    "sequence": [{"part": "a", "onto": "plate"}, {"part": "b", "onto": "plate"}],
                },
            ).json()["id"]
            yield srv, c, aid


POSES = {
    "poses": {
        "a": {"position": [-0.028, 0.002, 0.004], "orientation": [0.05, -0.03, 0.2, 0.978]},
        "b": {"position": [0.031, -0.001, -0.003], "orientation": [-0.04, 0.06, -0.5, 0.864]},
    }
}


def _stored(srv: Server) -> list[CorrectionRow]:
    """The corrections in the server's database, read by another connection (what a crash would keep)."""
    engine = sa.create_engine(f"sqlite:///{srv.data / 'cadloc.sqlite3'}")
    try:
        with engine.connect() as conn:
            return list(conn.execute(sa.select(CorrectionRow).order_by(CorrectionRow.id)).all())
    finally:
        engine.dispose()


def test_the_answer_is_the_response_models_json_and_is_stored_before_it(pins):
    srv, c, aid = pins
    r = c.post(f"/v1/assemblies/{aid}/corrections", json=POSES)
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    doc = r.json()
    # every field of the model, nulls included: what FastAPI's response_model would have sent
    assert Correction.model_validate(doc).model_dump(mode="json") == doc
    assert doc["parts"]["a"]["status"] == "corrected" and "alternative" in doc["parts"]["a"]
    assert r.headers["location"] == f"/v1/assemblies/{aid}/corrections/{doc['id']}"
    row = _stored(srv)[-1]  # committed when the answer came
    assert row.public_id == doc["id"] and row.assembly_id == aid
    rec = c.get(r.headers["location"]).json()
    assert rec["request"] == POSES and rec["result"]["parts"] == doc["parts"]

    many = c.post(f"/v1/assemblies/{aid}/corrections", json=[POSES, POSES])
    assert many.status_code == 200 and "location" not in many.headers
    docs = many.json()
    assert [Correction.model_validate(d).model_dump(mode="json") for d in docs] == docs
    assert docs[0]["parts"] == docs[1]["parts"] == doc["parts"] and docs[0]["id"] != docs[1]["id"]
    assert [row.public_id for row in _stored(srv)[-2:]] == [d["id"] for d in docs]


@pytest.mark.parametrize(
    ("poses", "words"),
    [
        ({"poses": {"c": {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}}}, "not an instance"),
        ({"poses": {"a": {"position": [0, 0, 0], "orientation": [0.9, 0.9, 0, 0]}}}, "norm"),
    ],
)
def test_a_refusal_in_the_worker_is_a_422_and_stores_nothing(pins, poses, words):
    srv, c, aid = pins
    before = len(_stored(srv))
    r = c.post(f"/v1/assemblies/{aid}/corrections", json=[POSES, poses])  # the first one is fine
    assert r.status_code == 422 and words in r.json()["detail"]
    assert len(_stored(srv)) == before
    assert c.post("/v1/assemblies/nope/corrections", json=POSES).status_code == 404
