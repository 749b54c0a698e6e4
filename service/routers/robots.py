"""Robots: configuration, measurements (time-ordered batches, all or nothing), the fused pose and the
stored trajectory; delete and reset."""

from __future__ import annotations

import base64
import binascii
import io
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Response

from cadloc.robot.errors import InvalidConfig

from ..deps import After, Limit, SettingsDep, StoreDep, edge
from ..schemas.common import ID_PATTERN, Time, errors
from ..schemas.robots import Accepted, MeasurementBatch, Robot, RobotConfig, RobotList, RobotPose, Trajectory

router = APIRouter(prefix="/v1/robots", tags=["robots"], dependencies=[Depends(edge)])
RobotId = Annotated[str, Path(pattern=ID_PATTERN)]


def check_map(doc: dict[str, Any], max_pixels: int) -> None:
    """Refuse a map image whose width x height exceeds `max_pixels`, reading only its header."""
    from PIL import Image, UnidentifiedImageError

    try:
        raw = base64.b64decode(doc["image"], validate=True)
        with Image.open(io.BytesIO(raw)) as img:  # lazy: the header only
            w, h = img.size
    except (binascii.Error, ValueError, UnidentifiedImageError, OSError, Image.DecompressionBombError):
        raise InvalidConfig("The map image is not a base64 PGM or PNG.") from None
    if w * h > max_pixels:
        raise InvalidConfig(
            f"The map image is {w} x {h} pixels, more than the limit of {max_pixels} pixels (max_map_pixels)."
        )


@router.post(
    "",
    status_code=201,
    response_model=Robot,
    responses=errors(401, 403, 409, 413, 422),
    summary="Register a robot (RobotConfig)",
)
def create_robot(config: RobotConfig, store: StoreDep, settings: SettingsDep, response: Response) -> dict[str, Any]:
    doc = config.model_dump(exclude_none=True)
    doc.pop("type", None)
    if "map" in doc:
        check_map(doc["map"], settings.max_map_pixels)
    robot = store.robots.create(doc)
    response.headers["Location"] = f"/v1/robots/{robot['id']}"
    return robot


@router.get("", response_model=RobotList, responses=errors(401, 422), summary="Robots, newest first")
def list_robots(store: StoreDep, limit: Limit = 100, after: After = None) -> dict[str, Any]:
    items, nxt = store.robots.page(limit, after)
    return {"items": items, "next": nxt}


@router.get("/{robot_id}", response_model=Robot, responses=errors(401, 404, 422), summary="A robot and its config")
def get_robot(robot_id: RobotId, store: StoreDep) -> dict[str, Any]:
    return store.robots.get(robot_id)


@router.delete(
    "/{robot_id}",
    status_code=204,
    response_class=Response,
    responses=errors(401, 403, 404, 422),
    summary="Delete a robot with its measurements and trajectory",
)
def delete_robot(robot_id: RobotId, store: StoreDep) -> Response:
    store.robots.delete(robot_id)
    return Response(status_code=204)


@router.post(
    "/{robot_id}/reset",
    response_model=RobotPose,
    responses=errors(401, 403, 404, 422),
    summary="Forget a robot's measurements and start again from its config (after a clock reset)",
)
def reset_robot(robot_id: RobotId, store: StoreDep) -> dict[str, Any]:
    return store.robots.reset(robot_id)


@router.post(
    "/{robot_id}/measurements",
    response_model=Accepted,
    responses=errors(401, 403, 404, 413, 422),
    summary="Feed measurements (all or none accepted)",
)
def add_measurements(robot_id: RobotId, batch: MeasurementBatch, store: StoreDep) -> dict[str, Any]:
    """The batch must be in time order, no older than what the robot has processed and no more than
    `max_time_jump` ahead of its clock. Anything the filter cannot use is a 422 naming the line, and
    then nothing of the batch is stored."""
    docs = [m.model_dump(exclude_none=True) for m in batch.measurements]
    return store.robots.add_measurements(robot_id, docs)


@router.get(
    "/{robot_id}/pose",
    response_model=RobotPose,
    responses=errors(401, 404, 422),
    summary="The fused pose with its 3x3 covariance",
)
def robot_pose(robot_id: RobotId, store: StoreDep) -> dict[str, Any]:
    return store.robots.pose(robot_id)


@router.get(
    "/{robot_id}/trajectory",
    response_model=Trajectory,
    responses=errors(401, 404, 422),
    summary="The stored fused poses in time order, one per measurement time",
)
def robot_trajectory(
    robot_id: RobotId,
    store: StoreDep,
    since: Annotated[Time | None, Query(description="s, from this time on")] = None,
    until: Annotated[Time | None, Query(description="s, up to this time")] = None,
    limit: Limit = 1000,
    after: After = None,
) -> dict[str, Any]:
    items, nxt = store.robots.trajectory(robot_id, since, until, limit, after)
    return {"items": items, "next": nxt}
