"""Planar faces grouped by plane, and the planes a part can rest on stably under gravity."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .brep import BrepRecords
from .geometry import perpendicular_basis

#: the centre of mass must project this far inside the support polygon, as a share of its size
STABILITY_MARGIN = 0.005


@dataclass(frozen=True)
class PlaneGroup:
    """Coplanar planar faces with one outward `normal` (3,), their area-weighted centroid `point`,
    total `area`, boundary `loops` (each face's outer loop first) and loops per face."""

    normal: np.ndarray
    point: np.ndarray
    area: float
    loops: tuple[np.ndarray, ...]
    face_loops: tuple[int, ...]
    faces: tuple[int, ...]


def plane_groups(rec: BrepRecords, tol: float) -> list[PlaneGroup]:
    """Group the planar faces by (outward normal, offset), largest area first."""
    groups: list[list[Any]] = []
    offsets = np.empty(len(rec.faces))  # the groups' offsets, in order: the few at this one's come first
    for f in rec.faces:
        if f.kind != "plane" or f.area <= 0:
            continue
        offset = float(f.normal @ f.centroid)
        # the first group with this normal among those at this offset (the same test, in the same
        # order, as over all groups)
        near = np.flatnonzero(np.abs(offsets[: len(groups)] - offset) < tol).tolist()
        for g in (groups[k] for k in near):
            if g[0] @ f.normal > 1 - 1e-9:
                g[2].append(f)
                break
        else:
            offsets[len(groups)] = offset
            groups.append([f.normal, offset, [f]])
    out = []
    for normal, _, faces in groups:
        area = sum(f.area for f in faces)
        point = sum(f.area * f.centroid for f in faces) / area
        loops = tuple(lp.points for f in faces for lp in f.loops)
        out.append(
            PlaneGroup(normal, point, area, loops, tuple(len(f.loops) for f in faces), tuple(f.index for f in faces))
        )
    # Areas to 9 significant digits: mirror-image faces tie (rounding and the model's own gaps differ
    # in the digits after), and the tie goes to the normal, then the offset.
    out.sort(key=lambda g: (-float(f"{g.area:.9g}"), tuple(np.round(g.normal, 9)), round(float(g.normal @ g.point), 9)))
    return out


def resting_planes(groups: list[PlaneGroup], rec: BrepRecords, center_of_mass: np.ndarray, tol: float) -> list[int]:
    """Indices of the plane groups the part can stand on, gravity along their outward normal.

    A plane qualifies when the whole part lies on its inner side (it is a supporting plane) and the
    centre of mass projects inside the convex hull of the contact (the group's boundary) with a margin.
    """
    all_pts = rec.points  # every face's boundary
    beyond = _beyond(all_pts, groups, tol)
    out = []
    for k, g in enumerate(groups):
        if beyond[k]:
            continue
        u, v = perpendicular_basis(g.normal)
        contact = np.vstack(g.loops)
        xy = np.column_stack([contact @ u, contact @ v])
        try:
            hull = ConvexHull(xy)
        except (QhullError, ValueError):
            continue
        c = np.array([center_of_mass @ u, center_of_mass @ v])
        size = float(np.sqrt(hull.volume))
        margin = STABILITY_MARGIN * size
        if np.all(hull.equations[:, :2] @ c + hull.equations[:, 2] <= -margin):
            out.append(k)
    return out


#: every how many-th point the first screen of `_beyond` takes
_SCREEN_STEP = 8


def _beyond(points: np.ndarray, groups: list[PlaneGroup], tol: float) -> list[bool]:
    """For each group, whether some point lies more than `tol` beyond its plane: `(points @ normal).max()
    > offset + tol`, each plane's own test, settled by screens where they are clear: first every
    `_SCREEN_STEP`-th point for all planes at once (most planes of a part have material beyond
    them), then all points for the planes left. The screens take the products term by term (no BLAS
    call: OpenBLAS's threads cost more than these small products, on a busy machine most of all),
    which may differ from the test's own in the last digits: a plane whose screened maximum comes
    within rounding of its threshold takes the test itself, so the answer is always the test's."""
    thresholds = np.array([float(g.normal @ g.point) + tol for g in groups])
    if not groups or not len(points):
        return [bool((points @ g.normal).max() > t) for g, t in zip(groups, thresholds.tolist(), strict=True)]
    normals = np.array([g.normal for g in groups])
    # |p . n| <= |p|_1 for a unit normal; the products differ by a few ulps of that at most
    slack = 1e-12 * (3.0 * float(np.abs(points).max()) + 1.0)
    sample = points[::_SCREEN_STEP]
    screened = _max_along(sample, normals)
    out: list[bool] = (screened > thresholds + slack).tolist()
    for k in np.flatnonzero(~np.array(out)).tolist():
        m, t = float(_max_along(points, normals[k : k + 1])[0]), float(thresholds[k])
        out[k] = m > t if abs(m - t) > slack else bool((points @ groups[k].normal).max() > t)
    return out


def _max_along(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """max over the points of p . n for each normal (m,): the products term by term."""
    x, y, z = points[:, 0:1], points[:, 1:2], points[:, 2:3]
    out: np.ndarray = (x * normals[:, 0] + y * normals[:, 1] + z * normals[:, 2]).max(axis=0)
    return out
