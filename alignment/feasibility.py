"""Geometric feasibility of a hypothesis: support under gravity (from the mates), and no
interpenetration with the parts already placed.

Penetration is measured on samples of each part (its mesh surface and interior points) against the
other part's mesh, with open3d's occupancy and distance queries: the depth is how far a sample of
either part lies inside the other. `Collisions` answers the same question as the reference `Collider`
but asks the mesh only where cheap bounds cannot: oriented bounding boxes first, then only the samples
inside the other part's box, and it remembers each answer by the two parts' relative pose (so a pin next
to a bracket is tested once, whatever the pin's spin). `near_rows` finds the placed parts whose boxes and
spheres a part can reach at all, so that few pairs are tested however large the assembly.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .frames import spin
from .mates import Mate, Placed
from .parts import PartGeometry
from .types import FloatArray, IntArray, Line, floats

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

SUPPORT_COS = float(np.cos(np.deg2rad(60.0)))
INTERIOR_DEPTH = 1e-3  # m: interior samples lie at least this deep inside their part
INTERIOR_SAMPLES = 2000  # about this many grid points over the part's box, before keeping the inside ones
OCCUPANCY_RAYS = 3  # rays per occupancy query (a majority vote)
POSE_KEY_RESOLUTION = 1e-6  # m and quaternion units: relative poses this close share a cached depth
CACHE_LIMIT = 200_000  # cached depths kept (oldest dropped first)
SWEEP_TOL = 1e-6  # m: boxes and spheres this far apart still count as met (`near_rows`, `sweep_spans`)
SAMPLE_CLUSTERS = 4  # per axis of a part's box: its samples are grouped in up to 4^3 clusters


HELD_FIT_CLEARANCE = 1e-5  # m: a round peg-in-hole fit this tight (drawn at nominal size) holds in any direction


def seated(mates: list[Mate], source: str) -> bool:
    """A hypothesis is seated along its fits when a face of it touches a face of its targets. At its
    designed placement a part held by a fit is seated too: a rod through two brackets' holes has nothing
    bearing on it along its axis (its nuts come after it), so the designed position along the axis is
    the only one there is; elsewhere along the axis it is not seated."""
    if any(m.kind == "plane" for m in mates):
        return True
    return source == "designed" and any(m.line is not None for m in mates)


def supported(mates: list[Mate], gravity: FloatArray) -> bool:
    """A part is supported if it rests on an upward-facing contact, hangs on a pin or in a hole whose
    axis is far from vertical, or is held by a zero-clearance round fit of any direction (a nut on its
    bolt, a threaded fastener drawn at its nominal size: threads are not modelled)."""
    up = -floats(gravity)
    for m in mates:
        if m.kind == "plane" and m.normal is not None and m.normal @ up >= SUPPORT_COS:
            return True
        if m.line is not None and abs(m.line[1] @ up) < SUPPORT_COS:
            return True
        if m.kind == "hole" and m.line is not None and m.clearance <= HELD_FIT_CLEARANCE:
            return True
    return False


# ------------------------------------------------------------------------------------------ meshes


def _open3d() -> Any:
    """open3d, typed loosely: its stubs do not cover the tensor API used here (Tensor from numpy)."""
    import open3d

    return open3d


_SCENES: dict[str, Any] = {}  # per process: open3d scenes cannot be pickled, so each process builds its own


def mesh_digest(geom: PartGeometry) -> str:
    """A content key of the part's mesh (the key of its raycasting scene and of its cached depths)."""
    mesh = geom.features.mesh
    h = hashlib.sha256(geom.id.encode())
    if mesh is not None:
        h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(mesh.triangles, dtype=np.int64).tobytes())
    return h.hexdigest()[:24]


def _scene(key: str, vertices: FloatArray, triangles: IntArray) -> Any:
    scene = _SCENES.get(key)
    if scene is None:
        o3d = _open3d()
        tm = o3d.t.geometry.TriangleMesh()
        tm.vertex.positions = o3d.core.Tensor(vertices.astype(np.float32))
        tm.triangle.indices = o3d.core.Tensor(triangles.astype(np.int32))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(tm)
        _SCENES[key] = scene
    return scene


def signed_distance(key: str, vertices: FloatArray, triangles: IntArray, local: FloatArray) -> FloatArray:
    """Signed distance (m, negative inside) of part-frame points to the mesh; 0 for the points outside
    (only the points inside need their distance)."""
    o3d = _open3d()
    if not len(local):
        return np.zeros(0)
    scene = _scene(key, vertices, triangles)
    occ = scene.compute_occupancy(o3d.core.Tensor(local.astype(np.float32)), nsamples=OCCUPANCY_RAYS)
    inside = floats(occ.numpy()) > 0.5
    out = np.zeros(len(local))
    if inside.any():  # the (slower) closest-point distance only for the points inside
        dist = scene.compute_distance(o3d.core.Tensor(local[inside].astype(np.float32)))
        out[inside] = -floats(dist.numpy())
    return out


