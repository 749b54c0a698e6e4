"""Candidate poses of a part on its targets: every discrete way its features can mate.

A candidate starts from an axis pair (a peg or hole of the part with a compatible hole or peg of a
target) and a direction sign, which fix the tilt; a pair of planes perpendicular to that axis (contact
or flush) fixes the position along it; the rotation about it comes from a polygonal section (one branch
per symmetric position), from a second axis pair at the same distance, or, if nothing fixes it, from the
observation (a free spin). Candidates far outside the position noise are not generated.
World frame, metres, radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from . import quat
from .frames import angle_between, rotation_between, spin
from .mates import (
    ANGLE_TOL,
    AxisPair,
    AxisStack,
    Mate,
    Placed,
    axis_mates,
    axis_pair,
    free_dofs,
    plane_mates,
    stack_axes,
)
from .options import DISTINCT_ANGLE, DISTINCT_POSITION, SAME_ANGLE, SAME_POSITION
from .parts import AxisFeature, PartGeometry
from .types import FloatArray, Line, floats

COS_PAR = float(np.cos(1e-3))
PLANE_ONLY_FREE = ("in_plane_x", "in_plane_y", "in_plane_rotation")
SUPPORT_FACE_COS = float(np.cos(np.deg2rad(60)))  # a plane-only fallback rests on faces this close to level


@dataclass(frozen=True)
class Candidate:
    """A hypothesised world pose (rotation, position), how it was generated, and, when it sits on a
    feature of a target whose spin is free, the angle `turn` = (target, rad) that target is turned by.
    `pair`: the part and target features (ids) it was generated from."""

    rotation: Rotation
    position: FloatArray
    source: str
    turn: tuple[str, float] | None = None
    pair: tuple[str, str] | None = None
    twins: tuple[Candidate, ...] = ()  # repeats of this pose reached from other feature pairs
    line: Line | None = None  # the target feature's axis it was generated on (world point, direction)
    observed: bool = False  # its turn about that axis is the observation's (nothing else fixed it)


@dataclass
class Hypothesis:
    """One distinct placement of a part: world pose, mates, free degrees of freedom and free spin line,
    the turn of a spinning target it sits on, and what scoring and the feasibility test found."""

    rotation: Rotation
    position: FloatArray
    mates: list[Mate]
    free: tuple[str, ...]
    spin_line: Line | None
    turn: tuple[str, float] | None = None  # a spinning target turned by this angle (rad) for it
    log_likelihood: float = -np.inf
    feasible: bool | None = None
    why: str = ""
    spin_pushed: bool = False  # the free spin was turned off its observed value to clear a collision
    why_part: str = ""  # the part the last collision test hit
    source: str = ""  # how its candidate was generated ("designed" for the designed pose)
    pair: tuple[str, str] | None = None  # the part and target features its candidate came from
    index: int = -1  # its place in its part's compiled table, when it comes from one
    candidate: Candidate | None = None  # what it was snapped from
    members: list[Hypothesis] = field(default_factory=list)  # all merged into it, in order, by `unique`
    twins: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)
    """The world poses (quaternion, position) of the other candidates merged into this one (equal under
    the part's symmetry): the reported pose is the twin nearest the observation among all of them."""


def _perp(v: FloatArray, u: FloatArray) -> FloatArray:
    return floats(v - np.outer(v @ u, u) if v.ndim == 2 else v - (v @ u) * u)


def turned(t: Placed, angle: float) -> Placed:
    """The target turned about its free spin line by `angle` (rad)."""
    assert t.spin_axis is not None
    q, u = t.spin_axis
    r, p = spin(t.rotation, t.position, q, u, angle)
    return Placed(t.name, t.geom, r[0], p[0], t.spin_axis)


_TargetAxis = tuple[Placed, AxisFeature, FloatArray, FloatArray]


def _axes_of(targets: Sequence[Placed]) -> list[_TargetAxis]:
    return [(t, g, floats(t.rotation.apply(g.direction)), t.to_world(g.point)) for t in targets for g in t.geom.axes]


def _planes_of(targets: Sequence[Placed]) -> tuple[FloatArray, FloatArray]:
    ts = [t for t in targets if len(t.geom.normals)]
    if not ts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return floats(np.vstack([t.world_normals for t in ts])), floats(np.vstack([t.to_world(t.geom.points) for t in ts]))


def generate(
    geom: PartGeometry,
    r_obs: Rotation,
    p_obs: FloatArray,
    targets: list[Placed],
    max_clearance: float,
    position_gate: float,
) -> list[Candidate]:
    """Candidates for a part (PartGeometry `geom`) observed at (r_obs, p_obs) on `targets`.

    `position_gate` (m): candidates whose origin is further than this from the observation along the
    mated axis, or in all, are skipped (a bound many noise standard deviations wide). A target whose
    spin is free is turned, for the pairs with its features off that spin line, so that the feature
    faces the part's observed feature (the part's observation then fixes the target's spin)."""
    if not geom.axes:
        return []
    base_axes = _axes_of(targets)
    base_planes = _planes_of(targets)
    out: list[Candidate] = []
    for f in geom.axes:
        xf_obs = r_obs.apply(f.point) + p_obs
        for t0, g, gd0, gp0 in base_axes:
            pair = axis_pair(f, g, max_clearance)
            if pair is None:
                continue
            t, gd, gp = t0, gd0, gp0
            view, t_axes, planes, turn = targets, base_axes, base_planes, None
            if t.spin_axis is not None and not _on_line(gp, gd, t.spin_axis):
                q, u = t.spin_axis
                a, b = _perp(gp - q, u), _perp(xf_obs - q, u)
                if np.linalg.norm(a) > 1e-6 and np.linalg.norm(b) > 1e-6:
                    ang = float(np.arctan2(u @ quat.cross(a, b), a @ b))
                    tt = turned(t, ang)
                    view = [tt if x is t else x for x in targets]
                    t_axes, planes, turn = _axes_of(view), _planes_of(view), (t.name, ang)
                    t = tt
                    gd, gp = floats(t.rotation.apply(g.direction)), t.to_world(g.point)
            for sign in (1.0, -1.0):
                dw = sign * gd
                r1 = rotation_between(r_obs.apply(f.direction), dw) * r_obs
                xf = floats(r1.apply(f.point))
                positions = _axial_positions(geom, r1, xf, gp, dw, planes[0], planes[1], p_obs, position_gate)
                fixed = _fixed_turns(geom, f, g, t, pair, r1, gp, dw, t_axes, max_clearance) if positions else []
                observed, thetas = not fixed, fixed or [0.0]
                for p in positions:
                    for theta in thetas:
                        r, pos = spin(r1, p, gp, dw, theta)
                        if np.linalg.norm(p_obs - pos[0]) <= position_gate:
                            source = f"{f.id}->{t.name}:{g.id}"
                            out.append(Candidate(r[0], pos[0], source, turn, (f.id, g.id), (), (gp, dw), observed))
    return out


def _axial_positions(
    geom: PartGeometry,
    r1: Rotation,
    xf: FloatArray,
    gp: FloatArray,
    dw: FloatArray,
    tn: FloatArray,
    tx: FloatArray,
    p_obs: FloatArray,
    gate: float,
) -> list[FloatArray]:
    """Part positions putting feature point xf on the target line (gp, dw) with a part plane
    perpendicular to the axis coincident with a target plane."""
    if not len(geom.normals) or not len(tn):
        return []
    n = floats(r1.apply(geom.normals))
    xa = floats(r1.apply(geom.points))
    pa = np.abs(n @ dw) > COS_PAR
    pb = np.abs(tn @ dw) > COS_PAR
    if not pa.any() or not pb.any():
        return []
    m, xb = tn[pb], tx[pb]  # (J, 3)
    # s such that m . (xa - xf + gp + s dw) = m . xb, for every (a, b)
    num = np.einsum("jk,jk->j", m, xb)[None] - (xa[pa] - xf + gp) @ m.T
    s = num / (m @ dw)[None]
    s = np.unique(np.round(s.ravel(), 9))
    along = (p_obs - (gp - xf)) @ dw
    s = s[np.abs(s - along) <= gate]
    return [floats(gp + si * dw - xf) for si in s]


def _fixed_turns(
    geom: PartGeometry,
    f: AxisFeature,
    g: AxisFeature,
    t: Placed,
    pair: AxisPair,
    r1: Rotation,
    gp: FloatArray,
    dw: FloatArray,
    t_axes: list[_TargetAxis],
    max_clearance: float,
) -> list[float]:
    """Rotations about the mated axis that line the part up (0 = as observed): the polygon branches,
    and the turns that bring a second part axis onto a compatible target axis at the same distance;
    none if nothing fixes the turn."""
    thetas: list[float] = []
    coupled = t.spin_axis is not None and _on_line(gp, dw, t.spin_axis)
    if pair.kind == "polygon" and not coupled:
        fx = r1.apply(f.x_dir)
        gx = t.rotation.apply(g.x_dir)
        base = float(np.arctan2(dw @ quat.cross(fx, gx), fx @ gx))
        k = int(round(2 * np.pi / pair.step))
        for off in pair.offsets:
            thetas.extend(base - off + i * pair.step for i in range(k))
    others = [f2 for f2 in geom.axes if f2 is not f]
    if others and len(t_axes) > 1:
        fpts = floats(r1.apply(np.array([f2.point for f2 in others]) - f.point))
        fdir = floats(r1.apply(np.array([f2.direction for f2 in others])))
        vp = _perp(fpts, dw)
        lp = np.linalg.norm(vp, axis=1)
        ok_f = (np.abs(fdir @ dw) >= COS_PAR) & (lp >= 1e-4)
        tp = np.array([a[3] for a in t_axes]) - gp
        td = np.array([a[2] for a in t_axes])
        vt = _perp(tp, dw)
        lt = np.linalg.norm(vt, axis=1)
        ok_t = np.abs(td @ dw) >= COS_PAR
        ok_t &= ~np.array([a[1] is g and a[0] is t for a in t_axes])
        close = ok_f[:, None] & ok_t[None] & (np.abs(lp[:, None] - lt[None]) <= pair.clearance + max_clearance + 1e-6)
        for i, j in zip(*np.nonzero(close), strict=True):
            pair2 = axis_pair(others[i], t_axes[j][1], max_clearance)
            if pair2 is None or abs(lp[i] - lt[j]) > pair.clearance + pair2.clearance + 1e-6:
                continue
            thetas.append(float(np.arctan2(dw @ quat.cross(vp[i], vt[j]), vp[i] @ vt[j])))
    if not thetas:
        return []
    # one angle per 1e-7 rad, kept exact (a rounded angle would put the part off its mates by up to
    # 5e-8 rad, by an amount that depends on the observation it was generated from)
    th = (np.asarray(thetas) + np.pi) % (2 * np.pi) - np.pi
    _, first = np.unique(np.round(th, 7), return_index=True)
    return [float(x) for x in th[np.sort(first)][np.argsort(np.round(th[np.sort(first)], 7), kind="stable")]]


def _thetas(
    geom: PartGeometry,
    f: AxisFeature,
    g: AxisFeature,
    t: Placed,
    pair: AxisPair,
    r1: Rotation,
    gp: FloatArray,
    dw: FloatArray,
    t_axes: list[_TargetAxis],
    max_clearance: float,
) -> list[float]:
    """`_fixed_turns`, or the observed turn (0) if nothing fixes it."""
    return _fixed_turns(geom, f, g, t, pair, r1, gp, dw, t_axes, max_clearance) or [0.0]


def _on_line(q: FloatArray, u: FloatArray, line: Line) -> bool:
    q2, u2 = line
    d = q - q2
    return bool(abs(u @ u2) > np.cos(ANGLE_TOL) and np.linalg.norm(d - (d @ u2) * u2) < 1e-6)


# ------------------------------------------------------------------------------------------------
# From candidates to distinct hypotheses (the same steps for the compiled plan and the reference)


def distinct(geom: PartGeometry, cands: list[Candidate]) -> list[Candidate]:
    """Drop raw candidates that repeat an earlier one (the same pose reached from other feature pairs)."""
    out: list[Candidate] = []
    buckets: dict[tuple[int, ...], list[int]] = {}
    for c in cands:
        com = c.rotation.apply(geom.com) + c.position
        key = tuple(int(k) for k in np.floor(com / 1e-3))
        near = buckets.get(key, [])  # an exact repeat lands in the same cell; `unique` merges the rest
        i = next(
            (
                i
                for i in near
                if np.linalg.norm(out[i].position - c.position) < DISTINCT_POSITION
                and angle_between(out[i].rotation, c.rotation) < DISTINCT_ANGLE
            ),
            None,
        )
        if i is not None:  # kept as a twin: which repeat comes first depends on the observation
            out[i] = replace(out[i], twins=(*out[i].twins, c))
            continue
        buckets.setdefault(key, []).append(len(out))
        out.append(c)
    return out


def evaluate(
    geom: PartGeometry,
    inst: str,
    c: Candidate,
    targets: list[Placed],
    max_clearance: float,
    refine: bool = True,
    planes: bool = True,
    stack: AxisStack | None = None,
) -> Hypothesis:
    """The candidate snapped onto its axis mates, with its mates (plane mates only if `planes`: the
    feasibility test adds them otherwise) and free degrees of freedom. `stack`: the targets' axes
    (`mates.stack_axes(targets)`), when known."""
    part = Placed(inst, geom, c.rotation, c.position)
    if stack is None:
        stack = stack_axes(targets)
    mates = axis_mates(part, targets, max_clearance, stack=stack)
    twins = []
    if refine and mates:
        part = snap(part, mates)
        mates = axis_mates(part, targets, max_clearance, stack=stack)
        for t in c.twins:  # the repeats, snapped the same way
            tp = Placed(inst, geom, t.rotation, t.position)
            tm = axis_mates(tp, targets, max_clearance, stack=stack)
            tp = snap(tp, tm) if tm else tp
            twins.append((floats(tp.rotation.as_quat()), tp.position))
    if planes:
        mates = plane_mates(part, targets) + mates
    coupled = {t.name for t in targets if t.spin_axis is not None}
    free, line = free_dofs(mates, coupled)
    return Hypothesis(
        part.rotation,
        part.position,
        mates,
        free,
        line,
        c.turn,
        source=c.source,
        pair=c.pair,
        twins=twins,
        candidate=c,
    )


def snap(part: Placed, mates: list[Mate]) -> Placed:
    """Snap the part so its mated axes are exactly coaxial: a 2D Procrustes fit about the first mate's
    direction (rotation only with two or more distinct mated axes), keeping the plane contact."""
    assert mates[0].line is not None
    u = mates[0].line[1]
    ms = [m for m in mates if m.line is not None and abs(m.line[1] @ u) > np.cos(1e-3)]
    feats = {f.id: f for f in part.geom.axes}
    x = np.array([part.to_world(feats[m.feature].point) for m in ms])
    y = np.array([m.line[0] for m in ms if m.line is not None])
    x = x - np.outer(x @ u, u)
    y = y - np.outer(y @ u, u)
    cx, cy = x.mean(0), y.mean(0)
    theta = 0.0
    if np.linalg.norm(x - cx, axis=1).max() > 1e-4:
        a, b = x - cx, y - cy
        theta = float(
            np.arctan2(np.einsum("ij,ij->", quat.cross(a, b), np.tile(u, (len(a), 1))), np.einsum("ij,ij->", a, b))
        )
    r, p = spin(part.rotation, part.position, cx, u, theta)
    return Placed(part.name, part.geom, r[0], floats(p[0] + (cy - cx)))


def same(geom: PartGeometry, a: Hypothesis, b: Hypothesis) -> bool:
    """Whether two hypotheses are one placement under the part's symmetry (and, with a free spin,
    up to that spin: same line, same tilt, same centre of mass height and distance from the line)."""
    ca = a.rotation.apply(geom.com) + a.position
    cb = b.rotation.apply(geom.com) + b.position
    if (a.spin_line is None) != (b.spin_line is None):
        return False
    reps = a.rotation * geom.sym_rotations
    if a.spin_line is None or b.spin_line is None:
        return bool(np.linalg.norm(ca - cb) < SAME_POSITION and np.min(angle_between(reps, b.rotation)) < SAME_ANGLE)
    (qa, ua), (qb, ub) = a.spin_line, b.spin_line
    d = qa - qb
    if abs(ua @ ub) < np.cos(SAME_ANGLE) or np.linalg.norm(d - (d @ ub) * ub) > SAME_POSITION:
        return False
    ra, rb = ca - qb, cb - qb
    ha, hb = ra @ ub, rb @ ub
    if abs(ha - hb) > SAME_POSITION or abs(np.linalg.norm(ra - ha * ub) - np.linalg.norm(rb - hb * ub)) > SAME_POSITION:
        return False
    # the same tilt: the part-frame direction of the line maps to it under some symmetric representative
    d_part = b.rotation.inv().apply(ub)
    return bool(np.min(np.linalg.norm(reps.apply(d_part) - ub, axis=1)) < SAME_ANGLE)


_NEIGHBOURS = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]


