"""Candidate poses of a part on its targets: every discrete way its features can mate.

A candidate starts from an axis pair (a peg or hole of the part with a compatible hole or peg of a
target) and a direction sign, which fix the tilt; a pair of planes perpendicular to that axis (contact
or flush) fixes the position along it; the rotation about it comes from a polygonal section (one branch
per symmetric position), from a second axis pair at the same distance, or, if nothing fixes it, from the
observation (a free spin). Candidates far outside the position noise are not generated.
World frame, metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .frames import rotation_between, spin
from .mates import ANGLE_TOL, Placed, axis_pair

COS_PAR = np.cos(1e-3)


@dataclass(frozen=True)
class Candidate:
    """A hypothesised world pose (rotation, position), how it was generated, and, when it sits on a
    feature of a target whose spin is free, the angle `turn` = (target, rad) that target is turned by."""

    rotation: Rotation
    position: np.ndarray
    source: str
    turn: tuple[str, float] | None = None


def _perp(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    return v - np.outer(v @ u, u) if v.ndim == 2 else v - (v @ u) * u


def turned(t: Placed, angle: float) -> Placed:
    """The target turned about its free spin line by `angle` (rad)."""
    q, u = t.spin_axis
    r, p = spin(t.rotation, t.position, q, u, angle)
    return Placed(t.name, t.geom, r[0], p[0], t.spin_axis)


def _axes_of(targets: list[Placed]) -> list:
    return [(t, g, t.rotation.apply(g.direction), t.to_world(g.point)) for t in targets for g in t.geom.axes]


def _planes_of(targets: list[Placed]) -> tuple[np.ndarray, np.ndarray]:
    ts = [t for t in targets if len(t.geom.normals)]
    if not ts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.vstack([t.world_normals for t in ts]), np.vstack([t.to_world(t.geom.points) for t in ts])


def generate(
    geom, r_obs: Rotation, p_obs: np.ndarray, targets: list[Placed], max_clearance: float, position_gate: float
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
        for t, g, gd, gp in base_axes:
            pair = axis_pair(f, g, max_clearance)
            if pair is None:
                continue
            view, t_axes, planes, turn = targets, base_axes, base_planes, None
            if t.spin_axis is not None and not _on_line(gp, gd, t.spin_axis):
                q, u = t.spin_axis
                a, b = _perp(gp - q, u), _perp(xf_obs - q, u)
                if np.linalg.norm(a) > 1e-6 and np.linalg.norm(b) > 1e-6:
                    ang = float(np.arctan2(u @ np.cross(a, b), a @ b))
                    tt = turned(t, ang)
                    view = [tt if x is t else x for x in targets]
                    t_axes, planes, turn = _axes_of(view), _planes_of(view), (t.name, ang)
                    t = tt
                    gd, gp = t.rotation.apply(g.direction), t.to_world(g.point)
            for sign in (1.0, -1.0):
                dw = sign * gd
                r1 = rotation_between(r_obs.apply(f.direction), dw) * r_obs
                xf = r1.apply(f.point)
                positions = _axial_positions(geom, r1, xf, gp, dw, planes[0], planes[1], p_obs, position_gate)
                thetas = _thetas(geom, f, g, t, pair, r1, gp, dw, t_axes, max_clearance) if positions else []
                for p in positions:
                    for theta in thetas:
                        r, pos = spin(r1, p, gp, dw, theta)
                        if np.linalg.norm(p_obs - pos[0]) <= position_gate:
                            out.append(Candidate(r[0], pos[0], f"{f.id}->{t.name}:{g.id}", turn))
    return out


def _axial_positions(geom, r1, xf, gp, dw, tn, tx, p_obs, gate):
    """Part positions putting feature point xf on the target line (gp, dw) with a part plane
    perpendicular to the axis coincident with a target plane."""
    if not len(geom.normals) or not len(tn):
        return []
    n = r1.apply(geom.normals)
    xa = r1.apply(geom.points)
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
    return [gp + si * dw - xf for si in s]


def _thetas(geom, f, g, t, pair, r1, gp, dw, t_axes, max_clearance) -> list[float]:
    """Rotations about the mated axis that line the part up (0 = as observed): the polygon branches,
    and the turns that bring a second part axis onto a compatible target axis at the same distance."""
    thetas: list[float] = []
    coupled = t.spin_axis is not None and _on_line(gp, dw, t.spin_axis)
    if pair.kind == "polygon" and not coupled:
        fx = r1.apply(f.x_dir)
        gx = t.rotation.apply(g.x_dir)
        base = np.arctan2(dw @ np.cross(fx, gx), fx @ gx)
        k = int(round(2 * np.pi / pair.step))
        for off in pair.offsets:
            thetas.extend(base - off + i * pair.step for i in range(k))
    others = [f2 for f2 in geom.axes if f2 is not f]
    if others and len(t_axes) > 1:
        fpts = r1.apply(np.array([f2.point for f2 in others]) - f.point)
        fdir = r1.apply(np.array([f2.direction for f2 in others]))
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
            thetas.append(float(np.arctan2(dw @ np.cross(vp[i], vt[j]), vp[i] @ vt[j])))
    if not thetas:
        thetas = [0.0]
    th = np.unique(np.round((np.asarray(thetas) + np.pi) % (2 * np.pi) - np.pi, 7))
    return th.tolist()


def _on_line(q: np.ndarray, u: np.ndarray, line) -> bool:
    q2, u2 = line
    d = q - q2
    return abs(u @ u2) > np.cos(ANGLE_TOL) and np.linalg.norm(d - (d @ u2) * u2) < 1e-6
