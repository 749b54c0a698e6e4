"""Coaxial surfaces of revolution merged into segments: one segment per physical cylinder or cone,
however many faces (half cylinders, B-spline patches) the exporter split it into."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .brep import BrepRecords, need
from .geometry import angular_span, canonical, cluster_lines, foot_point, perpendicular_basis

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
    concavity, overlapping along the axis). `tol` is the length tolerance in metres."""
    faces = [f for f in rec.faces if f.kind in ("cylinder", "cone") and f.concave is not None]
    if not faces:
        return []
    dirs = np.array([canonical(need(f.axis_dir, "axis")) for f in faces])
    feet = np.array([foot_point(need(f.axis_point, "axis point"), d) for f, d in zip(faces, dirs, strict=True)])
    labels = cluster_lines(feet, dirs, tol)
    segments: list[Segment] = []
    order = np.argsort(labels, kind="stable")
    for line, members_of_line in enumerate(np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)):
        members = members_of_line.tolist()
        d = dirs[members[0]]
        p0 = feet[members[0]]
        u, v = perpendicular_basis(d)
        items = []
        for i in members:
            f = faces[i]
            pts = f.boundary
            if len(pts) == 0:
                continue
            r = pts - p0
            t = r @ d
            radial = r - np.outer(t, d)
            rad = np.linalg.norm(radial, axis=1)
            ang = np.arctan2(radial @ v, radial @ u)
            lo, hi = int(np.argmin(t)), int(np.argmax(t))
            if f.kind == "cylinder":
                r_lo = r_hi = f.radius
            else:
                r_lo, r_hi = float(rad[lo]), float(rad[hi])
            items.append({"face": f, "t0": float(t.min()), "t1": float(t.max()), "r0": r_lo, "r1": r_hi, "ang": ang})
        segments.extend(_merge_line(items, p0, d, line, tol))
    return segments


def _key_matches(a: dict[str, Any], b: dict[str, Any], tol: float) -> bool:
    fa, fb = a["face"], b["face"]
    if fa.kind != fb.kind or fa.concave != fb.concave:
        return False
    if fa.kind == "cylinder":
        return bool(abs(fa.radius - fb.radius) < tol)
    return bool(abs(fa.half_angle - fb.half_angle) < 1e-4 and np.linalg.norm(fa.apex - fb.apex) < tol)


def _merge_line(items: list[dict[str, Any]], p0: np.ndarray, d: np.ndarray, line: int, tol: float) -> list[Segment]:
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
    out = []
    for g in groups:
        t0 = min(x["t0"] for x in g)
        t1 = max(x["t1"] for x in g)
        lo = min(g, key=lambda x: x["t0"])
        hi = max(g, key=lambda x: x["t1"])
        f0 = g[0]["face"]
        area = sum(x["face"].area for x in g)
        centroid = sum(x["face"].area * x["face"].centroid for x in g) / area if area > 0 else p0
        out.append(
            Segment(
                kind=f0.kind,
                axis_point=p0,
                axis_dir=d,
                line=line,
                t0=t0,
                t1=t1,
                r0=lo["r0"],
                r1=hi["r1"],
                span=angular_span(np.concatenate([x["ang"] for x in g])),
                concave=bool(f0.concave),
                faces=tuple(x["face"].index for x in g),
                area=area,
                centroid=np.asarray(centroid),
            )
        )
    return out