def unique(geom: PartGeometry, hyps: list[Hypothesis]) -> list[Hypothesis]:
    """Merge hypotheses equal under the part's symmetry (bucketed by centre of mass), keeping the one
    with the most mates."""
    out: list[Hypothesis] = []
    buckets: dict[tuple[int, ...], list[int]] = {}
    for h in hyps:
        com = floats(h.rotation.apply(geom.com) + h.position)
        if h.spin_line is not None:  # spin-invariant: height along the line and distance from it
            q, u = h.spin_line
            r = com - q
            com = np.array([r @ u, np.linalg.norm(r - (r @ u) * u), 1.0])
        k0, k1, k2 = (int(k) for k in np.floor(com / 1e-4))
        key = (k0, k1, k2)
        near = sorted({i for a, b, c in _NEIGHBOURS for i in buckets.get((k0 + a, k1 + b, k2 + c), ())})
        for i in near:
            if same(geom, h, out[i]):
                kept, other = (h, out[i]) if len(h.mates) > len(out[i].mates) else (out[i], h)
                kept.twins = [*kept.twins, (floats(other.rotation.as_quat()), other.position), *other.twins]
                kept.members = [*out[i].members, h]
                out[i] = kept
                break
        else:
            h.members = [h]
            buckets.setdefault(key, []).append(len(out))
            out.append(h)
    return out