def collision_samples(geom: PartGeometry, key: str, depth: float = INTERIOR_DEPTH) -> FloatArray:
    """Surface samples and interior points at least `depth` (m) inside the part (part frame): the
    interior points catch a part lying exactly where another one is."""
    mesh = geom.features.mesh
    if mesh is None:
        return np.zeros((0, 3))
    v = floats(mesh.vertices)
    lo, hi = v.min(0), v.max(0)
    size = hi - lo
    step = max(size.min() / 4, (np.prod(size) / INTERIOR_SAMPLES) ** (1 / 3))
    axes = [np.arange(lo[i] + step / 2, hi[i], step) for i in range(3)]
    grid = floats(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    inside = grid[signed_distance(key, v, tri, grid) < -depth] if len(grid) else grid
    return floats(np.vstack([geom.surface_samples, inside]))


class Collider:
    """The reference's penetration depth between placed parts (today's path, kept for
    `reference.correct`): a bounding-sphere test, then every sample inside the other's sphere."""

    def __init__(self) -> None:
        self._samples: dict[str, FloatArray] = {}
        self._keys: dict[str, str] = {}

    def _key(self, geom: PartGeometry) -> str:
        k = self._keys.get(geom.id)
        if k is None:
            k = self._keys[geom.id] = mesh_digest(geom)
        return k

    def samples(self, geom: PartGeometry) -> FloatArray:
        pts = self._samples.get(geom.id)
        if pts is None:
            pts = self._samples[geom.id] = collision_samples(geom, self._key(geom))
        return pts

    def _signed(self, geom: PartGeometry, local: FloatArray) -> FloatArray:
        mesh = geom.features.mesh
        assert mesh is not None
        return signed_distance(self._key(geom), floats(mesh.vertices), np.asarray(mesh.triangles), local)

    def depth(self, a: Placed, b: Placed) -> float:
        """How deep (m) either part's surface reaches into the other; 0 if they only touch or are apart."""
        if a.geom.features.mesh is None or b.geom.features.mesh is None:
            return 0.0
        ca, cb = a.to_world(a.geom.com), b.to_world(b.geom.com)
        if np.linalg.norm(ca - cb) > a.geom.radius + b.geom.radius:
            return 0.0
        worst = 0.0
        for x, y in ((a, b), (b, a)):
            pts = y.to_local(x.to_world(self.samples(x.geom)))
            # only points inside y's bounding sphere can be inside y
            near = np.linalg.norm(pts - y.geom.com, axis=1) <= y.geom.radius
            if near.any():
                worst = max(worst, float(-min(0.0, self._signed(y.geom, pts[near]).min())))
        return worst


# ------------------------------------------------------------------------------------- fast path


VOXELS = 4096  # about this many voxels in a part's bound grid (its cells are then a few mm)
FINE_CELL = 1.6e-3  # m: at most this fine a cell where a coarse cell of the bound grid is refined
FINE_CELLS = 4096  # coarse cells refined per part at most (in each process; about 125 values each)
FINE_RENT = 1.0  # a coarse cell is refined once it has left this many times its fine cells' count unsure
_CALL_POINTS = 25  # what a mesh query costs beyond its points, in points (about 27 us, 1.1 us a point)

CLEAR, PENETRATES, UNSURE = 0, 1, 2


class CollisionShape:
    """What the fast collision test needs of one part, in its own frame (picklable: the open3d scene
    is rebuilt from `vertices` and `triangles` in each process that needs it).

    `samples` (n, 3): surface and interior samples; `lo`, `hi` (3,): the mesh's bounding box; `com`,
    `radius`: a bounding sphere; `axis`: the continuous symmetry line (point, direction), if any; and,
    built on first use, a coarse grid of signed distances at cell centres (`bound`): with the distance
    1-Lipschitz, it proves a point clear of the part, or deep inside it, without the mesh. A coarse cell
    the grid leaves points unsure in is refined, once it has left as many as refining it takes, into cells
    at most FINE_CELL across (`_fine_classify`): each process refines its own (they are not pickled), up
    to FINE_CELLS a part."""

    def __init__(self, geom: PartGeometry) -> None:
        mesh = geom.features.mesh
        self.key = mesh_digest(geom)
        self.has_mesh = mesh is not None
        self.vertices = floats(mesh.vertices) if mesh is not None else np.zeros((0, 3))
        self.triangles = np.asarray(mesh.triangles, dtype=np.int64) if mesh is not None else np.zeros((0, 3), np.int64)
        samples = collision_samples(geom, self.key) if mesh is not None else np.zeros((0, 3))
        v = self.vertices if len(self.vertices) else floats(geom.points).reshape(-1, 3)
        self.lo = floats(v.min(0)) if len(v) else np.zeros(3)
        self.hi = floats(v.max(0)) if len(v) else np.zeros(3)
        self.samples, self.clusters = _clustered(samples, self.lo, self.hi)
        self.center = 0.5 * (self.lo + self.hi)
        self.half = 0.5 * (self.hi - self.lo)
        self.com = floats(geom.com)
        self.radius = geom.radius
        self.axis = None if geom.sym_axis is None else (floats(geom.sym_center), floats(geom.sym_axis))
        self.spin: tuple[_V, _V] | None = None  # the same line, as plain floats
        if self.axis is not None:
            c, u = self.axis[0].tolist(), self.axis[1].tolist()
            self.spin = ((c[0], c[1], c[2]), (u[0], u[1], u[2]))
        self.support_normals, self.support_offsets = _supporting_planes(geom, self.vertices, self.lo, self.hi)
        self.com_t: _V = tuple(self.com.tolist())  # the same, as plain floats
        self.center_t: _V = tuple(self.center.tolist())
        self.half_t: _V = tuple(self.half.tolist())
        self._grid: tuple[FloatArray, float, FloatArray] | None = None
        self._fine: tuple[IntArray, np.ndarray] | None = None  # (slot of each coarse cell or -1, values)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fine"] = None  # a per-process cache, refined where this process's tests need it
        return state

    def signed(self, local: FloatArray) -> FloatArray:
        return signed_distance(self.key, self.vertices, self.triangles, local)

    def bound(self) -> tuple[FloatArray, float, FloatArray]:
        """(origin (3,), cell (m), signed distance (nx, ny, nz) at cell centres; +inf outside the grid)."""
        if self._grid is None:
            size = np.maximum(self.hi - self.lo, 1e-6)
            cell = float((np.prod(size) / VOXELS) ** (1 / 3))
            cell = max(cell, float(size.max()) / 64)
            origin = self.lo - cell
            n = np.ceil((size + 2 * cell) / cell).astype(np.int64)
            axes = [origin[i] + cell * (np.arange(n[i]) + 0.5) for i in range(3)]
            centres = floats(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
            sd = self._exact_signed(centres).reshape(tuple(n.tolist()))
            self._grid = (floats(origin), cell, sd)
        return self._grid

    def _exact_signed(self, pts: FloatArray) -> FloatArray:
        o3d = _open3d()
        scene = _scene(self.key, self.vertices, self.triangles)
        t = o3d.core.Tensor(pts.astype(np.float32))
        occ = floats(scene.compute_occupancy(t, nsamples=OCCUPANCY_RAYS).numpy()) > 0.5
        dist = floats(scene.compute_distance(t).numpy())
        return floats(np.where(occ, -dist, dist))

    def classify_t(self, local: FloatArray, penetration: float) -> tuple[bool, FloatArray]:
        """`classify` for points as (3, n) coordinate rows (the points that may be deeper likewise)."""
        if len(self.support_offsets):
            height = self.support_normals @ local - self.support_offsets[:, None]  # (k, n)
            local = local.compress(height.max(0) < -penetration, axis=1)
            if not local.shape[1]:
                return False, local
        origin, cell, sd = self.bound()
        n0, n1, n2 = sd.shape
        g = local - origin[:, None]  # the coarse cell coordinates (3, n)
        g /= cell
        i = np.floor(g).astype(np.int64)
        i0, i1, i2 = i
        inside = (i0 >= 0) & (i0 < n0) & (i1 >= 0) & (i1 < n1) & (i2 >= 0) & (i2 < n2)
        d = np.full(local.shape[1], np.inf)
        d[inside] = sd[i0[inside], i1[inside], i2[inside]]
        h = cell * np.sqrt(3) / 2  # a point is at most this far from its cell's centre
        if bool((d + h < -penetration).any()):
            return True, local
        unsure = d - h < -penetration  # all inside the grid
        maybe = floats(local.compress(unsure, axis=1))
        if not maybe.shape[1] or self._divisions() == 1:
            return False, maybe
        return self._fine_classify(maybe, g.compress(unsure, axis=1), i.compress(unsure, axis=1), penetration)

    def _divisions(self) -> int:
        """Fine cells per coarse cell, along each axis."""
        return max(1, math.ceil(self.bound()[1] / FINE_CELL - 1e-9))

    def _fine_classify(
        self, local: FloatArray, g: FloatArray, i: IntArray, penetration: float
    ) -> tuple[bool, FloatArray]:
        """`classify_t` for points (3, m) the coarse grid left unsure (`g` their coarse cell coordinates,
        `i` their cells (3, m), all inside the grid), by the fine grids of their coarse cells (refined now
        where they have cost the mesh as much as refining them costs it, f^3 points, each time counted as
        its points and a query's own cost (_CALL_POINTS): the rent-or-buy rule, which never spends more
        than twice what the better choice in hindsight would, and leaves a cell met once or twice alone):
        each point is bounded by its own distance from its fine cell's centre, so that a point a
        millimetre or two off the part is proved clear."""
        origin, cell, sd = self.bound()
        n0, n1, n2 = sd.shape
        f = self._divisions()
        flat = (i[0] * n1 + i[1]) * n2 + i[2]
        fine = self._fine
        if fine is None:
            fine = self._fine = (np.full(n0 * n1 * n2, -1, dtype=np.int64), np.zeros((0, f, f, f), np.float32))
        slots = fine[0][flat]
        if (slots < 0).any():  # an unrefined cell's slot is -1 - what it has cost the mesh so far, in points
            cells, counts = np.unique(flat[slots < 0], return_counts=True)
            spent = fine[0][cells] - counts - _CALL_POINTS
            fine[0][cells] = spent
            due = cells[-1 - spent >= FINE_RENT * f**3]  # as many points to the mesh as refining them asks
            if len(due):
                fine = self._refine(due, f)
                slots = fine[0][flat]
        known = slots >= 0  # False in a cell not refined yet (or past FINE_CELLS): those stay unsure
        g -= i  # within the coarse cell, in [0, 1)
        g *= f
        j = np.floor(g).astype(np.int64)
        np.minimum(j, f - 1, out=j)  # a product that rounds up to f
        centre = origin[:, None] + (i + (j + 0.5) / f) * cell
        dist = np.sqrt(_squared_rows(local - centre))
        if known.all():
            v = fine[1][slots, j[0], j[1], j[2]].astype(np.float64)
            lo, hi = v - dist, v + dist
        else:
            lo, hi = np.full(len(flat), -np.inf), np.full(len(flat), np.inf)
            v = fine[1][slots[known], j[0, known], j[1, known], j[2, known]].astype(np.float64)
            lo[known], hi[known] = v - dist[known], v + dist[known]
        if bool((hi < -penetration).any()):  # surely deeper
            return True, local
        return False, floats(local.compress(lo < -penetration, axis=1))

    def _refine(self, cells: IntArray, f: int) -> tuple[IntArray, np.ndarray]:
        """The fine grids of coarse `cells` (flat indices) added: the signed distance at the centres of
        their f^3 fine cells. Made as new arrays and swapped in at once (a reader holds a whole pair)."""
        assert self._fine is not None
        slots, values = self._fine
        room = FINE_CELLS - len(values)
        cells = cells[: max(0, room)]
        if not len(cells):
            return self._fine
        origin, cell, sd = self.bound()
        n0, n1, n2 = sd.shape
        i = np.stack([cells // (n1 * n2), (cells // n2) % n1, cells % n2], 1)  # (c, 3)
        sub = (np.stack(np.meshgrid(*[np.arange(f)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) / f  # (f^3, 3)
        centres = origin + (i[:, None, :] + sub[None]) * cell
        new = self._exact_signed(centres.reshape(-1, 3)).astype(np.float32).reshape(-1, f, f, f)
        slots = slots.copy()
        slots[cells] = len(values) + np.arange(len(cells))
        self._fine = (slots, np.concatenate([values, new]))
        return self._fine

    def classify(self, local: FloatArray, penetration: float) -> tuple[bool, FloatArray]:
        """For part-frame points: whether one is surely deeper inside than `penetration`, and the
        points that may be (the others surely are not). A point within `penetration` of the outer side of a
        supporting plane (the part lies wholly on its inner side) cannot be deeper than that; the
        others are bounded by the distance grid."""
        deep, maybe = self.classify_t(np.ascontiguousarray(local.T), penetration)
        return deep, floats(np.ascontiguousarray(maybe.T))


@dataclass(frozen=True)
class Clusters:
    """A part's samples in groups (its box cut into SAMPLE_CLUSTERS^3 cells): group k is
    `samples[start[k]:start[k + 1]]`, all within `radius[k]` (m) of `centre[k]` (part frame). Whole groups
    are dropped by one test of their centre when they cannot reach the other part."""

    start: IntArray
    centre: FloatArray
    radius: FloatArray


_CLUSTER_ROWS: dict[str, tuple[FloatArray, FloatArray, IntArray]] = {}  # per process, by shape key


def _cluster_rows(s: CollisionShape) -> tuple[FloatArray, FloatArray, IntArray]:
    """A shape's cluster centres as (3, k) coordinate rows, their radii (k,) and sample counts (k,)."""
    found = _CLUSTER_ROWS.get(s.key)
    if found is None:
        cl = s.clusters
        found = _CLUSTER_ROWS[s.key] = (floats(np.ascontiguousarray(cl.centre.T)), cl.radius, np.diff(cl.start))
    return found


def _clustered(samples: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, Clusters]:
    """The samples ordered by cluster, and the clusters."""
    if not len(samples):
        return samples, Clusters(np.zeros(1, dtype=np.int64), np.zeros((0, 3)), np.zeros(0))
    k = SAMPLE_CLUSTERS
    cell = np.clip(((samples - lo) / np.maximum(hi - lo, 1e-12) * k).astype(np.int64), 0, k - 1)
    label = (cell[:, 0] * k + cell[:, 1]) * k + cell[:, 2]
    order = np.argsort(label, kind="stable")
    samples, label = floats(samples[order]), label[order]
    _, start = np.unique(label, return_index=True)
    bounds = np.append(start, len(samples)).astype(np.int64)
    centre = np.array([samples[a:b].mean(0) for a, b in zip(bounds[:-1], bounds[1:], strict=True)])
    radius = np.array(
        [
            np.linalg.norm(samples[a:b] - c, axis=1).max()
            for a, b, c in zip(bounds[:-1], bounds[1:], centre, strict=True)
        ]
    )
    return samples, Clusters(bounds, floats(centre), floats(radius) + 1e-9)


def _supporting_planes(
    geom: PartGeometry, vertices: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The part's planes (and its box faces) that it lies wholly behind: (k, 3) outward normals, (k,)
    offsets, with n . x <= offset for every point x of the part."""
    box_n = np.vstack([np.eye(3), -np.eye(3)])
    box_d = np.concatenate([hi, -lo])
    if not len(vertices) or not len(geom.normals):
        return box_n, box_d
    off = np.einsum("ij,ij->i", geom.normals, geom.points)
    behind = (vertices @ geom.normals.T - off).max(0) <= 1e-9
    return floats(np.vstack([box_n, geom.normals[behind]])), floats(np.concatenate([box_d, off[behind]]))


def _squared_rows(d: FloatArray) -> FloatArray:
    """(n,) squared lengths of the columns of d (3, n), summed as (x^2 + y^2) + z^2 (d is overwritten)."""
    np.multiply(d, d, out=d)
    s: FloatArray = np.add(d[0], d[1])
    s += d[2]
    return s


def _world_point(p: Placed, x: _V) -> _V:
    """p's part-frame point x in the world, in plain floats."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = _rows(p)
    x0, x1, x2 = x
    q0, q1, q2 = p.position_list
    return (
        m00 * x0 + m01 * x1 + m02 * x2 + q0,
        m10 * x0 + m11 * x1 + m12 * x2 + q1,
        m20 * x0 + m21 * x1 + m22 * x2 + q2,
    )


def _rows(p: Placed) -> list[list[float]]:
    """p's rotation matrix as rows of plain floats."""
    return p.matrix.tolist()  # type: ignore[no-any-return]


def _obb_separated(a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape) -> bool:
    """Whether the parts' oriented bounding boxes are disjoint (separating axis test, 15 axes), in plain
    floats: r = A^T B holds b's box axes in a's frame, t the centres' offset in a's frame."""
    am, bm = _rows(a), _rows(b)
    r = [[am[0][i] * bm[0][j] + am[1][i] * bm[1][j] + am[2][i] * bm[2][j] for j in range(3)] for i in range(3)]
    bc = _world_point(b, sb.center_t)
    pa = a.position_list
    d = (bc[0] - pa[0], bc[1] - pa[1], bc[2] - pa[2])
    ca = sa.center_t
    t = [am[0][i] * d[0] + am[1][i] * d[1] + am[2][i] * d[2] - ca[i] for i in range(3)]
    ar = [[abs(v) + 1e-12 for v in row] for row in r]
    ha, hb = sa.half_t, sb.half_t
    for i in range(3):
        if abs(t[i]) > ha[i] + ar[i][0] * hb[0] + ar[i][1] * hb[1] + ar[i][2] * hb[2]:
            return True
    for j in range(3):
        s = t[0] * r[0][j] + t[1] * r[1][j] + t[2] * r[2][j]
        if abs(s) > ha[0] * ar[0][j] + ha[1] * ar[1][j] + ha[2] * ar[2][j] + hb[j]:
            return True
    for i in range(3):  # the edge-edge axes a_i x b_j
        i1, i2 = _NEXT_I[i], _NEXT2_I[i]
        for j in range(3):
            j1, j2 = _NEXT_I[j], _NEXT2_I[j]
            lhs = abs(t[i2] * r[i1][j] - t[i1] * r[i2][j])
            rhs = ha[i1] * ar[i2][j] + ha[i2] * ar[i1][j] + hb[j1] * ar[i][j2] + hb[j2] * ar[i][j1]
            if lhs > rhs:
                return True
    return False


_NEXT_I = (1, 2, 0)
_NEXT2_I = (2, 0, 1)


# Single poses in plain floats: numpy's per-call cost is larger than the arithmetic on 4 numbers.
_Q = tuple[float, float, float, float]
_V = tuple[float, float, float]


def _qmul(a: _Q, b: _Q) -> _Q:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _qrot(q: _Q, v: _V) -> _V:
    x, y, z, w = q
    vx, vy, vz = v
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


def _about(u: _V, angle: float) -> _Q:
    s = math.sin(angle / 2)
    return (s * u[0], s * u[1], s * u[2], math.cos(angle / 2))


def _dot(a: _V, b: _V) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _plane_basis(u: _V) -> tuple[_V, _V]:
    """The fixed basis (e1, e2) of the plane perpendicular to unit u that `_angle_in_plane` measures in."""
    r = (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0)
    e1 = (u[1] * r[2] - u[2] * r[1], u[2] * r[0] - u[0] * r[2], u[0] * r[1] - u[1] * r[0])
    n = math.sqrt(_dot(e1, e1))
    e1 = (e1[0] / n, e1[1] / n, e1[2] / n)
    e2 = (u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0])
    return e1, e2


_BASES: dict[_V, tuple[_V, _V]] = {}  # per process: `_plane_basis` of the shapes' own spin axes


def _angle_in_plane(v: _V, u: _V, basis: tuple[_V, _V] | None = None) -> float | None:
    """The angle of v's part perpendicular to unit u, in a fixed basis of that plane (None if v is along u).
    `basis`: `_plane_basis(u)`, if known."""
    d = _dot(v, u)
    w = (v[0] - d * u[0], v[1] - d * u[1], v[2] - d * u[2])
    if _dot(w, w) < 1e-18:
        return None
    e1, e2 = _plane_basis(u) if basis is None else basis
    return math.atan2(_dot(w, e2), _dot(w, e1))


def _spin_basis(u: _V) -> tuple[_V, _V]:
    """`_plane_basis` of a shape's spin axis (made once per axis)."""
    found = _BASES.get(u)
    if found is None:
        found = _BASES[u] = _plane_basis(u)
    return found


def relative_key(a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape) -> tuple[object, ...]:
    """A key of a's pose in b's frame that does not change when either part turns about its own axis of
    revolution (a pin's spin), rounded to POSE_KEY_RESOLUTION. Each turn is removed by bringing a
    direction that turns with it to angle 0 about the axis."""
    bx, by, bz, bw = b.quat_list
    qb_inv: _Q = (-bx, -by, -bz, bw)
    ax_, ay_, az_, aw_ = a.quat_list
    q = _qmul(qb_inv, (ax_, ay_, az_, aw_))  # a in b's frame: x -> q x + p
    (pa0, pa1, pa2), (pb0, pb1, pb2) = a.position_list, b.position_list
    p = _qrot(qb_inv, (pa0 - pb0, pa1 - pb1, pa2 - pb2))
    if sb.spin is not None:  # b turns about its axis: x -> S x on the left
        cb, ub = sb.spin
        basis = _spin_basis(ub)
        if sa.spin is not None:  # a's centre, else its axis, as it turns about b's axis
            ca = _qrot(q, sa.spin[0])
            angle = _angle_in_plane((ca[0] + p[0] - cb[0], ca[1] + p[1] - cb[1], ca[2] + p[2] - cb[2]), ub, basis)
            if angle is None:
                angle = _angle_in_plane(_qrot(q, sa.spin[1]), ub, basis)
        else:  # a's frame axis least along b's axis
            frame = [_qrot(q, e) for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
            angle = _angle_in_plane(min(frame, key=lambda v: abs(_dot(v, ub))), ub, basis)
        if angle is not None:  # else coaxial: one spin, removed on the right below
            s = _about(ub, -angle)
            q = _qmul(s, q)
            r = _qrot(s, (p[0] - cb[0], p[1] - cb[1], p[2] - cb[2]))
            p = (r[0] + cb[0], r[1] + cb[1], r[2] + cb[2])
    if sa.spin is not None:  # a turns about its own axis: x -> x S on the right
        ca, ua = sa.spin
        w = (0.0, ua[2], -ua[1]) if abs(ua[0]) < 0.9 else (-ua[2], 0.0, ua[0])  # a direction across ua
        angle = _angle_in_plane(_qrot(q, w), _qrot(q, ua)) or 0.0
        s = _about(ua, -angle)
        sc = _qrot(s, ca)
        r = _qrot(q, (ca[0] - sc[0], ca[1] - sc[1], ca[2] - sc[2]))
        p = (r[0] + p[0], r[1] + p[1], r[2] + p[2])
        q = _qmul(q, s)
    res = POSE_KEY_RESOLUTION
    qi = [round(v / res) for v in q]
    lead = qi[3] if qi[3] else next((v for v in qi[:3] if v), 0)
    if lead < 0:  # q and -q are one rotation
        qi = [-v for v in qi]
    return (sa.key, sb.key, *qi, *(round(v / res) for v in p))


class Collisions:
    """Penetration between placed parts, as the reference measures it (how deep a sample of either part
    lies inside the other), asked of the mesh only where cheap bounds cannot answer: bounding spheres
    and boxes, then the parts' distance grids, then the mesh for the samples the grids leave unsure.
    Answers are cached by relative pose. `tests` counts mesh queries, `hits` cache hits."""

    def __init__(self) -> None:
        self._verdicts: dict[tuple[object, ...], bool] = {}
        self._depths: dict[tuple[object, ...], float] = {}
        self.tests = 0
        self.hits = 0

    def _remember(
        self,
        cache: dict[tuple[object, ...], float] | dict[tuple[object, ...], bool],
        key: tuple[object, ...],
        value: object,
    ) -> None:
        if len(cache) >= CACHE_LIMIT:
            cache.pop(next(iter(cache)))
        cache[key] = value  # type: ignore[assignment]

    @staticmethod
    def _apart(a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape) -> bool:
        if not sa.has_mesh or not sb.has_mesh:
            return True
        (a0, a1, a2), (b0, b1, b2) = _world_point(a, sa.com_t), _world_point(b, sb.com_t)
        if math.sqrt((a0 - b0) ** 2 + (a1 - b1) ** 2 + (a2 - b2) ** 2) > sa.radius + sb.radius:
            return True
        return _obb_separated(a, sa, b, sb)

    @staticmethod
    def _near(x: Placed, sx: CollisionShape, y: Placed, sy: CollisionShape) -> FloatArray:
        """x's samples in y's frame that lie inside y's box and sphere (only those can be inside y):
        only the clusters of samples whose bounding spheres reach y's box and sphere are moved."""
        return floats(np.ascontiguousarray(Collisions._near_t(x, sx, y, sy).T))

    @staticmethod
    def _near_t(x: Placed, sx: CollisionShape, y: Placed, sy: CollisionShape) -> FloatArray:
        """`_near` as (3, n) coordinate rows: each test then runs on whole rows, not on 3-wide ones."""
        m = y.matrix.T @ x.matrix  # x's frame to y's
        t = y.matrix.T @ (x.position - y.position)
        centres, radius, counts = _cluster_rows(sx)
        cc = m @ centres + t[:, None]  # (3, k): the clusters' centres in y's frame
        c, o = sy.center[:, None], sy.com[:, None]
        # each test on the three rows at once: the same differences and comparisons, element by element,
        # as one row at a time (and the squared distances summed in the same order, x then y, then z)
        reach = (np.abs(cc - c) <= sy.half[:, None] + radius + 1e-9).all(0)
        reach &= _squared_rows(cc - o) <= (sy.radius + radius) ** 2
        if not reach.any():
            return np.zeros((3, 0))
        if reach.all():
            local = sx.samples
        else:  # the reaching clusters' samples, in cluster order (the samples are sorted by cluster)
            local = sx.samples.compress(np.repeat(reach, counts), axis=0)
        pts = m @ local.T + t[:, None]
        keep = (np.abs(pts - c) <= sy.half[:, None] + 1e-9).all(0)
        keep &= _squared_rows(pts - o) <= sy.radius**2
        return floats(pts.compress(keep, axis=1))

    def penetrates(self, a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape, penetration: float) -> bool:
        """Whether either part reaches deeper than `penetration` (m) into the other."""
        if not sa.has_mesh or not sb.has_mesh:
            return False
        key = (*relative_key(a, sa, b, sb), penetration)
        found = self._verdicts.get(key)
        if found is not None:
            self.hits += 1
            return found
        if self._apart(a, sa, b, sb):
            self._remember(self._verdicts, key, False)
            return False
        unsure: list[tuple[CollisionShape, FloatArray]] = []
        verdict = False
        for x, sx, y, sy in ((a, sa, b, sb), (b, sb, a, sa)):
            pts = self._near_t(x, sx, y, sy)
            if not pts.shape[1]:
                continue
            deep, maybe = sy.classify_t(pts, penetration)
            if deep:
                verdict = True
                break
            if maybe.shape[1]:
                unsure.append((sy, maybe))
        if not verdict:
            for sy, pts in unsure:
                self.tests += 1
                if float(-min(0.0, sy.signed(np.ascontiguousarray(pts.T)).min())) > penetration:
                    verdict = True
                    break
        self._remember(self._verdicts, key, verdict)
        return verdict

    def depth(self, a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape) -> float:
        """How deep (m) either part reaches into the other; 0 if they only touch or are apart."""
        if self._apart(a, sa, b, sb):
            return 0.0
        key = relative_key(a, sa, b, sb)
        d = self._depths.get(key)
        if d is not None:
            return d
        self.tests += 1
        d = 0.0
        for x, sx, y, sy in ((a, sa, b, sb), (b, sb, a, sa)):
            pts = self._near(x, sx, y, sy)
            if len(pts):
                d = max(d, float(-min(0.0, sy.signed(pts).min())))
        self._remember(self._depths, key, d)
        return d


Box = tuple[tuple[float, float, float], tuple[float, float, float]]
"""A world bounding box: corners lo, hi (m), plain floats."""

BoundLists = tuple[list[list[float]], list[list[float]], list[list[float]], list[float]]
"""Placed parts' world boxes and spheres as plain floats: the `tolist` of box corners lo, hi ((3, n)
coordinate rows), sphere centres (n, 3) and radii (n,) (`scene.Run.bound_lists`)."""


def world_box(p: Placed, s: CollisionShape) -> Box:
    """The world bounding box (corners lo, hi, m, plain floats) of the part's oriented box, from its
    quaternion (the rotation matrix is not needed by a cached collision verdict)."""
    x, y, z, w = p.quat_list
    rows = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    (c0, c1, c2), (h0, h1, h2) = s.center_t, s.half_t
    lo, hi = [], []
    for (r0, r1, r2), q in zip(rows, p.position_list, strict=True):
        c = q + r0 * c0 + r1 * c1 + r2 * c2
        e = abs(r0) * h0 + abs(r1) * h1 + abs(r2) * h2
        lo.append(c - e)
        hi.append(c + e)
    return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])


FEW_ROWS = 32  # parts: up to this many, `near_rows` and `sweep_spans` loop over plain floats


def _within(c: list[float], q0: float, q1: float, q2: float, r: float) -> bool:
    """Whether point c is within r of (q0, q1, q2)."""
    d0, d1, d2 = c[0] - q0, c[1] - q1, c[2] - q2
    return d0 * d0 + d1 * d1 + d2 * d2 <= r * r


def _near_rows(
    box: Box,
    sphere: tuple[FloatArray, float],
    boxes: tuple[FloatArray, FloatArray],
    spheres: tuple[FloatArray, FloatArray],
    lists: BoundLists | None = None,
) -> list[int] | IntArray:
    """`near_rows`: a list up to FEW_ROWS parts, else an array."""
    (l0, l1, l2), (h0, h1, h2) = box
    com, radius = sphere
    blo, bhi = boxes
    t = SWEEP_TOL
    if len(spheres[1]) <= FEW_ROWS:
        a0, a1, a2, b0, b1, b2 = h0 + t, h1 + t, h2 + t, l0 - t, l1 - t, l2 - t
        if lists is None:
            lists = (blo.tolist(), bhi.tolist(), spheres[0].tolist(), spheres[1].tolist())
        (lo0, lo1, lo2), (hi0, hi1, hi2), centres, radii = lists
        near = [
            k
            for k in range(len(lo0))
            if lo0[k] <= a0 and hi0[k] >= b0 and lo1[k] <= a1 and hi1[k] >= b1 and lo2[k] <= a2 and hi2[k] >= b2
        ]
        if near:
            (q0, q1, q2), reach = com.tolist(), radius + t
            near = [k for k in near if _within(centres[k], q0, q1, q2, radii[k] + reach)]
        return near
    rows = np.flatnonzero((blo[0] <= h0 + t) & (bhi[0] >= l0 - t) & (blo[1] <= h1 + t) & (bhi[1] >= l1 - t))
    if len(rows):
        rows = rows[(blo[2, rows] <= h2 + t) & (bhi[2, rows] >= l2 - t)]
    if len(rows):
        d = spheres[0][rows] - com
        rows = rows[np.einsum("ij,ij->i", d, d) <= (spheres[1][rows] + (radius + t)) ** 2]
    return rows


def near_rows(
    box: Box,
    sphere: tuple[FloatArray, float],
    boxes: tuple[FloatArray, FloatArray],
    spheres: tuple[FloatArray, FloatArray],
    lists: BoundLists | None = None,
) -> IntArray:
    """The rows (in order) of the parts whose world boxes and bounding spheres (`boxes`: corners lo, hi
    as (3, n) coordinate rows; `spheres`: centres (n, 3), radii (n,), m) both meet the part's (`box`:
    `world_box`; `sphere`: centre (3,), radius), SWEEP_TOL wider: the meshes of the others are apart from
    the part's. A few passes over arrays: cheaper than a grid's cells up to thousands of parts; up to
    FEW_ROWS parts, a loop over plain floats (whose sums of squares may round otherwise than numpy's:
    a row may differ only at the margin, where the meshes are apart either way). `lists`: the same
    boxes and spheres as plain floats (`BoundLists`), if known."""
    found = _near_rows(box, sphere, boxes, spheres, lists)
    return found if isinstance(found, np.ndarray) else np.array(found, dtype=np.int64)


def near_list(
    box: Box,
    sphere: tuple[FloatArray, float],
    boxes: tuple[FloatArray, FloatArray],
    spheres: tuple[FloatArray, FloatArray],
    lists: BoundLists | None = None,
) -> list[int]:
    """`near_rows` as a list."""
    found = _near_rows(box, sphere, boxes, spheres, lists)
    return found.tolist() if isinstance(found, np.ndarray) else found


def ordered(names: Iterable[str], first: str) -> list[str]:
    """`names` with `first` moved to the front (the part hit last is the likeliest to be hit again)."""
    ns = list(names)
    return sorted(ns, key=lambda n: n != first)


# ------------------------------------------------------------------------------------ insertion path


PATH_STEP_FRACTION = 0.5  # the sweep's step: at most this fraction of the part's length along the axis
PATH_MIN_STEP = 1e-4  # m: the step of a part (almost) flat across its axis
PATH_SPINS = 12  # a part free to spin about its axis is slid at this many spins a turn (30 degrees apart)
PATH_BOX_TOL = 1e-9  # m: boxes closer than this along a separating axis still count as overlapping

_PATH_BOXES: dict[str, tuple[FloatArray, FloatArray]] = {}


def _local_box(geom: PartGeometry) -> tuple[FloatArray, FloatArray]:
    """The part's bounding box in its own frame: centre (3,) and half sizes (3,), from its mesh vertices
    (or its plane points when it has no mesh)."""
    box = _PATH_BOXES.get(geom.id)
    if box is None:
        mesh = geom.features.mesh
        v = floats(mesh.vertices) if mesh is not None else floats(geom.points).reshape(-1, 3)
        lo, hi = (v.min(0), v.max(0)) if len(v) else (np.zeros(3), np.zeros(3))
        box = _PATH_BOXES[geom.id] = (floats(0.5 * (lo + hi)), floats(0.5 * (hi - lo)))
    return box


_ROLES: dict[str, dict[str, str]] = {}  # per process: the roles of each part's axis features, by feature id


def _axis_role(geom: PartGeometry, feature: str) -> str | None:
    """The role ("peg" or "hole") of the part's axis feature with this id (the first, if ids repeat)."""
    roles = _ROLES.get(geom.id)
    if roles is None:
        roles = _ROLES[geom.id] = {}
        for f in geom.axes:
            roles.setdefault(f.id, f.role)
    return roles.get(feature)


def insertion_axes(
    part: Placed, mates: list[Mate], targets: Iterable[Placed]
) -> list[tuple[FloatArray, frozenset[str]]]:
    """The directions (world, unit) the part can be slid along onto its hypothesised pose, each with the
    targets that guide it there: a fit of a hole of the part over a peg of a target, or of a peg of the
    part in a hole of a target. Parallel fits share one direction (a plate over several pegs slides along
    all of them). Two holes lined up guide nothing: the part does not slide along them."""
    by_name = {t.name: t for t in targets}
    groups: list[tuple[FloatArray, set[str]]] = []
    for m in mates:
        t = by_name.get(m.target)
        if m.line is None or t is None:
            continue
        role, target_role = _axis_role(part.geom, m.feature), _axis_role(t.geom, m.target_feature)
        if role is None or target_role is None or role == target_role:
            continue
        u = floats(m.line[1]) / float(np.linalg.norm(m.line[1]))
        for d, names in groups:
            if abs(float(d @ u)) > _PARALLEL_COS:
                names.add(m.target)
                break
        else:
            groups.append((u, {m.target}))
    return [(d, frozenset(n)) for d, n in groups]


_PARALLEL_COS = float(np.cos(1e-4))  # the mates' parallel tolerance (mates.ANGLE_TOL)


def _box_overlaps(
    part: Placed, u: FloatArray, blockers: list[Placed], spheres: tuple[FloatArray, FloatArray] | None = None
) -> FloatArray:
    """(n, 2): for each blocker, the interval of t (m) over which the part's bounding box, moved by t u,
    overlaps the blocker's (the separating axis test solved for the translation); (inf, -inf) if never.
    Moving by -t u mirrors the interval. `spheres`: the blockers' bounding spheres, world centres (n, 3)
    and radii (n,), if known (`_spheres`)."""
    out = np.tile([np.inf, -np.inf], (len(blockers), 1))
    # the part's bounding sphere swept along the line first: most parts are nowhere near it
    centres, radii = spheres if spheres is not None else _spheres(blockers)
    d = centres - part.world_com
    off = d - np.outer(d @ u, u)
    radii = radii + part.geom.radius
    near = np.flatnonzero((off**2).sum(1) <= radii**2)
    if len(near):
        out[near] = _box_spans(part, u, [blockers[j] for j in near])
    return floats(out)


def _spheres(blockers: list[Placed]) -> tuple[FloatArray, FloatArray]:
    """The blockers' bounding spheres: world centres (n, 3), m, and radii (n,), m."""
    centres = np.array([o.world_com for o in blockers]).reshape(-1, 3)
    return floats(centres), floats(np.array([o.geom.radius for o in blockers]))


def _box_spans(part: Placed, u: FloatArray, blockers: list[Placed]) -> FloatArray:
    """`_box_overlaps` for blockers that may be reached."""
    ca, ha = _local_box(part.geom)
    a = part.matrix
    boxes = [_local_box(o.geom) for o in blockers]
    b = np.stack([o.matrix for o in blockers])  # (n, 3, 3)
    hb = np.stack([h for _, h in boxes])
    cb = np.stack([o.to_world(c) for o, (c, _) in zip(blockers, boxes, strict=True)])
    cross = np.cross(a.T[None, :, None, :], np.swapaxes(b, 1, 2)[:, None, :, :]).reshape(len(blockers), 9, 3)
    axes = np.concatenate([np.broadcast_to(a.T, (len(blockers), 3, 3)), np.swapaxes(b, 1, 2), cross], axis=1)
    degenerate = np.linalg.norm(axes, axis=2) <= 1e-9  # parallel edges: no separating axis there
    reach = np.abs(axes @ a) @ ha + np.einsum("naj,nj->na", np.abs(axes @ b), hb) + PATH_BOX_TOL
    d0 = np.einsum("nak,nk->na", axes, cb - part.to_world(ca))
    sp = axes @ u
    moving = (np.abs(sp) > 1e-12) & ~degenerate
    never = ((np.abs(d0) > reach) & ~moving & ~degenerate).any(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(moving, (d0 - reach) / sp, -np.inf)
        t2 = np.where(moving, (d0 + reach) / sp, np.inf)
    lo = np.where(moving, np.minimum(t1, t2), -np.inf).max(1)
    hi = np.where(moving, np.maximum(t1, t2), np.inf).min(1)
    out = np.stack([lo, hi], 1)
    out[never] = (np.inf, -np.inf)
    return floats(out)


class _PathPoses:
    """The poses the part is slid along u at: its own, and PATH_SPINS - 1 more turns about its free spin
    line when that line is the axis (see `path_blocked`), made when first asked for (most ways are clear
    at the part's own spin)."""

    def __init__(self, part: Placed, u: FloatArray, spin_line: Line | None) -> None:
        self.part, self.spin_line = part, spin_line
        spun = spin_line is not None and abs(float(floats(spin_line[1]) @ u)) > _PARALLEL_COS
        self.count = PATH_SPINS if spun else 1
        self._spun: tuple[Rotation, FloatArray] | None = None

    def __getitem__(self, k: int) -> Placed:
        if k == 0:
            return self.part
        if self._spun is None:
            assert self.spin_line is not None
            angles = 2 * np.pi * np.arange(1, PATH_SPINS) / PATH_SPINS
            p, (q, s) = self.part, self.spin_line
            self._spun = spin(p.rotation, p.position, floats(q), floats(s), angles)
        rs, ps = self._spun
        return Placed(self.part.name, self.part.geom, rs[k - 1], floats(ps[k - 1]))


_REACH_MARGIN = 1e-9  # m: a bounding sphere this much beyond the sweep's still counts as reached


def path_reach(
    part: Placed,
    mates: list[Mate],
    targets: Iterable[Placed],
    centres: FloatArray,
    radii: FloatArray,
    spin_line: Line | None = None,
    axes: list[tuple[FloatArray, frozenset[str]]] | None = None,
) -> np.ndarray:
    """(n,) bool: which bounding spheres (world centres (n, 3), radii (n,), m) the part's bounding sphere
    may meet when slid along any of its insertion axes (`axes`, if known: `insertion_axes`), at any of
    the spins `path_blocked` tries, either way. A sphere left out cannot block the way (the sweep tests
    the same spheres first, without the margin), so `path_blocked` among the reached parts alone gives the
    same answer. The spun centres lie on a circle about the spin line: within their distance d from the
    line, across u, of its point nearest to the part's centre, so a sphere farther than d beyond reach of
    that point's sweep is reached by none."""
    reach = np.zeros(len(radii), dtype=bool)
    if not len(radii):
        return reach
    lim = radii + part.geom.radius + _REACH_MARGIN
    com = part.world_com
    for u, _ in insertion_axes(part, mates, targets) if axes is None else axes:
        c, spread = com, 0.0
        if spin_line is not None and abs(float(floats(spin_line[1]) @ u)) > _PARALLEL_COS:
            q, s = floats(spin_line[0]), floats(spin_line[1])
            c = q + ((com - q) @ s) * s
            spread = float(np.linalg.norm(com - c)) + _REACH_MARGIN
        d = centres - c
        du = d @ u
        reach |= np.einsum("ij,ij->i", d, d) - du**2 <= (lim + spread) ** 2
    return reach


def sweep_spans(
    box: Box,
    sphere: tuple[FloatArray, float],
    u: FloatArray,
    boxes: tuple[FloatArray, FloatArray],
    spheres: tuple[FloatArray, FloatArray],
    lists: BoundLists | None = None,
) -> list[tuple[int, float, float]]:
    """The parts a part moved by t u (world, unit) may meet, each with an interval of t (m) outside which
    it meets neither their world bounding box nor their bounding sphere: (row, lo, hi), rows in order,
    lo > hi when never. `box`: the moving part's `world_box`; `sphere`: its world centre (3,) and radius
    (m); `boxes`: the others' corners lo, hi as (3, n) coordinate rows; `spheres`: their centres (n, 3)
    and radii (n,). Both tests are widened by SWEEP_TOL: a pose outside the interval provably keeps the
    parts' meshes apart (world boxes hold the oriented ones, spheres hold the meshes). The spheres the
    line of the sweep meets are found over arrays (up to FEW_ROWS parts, in plain floats: a row may
    round otherwise, at the margin), their few intervals in plain floats. `lists`: the boxes and spheres
    as plain floats (`BoundLists`), if known."""
    (plo, phi), (com, radius) = box, sphere
    centres, radii = spheres
    uu = u.tolist()
    met: list[tuple[int, float, float]] = []  # (row, t of the centre nearest the line, half chord squared)
    few = len(radii) <= FEW_ROWS
    if few:
        if lists is None:
            lists = (boxes[0].tolist(), boxes[1].tolist(), centres.tolist(), radii.tolist())
        (q0, q1, q2), (u0, u1, u2), reach = com.tolist(), uu, radius + SWEEP_TOL
        for r, ((c0, c1, c2), rad) in enumerate(zip(lists[2], lists[3], strict=True)):
            d0, d1, d2 = c0 - q0, c1 - q1, c2 - q2
            du = d0 * u0 + d1 * u1 + d2 * u2
            s2r = (rad + reach) ** 2 - ((d0 * d0 + d1 * d1 + d2 * d2) - du * du)
            if s2r >= 0:
                met.append((r, du, s2r))
        rows = [r for r, _, _ in met]
    else:
        d = centres - com
        dus = d @ u
        s2 = (radii + (radius + SWEEP_TOL)) ** 2 - (np.einsum("ij,ij->i", d, d) - dus**2)
        found = np.flatnonzero(s2 >= 0)
        rows = found.tolist()
        met = list(zip(rows, dus[found].tolist(), s2[found].tolist(), strict=True))
    if not met:
        return []
    if few and lists is not None:  # the same floats, gathered from the lists
        (l0, l1, l2), (h0, h1, h2) = lists[0], lists[1]
        blo, bhi = [[l0[r], l1[r], l2[r]] for r in rows], [[h0[r], h1[r], h2[r]] for r in rows]
    else:
        blo, bhi = boxes[0][:, rows].T.tolist(), boxes[1][:, rows].T.tolist()
    out = []
    for (r, c, s2r), bl, bh in zip(met, blo, bhi, strict=True):
        s = math.sqrt(s2r)
        lo, hi = c - s, c + s
        for ui, pl, ph, ql, qh in zip(uu, plo, phi, bl, bh, strict=True):  # the slabs, axis by axis
            a, b = ql - (ph + SWEEP_TOL), qh - (pl - SWEEP_TOL)
            if abs(ui) > 1e-12:
                a, b = a / ui, b / ui
                lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
            elif a > 0 or b < 0:  # this axis does not move: the slabs overlap at every t or at none
                lo, hi = math.inf, -math.inf
        out.append((r, lo, hi))
    return out


def sweep_met(lo: float, hi: float, step: float, sense: float) -> bool:
    """Whether the interval (lo, hi) (`sweep_spans`) holds a step of the sweep, t = sense k step for some
    k >= 1 (SWEEP_TOL wider)."""
    a, b = (lo, hi) if sense > 0 else (-hi, -lo)
    if a > b or b + SWEEP_TOL < step:
        return False
    return math.floor((b + SWEEP_TOL) / step) >= max(1, math.ceil((a - SWEEP_TOL) / step))


def sweep_clear(
    part: Placed,
    box: Box,
    axes: list[tuple[FloatArray, frozenset[str]]],
    rows_of: Mapping[str, int],
    boxes: tuple[FloatArray, FloatArray],
    spheres: tuple[FloatArray, FloatArray],
    lists: BoundLists | None = None,
) -> bool:
    """Whether the part at its own pose (`world_box` `box`) can be slid along one of its insertion `axes`
    (`insertion_axes`), one way or the other, without its box and bounding sphere meeting those of any
    placed part other than the axis's guides and itself: the placed parts' world `boxes` and `spheres` as
    `sweep_spans` takes them, their rows by name in `rows_of`. Then `path_blocked` finds the way clear
    too: each step it would test keeps the meshes apart. `lists`: the boxes and spheres as plain floats
    (`BoundLists`), if known."""
    sphere = (part.world_com, part.geom.radius)
    for u, guides in axes:
        skip = {rows_of[n] for n in (*guides, part.name) if n in rows_of}
        spans = [(lo, hi) for r, lo, hi in sweep_spans(box, sphere, u, boxes, spheres, lists) if r not in skip]
        step = path_step(part, u)
        for sense in (1.0, -1.0):
            if not any(sweep_met(lo, hi, step, sense) for lo, hi in spans):
                return True
    return False


def path_step(part: Placed, u: FloatArray) -> float:
    """The sweep's step (m): PATH_STEP_FRACTION of the part's length along the world direction u (of its
    bounding box, which is the part's own length when the axis is one of its box's)."""
    _, half = _local_box(part.geom)
    length = 2 * float(np.abs(part.matrix.T @ u) @ half)
    return max(PATH_STEP_FRACTION * length, PATH_MIN_STEP)


def path_blocker(
    part: Placed,
    u: FloatArray,
    blockers: list[Placed],
    penetrates: Callable[[Placed, Placed], bool],
    spans: FloatArray | None = None,
) -> str | None:
    """The first of `blockers` the part meets when slid from its pose along u (world, unit) out to beyond
    them all, or None if the way is clear. The part is tested at steps of `path_step`, only where its
    bounding box overlaps a blocker's (`spans`, from `_box_overlaps` along u, if known); nearest steps
    first, blockers in their given order at each step."""
    step = path_step(part, u)
    if spans is None:
        spans = _box_overlaps(part, u, blockers)
    events: list[tuple[int, int]] = []
    for j, (lo, hi) in enumerate(spans.tolist()):
        if hi < step or lo > hi:
            continue
        k0 = max(1, math.ceil(lo / step))
        k1 = math.floor(hi / step)
        events.extend((k, j) for k in range(k0, k1 + 1))
    for k, j in sorted(events):
        moved = Placed(part.name, part.geom, part.rotation, floats(part.position + k * step * u))
        if penetrates(moved, blockers[j]):
            return blockers[j].name
    return None


def path_blocked(
    part: Placed,
    mates: list[Mate],
    targets: list[Placed],
    placed: list[Placed],
    penetrates: Callable[[Placed, Placed], bool],
    spin_line: Line | None = None,
    axes: list[tuple[FloatArray, frozenset[str]]] | None = None,
) -> str:
    """Why the part could not be slid onto its hypothesised pose, or "" if it could.

    A part fitted coaxially (a hole over a peg, a peg in a hole) must be slid there along the fit's axis,
    one way or the other, from far away, without penetrating anything placed before it other than the
    parts guiding it along that axis: its other `targets` and the `placed` parts (world poses, in this
    order). A nut against the inner face of a bracket's wall is rejected: from the rod's near end its way
    crosses that wall, from the far end the other bracket's. A part whose spin about that axis is free
    (`spin_line`, world) may be slid at any spin: it is tried at PATH_SPINS spins a turn, its own first
    (a pendulum slid onto its shaft with its arm clear of the separator, then turned). `axes`: the
    part's `insertion_axes`, if known."""
    if axes is None:
        axes = insertion_axes(part, mates, targets)
    if not axes:
        return ""
    first: list[str] = []
    for u, guides in axes:
        blockers = [o for o in (*targets, *placed) if o.name not in guides and o.name != part.name]
        spheres = _spheres(blockers)  # one gather for every pose and both ways
        poses = _PathPoses(part, u, spin_line)
        made: dict[int, Placed] = {}
        spans: dict[int, FloatArray] = {}  # the box overlaps along +u of each pose, both ways use them
        hits = []
        for sense in (1.0, -1.0):
            hit = None
            for k in range(poses.count):
                p = made.get(k)
                if p is None:
                    p = made[k] = poses[k]
                span = spans.get(k)
                if span is None:
                    span = spans[k] = _box_overlaps(p, u, blockers, spheres)
                along = span if sense > 0 else -span[:, ::-1]
                found = path_blocker(p, sense * u, blockers, penetrates, along)
                if found is None:
                    return ""
                hit = hit or found
            assert hit is not None
            hits.append(hit)
        first = first or hits
    a, b = first
    way = f"'{a}' both ways" if a == b else f"'{a}' one way and '{b}' the other"
    return f"it could not be slid onto its axis: the way along it is blocked by {way}"
