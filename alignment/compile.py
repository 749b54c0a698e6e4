"""Compiling the hypotheses of a part: every distinct way it can sit on its targets, computed once per
configuration of those targets and reused by every correction that meets the same configuration.

A part's hypotheses depend on where its targets are relative to each other, not on where the
assembly is in the world, nor on the observation. So they are computed in the frame of one target
(the *anchor*: the first target whose spin is not free, else the first), with the candidate generation
of `hypotheses` run on a canonical observation and no position gate, and stored per hypothesis in
its own frame:

- most hypotheses in the anchor's frame;
- the designed candidate in the first target's frame (as the reference composes it);
- a hypothesis on a feature off the spin line of a spinning target, in that target's frame, with the
  features that fix the turn: at correction time the target's group turns so that its feature faces the
  part's observed feature.

A free spin (a pin in a round hole) is stored at an arbitrary spin and turned to its observed value
when scored. A spinning target whose features all lie on its spin line (a round peg, a shaft with a
square middle) is keyed without its spin: turning it changes none of the hypotheses of the parts on it.
Everything else in the key is exact (to 1e-9), so a table is only reused for the same configuration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from cadloc.cad.model import Pose

from . import quat
from .frames import compose
from .hypotheses import Candidate, Hypothesis, distinct, evaluate, generate, round_about, turned, unique
from .mates import ANGLE_TOL, Mate, Placed, plane_mates, stack_axes
from .parts import PartGeometry
from .types import BoolArray, FloatArray, IntArray, Line, MateKind, floats

CONFIG_RESOLUTION = 1e-9  # m and quaternion units: target configurations this close share a table
CANONICAL_POSITION = np.array([0.3141, 0.2718, 0.1618])  # m, anchor frame: a generic observed position
PART = "#part"  # the part's name inside a table; targets are "#0", "#1", ... in the order of `onto`

ANCHOR_FRAME = -1


def target_name(k: int) -> str:
    return f"#{k}"


def target_index(name: str) -> int:
    return int(name[1:])


@dataclass(frozen=True)
class TableMate:
    """A mate in its hypothesis's frame; the target by its index in the part's targets."""

    kind: MateKind
    feature: str
    target: int
    target_feature: str
    line: Line | None
    clearance: float
    overlap: float
    normal: FloatArray | None

    def to_world(
        self, matrix: FloatArray, position: FloatArray, onto: Sequence[str], perms: Sequence[Mapping[str, str]]
    ) -> Mate:
        """The mate in the world, given its hypothesis frame's world pose (rotation matrix, position);
        `perms` maps each target's feature ids from the twin the table was compiled on to the twin placed."""
        line = None
        if self.line is not None:
            line = (floats(matrix @ self.line[0] + position), floats(matrix @ self.line[1]))
        normal = None if self.normal is None else floats(matrix @ self.normal)
        return Mate(
            self.kind,
            self.feature,
            onto[self.target],
            perms[self.target].get(self.target_feature, self.target_feature),
            line,
            self.clearance,
            self.overlap,
            normal,
        )


def mates_to_world(
    mates: Sequence[TableMate],
    matrix: FloatArray,
    position: FloatArray,
    onto: Sequence[str],
    perms: Sequence[Mapping[str, str]],
) -> list[Mate]:
    """`TableMate.to_world` of each mate, their vectors turned in one stacked product (numpy's matmul of
    a matrix and a stack of vectors gives each vector the bits of `matrix @ vector`)."""
    vecs: list[FloatArray] = []
    for m in mates:
        if m.line is not None:
            vecs += m.line
        if m.normal is not None:
            vecs.append(m.normal)
    if len(vecs) < 2:
        return [m.to_world(matrix, position, onto, perms) for m in mates]
    w = np.matmul(matrix, floats(np.array(vecs))[..., None])[..., 0]
    out: list[Mate] = []
    at = 0
    for m in mates:
        line = None
        if m.line is not None:
            line = (floats(w[at] + position), w[at + 1])
            at += 2
        normal = None
        if m.normal is not None:
            normal = w[at]
            at += 1
        target = perms[m.target].get(m.target_feature, m.target_feature)
        out.append(Mate(m.kind, m.feature, onto[m.target], target, line, m.clearance, m.overlap, normal))
    return out


