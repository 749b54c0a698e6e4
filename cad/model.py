"""The assembly-feature model: plain, frozen, numpy-backed data with the contract's JSON form.

Everything here is in SI units (metres, radians) and, unless a field says otherwise, in the part's own
frame (the frame of its STEP geometry). Nothing here knows about the OpenCascade kernel: this is what
`cad/` hands to `alignment/` and the service.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation


def _vec(values: Any, n: int = 3) -> np.ndarray:
    """A float64 vector of length n (a copy: the dataclasses own their arrays).

    Not flagged read-only: scipy's Rotation.apply rejects read-only buffers."""
    return np.array(values, dtype=float).reshape(n)


def _list(a: np.ndarray | None) -> Any:
    return None if a is None else np.asarray(a, dtype=float).tolist()


@dataclass(frozen=True)
class Pose:
    """A rigid transform: `position` (3,) in metres and `orientation` (4,) a unit quaternion, scalar last."""

    position: np.ndarray
    orientation: np.ndarray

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
        m = np.eye(4)
        m[:3, :3] = self.rotation.as_matrix()
        m[:3, 3] = self.position
        return m

    def to_dict(self) -> dict:
        return {"position": _list(self.position), "orientation": _list(self.orientation)}

    @classmethod
    def from_dict(cls, d: dict) -> Pose:
        return cls(d["position"], d["orientation"])


@dataclass(frozen=True)
class Axis:
    """An oriented line: `point` (3,) and unit `direction` (3,)."""

    point: np.ndarray
    direction: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point))
        d = np.array(self.direction, dtype=float).reshape(3)
        object.__setattr__(self, "direction", _vec(d / np.linalg.norm(d)))

    def to_dict(self) -> dict:
        return {"point": _list(self.point), "direction": _list(self.direction)}

    @classmethod
    def from_dict(cls, d: dict) -> Axis:
        return cls(d["point"], d["direction"])


@dataclass(frozen=True)
class Counterbore:
    """A wider cylindrical recess at a hole's opening: `radius` and `depth` (from the opening) in metres."""

    radius: float
    depth: float

    def to_dict(self) -> dict:
        return {"radius": self.radius, "depth": self.depth}


@dataclass(frozen=True)
class Countersink:
    """A conical (or, on a polygonal hole, chamfered) mouth.

    `radius`: half-width of the mouth where it meets the surface (m); `angle`: the included angle (rad,
    pi/2 for a 45-degree chamfer); `depth`: its length along the axis (m, an extension of the contract).
    """

    radius: float
    angle: float
    depth: float

    def to_dict(self) -> dict:
        return {"radius": self.radius, "angle": self.angle, "depth": self.depth}


@dataclass(frozen=True)
class Opening:
    """Where a hole meets the outside: centre `point`, outward `direction` (out of the hole)."""

    point: np.ndarray
    direction: np.ndarray
    counterbore: Counterbore | None = None
    countersink: Countersink | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point))
        object.__setattr__(self, "direction", _vec(self.direction))

    def to_dict(self) -> dict:
        return {
            "point": _list(self.point),
            "direction": _list(self.direction),
            "counterbore": self.counterbore.to_dict() if self.counterbore else None,
            "countersink": self.countersink.to_dict() if self.countersink else None,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Opening:
        cb = d.get("counterbore")
        cs = d.get("countersink")
        return cls(
            d["point"],
            d["direction"],
            Counterbore(**cb) if cb else None,
            Countersink(cs["radius"], cs["angle"], cs.get("depth", 0.0)) if cs else None,
        )


@dataclass(frozen=True)
class Plane:
    """A group of coplanar planar faces with one outward normal.

    `outline` holds every boundary loop of every member face as (k, 3) arrays, each face's outer loop
    first; `face_loops[i]` is how many loops face i contributed (an extension of the contract).
    """

    id: str
    normal: np.ndarray
    point: np.ndarray
    area: float
    outline: tuple[np.ndarray, ...]
    face_loops: tuple[int, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _vec(self.normal))
        object.__setattr__(self, "point", _vec(self.point))

    @property
    def offset(self) -> float:
        """Signed distance of the plane from the origin along its normal (m)."""
        return float(self.normal @ self.point)

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "normal": _list(self.normal),
            "point": _list(self.point),
            "area": self.area,
            "outline": [_list(loop) for loop in self.outline],
            "face_loops": list(self.face_loops),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Plane:
        outline = tuple(np.array(loop, dtype=float).reshape(-1, 3) for loop in d["outline"])
        return cls(d["id"], d["normal"], d["point"], d["area"], outline, tuple(d.get("face_loops", [len(outline)])))


@dataclass(frozen=True)
class RoundHole:
    """A concave cylindrical hole. `axis` starts at the first opening and points out of it."""

    id: str
    axis: Axis
    radius: float
    depth: float
    through: bool
    openings: tuple[Opening, ...]

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "axis": self.axis.to_dict(),
            "radius": self.radius,
            "depth": self.depth,
            "through": self.through,
            "openings": [o.to_dict() for o in self.openings],
        }

    @classmethod
    def from_dict(cls, d: dict) -> RoundHole:
        return cls(
            d["id"],
            Axis.from_dict(d["axis"]),
            d["radius"],
            d["depth"],
            d["through"],
            tuple(Opening.from_dict(o) for o in d["openings"]),
        )


