"""What every resource shares: bounded numbers, vectors, poses, ids, pages and the Error document.

Units are SI (metres, radians, seconds). Bounds keep absurd-but-finite values out where physics
bounds them and never refuse a real one: coordinates within 1e8 m (beyond any planet-scale frame),
times within 1e10 s (ROS epoch stamps are about 1.7e9 s), covariance entries within 1e12.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

ID_PATTERN = r"^[A-Za-z0-9._:~-]{1,128}$"
ID_RE = re.compile(ID_PATTERN)
MAX_COORD = 1e8  # m
MAX_TIME = 1e10  # s
MAX_ANGLE = 1e4  # rad (unwrapped angles are fine; 1e308 is not)
MAX_COV = 1e12  # any covariance entry (m^2, rad^2, ...)
MAX_NAME = 256


class Request(BaseModel):
    """A request document: strict types (no "1.5" for a number, no true for an integer), no unknown field."""

    model_config = ConfigDict(strict=True, extra="forbid")


class Response(BaseModel):
    """A response document: the fields the contract names, and any extension the domain adds."""

    model_config = ConfigDict(extra="allow")


Id = Annotated[str, StringConstraints(pattern=ID_PATTERN)]
Name = Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME)]
Text = Annotated[str, StringConstraints(max_length=4096)]

Finite = Annotated[float, Field(allow_inf_nan=False)]
Coordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COORD, le=MAX_COORD)]
Positive = Annotated[float, Field(allow_inf_nan=False, gt=0, le=MAX_COORD)]
NonNegative = Annotated[float, Field(allow_inf_nan=False, ge=0, le=MAX_COORD)]
Angle = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_ANGLE, le=MAX_ANGLE)]
Time = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_TIME, le=MAX_TIME)]
CovEntry = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COV, le=MAX_COV)]
Unit = Annotated[float, Field(allow_inf_nan=False, ge=-1.0, le=1.0)]
QuatEntry = Annotated[float, Field(allow_inf_nan=False, ge=-1.01, le=1.01)]
Int64 = Annotated[int, Field(ge=-(2**63), le=2**63 - 1)]

Vec2 = Annotated[list[Coordinate], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
Quaternion = Annotated[list[QuatEntry], Field(min_length=4, max_length=4)]


Row2 = Annotated[list[CovEntry], Field(min_length=2, max_length=2)]
Row3 = Annotated[list[CovEntry], Field(min_length=3, max_length=3)]
Row6 = Annotated[list[CovEntry], Field(min_length=6, max_length=6)]
Matrix2 = Annotated[list[Row2], Field(min_length=2, max_length=2)]
Matrix3 = Annotated[list[Row3], Field(min_length=3, max_length=3)]
Matrix6 = Annotated[list[Row6], Field(min_length=6, max_length=6)]


class Pose(Request):
    """A rigid transform: `position` [x, y, z] in metres, `orientation` a unit quaternion [qx, qy, qz, qw]."""

    position: Vec3
    orientation: Quaternion


class ErrorItem(Response):
    """One validation failure: where (`loc`, the path into the document) and what (`msg`)."""

    loc: list[str | int]
    msg: str


class Error(Response):
    """Every 4xx (and the 503) answer: one human sentence in `detail`, the validation failures in `errors`."""

    detail: str
    errors: list[ErrorItem] | None = None
    file: str | None = Field(default=None, description="the uploaded file a CAD error is about")


class Created(Response):
    """An id the service gave."""

    id: Id


STATUS_TEXT = {
    401: "No API key, or an unknown one",
    403: "A read-only key on a write endpoint",
    404: "No resource with this id",
    409: "The resource exists already",
    413: "Over a size or count limit",
    422: "The request is malformed or impossible; `detail` says why",
    503: "The service is busy (see Retry-After) or not ready",
}


def one_or_many(v: Any) -> str:
    """The tag of `X | list[X]` bodies: "~many" for a list (errors then name only the branch meant)."""
    return "~many" if isinstance(v, list) else "~one"


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The `responses` of a route: each status it can answer with, documented as an Error."""
    return {c: {"model": Error, "description": STATUS_TEXT[c]} for c in codes}


def step_files_body(title: str, description: str, field: str = "files", max_items: int | None = None) -> dict[str, Any]:
    """The OpenAPI request body of a multipart upload of STEP files in `field` (the routes stream it
    through `service.uploads`, not through a model, so it is declared here as `openapi_extra`)."""
    files: dict[str, Any] = {"type": "array", "items": {"type": "string", "format": "binary"}, "minItems": 1}
    if max_items is not None:
        files["maxItems"] = max_items
    files["description"] = description
    schema = {"type": "object", "title": title, "required": [field], "properties": {field: files}}
    return {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": schema}}}}
