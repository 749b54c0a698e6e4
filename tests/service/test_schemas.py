"""The typed contract models and the domain's JSON documents agree field for field: every document
the domain writes validates against its model, dumps back to itself, and carries no field the model
does not declare (at any depth). So neither can drift without a failing test."""

from __future__ import annotations

from typing import Any

import pytest
from pydantic import BaseModel

from cadloc.service.schemas.assemblies import Correction, StoredAssembly
from cadloc.service.schemas.parts import PartFeatures
from cadloc.service.schemas.robots import RobotPose, TrajectoryEntry


def _undeclared(m: Any, where: str = "") -> list[str]:
    out = []
    if isinstance(m, BaseModel):
        out += [f"{where}.{k}" for k in (m.__pydantic_extra__ or {})]
        for name in type(m).model_fields:
            out += _undeclared(getattr(m, name), f"{where}.{name}")
    elif isinstance(m, dict):
        for k, v in m.items():
            out += _undeclared(v, f"{where}[{k}]")
    elif isinstance(m, list):
        for i, v in enumerate(m[:3]):
            out += _undeclared(v, f"{where}[{i}]")
    return out


def agree(model: type[BaseModel], doc: dict[str, Any]) -> None:
    m = model.model_validate(doc)
    assert not _undeclared(m), f"{model.__name__}: fields the model does not declare: {_undeclared(m)}"
    assert m.model_dump(mode="json", exclude_unset=True) == doc


def test_part_features(cranfield_features):
    for f in cranfield_features.values():
        agree(PartFeatures, f.to_dict(mesh=True))
        agree(PartFeatures, f.to_dict())


@pytest.fixture(scope="module")
def cranfield_problem(cranfield_features):
    from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
    from cadloc.cad.cranfield import cranfield_layout

    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    obs = draw_observations(instances, "plate_bottom", "stress", 3, 1)[0]
    return asm, obs


def test_assembly_and_correction(cranfield_features, cranfield_problem):
    from cadloc.alignment.correction import correct

    asm, obs = cranfield_problem
    agree(StoredAssembly, {"id": "x", **asm.to_dict()})
    doc = correct(asm, cranfield_features, obs).to_dict()
    agree(Correction, doc)
    statuses = {p["status"] for p in doc["parts"].values()}
    assert statuses & {"corrected", "low_confidence"}


def test_robot_pose_and_trajectory():
    from cadloc.robot.log import replay
    from cadloc.robot.simulate import SimConfig, simulate

    config, log, _ = simulate(2, SimConfig(duration=4))
    loc = replay(list(enumerate(log, 1)), config)
    agree(RobotPose, loc.pose())
    for entry in list(loc.trajectory)[-3:]:
        agree(TrajectoryEntry, entry)
