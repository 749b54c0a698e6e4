"""Prismatic rings: closed loops of faces parallel to one direction (planar walls, with cylinders of a
part turn at rounded corners). Concave rings are polygonal holes and pockets, convex ones polygonal
pegs. Found from the topology: two walls of a ring share a straight edge parallel to the ring's
direction on both faces' outer boundaries."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .brep import BrepRecords, FaceRec, need
from .geometry import canonical, parallel, perpendicular, perpendicular_basis, unit

_CHAMFER_MIN, _CHAMFER_MAX = np.radians(10.0), np.radians(80.0)


@dataclass(frozen=True)
class Ring:
    """A prismatic ring of faces around the line (`center`, `direction`).

    `t0 < t1`: the extent along `direction` where every wall is present (m, from `center`);
    `walls`: the planar walls, merged when coplanar, as (normal, point, width) with the in-section width;
    `x_dir`, `width`, `height`: the section's size (width along x_dir); `corner_radius` (0 if sharp).
    """

    faces: tuple[int, ...]
    direction: np.ndarray
    center: np.ndarray
    concave: bool
    t0: float
    t1: float
    sides: int
    width: float
    height: float
    x_dir: np.ndarray
    corner_radius: float
    full_extent: bool

    @property
    def length(self) -> float:
        return self.t1 - self.t0


def _compatible(f: FaceRec, u: np.ndarray) -> bool:
    if f.kind == "plane":
        return perpendicular(f.normal, u, 1e-5)
    if f.kind == "cylinder":
        return parallel(need(f.axis_dir, "cylinder axis"), u, 1e-5)
    return False


class _Directions:
    """The distinct directions (either sense) of a part's walls, in the order first met: `reps`,
    and the same rows as one (n, 3) table, rebuilt only when one is added."""

    def __init__(self) -> None:
        self.reps: list[np.ndarray] = []
        self._table = np.zeros((0, 3))

    def key(self, u: np.ndarray) -> int:
        """The index of the direction parallel to u, which is added when there is none."""
        if self.reps:
            k = int(np.argmax(np.abs(self._table @ u)))
            if parallel(self.reps[k], u, 1e-5):
                return k
        self.reps.append(canonical(u))
        self._table = np.array(self.reps)
        return len(self.reps) - 1


def prism_rings(rec: BrepRecords, tol: float) -> list[Ring]:
    """Every concave or convex prismatic ring of the part with at least three planar walls."""
    # A wall is bounded by one loop: a face with holes in it (a plate's face, a collar's annular end)
    # is a cap between rings, never a wall of one.
    outer_edges = [set(f.loops[0].edges) if len(f.loops) == 1 and f.loops[0].outer else set() for f in rec.faces]
    directions = _Directions()
    links: dict[int, dict[int, set[int]]] = {}
    for e in rec.edges:
        if e.kind != "line" or e.direction is None or len(set(e.faces)) != 2:
            continue
        a, b = e.faces[0], e.faces[1]
        fa, fb = rec.faces[a], rec.faces[b]
        if e.index not in outer_edges[a] or e.index not in outer_edges[b]:
            continue
        if not (_compatible(fa, e.direction) and _compatible(fb, e.direction)):
            continue
        graph = links.setdefault(directions.key(e.direction), {})
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set()).add(a)
    rings = []
    for key, graph in links.items():
        for comp in _components(graph):
            if len(comp) < 3 or any(len(graph[n]) != 2 for n in comp):
                continue
            ring = _ring(rec, sorted(comp), directions.reps[key], tol)
            if ring is not None:
                rings.append(ring)
    return rings


def _components(graph: dict[int, set[int]]) -> list[set[int]]:
    seen: set[int] = set()
    out = []
    for start in graph:
        if start in seen:
            continue
        comp, stack = set(), [start]
        while stack:
            n = stack.pop()
            if n in comp:
                continue
            comp.add(n)
            stack.extend(graph[n] - comp)
        seen |= comp
        out.append(comp)
    return out


def _ring(rec: BrepRecords, comp: list[int], d: np.ndarray, tol: float) -> Ring | None:
    faces = [rec.faces[i] for i in comp]
    planes = [f for f in faces if f.kind == "plane"]
    if len(planes) < 3:
        return None
    u, v = perpendicular_basis(d)
    # Section centre from the walls' boundaries (projected onto the plane normal to d).
    pts = np.vstack([f.boundary for f in faces])
    t_all = pts @ d
    sec = pts - np.outer(t_all, d)
    c = 0.5 * (sec.min(axis=0) + sec.max(axis=0))
    c = c - (c @ d) * d
    cosines = []
    for f in faces:
        x = f.centroid if f.kind == "plane" else f.sample
        n = f.normal - (f.normal @ d) * d
        to_c = c - (x - (x @ d) * d)
        cosines.append(float(unit(n) @ unit(to_c)))
    signs = np.array(cosines)
    if np.all(signs > 1e-3):
        concave = True
    elif np.all(signs < -1e-3):
        concave = False
    else:
        return None
    lo = np.array([(f.boundary @ d).min() for f in faces])
    hi = np.array([(f.boundary @ d).max() for f in faces])
    t0, t1 = float(lo.max()), float(hi.min())
    if t1 - t0 <= tol:
        return None
    full_extent = bool(np.ptp(lo) < tol and np.ptp(hi) < tol)
    walls = _merge_walls(planes, d, tol)
    longest = max(w for _, _, w in walls)
    dominant = [(n, p, w) for n, p, w in walls if w >= 0.2 * longest]
    if len(dominant) < 3:
        return None
    x_dir = _x_dir(dominant, tol)
    y_dir = np.cross(d, x_dir)
    width = float(np.ptp(sec @ x_dir))
    height = float(np.ptp(sec @ y_dir))
    sx, sy = sec @ x_dir, sec @ y_dir
    center = 0.5 * (sx.max() + sx.min()) * x_dir + 0.5 * (sy.max() + sy.min()) * y_dir
    corners = [need(f.radius, "corner radius") for f in faces if f.kind == "cylinder"]
    return Ring(
        tuple(comp),
        d,
        center,
        concave,
        t0,
        t1,
        len(dominant),
        width,
        height,
        x_dir,
        float(max(corners)) if corners else 0.0,
        full_extent,
    )


def _merge_walls(planes: list[FaceRec], d: np.ndarray, tol: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    walls: list[list[Any]] = []
    for f in planes:
        t = f.boundary @ d
        length = max(float(np.ptp(t)), tol)
        width = f.area / length
        for w in walls:
            if parallel(w[0], f.normal, 1e-5) and w[0] @ f.normal > 0 and abs(w[0] @ (f.centroid - w[1])) < tol:
                w[2] += width
                break
        else:
            walls.append([f.normal, f.centroid, width])
    return [(n, p, w) for n, p, w in walls]


def _x_dir(walls: list[tuple[np.ndarray, np.ndarray, float]], tol: float) -> np.ndarray:
    """Width direction: the normal of the most widely separated pair of opposite walls (ties broken
    towards the part's x, then y, then z axis); the largest wall's normal when none are opposite."""
    best = None
    for i, (ni, pi, _) in enumerate(walls):
        for nj, pj, _ in walls[i + 1 :]:
            if ni @ nj < -1 + 1e-8:
                sep = abs(ni @ (pi - pj))
                cand = canonical(ni)
                key = (round(sep / tol), abs(cand[0]), abs(cand[1]), abs(cand[2]))
                if best is None or key > best[0]:
                    best = (key, cand)
    if best is not None:
        return best[1]
    return canonical(max(walls, key=lambda w: w[2])[0])


def chamfer_faces(rec: BrepRecords, ring: Ring, sense: int, tol: float) -> list[FaceRec]:
    """Faces that chamfer a ring's end (`sense` +1: the t1 end, -1: the t0 end): inclined planes or
    cones next to the ring's walls, lying beyond that end."""
    d = ring.direction
    t_end = ring.t1 if sense > 0 else ring.t0
    ring_faces = set(ring.faces)
    neighbours: set[int] = set()
    for i in ring_faces:
        neighbours |= rec.neighbours[i]
    neighbours -= ring_faces
    out = []
    for i in sorted(neighbours):
        f = rec.faces[i]
        if f.kind not in ("plane", "cone"):
            continue
        t = f.boundary @ d
        beyond = (t.min() >= t_end - tol) if sense > 0 else (t.max() <= t_end + tol)
        if not beyond:
            continue
        n = f.normal
        tilt = np.arccos(np.clip(abs(n @ d), -1.0, 1.0))
        if not (_CHAMFER_MIN < tilt < _CHAMFER_MAX) or (n @ d) * sense <= 0:
            continue
        out.append(f)
    return out
