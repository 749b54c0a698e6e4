"""The single-receiver hybrid (angle + delay) RF method: request and answer. Bearings are planar
angles counter-clockwise from +x (rad); delays in s, lengths in m."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Discriminator, Field, Tag

from .common import Angle, Coordinate, Finite, Request, Response, Vec2

Delay = Annotated[float, Field(allow_inf_nan=False, ge=-1.0, le=1.0)]
Segment = Annotated[list[Vec2], Field(min_length=2, max_length=2)]


class RFPathDelay(Request):
    bearing: Angle
    delay: Delay = Field(description="s, over line of sight")


class RFPathDifference(Request):
    bearing: Angle
    path_difference: Coordinate = Field(description="m, over line of sight")


def _path_kind(v: Any) -> str:
    has = "delay" in v if isinstance(v, dict) else isinstance(v, RFPathDelay)
    return "~delay" if has else "~difference"


RFPath = Annotated[
    Annotated[RFPathDelay, Tag("~delay")] | Annotated[RFPathDifference, Tag("~difference")], Discriminator(_path_kind)
]


class RFRequest(Request):
    receiver: Vec2
    los_bearing: Angle
    paths: Annotated[list[RFPath], Field(min_length=1, max_length=1000)]
    reflectors: Annotated[list[Segment], Field(max_length=100_000)] = Field(
        description="reflecting edges as segments [[x1, y1], [x2, y2]]"
    )
    angle_sigma: Annotated[float, Field(allow_inf_nan=False, gt=0, le=10.0)] | None = None
    delay_sigma: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1.0)] | None = None
    path_difference_sigma: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1e6)] | None = None


class RFPathEstimate(Response):
    position: list[Finite] | None
    range: Finite | None = Field(description="m; null where the path gives none")
    sigma: Finite | None = None
    weight: Finite
    used: bool
    reason: str | None = None


class RFFix(Response):
    position: list[Finite]
    covariance: list[list[Finite]]
    paths: list[RFPathEstimate]