@dataclass(frozen=True)
class PolygonalHole:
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

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "axis": self.axis.to_dict(),
            "sides": self.sides,
            "width": self.width,
            "height": self.height,
            "x_dir": _list(self.x_dir),
            "corner_radius": self.corner_radius,
            "depth": self.depth,
            "through": self.through,
            "openings": [o.to_dict() for o in self.openings],
        }

    @classmethod
    def from_dict(cls, d: dict) -> PolygonalHole:
        return cls(
            d["id"],
            Axis.from_dict(d["axis"]),
            d["sides"],
            d["width"],
            d["height"],
            d["x_dir"],
            d["corner_radius"],
            d["depth"],
            d["through"],
            tuple(Opening.from_dict(o) for o in d["openings"]),
        )


@dataclass(frozen=True)
class Peg:
    """A convex protrusion (pin, shaft end, collar, boss).

    `axis.point` is the centre of the peg's section half-way along it; `axis.direction` points towards
    its free end when it has exactly one. `radius` for round pegs; `width`, `height`, `x_dir` for
    polygonal ones (as in PolygonalHole). `corner_radius` and `sides` extend the contract.
    """

    id: str
    axis: Axis
    shape: str
    length: float
    radius: float | None = None
    width: float | None = None
    height: float | None = None
    x_dir: np.ndarray | None = None
    sides: int | None = None
    corner_radius: float | None = None

    def __post_init__(self) -> None:
        if self.x_dir is not None:
            object.__setattr__(self, "x_dir", _vec(self.x_dir))

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "axis": self.axis.to_dict(),
            "shape": self.shape,
            "radius": self.radius,
            "width": self.width,
            "height": self.height,
            "x_dir": _list(self.x_dir),
            "length": self.length,
            "sides": self.sides,
            "corner_radius": self.corner_radius,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Peg:
        return cls(
            d["id"],
            Axis.from_dict(d["axis"]),
            d["shape"],
            d["length"],
            d.get("radius"),
            d.get("width"),
            d.get("height"),
            d.get("x_dir"),
            d.get("sides"),
            d.get("corner_radius"),
        )


@dataclass(frozen=True)
class AxisLine:
    """A distinct axis line of the part; `features` names the holes and pegs on it (an extension)."""

    id: str
    point: np.ndarray
    direction: np.ndarray
    kind: str
    features: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point))
        object.__setattr__(self, "direction", _vec(self.direction))

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "point": _list(self.point),
            "direction": _list(self.direction),
            "kind": self.kind,
            "features": list(self.features),
        }

    @classmethod
    def from_dict(cls, d: dict) -> AxisLine:
        return cls(d["id"], d["point"], d["direction"], d["kind"], tuple(d.get("features", ())))


@dataclass(frozen=True)
class MassProperties:
    """Uniform-density mass properties: `volume` (m^3), `center_of_mass` (3,), `principal_axes` (3, 3)
    with one unit axis per row (right-handed, ascending moment), `principal_moments` (3,) in m^5
    (second moments of volume about the centre of mass)."""

    volume: float
    center_of_mass: np.ndarray
    principal_axes: np.ndarray
    principal_moments: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_of_mass", _vec(self.center_of_mass))
        a = np.array(self.principal_axes, dtype=float).reshape(3, 3)
        object.__setattr__(self, "principal_axes", a)
        object.__setattr__(self, "principal_moments", _vec(self.principal_moments))


