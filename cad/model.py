"""The assembly-feature model: plain, frozen, numpy-backed values with the contract's JSON form.

Everything here is in SI units (metres, radians) and, unless a field says otherwise, in the part's own
frame (the frame of its STEP geometry). Nothing here knows about the OpenCascade kernel: this is what
`cad/` hands to `alignment/` and the service.

Every type is a frozen dataclass deriving from `cad.values.Value`: its numpy arrays are read-only
copies, `==` is exact and never raises, `hash` agrees with it, `isclose(a, b, ...)` compares within
tolerances, and `to_dict` / `from_dict` are the one codec of `cad.codec`, driven by the fields below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from .codec import FLATTEN, OMIT_NONE
from .values import QUATERNION, Value, frozen_array, isclose

__all__ = [
    "Axis",
    "AxisKind",
    "AxisLine",
    "Counterbore",
    "Countersink",
    "MassProperties",
    "Mesh",
    "Opening",
    "PartFeatures",
    "Peg",
    "PegShape",
    "Plane",
    "PolygonalHole",
    "Pose",
    "RoundHole",
    "Symmetry",
    "isclose",
]

#: what an axis line carries: a hole (round or polygonal), a peg, or only a surface of revolution
AxisKind = Literal["hole", "peg", "revolution"]
#: a peg's section: round (`radius`) or polygonal (`width`, `height`, `x_dir`, `sides`)
PegShape = Literal["round", "polygon"]


def _vec(values: Any, n: int = 3) -> np.ndarray:
    """A read-only float64 vector of length n (a copy: the values own their arrays)."""
    return frozen_array(values, (n,))


def _unit(values: Any) -> np.ndarray:
    d = np.array(values, dtype=float).reshape(3)
    return _vec(d / np.linalg.norm(d))


@dataclass(frozen=True, eq=False)
class Pose(Value):
    """A rigid transform: `position` (3,) in metres and `orientation` (4,) a unit quaternion, scalar last.

    `==` compares the numbers exactly (q and -q differ); `isclose` compares rotations (they agree).
    """

    position: np.ndarray
    orientation: np.ndarray = field(metadata={QUATERNION: True})

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec(self.position))
        object.__setattr__(self, "orientation", _vec(self.orientation, 4))

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    @classmethod
    def from_matrix(cls, m: np.ndarray) -> Pose:
        """From a 4x4 homogeneous matrix (translation in metres)."""
        m = np.asarray(m, dtype=float)
        return cls(m[:3, 3], Rotation.from_matrix(m[:3, :3]).as_quat())

    @property
    def rotation(self) -> Rotation:
        return Rotation.from_quat(self.orientation)

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous matrix (a new, writable array; translation in metres)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation.as_matrix()
        m[:3, 3] = self.position
        return m


@dataclass(frozen=True, eq=False)
class Axis(Value):
    """An oriented line: `point` (3,) and unit `direction` (3,)."""

    point: np.ndarray
    direction: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point))
        object.__setattr__(self, "direction", _unit(self.direction))


@dataclass(frozen=True, eq=False)
class Counterbore(Value):
    """A wider cylindrical recess at a hole's opening: `radius` and `depth` (from the opening) in metres."""

    radius: float
    depth: float


@dataclass(frozen=True, eq=False)
class Countersink(Value):
    """A conical (or, on a polygonal hole, chamfered) mouth.

    `radius`: half-width of the mouth where it meets the surface (m); `angle`: the included angle (rad,
    pi/2 for a 45-degree chamfer); `depth`: its length along the axis (m, an extension of the contract,
    0 when a document leaves it out).
    """

    radius: float
    angle: float
    depth: float = 0.0


@dataclass(frozen=True, eq=False)
class Opening(Value):
    """Where a hole meets the outside: centre `point`, outward `direction` (out of the hole)."""

    point: np.ndarray
    direction: np.ndarray
    counterbore: Counterbore | None = None
    countersink: Countersink | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point))
        object.__setattr__(self, "direction", _vec(self.direction))


@dataclass(frozen=True, eq=False)
class Plane(Value):
    """A group of coplanar planar faces with one outward normal.

    `outline` holds every boundary loop of every member face as (k, 3) arrays, each face's outer loop
    first; `face_loops[i]` is how many loops face i contributed (an extension of the contract; a
    document without it reads as one face holding every loop).
    """

    id: str
    normal: np.ndarray
    point: np.ndarray
    area: float
    outline: tuple[np.ndarray, ...]
    face_loops: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _vec(self.normal))
        object.__setattr__(self, "point", _vec(self.point))
        object.__setattr__(self, "outline", tuple(frozen_array(loop, (-1, 3)) for loop in self.outline))
        if not self.face_loops and self.outline:
            object.__setattr__(self, "face_loops", (len(self.outline),))

    @property
    def offset(self) -> float:
        """Signed distance of the plane from the origin along its normal (m)."""
        return float(self.normal @ self.point)


@dataclass(frozen=True, eq=False)
class RoundHole(Value):
    """A concave cylindrical hole. `axis` starts at the first opening and points out of it."""

    id: str
    axis: Axis
    radius: float
    depth: float
    through: bool
    openings: tuple[Opening, ...]