@dataclass(frozen=True)
class Origin:
    """Where a candidate came from, as the reference orders its candidates: the part feature (index,
    point and axis, part frame), the target (index) and its feature, and the line it was put on (the
    hypothesis's frame)."""

    feature: int
    point: FloatArray
    direction: FloatArray
    target: int
    target_feature: str
    line: Line


@dataclass(frozen=True)
class Member:
    """One candidate merged into a hypothesis whose free spin changes its mates (a plate hanging on one
    peg): its raw pose in the hypothesis's frame, whether its spin is the observation's, and the
    origins of the raw repeats it stands for (the first one generated orders it; none for the designed
    pose, which the reference tests first). Such a hypothesis is
    snapped again from its members at each correction (`placement.resolve`)."""

    quat: FloatArray
    pos: FloatArray
    from_obs: bool
    source: str
    origins: tuple[Origin, ...]
    mates: tuple[TableMate, ...]  # its axis mates, snapped (hypothesis frame)
    close: frozenset[tuple[int, int, str]]  # (part feature, target, target feature) pairs near coaxial
    spin_free: bool  # no turn about its line can bring another feature onto another axis


@dataclass(frozen=True)
class TurnSpec:
    """A hypothesis that turns its spinning target `target` (an index): the part feature's point
    (part frame) is to face the target feature's point (target frame) about the target's spin line."""

    target: int
    part_point: FloatArray
    target_point: FloatArray


def _inverse(r: Rotation, p: FloatArray) -> tuple[Rotation, FloatArray]:
    inv = r.inv()
    return inv, floats(-inv.apply(p))


def _table_mate(m: Mate, r: Rotation, p: FloatArray) -> TableMate:
    """A compile-frame mate mapped by (r, p) into its hypothesis's frame."""
    line = None
    if m.line is not None:
        line = (floats(r.apply(m.line[0]) + p), floats(r.apply(m.line[1])))
    normal = None if m.normal is None else floats(r.apply(m.normal))
    return TableMate(m.kind, m.feature, target_index(m.target), m.target_feature, line, m.clearance, m.overlap, normal)


def turned_view(view: Sequence[Placed], groups: Mapping[str, list[str]], turn: tuple[str, float]) -> list[Placed]:
    """The targets with the turned target's whole spin group turned by the angle."""
    name, angle = turn
    members = set(groups.get(name, [name]))
    return [turned(t, angle) if t.name in members else t for t in view]


