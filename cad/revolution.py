"""Coaxial surfaces of revolution merged into segments: one segment per physical cylinder or cone,
however many faces (half cylinders, B-spline patches) the exporter split it into."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .brep import BrepRecords, need
from .geometry import canonical_rows, cluster_lines, perpendicular_bases

#: a segment covering at least this much of the circle is a full ring (boundary sampled every 10 deg)
FULL_SPAN = 2 * np.pi - np.radians(21.0)


@dataclass(frozen=True)
class Segment:
    """A cylinder or cone about `axis_dir` (canonical sign) through `axis_point` (the line's foot).

    `t0 < t1` is its extent along the axis (m, measured from `axis_point`); `r0`, `r1` its radii at
    t0 and t1 (equal for a cylinder); `span` the angle it covers (rad); `concave`: material outside.
    """

    kind: Literal["cylinder", "cone"]
    axis_point: np.ndarray
    axis_dir: np.ndarray
    line: int
    t0: float
    t1: float
    r0: float
    r1: float
    span: float
    concave: bool
    faces: tuple[int, ...]
    area: float
    centroid: np.ndarray

    @property
    def full(self) -> bool:
        return bool(self.span >= FULL_SPAN)

    @property
    def radius(self) -> float:
        return max(self.r0, self.r1)

    @property
    def length(self) -> float:
        return self.t1 - self.t0


def revolution_segments(rec: BrepRecords, tol: float) -> list[Segment]:
    """Merge the cylinder and cone faces of `rec` into segments (coaxial, same radius or cone, same
    concavity, overlapping along the axis). `tol` is the length tolerance in metres.

    The faces' extents along their line and the polar angles of their boundary points are taken in
    one pass over all the points (each point measured from its line's foot, in its line's basis)."""
    faces = [f for f in rec.faces if f.kind in ("cylinder", "cone") and f.concave is not None]
    if not faces:
        return []
    dirs = canonical_rows(np.array([need(f.axis_dir, "axis") for f in faces]))
    points = np.array([need(f.axis_point, "axis point") for f in faces])
    feet = points - np.einsum("ij,ij->i", points, dirs)[:, None] * dirs  # each line's foot (`foot_point`)
    labels = cluster_lines(feet, dirs, tol)
    order = np.argsort(labels, kind="stable")
    lines = np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)
    # per line: its first face's direction and foot, and a basis normal to it
    first = np.array([m[0] for m in lines])
    line_d, line_p = dirs[first], feet[first]
    line_u, line_v = perpendicular_bases(line_d)
    line_of = np.empty(len(faces), dtype=np.int64)
    for k, m in enumerate(lines):
        line_of[m] = k
    counts = np.array([len(f.boundary) for f in faces])
    kept = np.flatnonzero(counts > 0)
    angles: dict[int, np.ndarray] = {}
    extents: dict[int, tuple[float, float, float, float]] = {}
    if len(kept):
        pts = np.vstack([faces[i].boundary for i in kept])
        n_pts = counts[kept]
        owner = np.repeat(np.arange(len(kept)), n_pts)
        line = line_of[kept][owner]
        d = line_d[line]
        r = pts - line_p[line]
        t = r[:, 0] * d[:, 0] + r[:, 1] * d[:, 1] + r[:, 2] * d[:, 2]
        radial = r - t[:, None] * d
        rad = np.sqrt(np.einsum("ij,ij->i", radial, radial))
        ang = np.arctan2(np.einsum("ij,ij->i", radial, line_v[line]), np.einsum("ij,ij->i", radial, line_u[line]))
        starts = np.cumsum(n_pts) - n_pts
        t_lo, t_hi = np.minimum.reduceat(t, starts), np.maximum.reduceat(t, starts)
        index = np.arange(len(t))
        at_lo = np.minimum.reduceat(np.where(t == t_lo[owner], index, len(t)), starts)  # first minimum
        at_hi = np.minimum.reduceat(np.where(t == t_hi[owner], index, len(t)), starts)
        for j, i in enumerate(kept.tolist()):
            angles[i] = ang[starts[j] : starts[j] + n_pts[j]]
            extents[i] = (float(t_lo[j]), float(t_hi[j]), float(rad[at_lo[j]]), float(rad[at_hi[j]]))
    groups: list[tuple[int, list[dict[str, Any]]]] = []  # (line, the faces of one segment)
    for k, members_of_line in enumerate(lines):
        items = []
        for i in members_of_line.tolist():
            if i not in extents:
                continue
            f = faces[i]
            t0, t1, r_lo, r_hi = extents[i]
            if f.kind == "cylinder":
                r_lo = r_hi = f.radius
            items.append({"face": f, "t0": t0, "t1": t1, "r0": r_lo, "r1": r_hi, "ang": angles[i]})
        groups.extend((k, g) for g in _merge_line(items, tol))
    if not groups:
        return []
    spans = _spans(
        np.concatenate([x["ang"] for _, g in groups for x in g]),
        np.repeat(np.arange(len(groups)), [sum(len(x["ang"]) for x in g) for _, g in groups]),
        len(groups),
    )
    return [_segment(g, line_p[k], line_d[k], k, span) for (k, g), span in zip(groups, spans.tolist(), strict=True)]


def _spans(angles: np.ndarray, group: np.ndarray, n: int) -> np.ndarray:
    """`angular_span` of each group's polar angles, (n,): `group` (k,) labels the angles (k,)."""
    a = np.mod(angles, 2 * np.pi)
    order = np.lexsort((a, group))
    a, g = a[order], group[order]
    starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
    ends = np.concatenate([starts[1:], [len(a)]])
    gaps = np.empty(len(a))
    gaps[:-1] = a[1:] - a[:-1]
    gaps[ends - 1] = a[starts] + 2 * np.pi - a[ends - 1]  # each group's gap across 2 pi
    span = 2 * np.pi - np.maximum.reduceat(gaps, starts)
    out = np.zeros(n)
    out[g[starts]] = np.where(ends - starts >= 2, span, 0.0)
    return out


def _key_matches(a: dict[str, Any], b: dict[str, Any], tol: float) -> bool:
    fa, fb = a["face"], b["face"]
    if fa.kind != fb.kind or fa.concave != fb.concave:
        return False
    if fa.kind == "cylinder":
        return bool(abs(fa.radius - fb.radius) < tol)
    return bool(abs(fa.half_angle - fb.half_angle) < 1e-4 and np.linalg.norm(fa.apex - fb.apex) < tol)


def _merge_line(items: list[dict[str, Any]], tol: float) -> list[list[dict[str, Any]]]:
    """The faces of one line grouped into segments: same key, overlapping along the axis."""
    groups: list[list[dict[str, Any]]] = []
    for it in sorted(items, key=lambda x: (x["t0"], x["t1"])):
        for g in groups:
            if (
                _key_matches(g[0], it, tol)
                and it["t0"] <= max(x["t1"] for x in g) + tol
                and it["t1"] >= min(x["t0"] for x in g) - tol
            ):
                g.append(it)
                break
        else:
            groups.append([it])
    return groups


def _segment(g: list[dict[str, Any]], p0: np.ndarray, d: np.ndarray, line: int, span: float) -> Segment:
    """The segment of a group of faces on the line (p0, d); `span` the angle it covers."""
    t0 = min(x["t0"] for x in g)
    t1 = max(x["t1"] for x in g)
    lo = min(g, key=lambda x: x["t0"])
    hi = max(g, key=lambda x: x["t1"])
    f0 = g[0]["face"]
    area = sum(x["face"].area for x in g)
    centroid = sum(x["face"].area * x["face"].centroid for x in g) / area if area > 0 else p0
    return Segment(
        kind=f0.kind,
        axis_point=p0,
        axis_dir=d,
        line=line,
        t0=t0,
        t1=t1,
        r0=lo["r0"],
        r1=hi["r1"],
        span=span,
        concave=bool(f0.concave),
        faces=tuple(x["face"].index for x in g),
        area=area,
        centroid=np.asarray(centroid),
    )