@dataclass(frozen=True)
class Symmetry:
    """The part's proper rotational symmetries about its centre of mass `center`.

    `continuous`: the axis of a continuous (revolution) symmetry, or None. `rotations` (k, 4): the
    discrete symmetry rotations as quaternions (scalar last), identity first; with a continuous axis
    they are the elements not generated by spins about it (for a round pin: the end-over-end flip).
    A point p maps to center + R (p - center).
    """

    center: np.ndarray
    continuous: Axis | None
    rotations: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec(self.center))
        r = np.array(self.rotations, dtype=float).reshape(-1, 4)
        object.__setattr__(self, "rotations", r)

    @property
    def order(self) -> int:
        """Number of discrete rotations (the group order, or 0 for a continuous group)."""
        return 0 if self.continuous is not None else len(self.rotations)

    def to_dict(self) -> dict:
        return {
            "center": _list(self.center),
            "continuous": self.continuous.to_dict() if self.continuous else None,
            "rotations": _list(self.rotations),
            "order": self.order,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Symmetry:
        c = d.get("continuous")
        return cls(d["center"], Axis.from_dict(c) if c else None, d["rotations"])


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: `vertices` (n, 3) float64 in metres, `triangles` (m, 3) int64, outward winding."""

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=float).reshape(-1, 3)
        t = np.array(self.triangles, dtype=np.int64).reshape(-1, 3)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)

    def to_dict(self) -> dict:
        return {"vertices": self.vertices.tolist(), "triangles": self.triangles.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Mesh:
        return cls(d["vertices"], d["triangles"])


@dataclass(frozen=True)
class PartFeatures:
    """All that assembly needs to know of one part (one solid, or one assembly instance)."""

    id: str
    name: str
    product: str
    source_units: str
    placement: Pose
    mass: MassProperties
    planes: tuple[Plane, ...]
    resting_planes: tuple[str, ...]
    holes: tuple[RoundHole, ...]
    polygonal_holes: tuple[PolygonalHole, ...]
    pegs: tuple[Peg, ...]
    axes: tuple[AxisLine, ...]
    symmetry: Symmetry
    mesh: Mesh | None = field(default=None, compare=False)
    units: str = "m"

    def feature(self, feature_id: str) -> Any:
        """The plane, hole, polygonal hole, peg or axis with this id (KeyError if none)."""
        for group in (self.planes, self.holes, self.polygonal_holes, self.pegs, self.axes):
            for f in group:
                if f.id == feature_id:
                    return f
        raise KeyError(feature_id)

    def to_dict(self, mesh: bool = False) -> dict:
        """The contract's PartFeatures document; the mesh only when asked for (and present)."""
        d = {
            "id": self.id,
            "name": self.name,
            "product": self.product,
            "units": self.units,
            "source_units": self.source_units,
            "placement": self.placement.to_dict(),
            "volume": self.mass.volume,
            "center_of_mass": _list(self.mass.center_of_mass),
            "principal_axes": _list(self.mass.principal_axes),
            "principal_moments": _list(self.mass.principal_moments),
            "planes": [p.to_dict() for p in self.planes],
            "resting_planes": list(self.resting_planes),
            "holes": [h.to_dict() for h in self.holes],
            "polygonal_holes": [h.to_dict() for h in self.polygonal_holes],
            "pegs": [p.to_dict() for p in self.pegs],
            "axes": [a.to_dict() for a in self.axes],
            "symmetry": self.symmetry.to_dict(),
        }
        if mesh and self.mesh is not None:
            d["mesh"] = self.mesh.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PartFeatures:
        mass = MassProperties(
            d["volume"], d["center_of_mass"], d["principal_axes"], d.get("principal_moments", [0.0, 0.0, 0.0])
        )
        return cls(
            id=d["id"],
            name=d["name"],
            product=d["product"],
            source_units=d["source_units"],
            placement=Pose.from_dict(d["placement"]),
            mass=mass,
            planes=tuple(Plane.from_dict(p) for p in d["planes"]),
            resting_planes=tuple(d["resting_planes"]),
            holes=tuple(RoundHole.from_dict(h) for h in d["holes"]),
            polygonal_holes=tuple(PolygonalHole.from_dict(h) for h in d["polygonal_holes"]),
            pegs=tuple(Peg.from_dict(p) for p in d["pegs"]),
            axes=tuple(AxisLine.from_dict(a) for a in d["axes"]),
            symmetry=Symmetry.from_dict(d["symmetry"]),
            mesh=Mesh.from_dict(d["mesh"]) if d.get("mesh") else None,
            units=d.get("units", "m"),
        )
