"""Per-part arrays the correction works on, precomputed once from `PartFeatures` (part frame, metres).

- planes: normals, points, in-plane bases, face regions (for contact-overlap tests) and region samples;
- axis features: every round or polygonal hole and peg as a segment on its axis with its section;
- symmetry: the discrete rotations and the continuous axis, as scipy Rotations;
- surface samples of the mesh (for penetration tests).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import PartFeatures, Plane

from .frames import in_plane_basis, unit
from .types import FloatArray, IntArray, Role, Shape, floats

REGION_SAMPLES = 400  # target number of samples over one plane's region
SURFACE_SAMPLES = 1500  # mesh surface samples for penetration tests


@dataclass(frozen=True)
class AxisFeature:
    """A hole or peg as a segment: points point + t * direction for t in [lo, hi] (part frame).

    `role` "peg" or "hole"; `shape` "round" (radius) or "polygon" (sides, width along x_dir, height,
    corner_radius). For a hole, direction points out of its first opening (t = 0) and the hole runs to
    t = -depth; a peg is centred on t = 0."""

    id: str
    role: Role
    shape: Shape
    point: FloatArray
    direction: FloatArray
    lo: float
    hi: float
    radius: float = 0.0
    width: float = 0.0
    height: float = 0.0
    sides: int = 0
    corner_radius: float = 0.0
    x_dir: FloatArray | None = None

    @property
    def inscribed(self) -> float:
        """Radius of the largest circle inside the section."""
        return self.radius if self.shape == "round" else 0.5 * min(self.width, self.height)

    @property
    def circumscribed(self) -> float:
        """Radius of the smallest circle around the section (rounded corners taken off)."""
        if self.shape == "round":
            return self.radius
        r = self.corner_radius
        return float(0.5 * np.hypot(self.width, self.height) - r * (np.sqrt(2) - 1))


@dataclass(frozen=True)
class PlaneRegion:
    """One plane's faces in its 2D basis: a list of (outer loop, [inner loops]) as (k, 2) arrays, and region
    samples."""

    basis: FloatArray  # (2, 3)
    faces: tuple[tuple[FloatArray, list[FloatArray]], ...]
    samples: FloatArray  # (m, 3) part-frame points inside the region

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The (2,) corners of the region's box in its basis."""
        if not self.faces:
            return np.full(2, np.inf), np.full(2, -np.inf)
        pts = np.vstack([outer for outer, _ in self.faces])
        return pts.min(0), pts.max(0)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Which of the (n, 2) in-plane points lie inside the region."""
        lo, hi = self.bounds
        box = ((xy >= lo) & (xy <= hi)).all(1)
        if not box.all():  # only the points in the region's box can be in it
            out = np.zeros(len(xy), bool)
            if box.any():
                out[box] = self.contains(xy[box])
            return out
        if not len(xy):
            return np.zeros(0, bool)
        a0, a1, b1, dx, dy, starts, faces = self._edges
        if not len(starts):
            return np.zeros(len(xy), bool)
        x, y = xy[:, 0:1], xy[:, 1:2]  # (n, 1): broadcast against every loop's edges at once
        crossed = ((a1 > y) != (b1 > y)) & (x < a0 + (y - a1) * dx / dy)  # as `polygon.contains`, per edge
        odd = np.logical_xor.reduceat(crossed, starts, axis=1)  # (n, loops): the even-odd rule of each
        inside = np.zeros(len(xy), bool)
        for outer, inners in faces:
            if outer < 0:
                continue
            hit = odd[:, outer]
            if inners:
                hit = hit & ~odd[:, inners].any(1)
            inside |= hit
        return inside

    @cached_property
    def _edges(
        self,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray, list[tuple[int, list[int]]]]:
        """Every loop's edges a -> b stacked, as `polygon.contains` computes them (a0, a1, b1, b0 - a0 and
        the non-zero dy, each (k,)), where each loop's edges start, and each face's outer and inner
        loops by index (-1: a loop of fewer than three points, which contains nothing)."""
        cols: list[list[FloatArray]] = [[], [], [], [], []]
        starts: list[int] = []
        faces: list[tuple[int, list[int]]] = []
        count = 0

        def add(loop: FloatArray) -> int:
            nonlocal count
            v = np.asarray(loop, dtype=float).reshape(-1, 2)
            if len(v) < 3:
                return -1
            b = np.roll(v, -1, axis=0)
            for c, col in zip(cols, (v[:, 0], v[:, 1], b[:, 1], b[:, 0] - v[:, 0]), strict=False):
                c.append(col)
            cols[4].append(np.where(b[:, 1] == v[:, 1], 1.0, b[:, 1] - v[:, 1]))
            starts.append(count)
            count += len(v)
            return len(starts) - 1

        for outer, inners in self.faces:
            o = add(outer)
            faces.append((o, [k for k in (add(inner) for inner in inners) if k >= 0]))
        if not starts:
            e = np.zeros(0)
            return e, e, e, e, e, np.zeros(0, dtype=np.int64), faces
        a0, a1, b1, dx, dy = (floats(np.concatenate(c)) for c in cols)
        return a0, a1, b1, dx, dy, np.array(starts, dtype=np.int64), faces


class PartGeometry:
    """The arrays of one part, built lazily from its PartFeatures."""

    def __init__(self, features: PartFeatures) -> None:
        self.features = features
        self.id = features.id
        f = features
        self.plane_ids = [p.id for p in f.planes]
        self.normals = np.array([p.normal for p in f.planes]).reshape(-1, 3)
        self.points = np.array([p.point for p in f.planes]).reshape(-1, 3)
        self.areas = np.array([p.area for p in f.planes])
        self.com = np.array(f.mass.center_of_mass, float)
        self.axes = _axis_features(f)
        self.axis_points = np.array([a.point for a in self.axes], dtype=np.float64).reshape(-1, 3)
        self.axis_directions = np.array([a.direction for a in self.axes], dtype=np.float64).reshape(-1, 3)
        sym = f.symmetry
        self.sym_center = np.array(sym.center, float)
        self.sym_rotations = Rotation.from_quat(sym.rotations) if len(sym.rotations) else Rotation.identity(1)
        if self.sym_rotations.single:
            self.sym_rotations = Rotation.concatenate([self.sym_rotations])
        self.sym_axis = None if sym.continuous is None else unit(sym.continuous.direction)

    @cached_property
    def regions(self) -> list[PlaneRegion]:
        return [_region(p) for p in self.features.planes]

    @cached_property
    def surface_samples(self) -> np.ndarray:
        """(n, 3) points on the mesh surface: its vertices and area-weighted samples (seeded)."""
        mesh = self.features.mesh
        if mesh is None or len(mesh.triangles) == 0:
            return np.zeros((0, 3))
        v, t = mesh.vertices, mesh.triangles
        tri = v[t]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        rng = np.random.default_rng(0)
        idx = rng.choice(len(t), SURFACE_SAMPLES, p=area / area.sum())
        u = rng.random((SURFACE_SAMPLES, 2))
        flip = u.sum(1) > 1
        u[flip] = 1 - u[flip]
        s = tri[idx, 0] + u[:, :1] * (tri[idx, 1] - tri[idx, 0]) + u[:, 1:] * (tri[idx, 2] - tri[idx, 0])
        return np.vstack([v, s])

    @cached_property
    def symmetry_maps(self) -> list[dict[str, str] | None]:
        """For each discrete symmetry rotation, the feature each plane and axis feature maps onto
        (by id; None if some feature has no image, when the symmetry is only approximate)."""
        return [_feature_map(self, self.sym_rotations[j]) for j in range(len(self.sym_rotations))]

    @cached_property
    def sym_quats(self) -> FloatArray:
        """(s, 4): the discrete symmetry rotations as quaternions (x, y, z, w), part frame."""
        return floats(self.sym_rotations.as_quat()).reshape(-1, 4)

    @cached_property
    def sym_identity(self) -> bool:
        """Whether the only symmetry rotation is exactly the identity (twins are the pose itself)."""
        return len(self.sym_quats) == 1 and self.sym_quats[0].tolist() == [0.0, 0.0, 0.0, 1.0]

    @cached_property
    def mapped_symmetries(self) -> tuple[list[int], FloatArray]:
        """The symmetry rotations that map every feature onto a feature (the identity first): their
        indices and quaternions (k, 4)."""
        usable = [j for j in range(len(self.sym_rotations)) if j == 0 or self.symmetry_maps[j] is not None]
        return usable, self.sym_quats[usable]

    @cached_property
    def radius(self) -> float:
        """Radius of a sphere about the centre of mass holding the whole part (m)."""
        pts = self.features.mesh.vertices if self.features.mesh is not None else self.points
        return float(np.linalg.norm(pts - self.com, axis=1).max()) if len(pts) else 0.0


def _across(x_dir: FloatArray | None, direction: FloatArray) -> FloatArray | None:
    """A polygon's x_dir made exactly perpendicular to its axis (it is measured on sampled edges, to
    about 1e-8): the turn that lines two sections up is then the same whatever pose it starts from."""
    if x_dir is None:
        return None
    d = np.asarray(direction, float)
    x = np.asarray(x_dir, float) - (np.asarray(x_dir, float) @ d) * d
    return floats(x / np.linalg.norm(x))


def _axis_features(f: PartFeatures) -> list[AxisFeature]:
    out = []
    for h in f.holes:
        out.append(
            AxisFeature(
                h.id,
                "hole",
                "round",
                np.array(h.axis.point),
                np.array(h.axis.direction),
                -h.depth,
                0.0,
                radius=h.radius,
            )
        )
    for p in f.polygonal_holes:
        out.append(
            AxisFeature(
                p.id,
                "hole",
                "polygon",
                np.array(p.axis.point),
                np.array(p.axis.direction),
                -p.depth,
                0.0,
                width=p.width,
                height=p.height,
                sides=p.sides,
                corner_radius=p.corner_radius,
                x_dir=_across(p.x_dir, p.axis.direction),
            )
        )
    for g in f.pegs:
        half = 0.5 * g.length
        if g.shape == "round":
            radius = float(g.radius or 0.0)
            out.append(
                AxisFeature(
                    g.id, "peg", "round", np.array(g.axis.point), np.array(g.axis.direction), -half, half, radius=radius
                )
            )
        else:
            out.append(
                AxisFeature(
                    g.id,
                    "peg",
                    "polygon",
                    np.array(g.axis.point),
                    np.array(g.axis.direction),
                    -half,
                    half,
                    width=float(g.width or 0.0),
                    height=float(g.height or 0.0),
                    sides=g.sides or 4,
                    corner_radius=g.corner_radius or 0.0,
                    x_dir=_across(g.x_dir, g.axis.direction),
                )
            )
    return out


def _region(plane: Plane) -> PlaneRegion:
    basis = in_plane_basis(plane.normal)
    faces = []
    i = 0
    for count in plane.face_loops:
        loops = plane.outline[i : i + count]
        i += count
        paths = [(np.asarray(loop) - plane.point) @ basis.T for loop in loops if len(loop) >= 3]
        if paths:
            faces.append((paths[0], paths[1:]))
    region = PlaneRegion(basis, tuple(faces), np.zeros((0, 3)))
    if not faces:
        return region
    xy = np.vstack([f[0] for f in faces])
    lo, hi = xy.min(0), xy.max(0)
    h = max(np.sqrt(max(plane.area, 1e-12) / REGION_SAMPLES), 1e-4)
    gx = np.arange(lo[0] + h / 2, hi[0], h)
    gy = np.arange(lo[1] + h / 2, hi[1], h)
    grid = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    grid = grid[region.contains(grid)] if len(grid) else grid
    samples = plane.point + grid @ basis
    return PlaneRegion(basis, tuple(faces), samples.reshape(-1, 3))


MAP_TOLERANCE = 1e-6  # m (and rad): a feature's image under a symmetry lies on another feature


def _feature_map(g: PartGeometry, s: Rotation) -> dict[str, str] | None:
    c = g.sym_center
    out: dict[str, str] = {}
    if len(g.normals):
        n = s.apply(g.normals).reshape(-1, 3)
        x = s.apply(g.points - c).reshape(-1, 3) + c
        off = np.einsum("ij,ij->i", n, x)
        own = np.einsum("ij,ij->i", g.normals, g.points)
        for i, pid in enumerate(g.plane_ids):
            match = np.nonzero(
                (np.linalg.norm(g.normals - n[i], axis=1) < 1e-4) & (np.abs(own - off[i]) < MAP_TOLERANCE)
            )[0]
            if not len(match):
                return None
            out[pid] = g.plane_ids[int(match[0])]
    for f in g.axes:
        p = s.apply(f.point - c) + c
        d = s.apply(f.direction)
        image = _axis_image(g, f, p, d)
        if image is None:
            return None
        out[f.id] = image
    return out


def _axis_image(g: PartGeometry, f: AxisFeature, p: np.ndarray, d: np.ndarray) -> str | None:
    a = np.sort([p @ d + f.lo, p @ d + f.hi])  # the image segment, measured along d
    for k in g.axes:
        if k.role != f.role or k.shape != f.shape:
            continue
        if abs(k.radius - f.radius) > MAP_TOLERANCE or abs(k.width - f.width) > MAP_TOLERANCE:
            continue
        if abs(k.height - f.height) > MAP_TOLERANCE or k.sides != f.sides:
            continue
        if abs(abs(k.direction @ d) - 1) > MAP_TOLERANCE:
            continue
        off = p - k.point
        if np.linalg.norm(off - (off @ k.direction) * k.direction) > MAP_TOLERANCE:
            continue
        sign = float(np.sign(k.direction @ d))
        b = np.sort([(k.point @ d) + sign * k.lo, (k.point @ d) + sign * k.hi])
        if np.abs(a - b).max() < MAP_TOLERANCE:
            return k.id
    return None