@dataclass(frozen=True, eq=False)
class PolygonalHole(Value):
    """A prismatic hole or pocket with `sides` straight walls.

    `width` is measured along `x_dir` (in the plane normal to the axis), `height` across it; corner
    roundings (concave quarter cylinders) give `corner_radius` (0 for sharp corners).
    """

    id: str
    axis: Axis
    sides: int
    width: float
    height: float
    x_dir: np.ndarray
    corner_radius: float
    depth: float
    through: bool
    openings: tuple[Opening, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_dir", _vec(self.x_dir))


@dataclass(frozen=True, eq=False)
class Peg(Value):
    """A convex protrusion (pin, shaft end, collar, boss).

    `axis.point` is the centre of the peg's section half-way along it; `axis.direction` points towards
    its free end when it has exactly one. `radius` for round pegs; `width`, `height`, `x_dir` for
    polygonal ones (as in PolygonalHole). `corner_radius` and `sides` extend the contract. `length` is
    keyword-only (the fields are in the document's order).
    """

    id: str
    axis: Axis
    shape: PegShape
    radius: float | None = None
    width: float | None = None
    height: float | None = None
    x_dir: np.ndarray | None = None
    length: float = field(kw_only=True)
    sides: int | None = None
    corner_radius: float | None = None

    def __post_init__(self) -> None:
        if self.x_dir is not None:
            object.__setattr__(self, "x_dir", _vec(self.x_dir))


@dataclass(frozen=True, eq=False)
class AxisLine(Value):
    """A distinct axis line of the part; `features` names the holes and pegs on it (an extension)."""

    id: str
    point: np.ndarray
    direction: np.ndarray
    kind: AxisKind
    features: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point))
        object.__setattr__(self, "direction", _vec(self.direction))


@dataclass(frozen=True, eq=False)
class MassProperties(Value):
    """Uniform-density mass properties: `volume` (m^3), `center_of_mass` (3,), `principal_axes` (3, 3)
    with one unit axis per row (right-handed, ascending moment), `principal_moments` (3,) in m^5
    (second moments of volume about the centre of mass; zero when a document leaves them out)."""

    volume: float
    center_of_mass: np.ndarray
    principal_axes: np.ndarray
    principal_moments: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_of_mass", _vec(self.center_of_mass))
        object.__setattr__(self, "principal_axes", frozen_array(self.principal_axes, (3, 3)))
        object.__setattr__(self, "principal_moments", _vec(self.principal_moments))


@dataclass(frozen=True, eq=False)
class Symmetry(Value):
    """The part's proper rotational symmetries about its centre of mass `center`.

    `continuous`: the axis of a continuous (revolution) symmetry, or None. `rotations` (k, 4): the
    discrete symmetry rotations as quaternions (scalar last), identity first; with a continuous axis
    they are the elements not generated by spins about it (for a round pin: the end-over-end flip).
    A point p maps to center + R (p - center). The document adds `order` (read-only).
    """

    __json_computed__ = ("order",)

    center: np.ndarray
    continuous: Axis | None
    rotations: np.ndarray = field(metadata={QUATERNION: True})

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec(self.center))
        object.__setattr__(self, "rotations", frozen_array(self.rotations, (-1, 4)))

    @property
    def order(self) -> int:
        """Number of discrete rotations (the group order, or 0 for a continuous group)."""
        return 0 if self.continuous is not None else len(self.rotations)


@dataclass(frozen=True, eq=False)
class Mesh(Value):
    """A triangle mesh: `vertices` (n, 3) float64 in metres, `triangles` (m, 3) int64, outward winding."""

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", frozen_array(self.vertices, (-1, 3)))
        object.__setattr__(self, "triangles", frozen_array(self.triangles, (-1, 3), np.int64))


@dataclass(frozen=True, eq=False)
class PartFeatures(Value):
    """All that assembly needs to know of one part (one solid, or one assembly instance).

    The document (`to_dict`) is the contract's PartFeatures: the mass properties' fields sit at its top
    level, and `mesh` is written only when asked for and present. `==` and `isclose` leave the mesh out.
    """

    id: str
    name: str
    product: str
    units: Literal["m"] = field(default="m", kw_only=True)
    source_units: str
    placement: Pose
    mass: MassProperties = field(metadata={FLATTEN: True})
    planes: tuple[Plane, ...]
    resting_planes: tuple[str, ...]
    holes: tuple[RoundHole, ...]
    polygonal_holes: tuple[PolygonalHole, ...]
    pegs: tuple[Peg, ...]
    axes: tuple[AxisLine, ...]
    symmetry: Symmetry
    mesh: Mesh | None = field(default=None, compare=False, metadata={OMIT_NONE: True})

    def feature(self, feature_id: str) -> Plane | RoundHole | PolygonalHole | Peg | AxisLine:
        """The plane, hole, polygonal hole, peg or axis with this id (KeyError if none)."""
        for group in (self.planes, self.holes, self.polygonal_holes, self.pegs, self.axes):
            for f in group:
                if f.id == feature_id:
                    return f
        raise KeyError(feature_id)

    def to_dict(self, mesh: bool = False) -> dict[str, Any]:
        """The contract's PartFeatures document; the mesh only when asked for (and present)."""
        from .codec import encode

        return encode(self, omit=frozenset() if mesh else frozenset({"mesh"}))
