"""Robots: configuration, measurements (time-ordered batches), fused pose; the RF method."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body, Depends

from cadloc.robot.rf import fix_to_dict, localize, parse_request

from ..deps import get_store
from ..keys import require
from ..storage import Store

router = APIRouter(tags=["robots"])


@router.post(
    "/v1/robots", status_code=201, dependencies=[Depends(require("write"))], summary="Register a robot (RobotConfig)"
)
def create_robot(config: dict[str, Any] = Body(...), store: Store = Depends(get_store)) -> dict:
    return store.robots.create(config)


@router.post(
    "/v1/robots/{robot_id}/measurements",
    dependencies=[Depends(require("write"))],
    summary="Feed measurements (all or none accepted)",
)
def add_measurements(robot_id: str, body: dict[str, Any] = Body(...), store: Store = Depends(get_store)) -> dict:
    from cadloc.robot.errors import InvalidMeasurement

    ms = body.get("measurements")
    if not isinstance(ms, list) or not ms:
        raise InvalidMeasurement('The body must be {"measurements": [Measurement, ...]} with at least one.')
    return store.robots.add_measurements(robot_id, ms)


@router.get(
    "/v1/robots/{robot_id}/pose",
    dependencies=[Depends(require("read"))],
    summary="The fused pose with its 3x3 covariance",
)
def robot_pose(robot_id: str, store: Store = Depends(get_store)) -> dict:
    return store.robots.pose(robot_id)


@router.post(
    "/v1/rf/localize",
    tags=["rf"],
    dependencies=[Depends(require("write"))],
    summary="Single-receiver hybrid (angle + delay) localization",
)
def rf_localize(req: dict[str, Any] = Body(...)) -> dict:
    return fix_to_dict(localize(**parse_request(req)))