def plane_only(
    geom: PartGeometry, inst: str, r_obs: Rotation, p_obs: FloatArray, targets: list[Placed], gravity: FloatArray
) -> list[Hypothesis]:
    """Fallback when no axis mate is possible: rest a part plane on an upward target plane, keeping
    the observed in-plane position and rotation."""
    up = -gravity
    out = []
    n = floats(r_obs.apply(geom.normals))
    for t in targets:
        m = floats(t.rotation.apply(t.geom.normals))
        xb = t.to_world(t.geom.points)
        for b in np.nonzero(m @ up > SUPPORT_FACE_COS)[0]:
            for a in range(len(n)):
                r = rotation_between(n[a], -m[b]) * r_obs
                xa = r.apply(geom.points[a]) + p_obs
                p = floats(p_obs + ((xb[b] - xa) @ m[b]) * m[b])
                part = Placed(inst, geom, r, p)
                mates = [mt for mt in plane_mates(part, [t]) if mt.kind == "plane"]
                if mates:
                    out.append(Hypothesis(r, p, mates, PLANE_ONLY_FREE, None))
    return unique(geom, out)


def round_about(geom: PartGeometry, rotation: Rotation, position: FloatArray, line: Line) -> bool:
    """Whether the part is a solid of revolution about the line (turning it about the line changes nothing)."""
    if geom.sym_axis is None:
        return False
    u = rotation.apply(geom.sym_axis)
    c = rotation.apply(geom.sym_center) + position
    q, v = line
    d = c - q
    return bool(abs(u @ v) > np.cos(1e-4) and np.linalg.norm(d - (d @ v) * v) < 1e-6)
