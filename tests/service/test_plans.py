"""Compiled plans in the store: made when an assembly is created, read by the correction workers, kept
across a restart, and compiled again (never unpickled) when the code that made them changed."""

from __future__ import annotations

import numpy as np
import pytest
import sqlalchemy as sa

from cadloc.alignment.correction import correct
from cadloc.alignment.model import parse_poses
from cadloc.alignment.plan import CODE_VERSION, AssemblyPlan, StalePlan
from cadloc.cad.features import ExtractOptions, extract_step_bytes
from cadloc.service import workers
from cadloc.service.db import PlanRow
from cadloc.service.settings import Settings
from cadloc.service.storage import Store
from cadloc.service.storage.assemblies import SERVICE_OPTIONS
from tests.alignment.builders import base_plate, collared_pin
from tests.cad.builders import to_step


def _extract(data: bytes, filename: str):
    return extract_step_bytes(data, filename, ExtractOptions(mesh=True))


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with a plate and two pins in it, and the assembly's id."""
    d = tmp_path_factory.mktemp("plans")
    settings = Settings(data_dir=d / "data", preload_cranfield=False)
    store = Store(settings)
    plate = store.parts.ingest(
        to_step(d, base_plate(round_holes=[(-30, 0), (30, 0)]), name="plate").read_bytes(), "plate.step", _extract
    )[0]["id"]
    pin = store.parts.ingest(to_step(d, collared_pin(), name="pin").read_bytes(), "pin.step", _extract)[0]["id"]
    doc = {
        "name": "pins",
        "parts": {"plate": plate, "a": pin, "b": pin},
        "base": "plate",
        "sequence": [{"part": "a", "onto": ["plate"]}, {"part": "b", "onto": ["plate"]}],
    }
    aid = store.assemblies.create(doc)["id"]
    return settings, store, aid


POSES = {
    "poses": {
        "a": {"position": [-0.028, 0.002, 0.004], "orientation": [0.05, -0.03, 0.2, 0.978]},
        "b": {"position": [0.031, -0.001, -0.003], "orientation": [-0.04, 0.06, -0.5, 0.864]},
    }
}


def _row(store: Store, aid: str) -> PlanRow:
    with store.session() as s:
        row = s.get(PlanRow, aid)
        assert row is not None
        return row


def test_the_plan_is_stored_at_creation_with_its_code_version(stored):
    _, store, aid = stored
    row = _row(store, aid)
    assert row.code_version == CODE_VERSION
    plan = AssemblyPlan.from_bytes(row.plan)
    assert set(plan.assembly.parts) == {"plate", "a", "b"} and row.key == plan.key


def test_the_worker_corrects_with_the_stored_plan_as_the_direct_call_does(stored, monkeypatch):
    settings, store, aid = stored
    workers._PLANS.clear()
    monkeypatch.setattr(workers, "compile_plan", _refuse)  # the stored plan is read, not rebuilt
    got = workers.correct_job(settings.url(), aid, [POSES, POSES])
    asm = store.assemblies.assembly(aid)
    feats = {r: store.parts.features(r) for r in set(asm.parts.values())}
    want = correct(asm, feats, parse_poses(POSES, asm), SERVICE_OPTIONS).to_dict()
    assert len(got) == 2 and got[0] == got[1]
    for name in ("a", "b"):
        assert got[0]["parts"][name]["status"] == want["parts"][name]["status"] == "corrected"
        assert np.allclose(
            got[0]["parts"][name]["pose"]["position"], want["parts"][name]["pose"]["position"], atol=1e-12
        )


def _refuse(*args, **kwargs):
    raise AssertionError("the plan was compiled again")


def test_a_restart_reads_the_plan_instead_of_compiling_it(stored, monkeypatch):
    settings, _, aid = stored
    again = Store(settings)  # a new process's store on the same database
    monkeypatch.setattr(again.assemblies, "compile", _refuse)
    again.assemblies.check_request(aid, [POSES])  # a correction request: the plan must be there
    assert aid in again.assemblies._planned


def test_a_plan_of_other_code_is_compiled_again_never_misused(stored):
    settings, store, aid = stored
    row = _row(store, aid)
    stale = b"0" * len(CODE_VERSION) + row.plan[len(CODE_VERSION) :]
    with pytest.raises(StalePlan):
        AssemblyPlan.from_bytes(stale)
    with store.write_session.begin() as s:
        s.execute(sa.update(PlanRow).where(PlanRow.assembly_id == aid).values(code_version="older", plan=stale))
    workers._PLANS.clear()
    # a worker finds no plan of its code: it compiles one itself rather than read the stale one
    got = workers.correct_job(settings.url(), aid, [POSES])
    assert got[0]["parts"]["a"]["status"] == "corrected"
    # the next request's check stores a fresh one
    again = Store(settings)
    again.assemblies.check_request(aid, [POSES])
    row = _row(again, aid)
    assert row.code_version == CODE_VERSION
    assert AssemblyPlan.from_bytes(row.plan).key == row.key
