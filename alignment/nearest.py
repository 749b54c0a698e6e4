"""The seed paper's correction, as the baseline: snap each step to the nearest candidate.

1. gravity / orientation: the part plane whose normal is nearest to gravity in the observation is
   turned (by the smallest rotation) to face down onto a level target face;
2. plane: the part moves along that normal onto the nearest such target plane;
3. holes: the nearest compatible pair of axis features perpendicular to it makes them coaxial; the
   rotation about the axis snaps to the nearest polygon branch or second pair, else stays observed.
No scores, no feasibility. World frame, metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .frames import rotation_between, spin
from .hypotheses import _thetas
from .mates import Placed, axis_pair
from .parts import PartGeometry
from .types import FloatArray

LEVEL_COS = np.cos(np.deg2rad(1.0))  # the gravity step rests parts on level target faces only


def nearest_pose(
    geom: PartGeometry,
    r_obs: Rotation,
    p_obs: FloatArray,
    targets: list[Placed],
    gravity: FloatArray,
    max_clearance: float,
) -> tuple[Rotation, FloatArray]:
    """The nearest-snapped world pose (rotation, position); the observation where no step applies."""
    up = -np.asarray(gravity, float)
    tn = np.vstack([t.rotation.apply(t.geom.normals) for t in targets])
    tx = np.vstack([t.to_world(t.geom.points) for t in targets])
    upward = tn @ up > LEVEL_COS
    if not len(geom.normals) or not upward.any():
        return r_obs, p_obs
    n = r_obs.apply(geom.normals)
    # 1. the part normal nearest to opposite an upward target normal
    cos = n @ (-tn[upward]).T
    a, j = np.unravel_index(np.argmax(cos), cos.shape)
    m = tn[upward][j]
    r = rotation_between(n[a], -m) * r_obs
    p = p_obs.copy()
    # 2. of the part planes with that normal and the target planes facing them, the nearest pair
    part_same = np.nonzero(geom.normals @ geom.normals[a] > np.cos(1e-3))[0]
    xa = r.apply(geom.points[part_same]) + p  # (k, 3)
    same = np.nonzero(tn @ m > np.cos(1e-3))[0]
    gaps = (tx[same] @ m)[None, :] - (xa @ m)[:, None]  # (k, J)
    i, k2 = np.unravel_index(np.argmin(np.abs(gaps)), gaps.shape)
    p = p + gaps[i, k2] * m
    # 3. the nearest compatible axis pair along m
    best = None
    for f in geom.axes:
        fd = r.apply(f.direction)
        if abs(fd @ m) < np.cos(1e-3):
            continue
        fp = r.apply(f.point) + p
        for t in targets:
            for g in t.geom.axes:
                gd = t.rotation.apply(g.direction)
                pair = axis_pair(f, g, max_clearance)
                if pair is None or abs(gd @ m) < np.cos(1e-3):
                    continue
                gp = t.to_world(g.point)
                off = gp - fp
                off = off - (off @ m) * m
                d = np.linalg.norm(off)
                if best is None or d < best[0]:
                    best = (d, f, t, g, pair, off, gp)
    if best is None:
        return r, p
    _, f, t, g, pair, off, gp = best
    p = p + off
    t_axes = [(tt, gg, tt.rotation.apply(gg.direction), tt.to_world(gg.point)) for tt in targets for gg in tt.geom.axes]
    thetas = np.asarray(_thetas(geom, f, g, t, pair, r, gp, m, t_axes, max_clearance))
    k = int(np.argmin(np.abs((thetas + np.pi) % (2 * np.pi) - np.pi)))
    rr, pp = spin(r, p, gp, m, thetas[k])
    return rr[0], pp[0]
