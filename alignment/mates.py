"""Which features of a part mate with which features of its targets, for a given world pose.

A mate is a plane contact (normals opposite, planes coincident, regions overlapping), a flush pair
(normals equal, planes coincident, regions adjacent), or an axis mate: a peg in a hole or a hole over a
hole, coaxial, of compatible section (round or polygonal, within the radial clearance) and overlapping
(or, for two holes, meeting) along the axis. All positions in metres, world frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from .parts import AxisFeature, PartGeometry
from .types import FloatArray, IntArray, Line, MateKind, floats

ANGLE_TOL = 1e-4  # rad: normals / axes parallel
_COS_ANGLE_TOL = float(np.cos(ANGLE_TOL))
PLANE_TOL = 1e-5  # m: planes coincident
AXIAL_TOL = 1e-4  # m: segments overlap / holes meet
FLUSH_GAP = 5e-3  # m: flush faces must be this close in their plane
MIN_OVERLAP_SAMPLES = 2  # region samples of the smaller face that must lie on the other
SECTION_TOL = float(np.deg2rad(2.0))  # rad: polygon sections this close to lined up mate


if TYPE_CHECKING:
    from functools import cached_property as _once
else:

    class _once:  # noqa: N801 - used as a decorator, like the functools one
        """`functools.cached_property` without its lock (Python 3.11's takes a lock at every first access,
        and a Placed is made for every pose tested): the value is made by the first access and kept in the
        instance's __dict__, which later accesses read directly."""

        def __init__(self, func: Any) -> None:
            self.func, self.name, self.__doc__ = func, func.__name__, func.__doc__

        def __set_name__(self, owner: type, name: str) -> None:
            self.name = name

        def __get__(self, instance: Any, owner: type | None = None) -> Any:
            if instance is None:
                return self
            value = instance.__dict__[self.name] = self.func(instance)
            return value