class PartTable:
    """The distinct hypotheses of one part on one configuration of its targets.

    Per hypothesis h: `frame[h]` (ANCHOR_FRAME, or the index of the target whose own frame it is in),
    `quat[h]` (x, y, z, w) and `pos[h]` (m) in that frame, its free spin line `lines[h]` in that frame
    (or None), whether that spin is to be taken from the observation (`from_obs`), its free degrees of
    freedom, its axis mates, and the turn of a spinning target it needs (`turn`). Plane mates are
    computed when first needed (`plane_mates`) and kept."""

    def __init__(
        self,
        geom: PartGeometry,
        view: list[Placed],
        groups: dict[str, list[str]],
        hyps: list[Hypothesis],
        max_clearance: float,
    ) -> None:
        self.geom = geom
        self.view = view
        self.groups = groups
        n = len(hyps)
        self.n = n
        self.frame = np.full(n, ANCHOR_FRAME, dtype=np.int64)
        self.quat = np.zeros((n, 4))
        self.pos = np.zeros((n, 3))
        self.lines: list[Line | None] = []
        self.from_obs = np.zeros(n, dtype=bool)
        self.free: list[tuple[str, ...]] = []
        self.source: list[str] = []  # how each was generated ("designed": the designed pose)
        self.axis: list[list[TableMate]] = []
        self.turn: list[TurnSpec | None] = []
        self.twins: list[list[tuple[FloatArray, FloatArray]]] = []  # (quat, position) in the hypothesis frame
        self.members: list[list[Member] | None] = []  # for a free spin that is not about an axis of revolution
        self._compile_pose: list[tuple[Rotation, FloatArray]] = []
        self._compile_turn: list[tuple[str, float] | None] = []
        self._to_frame: list[tuple[Rotation, FloatArray]] = []
        self._planes: list[list[TableMate] | None] = [None] * n
        self.memo: dict[tuple[object, ...], bool] = {}  # feasibility facts that hold for this configuration
        self.orders: dict[tuple[object, ...], tuple[float, ...]] = {}  # where members are generated
        self._tree: cKDTree | None = None
        for i, h in enumerate(hyps):
            k, frame = ANCHOR_FRAME, (Rotation.identity(), np.zeros(3))
            spec = None
            if h.turn is not None:
                k = target_index(h.turn[0])
                t = turned(view[k], h.turn[1])
                frame = (t.rotation, t.position)
                spec = _turn_spec(geom, view[k], k, h)
            elif h.source == "designed":
                k = 0
                frame = (view[0].rotation, view[0].position)
            to_frame = _inverse(*frame)
            ri, pi = to_frame
            self.frame[i] = k
            self.quat[i] = (ri * h.rotation).as_quat()
            self.pos[i] = ri.apply(h.position) + pi
            line = None
            if h.spin_line is not None:
                line = (floats(ri.apply(h.spin_line[0]) + pi), floats(ri.apply(h.spin_line[1])))
            self.lines.append(line)
            self.from_obs[i] = h.spin_line is not None and h.candidate is not None and h.candidate.observed
            self.free.append(h.free)
            self.source.append(h.source)
            self.axis.append([_table_mate(m, ri, pi) for m in h.mates])
            self.turn.append(spec)
            qi = floats(ri.as_quat())
            self.twins.append([(quat.mul(qi, q), floats(ri.apply(p) + pi)) for q, p in h.twins])
            members = None
            if h.spin_line is not None and not round_about(geom, h.rotation, h.position, h.spin_line):
                members = [
                    _member(m, ri, pi, geom, turned_view(view, groups, m.turn) if m.turn else view, max_clearance)
                    for m in h.members
                    if m.candidate is not None
                ]
            self.members.append(members)
            self._compile_pose.append((h.rotation, h.position))
            self._compile_turn.append(h.turn)
            self._to_frame.append(to_frame)

    def near(self, point: FloatArray, radius: float) -> IntArray:
        """The hypotheses whose position may lie within `radius` (m) of `point` (anchor frame) once placed:
        a free spin moves a position about its line, so its reach is added; hypotheses in a target's own
        frame are always included. Sorted, as the table is."""
        if self._tree is None and self._always is None:
            anchored = np.nonzero(self.frame == ANCHOR_FRAME)[0]
            self._anchored = anchored
            self.has_members = np.array([m is not None for m in self.members], dtype=bool)
            self._tree = cKDTree(self.pos[anchored]) if len(anchored) else None
            reach = [
                2 * float(np.linalg.norm((p - ln[0]) - ((p - ln[0]) @ ln[1]) * ln[1]))
                for p, ln in zip(self.pos, self.lines, strict=True)
                if ln is not None
            ]
            self._reach = max(reach, default=0.0)
            # snapped again at each correction, or placed by a target's own frame: always included
            self._always = np.nonzero((self.frame != ANCHOR_FRAME) | self.has_members)[0].astype(np.int64)
        assert self._always is not None
        if self._tree is None:
            return self._always
        found = self._anchored[np.asarray(self._tree.query_ball_point(point, radius + self._reach), dtype=np.int64)]
        if not len(self._always):
            return np.sort(found).astype(np.int64)
        return np.unique(np.concatenate([found, self._always])).astype(np.int64)

    _reach = 0.0
    has_members: BoolArray = np.zeros(0, dtype=bool)
    _always: IntArray | None = None
    _anchored: IntArray = np.zeros(0, dtype=np.int64)

    def member_arrays(self, i: int) -> tuple[FloatArray, FloatArray, IntArray, FloatArray, FloatArray]:
        """Hypothesis i's members stacked (its frame): quaternions (k, 4), positions (k, 3), which take
        their spin from the observation (indices), and those ones' lines (points, directions (j, 3))."""
        found = self._members.get(i)
        if found is None:
            ms = self.members[i]
            assert ms is not None
            spun = [n for n, m in enumerate(ms) if m.from_obs and m.origins]
            found = (
                floats(np.array([m.quat for m in ms])).reshape(-1, 4),
                floats(np.array([m.pos for m in ms])).reshape(-1, 3),
                np.array(spun, dtype=np.int64),
                floats(np.array([ms[n].origins[0].line[0] for n in spun])).reshape(-1, 3),
                floats(np.array([ms[n].origins[0].line[1] for n in spun])).reshape(-1, 3),
            )
            self._members[i] = found
        return found

    @cached_property
    def _members(self) -> dict[int, tuple[FloatArray, FloatArray, IntArray, FloatArray, FloatArray]]:
        return {}

    def member_facts(self, i: int) -> list[tuple[bool, int, bool]]:
        """Of each member of hypothesis i: whether its spin is free (`Member.spin_free`), how many axis
        mates it has, and whether one of them is a polygon fit."""
        found = self._facts.get(i)
        if found is None:
            ms = self.members[i]
            assert ms is not None
            found = [(m.spin_free, len(m.mates), any(t.kind == "polygon" for t in m.mates)) for m in ms]
            self._facts[i] = found
        return found

    @cached_property
    def _facts(self) -> dict[int, list[tuple[bool, int, bool]]]:
        return {}

    @cached_property
    def orders_by_perms(self) -> dict[object, dict[tuple[int, int], tuple[float, ...]]]:
        """Where each member (i, n) is generated (`placement.generation_order`), by the perms' key."""
        return {}

    @property
    def has_line(self) -> BoolArray:
        """(n,): which hypotheses have a free spin line (`lines`)."""
        return self._line_arrays[0]

    @property
    def line_points(self) -> FloatArray:
        """(n, 3): the spin lines' points in each hypothesis's frame (zero where there is none)."""
        return self._line_arrays[1]

    @property
    def line_directions(self) -> FloatArray:
        """(n, 3): the spin lines' directions in each hypothesis's frame (zero where there is none)."""
        return self._line_arrays[2]

    @cached_property
    def _line_arrays(self) -> tuple[BoolArray, FloatArray, FloatArray]:
        has = np.array([ln is not None for ln in self.lines], dtype=bool)
        pts, dirs = np.zeros((self.n, 3)), np.zeros((self.n, 3))
        for h, ln in enumerate(self.lines):
            if ln is not None:
                pts[h], dirs[h] = ln
        return has, pts, dirs

    def plane_mates(self, i: int) -> list[TableMate]:
        """The plane contacts and flush pairs of hypothesis i, in its frame."""
        found = self._planes[i]
        if found is None:
            r, p = self._compile_pose[i]
            turn = self._compile_turn[i]
            view = turned_view(self.view, self.groups, turn) if turn is not None else self.view
            ri, pi = self._to_frame[i]
            found = [_table_mate(m, ri, pi) for m in plane_mates(Placed(PART, self.geom, r, p), view, least=True)]
            self._planes[i] = found
        return found


