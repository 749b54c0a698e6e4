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
    out = []
    for k, g in enumerate(groups):
        offset = float(g.normal @ g.point)
        if (all_pts @ g.normal).max() > offset + tol:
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