@dataclass(frozen=True)
class Placed:
    """A part at a world pose: its geometry, rotation, position, and the world line (point, direction)
    about which its pose is still free, if any."""

    name: str
    geom: PartGeometry
    rotation: Rotation
    position: np.ndarray
    spin_axis: tuple[np.ndarray, np.ndarray] | None = None

    @_once
    def quat(self) -> FloatArray:
        """(4,): the rotation as a unit quaternion (x, y, z, w)."""
        return floats(self.rotation.as_quat())

    @_once
    def quat_list(self) -> list[float]:
        """`quat` as plain floats."""
        return self.quat.tolist()  # type: ignore[no-any-return]

    @_once
    def position_list(self) -> list[float]:
        """The position as plain floats."""
        return floats(self.position).tolist()  # type: ignore[no-any-return]

    @_once
    def matrix(self) -> FloatArray:
        """(3, 3): the rotation as a matrix (x_world = matrix @ x + position)."""
        return floats(self.rotation.as_matrix())

    @_once
    def _matrix_t(self) -> FloatArray:
        return self.matrix.T

    @_once
    def world_com(self) -> FloatArray:
        """(3,): the part's centre of mass in the world (the centre of its bounding sphere)."""
        return self.to_world(self.geom.com)

    def to_world(self, x: FloatArray) -> FloatArray:
        """Part-frame points (..., 3) in the world."""
        out: FloatArray = np.asarray(x) @ self._matrix_t + self.position
        return out

    def to_local(self, x: FloatArray) -> FloatArray:
        """World points (..., 3) in the part's frame."""
        out: FloatArray = (np.asarray(x) - self.position) @ self.matrix
        return out

    @_once
    def world_normals(self) -> FloatArray:
        return floats(self.geom.normals @ self.matrix.T) if len(self.geom.normals) else np.zeros((0, 3))

    @_once
    def world_offsets(self) -> FloatArray:
        if not len(self.geom.normals):
            return np.zeros(0)
        return floats(np.einsum("ij,ij->i", self.world_normals, self.to_world(self.geom.points)))

    @_once
    def _regions(self) -> dict[int, tuple[FloatArray, FloatArray, FloatArray]]:
        return {}

    def world_region(self, i: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Plane i's region samples in the world (m, 3), and their least and greatest coordinates (3,)
        (made once per pose: a placed part is a target of many hypotheses)."""
        found = self._regions.get(i)
        if found is None:
            w = self.to_world(self.geom.regions[i].samples)
            found = self._regions[i] = (w, w.min(0), w.max(0)) if len(w) else (w, w, w)
        return found

    @_once
    def world_axes(self) -> tuple[FloatArray, FloatArray]:
        """(k, 3) points and (k, 3) directions of the axis features in the world."""
        ax = self.geom.axes
        if not ax:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return (
            self.to_world(self.geom.axis_points),
            floats(self.geom.axis_directions @ self.matrix.T),
        )


@dataclass(frozen=True)
class AxisPair:
    """How a part axis feature can mate with a target axis feature: `kind` "hole" (round, spin free) or
    "polygon" (orientation fixed modulo `step`), the radial `clearance` (m), and for polygons the angle
    `offset` between the two x_dirs that makes the sections line up (0, or pi/2 for swapped sides)."""

    kind: Literal["hole", "polygon"]
    clearance: float
    step: float = 0.0
    offsets: tuple[float, ...] = (0.0,)


def axis_pair(f: AxisFeature, g: AxisFeature, max_clearance: float) -> AxisPair | None:
    """Whether part feature f can be coaxial with target feature g (None if not)."""
    if f.role == "peg" and g.role == "peg":
        return None
    if f.role == "hole" and g.role == "hole":
        if f.shape == g.shape == "round" and abs(f.radius - g.radius) <= max_clearance:
            return AxisPair("hole", float(abs(f.radius - g.radius) + AXIAL_TOL))
        if f.shape == g.shape == "polygon":
            return _polygon_pair(f, g, max_clearance, either=True)
        return None
    peg, hole = (f, g) if f.role == "peg" else (g, f)
    if peg.shape == hole.shape == "polygon":
        return _polygon_pair(peg, hole, max_clearance)
    if hole.shape == "round":
        c = float(hole.radius - peg.circumscribed)
    else:
        c = float(hole.inscribed - peg.radius) if peg.shape == "round" else -1.0
    return AxisPair("hole", c) if 0.0 <= c <= max_clearance else None


def _polygon_pair(peg: AxisFeature, hole: AxisFeature, max_clearance: float, either: bool = False) -> AxisPair | None:
    if peg.sides != hole.sides or peg.sides < 3:
        return None
    square = abs(peg.width - peg.height) < 1e-6 and abs(hole.width - hole.height) < 1e-6
    step = (2 * np.pi / peg.sides) if (square or peg.sides != 4) else np.pi
    offsets: list[float] = []
    clear: list[float] = []
    for off, (w, h) in ((0.0, (peg.width, peg.height)), (np.pi / 2, (peg.height, peg.width))):
        dw, dh = hole.width - w, hole.height - h
        if either:
            dw, dh = abs(dw), abs(dh)
        if 0.0 <= dw <= 2 * max_clearance and 0.0 <= dh <= 2 * max_clearance:
            offsets.append(off)
            clear.append(0.5 * min(dw, dh))
        if square:
            break
    if not offsets:
        return None
    return AxisPair("polygon", float(min(clear) + AXIAL_TOL * either), float(step), tuple(offsets))


@dataclass(frozen=True)
class Mate:
    """One mate found at a pose. For axis mates, `line` is the world (point, direction) of the target
    feature's axis and `clearance` the radial clearance; for plane contacts, `overlap` (m^2)."""

    kind: MateKind
    feature: str
    target: str
    target_feature: str
    line: Line | None = None
    clearance: float = 0.0
    overlap: float = 0.0
    normal: FloatArray | None = None


def plane_mates(part: Placed, targets: list[Placed], least: bool = False, flush: bool = True) -> list[Mate]:
    """Contacts and flush pairs between the part's planes and the targets' planes, target by target
    (its contacts, then its flush pairs). With `least`, a contact's `overlap` is only a lower bound
    (enough samples to know the faces overlap); without `flush`, the contacts alone (`flush_mates`
    gives the rest)."""
    g = part.geom
    if not len(g.normals):
        return []
    n, off = part.world_normals, part.world_offsets
    out = []
    for t in targets:
        tg = t.geom
        if not len(tg.normals):
            continue
        m, toff = t.world_normals, t.world_offsets
        dot = n @ m.T
        contact = (dot < -_COS_ANGLE_TOL) & (np.abs(off[:, None] + toff[None]) < PLANE_TOL)
        for a, b in zip(*np.nonzero(contact), strict=True):
            ov = contact_overlap(part, a, t, b, least)
            if ov > 0:
                out.append(Mate("plane", g.plane_ids[a], t.name, tg.plane_ids[b], overlap=ov, normal=m[b]))
        if flush:
            out += flush_mates(part, t, dot)
    return out


def flush_mates(part: Placed, t: Placed, dot: FloatArray | None = None) -> list[Mate]:
    """The flush pairs of the part's planes with target t's (`plane_mates`'s, for one target). `dot`: the
    cosines of their normals (`plane_mates`'s), if known."""
    g, tg = part.geom, t.geom
    if not len(g.normals) or not len(tg.normals):
        return []
    off, m, toff = part.world_offsets, t.world_normals, t.world_offsets
    if dot is None:
        dot = part.world_normals @ m.T
    flush = (dot > _COS_ANGLE_TOL) & (np.abs(off[:, None] - toff[None]) < PLANE_TOL)
    out = []
    for a, b in zip(*np.nonzero(flush), strict=True):
        if _region_gap(part, a, t, b) <= FLUSH_GAP:
            out.append(Mate("flush", g.plane_ids[a], t.name, tg.plane_ids[b], normal=m[b]))
    return out


OVERLAP_CHUNK = 32  # region samples tested at a time when only whether faces overlap matters


def contact_overlap(part: Placed, a: int, target: Placed, b: int, least: bool = False) -> float:
    """Area (m^2) where part plane a lies on target plane b, from the region samples of the smaller;
    with `least`, from the samples tested until MIN_OVERLAP_SAMPLES of them are on the other face (a
    lower bound, positive exactly when the full count is)."""
    pa, pb = part.geom.areas[a], target.geom.areas[b]
    if pa <= pb:
        src, i, dst, j = part, a, target, b
    else:
        src, i, dst, j = target, b, part, a
    reg_s, reg_d = src.geom.regions[i], dst.geom.regions[j]
    if not len(reg_s.samples):
        return 0.0
    local = dst.to_local(src.world_region(i)[0])
    xy = (local - dst.geom.points[j]) @ reg_d.basis.T
    if least:
        hits, start, step = 0, 0, OVERLAP_CHUNK
        while start < len(xy) and hits < MIN_OVERLAP_SAMPLES:
            hits += int(reg_d.contains(xy[start : start + step]).sum())
            start, step = start + step, step * 4
    else:
        hits = int(reg_d.contains(xy).sum())
    if hits < MIN_OVERLAP_SAMPLES:
        return 0.0
    return float(min(pa, pb) * hits / len(reg_s.samples))


def _region_gap(part: Placed, a: int, target: Placed, b: int) -> float:
    if not len(part.geom.regions[a].samples) or not len(target.geom.regions[b].samples):
        return np.inf
    _, alo, ahi = part.world_region(a)
    _, blo, bhi = target.world_region(b)
    gap = np.maximum(0.0, np.maximum(blo - ahi, alo - bhi))
    return float(np.linalg.norm(gap))


_PAIRS: dict[tuple[str, str, float], list[list[AxisPair | None]]] = {}


def _pair_table(pg: PartGeometry, tg: PartGeometry, max_clearance: float) -> list[list[AxisPair | None]]:
    """axis_pair for every (part feature, target feature), cached by part ids."""
    key = (pg.id, tg.id, max_clearance)
    table = _PAIRS.get(key)
    if table is None:
        table = _PAIRS[key] = [[axis_pair(f, g, max_clearance) for g in tg.axes] for f in pg.axes]
    return table


@dataclass(frozen=True)
class AxisStack:
    """The axis features of some targets in the world, stacked: points (m, 3), directions (m, 3), and
    for each row the index of its target (`owner`) and its index among that target's axes (`local`)."""

    points: FloatArray
    directions: FloatArray
    owner: list[int]
    local: list[int]
    owners: IntArray  # `owner` as an array (for ordering the pairs found)


def stack_axes(targets: Sequence[Placed]) -> AxisStack:
    """The targets' axis features stacked (see AxisStack); the rows of one target are its world_axes."""
    pts: list[FloatArray] = []
    dirs: list[FloatArray] = []
    owner: list[int] = []
    local: list[int] = []
    for k, t in enumerate(targets):
        n = len(t.geom.axes)
        if n:
            p, d = t.world_axes
            pts.append(p)
            dirs.append(d)
            owner += [k] * n
            local += range(n)
    if not pts:
        return AxisStack(np.zeros((0, 3)), np.zeros((0, 3)), [], [], np.zeros(0, dtype=np.int64))
    if len(pts) == 1:
        return AxisStack(pts[0], dirs[0], owner, local, np.array(owner, dtype=np.int64))
    return AxisStack(np.vstack(pts), np.vstack(dirs), owner, local, np.array(owner, dtype=np.int64))


def axis_mates(
    part: Placed, targets: list[Placed], max_clearance: float, slack: float = 0.0, stack: AxisStack | None = None
) -> list[Mate]:
    """Axis mates (peg in hole, hole over peg, hole over hole) coaxial at the part's pose, within each
    pair's clearance (plus `slack`, m), target by target in order. `stack`: `stack_axes(targets)`, when
    the caller asks for several poses against the same targets."""
    out: list[Mate] = []
    fp, fd = part.world_axes
    s = stack if stack is not None else stack_axes(targets)
    if not len(fp) or not s.owner:
        return out
    gp, gd = s.points, s.directions
    dot = fd @ gd.T
    parallel = np.abs(dot) > _COS_ANGLE_TOL
    if not parallel.any():
        return out
    off = fp[:, None] - gp[None]
    along = np.einsum("ijk,jk->ij", off, gd)
    perp = off - along[..., None] * gd[None]
    dist = np.sqrt(np.add.reduce(perp * perp, axis=2))  # np.linalg.norm's own steps, without its checks
    ii, jj = np.nonzero(parallel & (dist < max_clearance + slack + 1e-6))
    if len(ii) > 1 and s.owner[0] != s.owner[-1]:  # target by target, then as found
        order = np.lexsort((jj, ii, s.owners[jj]))
        ii, jj = ii[order], jj[order]
    for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
        t, jl = targets[s.owner[j]], s.local[j]
        pair = _pair_table(part.geom, t.geom, max_clearance)[i][jl]
        if pair is None or float(dist[i, j]) > pair.clearance + slack + 1e-6:
            continue
        f, g = part.geom.axes[i], t.geom.axes[jl]
        if (
            pair.kind == "polygon"
            and not _spins_about(t, gp[j], gd[j])
            and not _sections_aligned(part, f, t, g, gd[j], pair)
        ):
            continue
        if not _overlap_along(f, g, float(along[i, j]), float(dot[i, j])):
            continue
        out.append(Mate(pair.kind, f.id, t.name, g.id, (gp[j], gd[j]), pair.clearance))
    return out


def _overlap_along(f: AxisFeature, g: AxisFeature, along: float, dot: float) -> bool:
    """Whether the features' extents along the mated axis overlap (a peg and a hole) or meet (two
    holes): f's extent [lo, hi] placed at `along` on g's axis, turned by the cosine `dot` (plain floats:
    the same arithmetic as the arrays, without their cost for two numbers)."""
    a0, a1 = along + f.lo * dot, along + f.hi * dot
    if a0 > a1:
        a0, a1 = a1, a0
    b0, b1 = (g.lo, g.hi) if g.lo <= g.hi else (g.hi, g.lo)
    if f.role == "hole" and g.role == "hole":
        return min(abs(a0 - b1), abs(a1 - b0)) <= AXIAL_TOL
    return min(a1, b1) - max(a0, b0) > AXIAL_TOL


def _spins_about(t: Placed, q: FloatArray, u: FloatArray) -> bool:
    """Whether the target's pose is free to spin about the line (q, u): it then turns with the part."""
    if t.spin_axis is None:
        return False
    q2, u2 = t.spin_axis
    d = q - q2
    return bool(abs(u @ u2) > np.cos(ANGLE_TOL) and np.linalg.norm(d - (d @ u2) * u2) < 1e-6)


def _sections_aligned(
    part: Placed,
    f: AxisFeature,
    t: Placed,
    g: AxisFeature,
    gd: FloatArray,
    pair: AxisPair,
    tol: float = SECTION_TOL,
) -> bool:
    assert f.x_dir is not None and g.x_dir is not None
    fx = part.matrix @ f.x_dir
    gx = t.matrix @ g.x_dir
    c = (fx[1] * gx[2] - fx[2] * gx[1], fx[2] * gx[0] - fx[0] * gx[2], fx[0] * gx[1] - fx[1] * gx[0])
    ang = float(np.arctan2(gd[0] * c[0] + gd[1] * c[1] + gd[2] * c[2], fx @ gx))
    for off in pair.offsets:
        r = (ang - off) % pair.step
        if min(r, pair.step - r) < tol:
            return True
    return False


def free_dofs(
    mates: list[Mate], coupled: set[str] | frozenset[str] = frozenset()
) -> tuple[tuple[str, ...], Line | None]:
    """The degrees of freedom the mates leave free and, for a free spin, its world line.

    `coupled` names target instances whose own spin is free about the mated line: a polygon mate with
    one of them turns that target with the part instead of fixing the part's spin."""
    lines = [(m, m.line) for m in mates if m.line is not None]
    if not lines:
        return ("in_plane_x", "in_plane_y", "in_plane_rotation"), None
    if any(m.kind == "polygon" and m.target not in coupled for m, _ in lines):
        return (), None
    q, u = lines[0][1]
    for _, (q2, _u2) in lines[1:]:
        d = q2 - q
        if np.linalg.norm(d - (d @ u) * u) > 1e-6:
            return (), None
    return ("spin",), (q, u)
