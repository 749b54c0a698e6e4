"""A part's proper rotational symmetries, derived from its geometry.

A rotation R about the centre of mass is a symmetry when it maps the part's characteristic elements
onto themselves: every plane (outward normal, centroid, area), every cylinder or cone segment (axis,
centroid, radius, area) and every other face (centroid, area) lands on an element of the same kind
and size. Segments and plane groups are used rather than faces, so that how an exporter split a
surface does not matter. Candidate axes come from the inertia tensor and the features; a candidate
must leave the inertia tensor unchanged before it is tested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .brep import BrepRecords
from .geometry import canonical, unit
from .model import Axis, MassProperties, Symmetry
from .planes import PlaneGroup
from .revolution import Segment

_ORDERS = (12, 8, 6, 5, 4, 3, 2)
# Angles that no finite rotation group of a part contains, to test for a continuous symmetry.
_IRRATIONAL = (1.0, 2.0 * np.pi / np.sqrt(2.0) % (2 * np.pi), 2.5)


@dataclass(frozen=True)
class _Elements:
    kind: np.ndarray  # (n,) int
    point: np.ndarray  # (n, 3)
    direction: np.ndarray  # (n, 3), zero where there is none
    signed: np.ndarray  # (n,) bool: direction compared with its sign (plane normals)
    size: np.ndarray  # (n, 2) sizes compared relatively


def _elements(groups: list[PlaneGroup], segments: list[Segment], rec: BrepRecords) -> _Elements:
    kinds, pts, dirs, signed, sizes = [], [], [], [], []
    for g in groups:
        kinds.append(0)
        pts.append(g.point)
        dirs.append(g.normal)
        signed.append(True)
        sizes.append((g.area, 0.0))
    used: set[int] = set()
    for s in segments:
        kinds.append(1 if s.kind == "cylinder" else 2)
        pts.append(s.centroid)
        dirs.append(s.axis_dir)
        signed.append(False)
        sizes.append((s.area, s.radius))
        used.update(s.faces)
    for f in rec.faces:
        if f.kind == "plane" or f.index in used:
            continue
        kinds.append(3)
        pts.append(f.centroid)
        dirs.append(np.zeros(3))
        signed.append(False)
        sizes.append((f.area, 0.0))
    return _Elements(
        np.array(kinds),
        np.array(pts).reshape(-1, 3),
        np.array(dirs).reshape(-1, 3),
        np.array(signed, dtype=bool),
        np.array(sizes).reshape(-1, 2),
    )


def _maps_onto_itself(el: _Elements, rot: Rotation, center: np.ndarray, tol: float) -> bool:
    p = rot.apply(el.point - center) + center
    d = rot.apply(el.direction)
    for k in np.unique(el.kind):
        idx = np.flatnonzero(el.kind == k)
        dist = np.linalg.norm(p[idx, None, :] - el.point[None, idx, :], axis=2)
        dots = d[idx] @ el.direction[idx].T
        dir_ok = np.where(el.signed[idx, None], dots > 1 - 1e-6, np.abs(dots) > 1 - 1e-6)
        dir_ok |= (np.linalg.norm(el.direction[idx], axis=1) == 0)[None, :]
        s_a, s_b = el.size[idx, None, :], el.size[None, idx, :]
        size_ok = np.all(np.abs(s_a - s_b) <= 1e-4 * np.maximum(np.abs(s_a), np.abs(s_b)) + 1e-12, axis=2)
        ok = (dist < tol) & dir_ok & size_ok
        if not ok.any(axis=1).all():
            return False
    return True


def _same(a: Rotation, b: Rotation) -> bool:
    return bool((a * b.inv()).magnitude() < 1e-6)


def symmetry(
    mass: MassProperties, groups: list[PlaneGroup], segments: list[Segment], rec: BrepRecords, tol: float
) -> Symmetry:
    """The rotation group of the part about its centre of mass (see `Symmetry`)."""
    center = mass.center_of_mass
    el = _elements(groups, segments, rec)
    inertia = mass.principal_axes.T @ np.diag(mass.principal_moments) @ mass.principal_axes
    scale = float(np.abs(mass.principal_moments).max()) or 1.0
    candidates = _candidate_axes(mass, groups, segments, center, tol)

    def is_symmetry(rot: Rotation) -> bool:
        m = rot.as_matrix()
        if np.abs(m @ inertia @ m.T - inertia).max() > 1e-6 * scale:
            return False
        return _maps_onto_itself(el, rot, center, tol)

    continuous = None
    generators: list[Rotation] = []
    for axis in candidates:
        if continuous is None and all(is_symmetry(Rotation.from_rotvec(a * axis)) for a in _IRRATIONAL):
            continuous = axis
            continue
        if continuous is not None and abs(axis @ continuous) > 1e-6:
            continue  # spins about the continuous axis are already covered
        for n in _ORDERS:
            rot = Rotation.from_rotvec(2 * np.pi / n * axis)
            if is_symmetry(rot):
                if continuous is not None and n != 2:
                    break
                generators.append(rot)
                break
    if continuous is not None:
        flips = [g for g in generators if abs(g.as_rotvec() @ continuous) < 1e-6]
        elements = [Rotation.identity()] + flips[:1]
        return Symmetry(center, Axis(center, continuous), np.array([r.as_quat() for r in elements]))
    group = _closure(generators)
    return Symmetry(center, None, np.array([r.as_quat() for r in group]))


def _candidate_axes(
    mass: MassProperties, groups: list[PlaneGroup], segments: list[Segment], center: np.ndarray, tol: float
) -> list[np.ndarray]:
    dirs = [mass.principal_axes[k] for k in range(3)]
    dirs += [g.normal for g in groups[:24]]
    for s in segments:
        r = center - s.axis_point
        if np.linalg.norm(r - (r @ s.axis_dir) * s.axis_dir) < tol:
            dirs.append(s.axis_dir)
    # In-plane bisectors of the principal axes catch diagonal two-fold axes.
    a = mass.principal_axes
    dirs += [unit(a[i] + a[j]) for i in range(3) for j in range(i + 1, 3)]
    dirs += [unit(a[i] - a[j]) for i in range(3) for j in range(i + 1, 3)]
    out: list[np.ndarray] = []
    for d in dirs:
        d = canonical(d)
        if not any(abs(d @ o) > 1 - 1e-9 for o in out):
            out.append(d)
    return out


def _closure(generators: list[Rotation], limit: int = 120) -> list[Rotation]:
    group = [Rotation.identity()]
    frontier = list(group)
    while frontier and len(group) < limit:
        new: list[Rotation] = []
        for g in frontier:
            for h in generators:
                r = h * g
                if not any(_same(r, x) for x in group + new):
                    new.append(r)
        group += new
        frontier = new
    return group
