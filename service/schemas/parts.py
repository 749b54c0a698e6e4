"""Parts: PartFeatures and its feature types (the contract's document, part frame, metres), the
stored part, its summary in lists and the upload answer."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import Field

from .common import Finite, Id, Name, Pose, Response, Vec3

Loop = list[Vec3]


class Axis(Response):
    """An oriented line: a point and a unit direction."""

    point: Vec3
    direction: Vec3


class Counterbore(Response):
    radius: Finite
    depth: Finite


class Countersink(Response):
    radius: Finite
    angle: Finite = Field(description="the included angle, rad")
    depth: Finite | None = None


class Opening(Response):
    """Where a hole meets the outside: its centre and the outward direction."""

    point: Vec3
    direction: Vec3
    counterbore: Counterbore | None = None
    countersink: Countersink | None = None


class Plane(Response):
    """A group of coplanar faces; `normal` points out of the material; `outline` holds boundary loops."""

    id: Name
    normal: Vec3
    point: Vec3
    area: Finite
    outline: list[Loop]
    face_loops: list[int] | None = None


class RoundHole(Response):
    id: Name
    axis: Axis
    radius: Finite
    depth: Finite
    through: bool
    openings: list[Opening]


class PolygonalHole(Response):
    id: Name
    axis: Axis
    sides: int
    width: Finite
    height: Finite
    x_dir: Vec3
    corner_radius: Finite
    depth: Finite
    through: bool
    openings: list[Opening]


class Peg(Response):
    id: Name
    axis: Axis
    shape: Literal["round", "polygon"]
    radius: Finite | None = None
    width: Finite | None = None
    height: Finite | None = None
    x_dir: Vec3 | None = None
    length: Finite
    sides: int | None = None
    corner_radius: Finite | None = None


class AxisLine(Response):
    id: Name
    point: Vec3
    direction: Vec3
    kind: Literal["hole", "peg", "revolution"]
    features: list[str] | None = None


class Symmetry(Response):
    """Proper rotational symmetries about `center`: a continuous axis or discrete rotations (x, y, z, w)."""

    center: Vec3
    continuous: Axis | None = None
    rotations: list[Annotated[list[Finite], Field(min_length=4, max_length=4)]]
    order: int


class Mesh(Response):
    """Triangles (vertex indices) over vertices in metres, outward winding."""

    vertices: list[Vec3]
    triangles: list[Annotated[list[int], Field(min_length=3, max_length=3)]]


class PartFeatures(Response):
    """What assembly needs to know of one part, in the part's own frame (see docs/http.md)."""

    id: Id
    name: str
    product: str
    units: Literal["m"]
    source_units: str
    placement: Pose
    volume: Finite
    center_of_mass: Vec3
    principal_axes: Annotated[list[Vec3], Field(min_length=3, max_length=3)]
    principal_moments: Vec3 | None = None
    planes: list[Plane]
    resting_planes: list[str]
    holes: list[RoundHole]
    polygonal_holes: list[PolygonalHole]
    pegs: list[Peg]
    axes: list[AxisLine]
    symmetry: Symmetry
    mesh: Mesh | None = None


class Part(Response):
    """A stored part: its id (`<sha256[:16]>:<instance path>`), name, file hash and features."""

    id: Id
    name: str
    sha256: str
    features: PartFeatures


class Upload(Response):
    """The parts of the uploaded files, one entry per part (solid or assembly instance)."""

    parts: list[Part]


class PartSummary(Response):
    id: Id
    name: str
    product: str
    sha256: str
    filename: str
    created: datetime | None = None


class PartList(Response):
    items: list[PartSummary]
    next: str | None = Field(description="the cursor of the next page (pass it as ?after=), or null at the end")


__all__ = ["Part", "PartFeatures", "PartList", "PartSummary", "Upload"]