def _member(
    h: Hypothesis, ri: Rotation, pi: FloatArray, geom: PartGeometry, view: list[Placed], max_clearance: float
) -> Member:
    c = h.candidate
    assert c is not None
    return Member(
        floats((ri * c.rotation).as_quat()),
        floats(ri.apply(c.position) + pi),
        c.observed,
        c.source,
        tuple(_origin(x, ri, pi, geom) for x in (c, *c.twins) if x.pair is not None and x.line is not None),
        tuple(_table_mate(m, ri, pi) for m in h.mates),
        frozenset(close_pairs(Placed(PART, geom, c.rotation, c.position), view, max_clearance)),
        _spin_free(Placed(PART, geom, c.rotation, c.position), view, h.spin_line, max_clearance),
    )


def _spin_free(part: Placed, targets: Sequence[Placed], line: Line | None, max_clearance: float) -> bool:
    """Whether turning the part about its free line keeps every pair of its axes and the targets' as
    far from coaxial as it is now: an axis off the line keeps its angle to the line and its distance from
    it, so it can only come onto a target axis of the same angle and distance."""
    if line is None:
        return True
    q, u = line
    fp, fd = part.world_axes

    def shape(p: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        cos = np.abs(d @ u)
        off = p - q
        rho = np.linalg.norm(off - np.outer(off @ u, u), axis=1)  # distance of the axis point from the line
        return cos, rho

    if not len(fp):
        return True
    cf, rf = shape(fp, fd)
    on_line = (cf > np.cos(ANGLE_TOL)) & (rf < 1e-6)
    for t in targets:
        gp, gd = t.world_axes
        if not len(gp):
            continue
        cg, rg = shape(gp, gd)
        near = np.abs(cf[:, None] - cg[None]) < 1e-3
        if not (cf[:, None] > np.cos(ANGLE_TOL)).all() or not (cg > np.cos(ANGLE_TOL)).all():
            near &= True  # tilted axes: any distance may meet as the part turns
        else:
            near &= np.abs(rf[:, None] - rg[None]) <= max_clearance + 1e-6
        near &= ~on_line[:, None]
        if near.any():
            return False
    return True


AxesStack = tuple[FloatArray, FloatArray, list[tuple[int, str]]]


def target_axes(targets: Sequence[Placed]) -> AxesStack:
    """Every target's axis features in the world, stacked: points (n, 3), directions (n, 3), and each
    one's (target index, feature id)."""
    gp, gd, ids = [], [], []
    for k, t in enumerate(targets):
        if not t.geom.axes:
            continue
        p, d = t.world_axes
        gp.append(p)
        gd.append(d)
        ids += [(k, a.id) for a in t.geom.axes]
    if not ids:
        return np.zeros((0, 3)), np.zeros((0, 3)), []
    return floats(np.vstack(gp)), floats(np.vstack(gd)), ids


def close_pairs(
    part: Placed, targets: Sequence[Placed], max_clearance: float, stack: AxesStack | None = None
) -> set[tuple[int, int, str]]:
    """The (part feature, target index, target feature id) pairs whose axes are parallel and within the
    clearance at the part's pose: the pairs `mates.axis_mates` looks at. `stack`: `target_axes(targets)`,
    if already known."""
    gp, gd, ids = stack if stack is not None else target_axes(targets)
    fp, fd = part.world_axes
    if not len(fp) or not ids:
        return set()
    off = fp[:, None] - gp[None]
    along = np.einsum("ijk,jk->ij", off, gd)
    dist = np.linalg.norm(off - along[..., None] * gd[None], axis=2)
    close = (np.abs(fd @ gd.T) > np.cos(ANGLE_TOL)) & (dist < max_clearance + 1e-6)
    return {(int(i), *ids[j]) for i, j in zip(*np.nonzero(close), strict=True)}


def _origin(c: Candidate, ri: Rotation, pi: FloatArray, geom: PartGeometry) -> Origin:
    assert c.pair is not None and c.line is not None
    fi = next(k for k, a in enumerate(geom.axes) if a.id == c.pair[0])
    f = geom.axes[fi]
    target = target_index(c.source.split("->", 1)[1].split(":", 1)[0])
    line = (floats(ri.apply(c.line[0]) + pi), floats(ri.apply(c.line[1])))
    return Origin(fi, floats(f.point), floats(f.direction), target, c.pair[1], line)


def _turn_spec(geom: PartGeometry, target: Placed, k: int, h: Hypothesis) -> TurnSpec:
    assert h.pair is not None
    f = next(a for a in geom.axes if a.id == h.pair[0])
    g = next(a for a in target.geom.axes if a.id == h.pair[1])
    return TurnSpec(k, floats(f.point), floats(g.point))


def compile_table(
    geom: PartGeometry,
    view: list[Placed],
    groups: dict[str, list[str]],
    designed: Pose | None,
    max_clearance: float,
    observed: tuple[Rotation, FloatArray] | None = None,
) -> PartTable:
    """The table of the part on the targets `view` (anchor frame, named "#0", "#1", ...).

    Runs the reference's generation on a canonical observation (or on `observed`, in the anchor frame,
    for a configuration whose hypotheses depend on it) with no position gate; `designed` is the
    designed pose in the first target's frame, tested as a hypothesis too — unless that target spins
    freely: its frame's turn about its axis is then only its observed spin, and the designed pose
    composed with it would stand off the design by that spin's error (a plate on a shaft would be
    turned off its pegs)."""
    r_obs, p_obs = observed if observed is not None else (Rotation.identity(), CANONICAL_POSITION)
    cands = generate(geom, r_obs, floats(p_obs), view, max_clearance, np.inf)
    if designed is not None and view[0].spin_axis is None:  # not on a freely spinning target (below)
        t0 = view[0]
        d = compose(Pose(t0.position, t0.rotation.as_quat()), designed)
        cands.insert(0, Candidate(d.rotation, d.position, "designed"))
    cands = distinct(geom, cands)
    hyps = []
    stack = stack_axes(view)
    for c in cands:
        if c.turn is None:
            hyps.append(evaluate(geom, PART, c, view, max_clearance, planes=False, stack=stack))
        else:
            hyps.append(evaluate(geom, PART, c, turned_view(view, groups, c.turn), max_clearance, planes=False))
    hyps = unique(geom, hyps)
    hyps = [h for h in hyps if any(m.line is not None for m in h.mates)]
    return PartTable(geom, view, groups, hyps, max_clearance)


# -------------------------------------------------------------------------------- configurations


@dataclass(frozen=True)
class Configuration:
    """Where a part's targets are, as far as its hypotheses care: the anchor's world pose, the targets
    in the anchor's frame (`view`), their spin groups, the feature-id maps from the twin of each target
    in the view to the twin placed (`perms`), and the key of its table (None: the hypotheses depend on
    the observation, so the table is compiled for it and not kept)."""

    anchor: int
    rotation: Rotation
    position: FloatArray
    groups: dict[str, list[str]]
    perms: list[dict[str, str]]
    key: tuple[object, ...] | None
    perm_key: tuple[object, ...] | None
    """The twins `perms` stand for (None when the table is not kept)."""
    exact: list[bool]
    """Target k's mesh stands exactly as in the view, or as a symmetric twin of it, or turned about an axis
    it is round about: a collision with it is the same in every correction of this configuration."""
    canon: list[Placed]
    """The targets (world), each replaced by its canonical twin where the key uses one."""
    inverse: tuple[Rotation, FloatArray]
    """The anchor's world pose inverted (rotation, position): world to anchor frame."""

    @cached_property
    def view(self) -> list[Placed]:
        """The targets in the anchor's frame, named "#0", "#1", ... (built only to compile a table)."""
        fr, fp = self.inverse
        view: list[Placed] = []
        for k, t in enumerate(self.canon):
            line = None
            if t.spin_axis is not None:
                line = (floats(fr.apply(t.spin_axis[0]) + fp), floats(fr.apply(t.spin_axis[1])))
            view.append(Placed(target_name(k), t.geom, fr * t.rotation, floats(fr.apply(t.position) + fp), line))
        return view


def _on_line(points: FloatArray, dirs: FloatArray, line: Line) -> bool:
    q, u = line
    if not len(points):
        return True
    d = points - q
    off = np.linalg.norm(d - np.outer(d @ u, u), axis=1)
    return bool((np.abs(dirs @ u) > np.cos(ANGLE_TOL)).all() and (off < 1e-6).all())


def _spin_invariant(t: Placed, directions: FloatArray) -> bool:
    """Whether turning the spinning target t about its line changes no hypothesis of a part on it: its
    axis features lie on the line, and none of its planes off the line's direction faces along a mate
    axis (`directions`, world) where it could stop a part."""
    assert t.spin_axis is not None
    pts, dirs = t.world_axes
    if not _on_line(pts, dirs, t.spin_axis):
        return False
    u = t.spin_axis[1]
    n = t.world_normals
    off = n[np.abs(n @ u) < np.cos(ANGLE_TOL)]
    return not (len(off) and len(directions) and (np.abs(off @ directions.T) > np.cos(1e-3)).any())


def _canonical(t: Placed, reference: Rotation, despin: bool, base: Placed) -> tuple[Placed, dict[str, str]]:
    """The symmetric twin of the target nearest the `reference` orientation (spin removed first when
    `despin`), and the map of feature ids from that twin to the placed one."""
    g = t.geom
    usable, qs = g.mapped_symmetries
    c = g.sym_center
    q = quat.mul(t.quat, qs)  # (k, 4): every twin
    p = t.position + t.matrix @ c - quat.rotate(q, c)
    if despin:
        assert t.spin_axis is not None
        line_q, u = t.spin_axis
        qb = quat.conj(base.quat)
        tau = quat.twist(quat.mul(qb, q), quat.rotate(qb, u))
        s = quat.about(u, -tau)
        q = quat.mul(s, q)
        p = line_q + quat.rotate(s, p - line_q)
    a = quat.angle(quat.mul(quat.conj(floats(reference.as_quat())), q))
    k = int(np.flatnonzero(a <= a.min() + 1e-9)[0])
    twin = Placed(t.name, g, Rotation.from_quat(q[k]), floats(p[k]), t.spin_axis)
    return twin, dict(g.symmetry_maps[usable[k]] or {})


def _rounded(x: FloatArray) -> list[int]:
    rounded: list[int] = np.round(floats(x) / CONFIG_RESOLUTION).astype(np.int64).tolist()
    return rounded


def configure(
    part_id: str,
    designed: Pose | None,
    targets: Sequence[Placed],
    groups: Mapping[str, list[str]],
    base: Placed,
    max_clearance: float,
    memo: dict[tuple[object, ...], Configuration] | None = None,
) -> Configuration:
    """The configuration of a part (id `part_id`) on its placed `targets` (world), in the order of its
    sequence entry. With several targets, each target that no hypothesis is expressed in is replaced by
    a canonical twin (and a canonical spin, when its spin changes nothing for the part), so that the
    same physical configuration always gives the same key. `memo`: configurations already made, by the
    exact bits of everything they are made of (one dict per plan: its geometries are told apart by
    identity); targets that stand where they stood before give the same configuration."""
    exact: tuple[object, ...] | None = None
    if memo is not None:
        exact = (
            part_id,
            max_clearance,
            None if designed is None else (floats(designed.position).tobytes(), floats(designed.orientation).tobytes()),
            base.quat.tobytes(),
            *(
                (
                    t.name,
                    id(t.geom),
                    t.quat.tobytes(),
                    floats(t.position).tobytes(),
                    None if t.spin_axis is None else (t.spin_axis[0].tobytes(), t.spin_axis[1].tobytes()),
                    tuple(groups.get(t.name, ())),
                )
                for t in targets
            ),
        )
        found = memo.get(exact)
        if found is not None:
            return found
    spinning = [t.spin_axis is not None for t in targets]
    dirs = [t.world_axes[1] for t in targets]
    directions = floats(np.vstack(dirs)) if dirs else np.zeros((0, 3))
    invariant = [s and _spin_invariant(t, directions) for t, s in zip(targets, spinning, strict=True)]
    multi = len(targets) > 1
    dynamic = multi and any(t.spin_axis is not None and not _on_line(*t.world_axes, t.spin_axis) for t in targets)
    anchor = next((i for i, s in enumerate(spinning) if not s), 0)
    canon = list(targets)
    perms: list[dict[str, str]] = [{} for _ in targets]
    if multi and not dynamic:
        order = [anchor] + [k for k in range(len(targets)) if k != anchor]
        reference = base.rotation
        for k in order:
            t = targets[k]
            if (k == 0 and designed is not None) or (spinning[k] and not invariant[k]):
                continue
            canon[k], perms[k] = _canonical(t, reference, invariant[k], base)
            if k == anchor:
                reference = canon[k].rotation
    fr, fp = _inverse(canon[anchor].rotation, canon[anchor].position)
    key: list[object] = [part_id, max_clearance]
    if designed is not None:
        key += ["designed", *_rounded(designed.position), *_rounded(_positive(designed.orientation))]
    names = {t.name: target_name(k) for k, t in enumerate(targets)}
    for k, t in enumerate(canon):
        if k == anchor:  # fr * its rotation is the identity, with a vector part exactly zero, and p exactly 0
            key += [t.geom.id, *_ANCHOR_KEY]
        else:
            key += [
                t.geom.id,
                *_rounded(_positive(floats((fr * t.rotation).as_quat()))),
                *_rounded(fr.apply(t.position) + fp),
            ]
        if t.spin_axis is None:
            key.append("-")
        else:
            key += [*_rounded(fr.apply(t.spin_axis[0]) + fp), *_rounded(fr.apply(t.spin_axis[1]))]
    local_groups: dict[str, list[str]] = {}
    for t in targets:
        members = [names[m] for m in groups.get(t.name, [t.name]) if m in names]
        local_groups[names[t.name]] = members
        key.append(tuple(members))
    config = Configuration(
        anchor,
        canon[anchor].rotation,
        canon[anchor].position,
        local_groups,
        perms,
        None if dynamic else tuple(key),
        None if dynamic else tuple(tuple(sorted(p.items())) for p in perms),
        [not (multi and inv) or t.geom.sym_axis is not None for t, inv in zip(targets, invariant, strict=True)],
        canon,
        (fr, fp),
    )
    if memo is not None and exact is not None:
        if len(memo) >= 4096:  # a spinning target's every spin makes another: keep a few thousand
            memo.clear()
        memo[exact] = config
    return config


_ANCHOR_KEY = (0, 0, 0, round(1 / CONFIG_RESOLUTION), 0, 0, 0)


def _positive(q: FloatArray) -> FloatArray:
    return floats(-q if q[3] < 0 else q)
