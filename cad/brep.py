"""From a kernel B-rep to plain records: faces with their analytic surface, edges, boundary loops.

This is the one place (with `mesh.py`, `mass.py` and `step_import.py`) that talks to OpenCascade.
Every record is in metres, in the part's own frame; normals point out of the material.
B-spline faces that are in fact planes, cylinders or cones are recognised as such.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, TypeAlias, TypeVar

import numpy as np
from OCP.Bnd import Bnd_Box
from OCP.BRep import BRep_Tool
from OCP.BRepAdaptor import BRepAdaptor_Curve, BRepAdaptor_Curve2d, BRepAdaptor_Surface
from OCP.BRepBndLib import BRepBndLib
from OCP.BRepLProp import BRepLProp_SLProps
from OCP.BRepTools import BRepTools, BRepTools_WireExplorer
from OCP.GCPnts import GCPnts_QuasiUniformDeflection
from OCP.Geom import Geom_BSplineSurface, Geom_Surface
from OCP.Geom2d import Geom2d_BSplineCurve
from OCP.GeomAbs import (
    GeomAbs_BezierSurface,
    GeomAbs_BSplineCurve,
    GeomAbs_BSplineSurface,
    GeomAbs_Circle,
    GeomAbs_CN,
    GeomAbs_Cone,
    GeomAbs_Cylinder,
    GeomAbs_Line,
    GeomAbs_OffsetSurface,
    GeomAbs_Plane,
    GeomAbs_Sphere,
    GeomAbs_SurfaceOfRevolution,
    GeomAbs_Torus,
)
from OCP.GeomAdaptor import GeomAdaptor_Surface
from OCP.GeomConvert import GeomConvert_SurfToAnaSurf
from OCP.GeomLib import GeomLib_IsPlanarSurface
from OCP.gp import (
    gp_Ax3,
    gp_Cone,
    gp_Cylinder,
    gp_Dir,
    gp_Lin,
    gp_Pln,
    gp_Pnt,
    gp_Pnt2d,
    gp_Sphere,
    gp_Torus,
    gp_Vec,
    gp_Vec2d,
)
from OCP.IntCurvesFace import IntCurvesFace_Intersector
from OCP.TColStd import TColStd_Array1OfReal
from OCP.TopAbs import TopAbs_FACE, TopAbs_FORWARD, TopAbs_REVERSED, TopAbs_WIRE
from OCP.TopExp import TopExp, TopExp_Explorer
from OCP.TopoDS import TopoDS, TopoDS_Edge, TopoDS_Face, TopoDS_Shape, TopoDS_Wire
from OCP.TopTools import TopTools_IndexedMapOfShape

from .bspline import CurveTable
from .geometry import cross, norm
from .integrals import (
    N_TERMS,
    BSplineSurface,
    FaceBoundary,
    Frame,
    SurfaceEvaluator,
    SurfaceKind,
    face_integrals,
    gauss,
)
from .step_import import MM

#: what a face's surface is, once B-spline faces that are analytic are recognised
FaceKind = Literal["plane", "cylinder", "cone", "torus", "sphere", "revolution", "other"]
#: what an edge's curve is ("line" also for a straight B-spline; "degenerate": a point, at a pole)
EdgeKind = Literal["line", "circle", "other", "degenerate"]
#: an analytic surface of the kernel (OCP's gp_ types carry no type information for mypy)
_AnalyticSurface: TypeAlias = "gp_Pln | gp_Cylinder | gp_Cone | gp_Torus | gp_Sphere"

# Tolerances for recognising analytic surfaces inside B-spline faces (kernel units, mm).
_ANALYTIC_TOL_MM = 1e-4
_CIRCLE_STEP = np.pi / 18.0  # boundary sampling of circular edges
#: curve types by their kernel number (`GeomAbs_CurveType.value`)
_LINE, _CIRCLE = int(GeomAbs_Line.value), int(GeomAbs_Circle.value)
_BSPLINE_CURVE = int(GeomAbs_BSplineCurve.value)


@dataclass
class EdgeRec:
    """A B-rep edge: `kind`, sample `points` (k, 3) in edge order (m), `direction` (3,) for lines,
    `center`, `axis`, `radius` for circles, `faces` the indices of the faces it bounds."""

    index: int
    kind: EdgeKind
    points: np.ndarray
    direction: np.ndarray | None = None
    center: np.ndarray | None = None
    axis: np.ndarray | None = None
    radius: float | None = None
    faces: list[int] = field(default_factory=list)


@dataclass
class LoopRec:
    """A boundary loop of a face: `outer`, the edge indices in order, and the loop's points (k, 3)."""

    outer: bool
    edges: list[int]
    points: np.ndarray


@dataclass
class FaceRec:
    """A B-rep face with its surface recognised.

    `normal`: outward unit normal at `sample` (3,); for planes the plane's outward normal. `area` (m^2)
    and `centroid` (3,) come from the face integrals (`cad.integrals`). For cylinders, cones, tori and
    revolution surfaces `axis_point` / `axis_dir` give the axis, `radius` the cylinder radius (or cone
    reference radius, or torus major radius), `half_angle` the cone's semi-angle, and `concave` is True
    when the material is outside the surface (a hole wall rather than a pin).
    """

    index: int
    kind: FaceKind
    area: float
    centroid: np.ndarray
    sample: np.ndarray
    normal: np.ndarray
    loops: list[LoopRec]
    axis_point: np.ndarray | None = None
    axis_dir: np.ndarray | None = None
    radius: float | None = None
    half_angle: float | None = None
    apex: np.ndarray | None = None
    concave: bool | None = None

    @cached_property
    def boundary(self) -> np.ndarray:
        """All boundary sample points, (k, 3) (computed once: the loops do not change)."""
        pts = [lp.points for lp in self.loops if len(lp.points)]
        return np.vstack(pts) if pts else np.zeros((0, 3))


@dataclass
class BrepRecords:
    """A part's faces and edges as plain data. `integrals` (n_faces, N_TERMS) are the face integrals
    of `cad.integrals` in kernel units (mm) about `reference` (3,, mm), from which `cad.mass` takes
    the volume properties."""

    faces: list[FaceRec]
    edges: list[EdgeRec]
    size: float  # bounding-box diagonal (m)
    bbox: np.ndarray  # (2, 3) min, max (m)
    integrals: np.ndarray = field(default_factory=lambda: np.zeros((0, N_TERMS)))
    reference: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: every face's boundary points one after the other, faces in order (k, 3), m
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: each face's box of its boundary points (n_faces, 2, 3): min, max (m); +inf, -inf for none
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))

    @cached_property
    def neighbours(self) -> list[set[int]]:
        """For each face, the other faces it shares an edge with (computed once, for every recogniser
        that asks)."""
        out: list[set[int]] = [set() for _ in self.faces]
        for e in self.edges:
            for a in e.faces:
                out[a].update(e.faces)
        for i, n in enumerate(out):
            n.discard(i)
        return out


T = TypeVar("T")
#: the points of a loop or circle not yet sampled (filled in by `_EdgeSampler.fill_loops`)
_NO_POINTS = np.zeros((0, 3))
_NO_POINTS.flags.writeable = False
#: a 3-vector as plain floats (scalar arithmetic on these beats numpy's dispatch on tiny arrays)
Vec3: TypeAlias = tuple[float, float, float]


def _pieces(a: np.ndarray, counts: Sequence[int] | np.ndarray) -> list[np.ndarray]:
    """`a` cut into consecutive pieces of `counts` rows, as views: what `np.split` gives at the
    counts' running sums (whose per-piece cost shows with thousands of pieces)."""
    ends = np.cumsum(counts).tolist()
    return [a[i:j] for i, j in zip([0, *ends[:-1]], ends, strict=True)]


def need(value: T | None, what: str) -> T:
    """`value`, which the record's kind guarantees is set (a cylinder's axis, a circle's centre)."""
    if value is None:
        raise ValueError(f"{what} is missing")
    return value


def _pnt(p: gp_Pnt) -> np.ndarray:
    return np.array(p.Coord())


def _dir(d: gp_Dir) -> np.ndarray:
    return np.array(d.Coord())


class _EdgeSampler:
    """Samples each edge once; lines by their ends, circles analytically, others by deflection."""

    def __init__(self, deflection_mm: float) -> None:
        self.map = TopTools_IndexedMapOfShape()
        self.records: dict[int, EdgeRec] = {}
        self.deflection = deflection_mm
        # Edges whose curve is a line or a circle (not merely close to one), in kernel units and as
        # plain floats (the walk along a face's boundary does scalar arithmetic on them): a line's
        # ends, a circle's (centre, x, y, axis, radius, t0, t1).
        self.lines: dict[int, tuple[Vec3, Vec3]] = {}
        self.circles: dict[int, tuple[Vec3, Vec3, Vec3, Vec3, float, float, float]] = {}
        # Degenerate edges (a cone's apex, a sphere's pole): their one point, in kernel units.
        self.poles: dict[int, Vec3] = {}
        self.walkable: set[int] = set()  # the keys of lines, circles and poles
        self._arcs: list[tuple[EdgeRec, int]] = []  # circles whose points are still to sample, and how many
        self._segments: list[EdgeRec] = []  # lines whose points and direction are still to set
        self.loops: list[tuple[LoopRec, list[bool]]] = []  # loops whose points are to fill, edge senses

    def fill_loops(self) -> np.ndarray:
        """Sample the circles and fill every loop's points (edge points in travel order, each edge's
        last point left out as the next one's first), in one pass over all of them; all the points,
        (k, 3), each loop's a slice of them in the order the loops were added."""
        self._set_lines()
        self._sample_arcs()
        if not self.loops:
            return np.zeros((0, 3))
        counts = {i: len(r.points) for i, r in self.records.items()}
        keys = list(counts)
        offsets = dict(zip(keys, np.cumsum([0] + [counts[i] for i in keys[:-1]]).tolist(), strict=True))
        table = np.concatenate([self.records[i].points for i in keys] + [np.zeros((0, 3))])
        first: list[int] = []
        step: list[int] = []
        size: list[int] = []
        per_loop: list[int] = []
        for loop, travel in self.loops:
            total = 0
            for index, backwards in zip(loop.edges, travel, strict=True):
                n = counts[index]
                if n == 0:
                    continue
                take = n - 1 if n > 1 else 1
                o = offsets[index]
                first.append(o + n - 1 if backwards else o)
                step.append(-1 if backwards else 1)
                size.append(take)
                total += take
            per_loop.append(total)
        sizes = np.array(size, dtype=np.int64)
        owner = np.repeat(np.arange(len(sizes)), sizes)
        k = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        points = table[np.array(first, dtype=np.int64)[owner] + np.array(step, dtype=np.int64)[owner] * k]
        for (loop, _), pts in zip(self.loops, _pieces(points, per_loop), strict=True):
            loop.points = pts
        self.loops = []
        return points

    def _set_lines(self) -> None:
        """The ends (m) and unit direction of all the lines recorded so far, in one pass."""
        if not self._segments:
            return
        lines = self.lines
        ends = np.array([a + b for a, b in (lines[rec.index] for rec in self._segments)]).reshape(-1, 2, 3)  # mm
        d = ends[:, 1] - ends[:, 0]
        length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        direction = d / np.where(length > 0, length, 1.0)[:, None]
        points = ends * MM
        for rec, p, d, some in zip(self._segments, points, direction, (length > 0).tolist(), strict=True):
            rec.points = p
            rec.direction = d if some else None
        self._segments = []

    def _sample_arcs(self) -> None:
        """Points on all the circles recorded so far, every _CIRCLE_STEP at most, ends included (m),
        and their centres (m) and axes."""
        if not self._arcs:
            return
        circles = self.circles
        # (n, 4, 3): c, x, y, axis (from flat rows: numpy reads nested tuples slowly)
        frames = np.array([c + x + y + a for c, x, y, a, *_ in (circles[rec.index] for rec, _ in self._arcs)])
        frames = frames.reshape(-1, 4, 3)
        centres = frames[:, 0] * MM
        for (rec, _), c, a in zip(self._arcs, centres, frames[:, 3], strict=True):
            rec.center, rec.axis = c, a
        rows = frames[:, :3].reshape(-1, 9)
        params = np.array([circles[rec.index][4:] for rec, _ in self._arcs])  # r, t0, t1
        ks = np.array([k for _, k in self._arcs])
        owner = np.repeat(np.arange(len(ks)), ks)
        j = np.arange(int(ks.sum())) - np.repeat(np.cumsum(ks) - ks, ks)
        r, t0, t1 = params[owner, 0], params[owner, 1], params[owner, 2]
        t = np.where(j == ks[owner] - 1, t1, t0 + j * ((t1 - t0) / (ks[owner] - 1)))
        c, xd, yd = rows[owner, 0:3], rows[owner, 3:6], rows[owner, 6:9]
        pts = (c + (r * np.cos(t))[:, None] * xd + (r * np.sin(t))[:, None] * yd) * MM
        for (rec, _), p in zip(self._arcs, _pieces(pts, ks), strict=True):
            rec.points = p
        self._arcs = []

    def record(self, edge: TopoDS_Edge, idx: int) -> EdgeRec:
        """The record of a new edge, `idx` its index in `map`."""
        if BRep_Tool.Degenerated_s(edge):
            rec = EdgeRec(idx, "degenerate", np.zeros((0, 3)))
            self.records[idx] = rec
            self.poles[idx] = BRep_Tool.Pnt_s(TopExp.FirstVertex_s(edge)).Coord()
            self.walkable.add(idx)
            return rec
        curve = BRepAdaptor_Curve(edge)
        t0, t1 = curve.FirstParameter(), curve.LastParameter()
        ctype = curve.GetType().value
        if ctype == _LINE:
            rec = EdgeRec(idx, "line", _NO_POINTS)  # its points and direction: `_set_lines`
            self.lines[idx] = (curve.Value(t0).Coord(), curve.Value(t1).Coord())
            self._segments.append(rec)
            self.walkable.add(idx)
        elif ctype == _CIRCLE:
            circ = curve.Circle()
            k = max(2, math.ceil((t1 - t0) / _CIRCLE_STEP) + 1)
            pos = circ.Position()
            c, xd, yd = pos.Location().Coord(), pos.XDirection().Coord(), pos.YDirection().Coord()
            axis = pos.Direction().Coord()
            r = circ.Radius()
            rec = EdgeRec(idx, "circle", _NO_POINTS, radius=r * MM)
            self._arcs.append((rec, k))  # sampled, its centre and axis set, with the others (`_sample_arcs`)
            self.circles[idx] = (c, xd, yd, axis, r, t0, t1)
            self.walkable.add(idx)
        else:
            sampler = GCPnts_QuasiUniformDeflection(curve, self.deflection, t0, t1)
            if sampler.IsDone() and sampler.NbPoints() >= 2:
                pts = np.array([sampler.Value(i).Coord() for i in range(1, sampler.NbPoints() + 1)]) * MM
            else:
                pts = np.array([curve.Value(t).Coord() for t in np.linspace(t0, t1, 9)]) * MM
            chord = pts[-1] - pts[0]
            length = np.linalg.norm(chord)
            if length > 0 and _collinear(pts, pts[0], chord / length):
                rec = EdgeRec(idx, "line", pts[[0, -1]], direction=chord / length)
            else:
                rec = EdgeRec(idx, "other", pts)
        self.records[idx] = rec
        return rec


def _collinear(pts: np.ndarray, origin: np.ndarray, direction: np.ndarray, tol: float = 1e-8) -> bool:
    """All points within `tol` metres of the line (a B-spline edge that is in fact straight)."""
    r = pts - origin
    return bool(np.all(np.linalg.norm(r - np.outer(r @ direction, direction), axis=1) < tol))


class _UVBoundary:
    """Gauss-Legendre nodes on a face's boundary in its parameter space (u, v, du, dv), from its pcurves.

    Lines are integrated from their ends, circles from their analytic form, B-spline pcurves in numpy
    one polynomial piece at a time, other pcurves by the kernel. `planar` faces need fewer nodes on
    lines (the integrands are polynomials there)."""

    _QUARTER = 0.5 * np.pi

    #: nodes on a straight pcurve: F is a polynomial of degree 4 at most along one on a plane,
    #: cylinder or cone; trigonometric on spheres and tori (per quarter turn); free-form elsewhere
    #: (smooth between the surface's knots, where the pcurves are cut: on polynomial B-spline surfaces
    #: 6 nodes there keep the face integrals within 1e-8 relative of a rule with 3 times as many nodes
    #: on the NIST files; rational ones and other surfaces keep 10)
    _LINE_NODES = {"plane": 3, "cylinder": 3, "cone": 3, "sphere": 10, "torus": 10, "bspline": 6, "rational": 10}
    #: nodes per smooth piece of a free-form pcurve: 8 make F dv exact on planes, cylinders and cones
    #: (polynomials of degree 15 at most along a cubic pcurve); 6 on polynomial B-splines, as above
    _SPAN_NODES = {"bspline": 6}

    def __init__(self, kind: str, breaks_u: np.ndarray, breaks_v: np.ndarray, batch: _PcurveBatch) -> None:
        self.batch = batch  # where B-spline pcurves wait to be evaluated, all of the part's at once
        self.line_nodes = gauss(self._LINE_NODES.get(kind, 10))
        self.straight_kinds = _STRAIGHT_ON.get(kind, ())
        self.span_nodes = self._SPAN_NODES.get(kind, 8)  # per smooth piece of a free-form pcurve
        self.breaks = (breaks_u, breaks_v)  # the surface's knots: pcurves are cut where they cross one
        self.lines: list[tuple[float, float, float, float]] = []  # u0, v0, u1, v1 in travel order
        self.nodes: list[np.ndarray] = []  # (k, 4): u, v, du, dv (weights included)
        self.ends: list[tuple[float, float, float, float]] = []  # each pcurve's start and end, in travel order
        self.free_form = False  # a pcurve other than a line or circle: its ends may leave gaps

    def add(self, edge: TopoDS_Edge, face: TopoDS_Face, reverse: bool, straight: bool = False) -> None:
        """One pcurve of the face; `straight` when it is known to be a line in (u, v) (a line on a
        plane, a generator or a parallel circle of a cylinder or cone), whatever the kernel stores."""
        curve = BRepAdaptor_Curve2d(edge, face)
        t0, t1 = curve.FirstParameter(), curve.LastParameter()
        (ua, va), (ub, vb) = curve.Value(t0).Coord(), curve.Value(t1).Coord()
        self.ends.append((ub, vb, ua, va) if reverse else (ua, va, ub, vb))
        if straight:
            self.lines.append(self.ends[-1])
            return
        ctype = curve.GetType().value  # (a pybind11 enum's == costs microseconds; its number does not)
        if ctype == _LINE:
            self.lines.append(self.ends[-1])
            return
        if ctype == _CIRCLE:
            circ = curve.Circle()
            c = np.array(circ.Location().Coord())
            xd, yd = np.array(circ.XAxis().Direction().Coord()), np.array(circ.YAxis().Direction().Coord())
            self.add_arc(c, xd, yd, circ.Radius(), t0, t1, reverse)
            return
        else:
            bspline = curve.BSpline() if ctype == _BSPLINE_CURVE else None
            poles = _poles(bspline) if bspline is not None else None
            if poles is not None and _straight(poles):
                self.lines.append(self.ends[-1])  # a line written as a B-spline: only its ends matter
                return
            self.free_form = True
            if bspline is not None and poles is not None and not bspline.IsPeriodic():
                self.batch.add(self, bspline, np.array(poles), t0, t1, reverse)
                return
            else:
                n_int = curve.NbIntervals(GeomAbs_CN)
                knots = TColStd_Array1OfReal(1, n_int + 1)
                curve.Intervals(knots, GeomAbs_CN)
                ends = [knots.Value(i) for i in range(1, n_int + 2)]
                if bspline is not None:  # periodic: its knots, in and beyond the first period
                    period = bspline.LastParameter() - bspline.FirstParameter()
                    k = np.array([bspline.Knot(i) for i in range(1, bspline.NbKnots() + 1)])
                    k = np.concatenate([k + j * period for j in range(-2, 3)])
                    ends += k[(k > t0) & (k < t1)].tolist()
                bounds = np.unique(ends)
                if len(self.breaks[0]) or len(self.breaks[1]):

                    def points(ts: np.ndarray) -> np.ndarray:
                        return np.array([curve.Value(float(x)).Coord() for x in ts]).reshape(-1, 2)

                    found = _crossings(lambda _rows, ts: points(ts), [bounds], [self.breaks])[0]
                    bounds = np.unique(np.concatenate([bounds, found]))
                t, w = _span_nodes(bounds, 12)
                uvd = np.empty((len(t), 4))
                p, d = gp_Pnt2d(), gp_Vec2d()
                for i, ti in enumerate(t):
                    curve.D1(float(ti), p, d)
                    uvd[i] = (p.X(), p.Y(), d.X(), d.Y())
        uvd[:, 2:] *= (-w if reverse else w)[:, None]
        self.nodes.append(uvd)

    def add_arc(
        self, c: np.ndarray, xd: np.ndarray, yd: np.ndarray, r: float, t0: float, t1: float, reverse: bool
    ) -> None:
        """A circular arc in (u, v): c + r (cos t xd + sin t yd) for t from t0 to t1 (backwards when
        `reverse`), by 10 nodes per quarter turn."""
        pieces = max(1, int(np.ceil((t1 - t0) / self._QUARTER)))
        t, w = _span_nodes(np.linspace(t0, t1, pieces + 1), 10)
        cos, sin = np.cos(t)[:, None], np.sin(t)[:, None]
        uvd = np.column_stack([c + r * (cos * xd + sin * yd), r * (-sin * xd + cos * yd)])
        uvd[:, 2:] *= (-w if reverse else w)[:, None]
        self.nodes.append(uvd)

    def add_arcs(self, arcs: np.ndarray, reverse: np.ndarray) -> None:
        """Circular arcs in (u, v), as `add_arc` for each, in one pass: rows (cu, cv, xu, xv, yu, yv,
        r, t0, t1) of c + r (cos t x + sin t y), with `reverse` (bool) per row."""
        t0, t1 = arcs[:, 7], arcs[:, 8]
        pieces = np.maximum(1, np.ceil((t1 - t0) / self._QUARTER)).astype(int)
        x, w = gauss(10)
        owner = np.repeat(np.arange(len(arcs)), pieces)
        first = np.repeat(np.cumsum(pieces) - pieces, pieces)
        k = np.arange(len(owner)) - first  # the piece's number within its arc
        h = ((t1 - t0) / pieces)[owner]
        a = t0[owner] + k * h
        t = (a[:, None] + h[:, None] * x[None, :]).ravel()
        wt = (h[:, None] * w[None, :]).ravel()
        row = arcs[np.repeat(owner, len(x))]
        wt = np.where(reverse[np.repeat(owner, len(x))], -wt, wt)
        r = row[:, 6]
        cos, sin = r * np.cos(t), r * np.sin(t)
        uvd = np.empty((len(t), 4))
        uvd[:, 0] = row[:, 0] + cos * row[:, 2] + sin * row[:, 4]
        uvd[:, 1] = row[:, 1] + cos * row[:, 3] + sin * row[:, 5]
        uvd[:, 2] = (-sin * row[:, 2] + cos * row[:, 4]) * wt
        uvd[:, 3] = (-sin * row[:, 3] + cos * row[:, 5]) * wt
        self.nodes.append(uvd)

    def measured_lines(
        self, angular_u: bool, angular_v: bool, inner_v: bool
    ) -> tuple[list[tuple[float, float, float, float]], bool]:
        """The lines that carry a measure (a line along the inner parameter adds nothing: its dv, or
        du, is zero), the closures of free-form loops included; and whether one rule on each of them
        will do (no knots to cut at, and none sweeps more than a quarter turn)."""
        if self.free_form:
            self.lines.extend(self._gaps())
        lines = [s for s in self.lines if (s[2] != s[0] if inner_v else s[3] != s[1])]
        if lines and not (len(self.breaks[0]) or len(self.breaks[1])):
            reach = max(
                max(abs(s[2] - s[0]) for s in lines) if angular_u else 0.0,
                max(abs(s[3] - s[1]) for s in lines) if angular_v else 0.0,
            )
            return lines, reach <= self._QUARTER * (1 + 1e-9)
        return lines, False

    def arrays(
        self,
        angular_u: bool,
        angular_v: bool,
        lines: list[tuple[float, float, float, float]],
        one_rule: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All nodes (u, v, du, dv), with those of `lines` (`measured_lines`): `one_rule` when one
        rule each will do (`_one_rule_nodes`, for many faces at once), else lines that sweep an angle
        split in quarter turns and lines cut where they cross a surface knot (`breaks`)."""
        parts = list(self.nodes)
        if one_rule is not None:
            parts.append(one_rule)
            lines = []
        if lines:
            seg = np.array(lines)
            d = seg[:, 2:] - seg[:, :2]
            span = np.zeros(len(seg))
            if angular_u:
                span = np.maximum(span, np.abs(d[:, 0]))
            if angular_v:
                span = np.maximum(span, np.abs(d[:, 1]))
            pieces = np.maximum(1, np.ceil(span / self._QUARTER - 1e-9)).astype(int)
            crossing = np.zeros(len(seg), dtype=bool)
            for k, knots in enumerate(self.breaks):
                if len(knots):
                    lo = np.minimum(seg[:, k], seg[:, k + 2])
                    hi = np.maximum(seg[:, k], seg[:, k + 2])
                    crossing |= ((knots[None, :] > lo[:, None]) & (knots[None, :] < hi[:, None])).any(axis=1)
            x, w = self.line_nodes
            simple = (pieces == 1) & ~crossing
            if simple.any():  # one piece each: all at once
                sd, s0 = d[simple], seg[simple, :2]
                pts = s0[:, None, :] + x[None, :, None] * sd[:, None, :]
                der = w[None, :, None] * sd[:, None, :]
                parts.append(np.concatenate([pts, der], axis=2).reshape(-1, 4))
            for i in np.flatnonzero(~simple):
                cuts = [np.linspace(0.0, 1.0, pieces[i] + 1)]
                for k, knots in enumerate(self.breaks):
                    if len(knots) and d[i, k] != 0:
                        f = (knots - seg[i, k]) / d[i, k]
                        cuts.append(f[(f > 0) & (f < 1)])
                t, wt = _span_nodes(np.unique(np.concatenate(cuts)), len(x))
                pts = seg[i, :2] + t[:, None] * d[i]
                parts.append(np.column_stack([pts, wt[:, None] * d[i]]))
        if not parts:
            return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)
        a = np.vstack(parts).T if len(parts) > 1 else parts[0].T
        return a[0], a[1], a[2], a[3]

    def _gaps(self) -> list[tuple[float, float, float, float]]:
        """Straight closures from each pcurve's end to the nearest start: free-form pcurves meet only
        within the vertices' tolerance, and Green's theorem wants closed loops."""
        ends = np.array(self.ends)
        gap = np.linalg.norm(ends[:, None, 2:] - ends[None, :, :2], axis=2)
        nearest = np.argmin(gap, axis=1)
        return [(*ends[i, 2:], *ends[j, :2]) for i, j in enumerate(nearest) if gap[i, j] > 0]


def _poles(curve: Geom2d_BSplineCurve) -> list[tuple[float, float]]:
    """A 2-D B-spline's poles, (u, v) each."""
    return [curve.Pole(i).Coord() for i in range(1, curve.NbPoles() + 1)]


def _straight(poles: list[tuple[float, float]], tol: float = 1e-12) -> bool:
    """Whether a 2-D B-spline's poles lie on one line (to `tol` relative to their extent): then so does
    the curve, and a loop integral along it needs only its ends. (Plain floats: the poles are few, and
    numpy's dispatch on arrays this short costs more than the arithmetic.)"""
    (x0, y0), (x1, y1) = poles[0], poles[-1]
    dx, dy = x1 - x0, y1 - y0
    length = float(np.hypot(dx, dy))
    xs, ys = zip(*poles, strict=True)
    bound = tol * max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    if length <= bound:
        return False
    # every pole's offset within the bound (stops at the first one beyond it)
    return all(abs((x - x0) * dy - (y - y0) * dx) / length <= bound for x, y in poles)


def _span_nodes(bounds: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights, n on each interval between consecutive `bounds`."""
    x, w = gauss(n)
    h = np.diff(bounds)
    return (bounds[:-1, None] + h[:, None] * x[None, :]).ravel(), (h[:, None] * w[None, :]).ravel()


@dataclass
class _PcurveJob:
    """A B-spline pcurve waiting for its nodes: the face's boundary, its slot in `nodes`, the
    curve as plain data (flat knots, poles (n, 2), weights or None) and its range and sense."""

    uv: _UVBoundary
    slot: int
    knots: np.ndarray
    degree: int
    poles: np.ndarray
    weights: np.ndarray | None
    t0: float
    t1: float
    reverse: bool


class _PcurveBatch:
    """The non-periodic B-spline pcurves of a part, read from the kernel face by face and evaluated
    in numpy all at once (`run`): curves of one degree and kind share one `CurveTable`."""

    def __init__(self) -> None:
        self.jobs: list[_PcurveJob] = []

    def add(
        self, uv: _UVBoundary, curve: Geom2d_BSplineCurve, poles: np.ndarray, t0: float, t1: float, reverse: bool
    ) -> None:
        """Read the curve (poles (n, 2) given) and keep a slot for its nodes in `uv.nodes`."""
        seq = curve.KnotSequence()
        knots = np.array([seq.Value(i) for i in range(seq.Lower(), seq.Upper() + 1)])
        n = len(poles)
        weights = np.array([curve.Weight(i) for i in range(1, n + 1)]) if curve.IsRational() else None
        self.jobs.append(_PcurveJob(uv, len(uv.nodes), knots, curve.Degree(), poles, weights, t0, t1, reverse))
        uv.nodes.append(_NO_NODES)

    def run(self) -> None:
        """Gauss-Legendre nodes on every waiting pcurve, into its face's `nodes` (u, v, du, dv with
        the weights): the rule restarts at the curve's own knots and where the curve crosses one of
        the surface's knots in u or v (the integrand is smooth only between those)."""
        jobs, self.jobs = self.jobs, []
        if not jobs:
            return
        evaluate = self._evaluator(jobs)
        bounds = []
        for job in jobs:
            k = job.knots
            b = np.concatenate([[job.t0], k[(k > job.t0) & (k < job.t1)], [job.t1]])  # sorted: the knots are
            bounds.append(b[np.concatenate([[True], b[1:] != b[:-1]])])  # without repeats (np.unique)
        crossing = [i for i, job in enumerate(jobs) if len(job.uv.breaks[0]) or len(job.uv.breaks[1])]
        if crossing:
            ids = np.array(crossing)
            found = _crossings(
                lambda rows, t: evaluate(ids[rows], t)[0],
                [bounds[i] for i in crossing],
                [jobs[i].uv.breaks for i in crossing],
            )
            for i, f in zip(crossing, found, strict=True):
                bounds[i] = np.unique(np.concatenate([bounds[i], f]))
        ts, ws = [], []
        for job, b in zip(jobs, bounds, strict=True):
            nodes = job.uv.span_nodes
            if len(b) > 8:  # short pieces: fewer nodes on each keep the same precision
                nodes = max(4, nodes // 2)
            t, w = _span_nodes(b, nodes + 4 if job.weights is not None else nodes)
            ts.append(t)
            ws.append(-w if job.reverse else w)
        counts = [len(t) for t in ts]
        pts, der = evaluate(np.repeat(np.arange(len(jobs)), counts), np.concatenate(ts))
        uvd_all = np.column_stack([pts, der * np.concatenate(ws)[:, None]])
        for job, uvd in zip(jobs, _pieces(uvd_all, counts), strict=True):
            job.uv.nodes[job.slot] = uvd

    @staticmethod
    def _evaluator(jobs: list[_PcurveJob]) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """evaluate(rows, t): the points and first derivatives (k, 2) of curve jobs[rows[i]] at t[i]."""
        groups: dict[tuple[int, bool], list[int]] = {}
        for i, job in enumerate(jobs):
            groups.setdefault((job.degree, job.weights is not None), []).append(i)
        tables = []
        where = np.empty(len(jobs), dtype=np.int64)  # each job's table, and its row in that table
        row_of = np.empty(len(jobs), dtype=np.int64)
        for g, ((degree, rational), members) in enumerate(groups.items()):
            sub = [jobs[i] for i in members]
            weights = [need(j.weights, "weights") for j in sub] if rational else None
            tables.append(CurveTable([j.knots for j in sub], degree, [j.poles for j in sub], weights))
            where[members] = g
            row_of[members] = np.arange(len(members))

        def evaluate(rows: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            if len(tables) == 1:
                return tables[0](row_of[rows], t)
            pts, der = np.empty((len(t), 2)), np.empty((len(t), 2))
            table = where[rows]
            for g, tab in enumerate(tables):
                sel = np.flatnonzero(table == g)
                if len(sel):
                    pts[sel], der[sel] = tab(row_of[rows[sel]], t[sel])
            return pts, der

        return evaluate


#: a surface without knots to cut its boundary at
_NO_BREAKS = np.zeros(0)
_NO_BREAKS.flags.writeable = False
#: a slot for nodes still to compute
_NO_NODES = np.zeros((0, 4))
_NO_NODES.flags.writeable = False


def _crossings(
    points: Callable[[np.ndarray, np.ndarray], np.ndarray],
    bounds: list[np.ndarray],
    breaks: list[tuple[np.ndarray, np.ndarray]],
) -> list[np.ndarray]:
    """For each of several curves (`points(rows, t)` -> (k, 2): curve rows[i] at t[i]), the parameters
    where it crosses u = b or v = b for the b in its `breaks`, bracketed on a grid of 8 samples per
    interval of its `bounds` and found by bisection; all curves' brackets at once, each curve's
    iteration stopping when all of its own have converged."""
    steps = np.linspace(0.0, 1.0, 9)
    grids = [np.unique((b[:-1, None] + np.diff(b)[:, None] * steps[None, :]).ravel()) for b in bounds]
    counts = [len(g) for g in grids]
    every = points(np.repeat(np.arange(len(grids)), counts), np.concatenate(grids))
    brackets: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for c, (grid, values, brk) in enumerate(zip(grids, _pieces(every, counts), breaks, strict=True)):
        at: list[np.ndarray] = []  # grid indices where the curve crosses a break, before the crossing
        axis: list[np.ndarray] = []
        level: list[np.ndarray] = []
        for k in (0, 1):
            if len(brk[k]):  # every break of this parameter at once: (grid, breaks) sides
                side = values[:, k, None] > brk[k][None, :]
                before, which = np.nonzero(side[1:] != side[:-1])
                at.append(before)
                axis.append(np.full(len(before), k))
                level.append(brk[k][which])
        before = np.concatenate(at) if at else np.zeros(0, dtype=np.int64)
        if len(before):
            ax, lv = np.concatenate(axis), np.concatenate(level)
            # the bracket's ends, as sampled on the grid
            f_lo, f_hi = values[before, ax] - lv, values[before + 1, ax] - lv
            brackets.append((np.full(len(before), c), grid[before], grid[before + 1], ax, lv, np.stack([f_lo, f_hi])))
    out = [np.zeros(0) for _ in bounds]
    if not brackets:
        return out
    curve = np.concatenate([b[0] for b in brackets])
    lo, hi = np.concatenate([b[1] for b in brackets]), np.concatenate([b[2] for b in brackets])
    ax, lv = np.concatenate([b[3] for b in brackets]), np.concatenate([b[4] for b in brackets])
    f = np.concatenate([b[5] for b in brackets], axis=1)
    f_lo, f_hi = f[0], f[1]
    t = 0.5 * (lo + hi)
    live = np.arange(len(lo))  # the brackets of the curves still iterating
    for _ in range(60):  # regula falsi, Illinois variant: the curve is smooth inside each bracket
        a, b, fa, fb, axis_, level_ = lo[live], hi[live], f_lo[live], f_hi[live], ax[live], lv[live]
        denom = fb - fa
        tl = np.where(denom != 0, b - fb * (b - a) / np.where(denom != 0, denom, 1.0), 0.5 * (a + b))
        tl = np.minimum(np.maximum(tl, np.minimum(a, b)), np.maximum(a, b))  # into the bracket
        f_t = points(curve[live], tl)[np.arange(len(live)), axis_] - level_
        t[live] = tl
        failing = np.abs(f_t) > 1e-14 * (1.0 + np.abs(level_))
        if not failing.any():
            break
        going = np.isin(curve[live], curve[live][failing])  # a curve stops when all its brackets are done
        same = np.sign(f_t) == np.sign(fb)
        # the end that moves takes the new value; the one that stays is halved (Illinois)
        f_lo[live] = np.where(same, 0.5 * fa, fb)
        lo[live] = np.where(same, a, b)
        hi[live], f_hi[live] = tl, f_t
        live = live[going]
    for c in np.unique(curve).tolist():
        out[c] = t[curve == c]
    return out


def _wire_loop(
    wire: TopoDS_Wire,
    face: TopoDS_Face,
    face_index: int,
    face_reversed: bool,
    sampler: _EdgeSampler,
    outer: bool,
    uses: list[tuple[int, bool, TopoDS_Edge]],
) -> LoopRec:
    """One boundary loop of `face` in order. Each edge's use is appended to `uses`: its index,
    whether the forward face runs it backwards (its own orientation, turned once more when the face
    is reversed: the side the material is on), and the edge itself; each edge's record gets
    `face_index` among its faces (once). The loop's points are filled in later, for all loops at
    once (`_EdgeSampler.fill_loops`)."""
    edges: list[int] = []
    travel: list[bool] = []
    add, records, record = sampler.map.Add, sampler.records, sampler.record
    exp = BRepTools_WireExplorer(wire, face)
    while exp.More():
        edge = exp.Current()
        index = add(edge)  # the edge's index, new or not
        rec = records.get(index)
        if rec is None:
            rec = record(edge, index)
        faces = rec.faces
        if not faces or faces[-1] != face_index:
            faces.append(face_index)
        edges.append(index)
        travel.append(exp.Orientation().value == _REVERSED)
        uses.append((index, (edge.Orientation().value == _REVERSED) != face_reversed, edge))
        exp.Next()
    loop = LoopRec(outer, edges, _NO_POINTS)
    sampler.loops.append((loop, travel))  # `_face_record` puts the face's outer loop first
    return loop


def _in_travel_order(
    uses: list[list[tuple[int, bool, TopoDS_Edge]]], sampler: _EdgeSampler
) -> list[list[tuple[int, bool, TopoDS_Edge]]]:
    """Each loop's uses in the order the forward face travels them: the wire explorer's order, or
    its reverse when every edge runs against it."""
    out = []
    for loop in uses:
        if len(loop) > 1:
            (a0, b0), (a1, b1) = (_ends(index, sampler, backwards) for index, backwards, _ in loop[:2])
            if math.dist(b0, a1) > math.dist(b1, a0):
                loop = loop[::-1]
        out.append(loop)
    return out


def _on_circle(c: Vec3, xd: Vec3, yd: Vec3, r: float, t: float) -> Vec3:
    """The point at angle t of the circle c + r (cos t xd + sin t yd)."""
    ct, st = r * math.cos(t), r * math.sin(t)
    return (c[0] + ct * xd[0] + st * yd[0], c[1] + ct * xd[1] + st * yd[1], c[2] + ct * xd[2] + st * yd[2])


def _ends(index: int, sampler: _EdgeSampler, backwards: bool = False) -> tuple[Vec3, Vec3]:
    """The first and last point of a line, circle or degenerate edge (kernel units), swapped when
    `backwards`."""
    if index in sampler.lines:
        a, b = sampler.lines[index]
    elif index in sampler.poles:
        a = b = sampler.poles[index]
    else:
        c, xd, yd, _axis, r, t0, t1 = sampler.circles[index]
        a, b = _on_circle(c, xd, yd, r, t0), _on_circle(c, xd, yd, r, t1)
    return (b, a) if backwards else (a, b)


def _sub_dot(p: Vec3, o: Vec3, e: Vec3) -> float:
    """(p - o) . e for 3-vectors as float tuples."""
    return (p[0] - o[0]) * e[0] + (p[1] - o[1]) * e[1] + (p[2] - o[2]) * e[2]


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _walk_loop(
    loop: list[tuple[int, bool, TopoDS_Edge]],
    sampler: _EdgeSampler,
    loc: Vec3,
    ex: Vec3,
    ey: Vec3,
    ez: Vec3,
    axial: float,
    turn: float,
) -> list[tuple[float, float, float, float]] | None:
    """One loop of a cylinder or cone face in (u, v), from its first vertex; None when an edge is
    neither a generator nor a parallel, or when the loop does not close (it winds about the axis).

    A cone's apex (a degenerate edge) is a parallel of radius zero whose sweep the 3-D geometry
    does not give: it is the one that closes the loop (the edges after it are shifted in u by what
    the loop lacks). A generator's u is taken at its end away from the axis (at the apex every u is
    the same point)."""

    def at(p: Vec3) -> tuple[float, float]:
        return math.atan2(_sub_dot(p, loc, ey), _sub_dot(p, loc, ex)), _sub_dot(p, loc, ez) / axial

    degenerate = [index in sampler.poles for index, _, _ in loop]
    if all(degenerate) or sum(degenerate) > 1:
        return None
    first = degenerate.index(False)
    loop = loop[first:] + loop[:first]  # start on an edge that fixes u
    out: list[tuple[float, float, float, float]] = []
    u = v = u0 = v0 = 0.0
    pole_at: int | None = None  # where the apex comes in `out`
    for k, (index, reverse, _) in enumerate(loop):
        if index in sampler.poles:
            pole_at = len(out)
            continue
        if index in sampler.lines:
            a, b = sampler.lines[index]
            start, end = (b, a) if reverse else (a, b)
            xs, ys = _sub_dot(start, loc, ex), _sub_dot(start, loc, ey)
            xe, ye = _sub_dot(end, loc, ex), _sub_dot(end, loc, ey)
            su = math.atan2(ys, xs) if math.hypot(xs, ys) >= math.hypot(xe, ye) else math.atan2(ye, xe)
            sv = _sub_dot(start, loc, ez) / axial
            if k == 0:
                u, v = u0, v0 = su, sv
            elif abs(_wrap(su - u)) > 1e-9 or abs(sv - v) > 1e-7:
                return None
            v_end = _sub_dot(end, loc, ez) / axial
            out.append((u, v, u, v_end))
            v = v_end
            continue
        c, xd, yd, axis, r, t0, t1 = sampler.circles[index]
        along = _dot(axis, ez)
        if abs(abs(along) - 1.0) > 1e-9:
            return None  # not a parallel
        su, sv = at(_on_circle(c, xd, yd, r, t1 if reverse else t0))
        if k == 0:
            u, v = u0, v0 = su, sv
        elif abs(_wrap(su - u)) > 1e-9 or abs(sv - v) > 1e-7:
            return None
        sweep = (t1 - t0) * math.copysign(1.0, along) * turn * (-1.0 if reverse else 1.0)
        out.append((u, v, u + sweep, v))
        u += sweep
    if pole_at is not None and u != u0:
        # the apex sweeps what closes the loop: the edges after it move by that much in u
        shift = u0 - u
        apex_v = out[pole_at - 1][3] if pole_at > 0 else v0
        after = [(a0 + shift, b0, a1 + shift, b1) for a0, b0, a1, b1 in out[pole_at:]]
        start_u = out[pole_at - 1][2] if pole_at > 0 else u0
        out = [*out[:pole_at], (start_u, apex_v, start_u + shift, apex_v), *after]
        u = u0
    if abs(u - u0) > 1e-9 or abs(v - v0) > 1e-7:
        return None  # a loop that winds around the axis: the domain needs its seam
    return out


def _wrap(a: float) -> float:
    """An angle difference brought into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def _walk_boundary(
    uv: _UVBoundary,
    kind: str,
    frame: Frame | BSplineSurface | SurfaceEvaluator,
    uses: list[list[tuple[int, bool, TopoDS_Edge]]],
    sampler: _EdgeSampler,
) -> bool:
    """The face's boundary in (u, v) straight from its 3-D edges, without the kernel's pcurves: on a
    plane by projection, on a cylinder or cone by walking each loop from its first vertex (a line is
    a generator at constant u, a circle a parallel at constant v that turns u by its own sweep).
    Only for loops of lines and circles; False (nothing added) when the face needs its pcurves."""
    if kind not in ("plane", "cylinder", "cone") or not isinstance(frame, Frame):
        return False
    walkable = sampler.walkable
    if not all(i in walkable for loop in uses for i, _, _ in loop):
        return False
    lines: list[tuple[float, float, float, float]] = []
    arcs: list[tuple[float, float, float, float, float, float, float, float, float, bool]] = []
    loc, ex, ey, ez = (tuple(a.tolist()) for a in (frame.loc, frame.x, frame.y, frame.z))
    if kind == "plane":
        for loop in uses:
            for index, reverse, _ in loop:
                if index in sampler.lines:
                    a, b = sampler.lines[index]
                    if reverse:
                        a, b = b, a
                    lines.append(
                        (_sub_dot(a, loc, ex), _sub_dot(a, loc, ey), _sub_dot(b, loc, ex), _sub_dot(b, loc, ey))
                    )
                elif index in sampler.circles:
                    c, xd, yd, _axis, r, t0, t1 = sampler.circles[index]
                    arcs.append(
                        (
                            _sub_dot(c, loc, ex),
                            _sub_dot(c, loc, ey),
                            _dot(xd, ex),
                            _dot(xd, ey),
                            _dot(yd, ex),
                            _dot(yd, ey),
                            r,
                            t0,
                            t1,
                            reverse,
                        )
                    )
                else:
                    return False
    else:
        axial = 1.0 if kind == "cylinder" else math.cos(frame.angle)  # v per unit of height
        # u turns about +z or -z: the sign of (x cross y) . z
        turn = math.copysign(
            1.0,
            (ex[1] * ey[2] - ex[2] * ey[1]) * ez[0]
            + (ex[2] * ey[0] - ex[0] * ey[2]) * ez[1]
            + (ex[0] * ey[1] - ex[1] * ey[0]) * ez[2],
        )

        for loop in _in_travel_order(uses, sampler):
            walked = _walk_loop(loop, sampler, loc, ex, ey, ez, axial, turn)
            if walked is None:
                return False
            lines.extend(walked)
    uv.lines.extend(lines)
    uv.ends.extend(lines)
    if arcs:
        uv.add_arcs(np.array([a[:9] for a in arcs]), np.array([a[9] for a in arcs]))
    return True


def _as_analytic(surface: Geom_Surface) -> tuple[FaceKind, _AnalyticSurface] | None:
    """A B-spline / offset surface converted to its analytic form when it is one, else None."""
    planar = GeomLib_IsPlanarSurface(surface, _ANALYTIC_TOL_MM)
    if planar.IsPlanar():
        return "plane", planar.Plan()
    conv = GeomConvert_SurfToAnaSurf(surface)
    analytic = conv.ConvertToAnalytical(_ANALYTIC_TOL_MM)
    if analytic is None:
        return None
    ad = GeomAdaptor_Surface(analytic)
    t = ad.GetType().value
    if t == _PLANE:
        return "plane", ad.Plane()
    if t == _CYLINDER:
        return "cylinder", ad.Cylinder()
    if t == _CONE:
        return "cone", ad.Cone()
    if t == _TORUS:
        return "torus", ad.Torus()
    if t == _SPHERE:
        return "sphere", ad.Sphere()
    return None


def _frame(position: gp_Ax3, **extra: float) -> Frame:
    """The frame of a kernel position: its origin and axes read once, as one (4, 3) table whose
    rows the frame holds."""
    rows = np.array(
        (
            position.Location().Coord(),
            position.XDirection().Coord(),
            position.YDirection().Coord(),
            position.Direction().Coord(),
        )
    )
    return Frame(rows[0], rows[1], rows[2], rows[3], **extra)


def _node_rule(kind: SurfaceKind, geometry: Frame | BSplineSurface | SurfaceEvaluator) -> str:
    """Which boundary rule a face takes: its kind, "rational" for a rational B-spline surface."""
    if isinstance(geometry, BSplineSurface) and geometry.rational:
        return "rational"
    return kind


def _inner_knots(knots: np.ndarray) -> np.ndarray:
    k = np.unique(knots)
    return k[1:-1]


def _intervals(adaptor: BRepAdaptor_Surface, along_u: bool) -> np.ndarray:
    """The interior bounds of a surface's smooth pieces in u (or v), by the kernel."""
    n = adaptor.NbUIntervals(GeomAbs_CN) if along_u else adaptor.NbVIntervals(GeomAbs_CN)
    bounds = TColStd_Array1OfReal(1, n + 1)
    if along_u:
        adaptor.UIntervals(bounds, GeomAbs_CN)
    else:
        adaptor.VIntervals(bounds, GeomAbs_CN)
    return np.array([bounds.Value(i) for i in range(2, n + 1)])


class _KernelSurface:
    """Any other surface, evaluated by the kernel one point at a time (slow: for rare faces)."""

    def __init__(self, adaptor: BRepAdaptor_Surface) -> None:
        self.adaptor = adaptor

    def __call__(self, s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = np.empty((*s.shape, 3, 3))
        p, du, dv = gp_Pnt(), gp_Vec(), gp_Vec()
        flat = out.reshape(-1, 3, 3)
        for k, (a, b) in enumerate(zip(s.ravel(), v.ravel(), strict=True)):
            self.adaptor.D1(float(a), float(b), p, du, dv)
            flat[k] = (p.Coord(), du.Coord(), dv.Coord())
        return out[..., 0, :], out[..., 1, :], out[..., 2, :]


def _bspline_surface(b: Geom_BSplineSurface) -> BSplineSurface:
    """The poles, knots and degrees of a B-spline surface (the adaptor's: the face's location applied)."""
    nu, nv = b.NbUPoles(), b.NbVPoles()
    poles = np.empty((nu, nv, 4))
    rational = b.IsURational() or b.IsVRational()
    for i in range(1, nu + 1):
        for j in range(1, nv + 1):
            w = b.Weight(i, j) if rational else 1.0
            x, y, z = b.Pole(i, j).Coord()
            poles[i - 1, j - 1] = (w * x, w * y, w * z, w)
    uk, vk = b.UKnotSequence(), b.VKnotSequence()
    tu = np.array([uk.Value(i) for i in range(uk.Lower(), uk.Upper() + 1)])
    tv = np.array([vk.Value(i) for i in range(vk.Lower(), vk.Upper() + 1)])
    return BSplineSurface(tu, tv, b.UDegree(), b.VDegree(), poles)


#: 3-D edges whose pcurves on a surface of this kind are straight lines in (u, v)
_STRAIGHT_ON = {"plane": ("line",), "cylinder": ("line", "circle"), "cone": ("line", "circle")}


#: the surface types by their kernel number (`GeomAbs_SurfaceType.value`): one dispatch per face
_PLANE, _CYLINDER, _CONE, _SPHERE, _TORUS = (
    int(t.value) for t in (GeomAbs_Plane, GeomAbs_Cylinder, GeomAbs_Cone, GeomAbs_Sphere, GeomAbs_Torus)
)
_BSPLINE_SURFACE = int(GeomAbs_BSplineSurface.value)
_FREE_FORM_SURFACES = {int(t.value) for t in (GeomAbs_BSplineSurface, GeomAbs_BezierSurface, GeomAbs_OffsetSurface)}
_REVOLUTION_SURFACE = int(GeomAbs_SurfaceOfRevolution.value)
_REVERSED = int(TopAbs_REVERSED.value)


@dataclass
class _PendingBoundary:
    """A face's boundary whose B-spline pcurves wait in the part's `_PcurveBatch`: `finish` (after
    the batch ran) gives its `FaceBoundary`."""

    uv: _UVBoundary
    angular: tuple[bool, bool]
    inner_v: bool  # the lines' rule along v (see `_UVBoundary.arrays`)
    kind: SurfaceKind
    geometry: Frame | BSplineSurface | SurfaceEvaluator
    sense: float
    inner: Literal["u", "v"]
    breaks: np.ndarray

    def finish(self, lines: list[tuple[float, float, float, float]], one_rule: np.ndarray | None) -> FaceBoundary:
        """The boundary, given its `measured_lines` and their nodes when one rule each does."""
        u, v, du, dv = self.uv.arrays(*self.angular, lines, one_rule)
        return FaceBoundary(self.kind, self.geometry, self.sense, u, v, du, dv, self.inner, self.breaks)


def _one_rule_nodes(lines: np.ndarray, x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Gauss-Legendre nodes (x, w on [0, 1]) on straight lines (u0, v0, u1, v1) in (u, v), one rule
    each: (len(lines) * len(x), 4) rows (u, v, du, dv) with the weights, line after line."""
    d = lines[:, 2:] - lines[:, :2]
    uvd = np.empty((len(lines), len(x), 4))
    uvd[:, :, :2] = lines[:, None, :2] + x[None, :, None] * d[:, None, :]
    uvd[:, :, 2:] = w[None, :, None] * d[:, None, :]
    return uvd.reshape(-1, 4)


def _finish_boundaries(pending: list[_PendingBoundary]) -> list[FaceBoundary]:
    """Every face's `FaceBoundary`, the lines that take one rule each done for all faces at once
    (per rule)."""
    planned = [p.uv.measured_lines(*p.angular, p.inner_v) for p in pending]
    by_rule: dict[int, list[int]] = {}
    for i, (_, quick) in enumerate(planned):
        if quick:
            by_rule.setdefault(len(pending[i].uv.line_nodes[0]), []).append(i)
    one_rule: list[np.ndarray | None] = [None] * len(pending)
    for n, members in by_rule.items():
        x, w = pending[members[0]].uv.line_nodes
        nodes = _one_rule_nodes(np.array([s for i in members for s in planned[i][0]]), x, w)
        counts = [n * len(planned[i][0]) for i in members]
        for i, part in zip(members, _pieces(nodes, counts), strict=True):
            one_rule[i] = part
    return [p.finish(lines, one_rule[i]) for i, (p, (lines, _)) in enumerate(zip(pending, planned, strict=True))]


def _face_record(
    index: int, face: TopoDS_Face, sampler: _EdgeSampler, batch: _PcurveBatch
) -> tuple[FaceRec, _PendingBoundary]:
    adaptor = BRepAdaptor_Surface(face, False)
    stype = adaptor.GetType().value
    reversed_face = face.Orientation().value == _REVERSED
    # The surface, read once: its frame for the integrals (`cad.integrals`) and what the record
    # keeps of it (axis, radii).
    breaks_u = breaks_v = _NO_BREAKS
    geometry: Frame | BSplineSurface | SurfaceEvaluator
    analytic: tuple[FaceKind, _AnalyticSurface] | None = None
    if stype == _PLANE:
        position = adaptor.Plane().Position()
        kind: SurfaceKind = "plane"
        geometry = frame = _frame(position)
        # S_u x S_v is the frame's z for a right-handed frame, -z for a left-handed one
        sample = frame.loc * MM
        normal = frame.z if position.Direct() != reversed_face else -frame.z
    else:
        if stype == _CYLINDER:
            g = adaptor.Cylinder()
            kind, geometry = "cylinder", _frame(g.Position(), radius=g.Radius())
        elif stype == _CONE:
            g = adaptor.Cone()
            kind, geometry = "cone", _frame(g.Position(), radius=g.RefRadius(), angle=g.SemiAngle())
        elif stype == _SPHERE:
            g = adaptor.Sphere()
            kind, geometry = "sphere", _frame(g.Position(), radius=g.Radius())
        elif stype == _TORUS:
            g = adaptor.Torus()
            kind, geometry = "torus", _frame(g.Position(), radius=g.MajorRadius(), minor=g.MinorRadius())
        else:
            kind, geometry = "kernel", _KernelSurface(adaptor)
            if stype == _BSPLINE_SURFACE:
                b = adaptor.BSpline()
                if not (b.IsUPeriodic() or b.IsVPeriodic()):
                    geometry = _bspline_surface(b)
                    kind = "bspline"
                    breaks_u, breaks_v = _inner_knots(geometry.tu), _inner_knots(geometry.tv)
            if kind == "kernel":
                breaks_u, breaks_v = _intervals(adaptor, True), _intervals(adaptor, False)
            if stype in _FREE_FORM_SURFACES:
                analytic = _as_analytic(BRep_Tool.Surface_s(face))
        # the normal at the middle of the face's parameter box
        u0, u1, v0, v1 = BRepTools.UVBounds_s(face)
        props = BRepLProp_SLProps(adaptor, 0.5 * (u0 + u1), 0.5 * (v0 + v1), 1, 1e-9)
        sample = _pnt(props.Value()) * MM
        normal = _dir(props.Normal()) if props.IsNormalDefined() else np.zeros(3)
        if reversed_face:
            normal = -normal
    uv = _UVBoundary(_node_rule(kind, geometry), breaks_u, breaks_v, batch)
    wires = []
    exp = TopExp_Explorer(face, TopAbs_WIRE)
    while exp.More():
        wires.append(TopoDS.Wire_s(exp.Current()))
        exp.Next()
    # the kernel's outer wire is the only one where there is one (`BRepTools::OuterWire`)
    outer_wire = BRepTools.OuterWire_s(face) if len(wires) > 1 else None
    loops: list[LoopRec] = []
    uses: list[list[tuple[int, bool, TopoDS_Edge]]] = []
    for wire in wires:
        uses.append([])
        outer = outer_wire is None or wire.IsSame(outer_wire)
        loops.append(_wire_loop(wire, face, index, reversed_face, sampler, outer, uses[-1]))
    if not _walk_boundary(uv, kind, geometry, uses, sampler):
        # The pcurves, as the forward face sees them: an edge's own orientation, turned once more
        # when the face is reversed.
        forward = TopoDS.Face_s(face.Oriented(TopAbs_FORWARD))
        for loop in uses:
            for edge_index, backwards, edge in loop:
                on_forward = TopoDS.Edge_s(edge.Reversed()) if reversed_face else edge
                is_analytic = edge_index in sampler.lines or edge_index in sampler.circles
                straight = is_analytic and sampler.records[edge_index].kind in uv.straight_kinds
                uv.add(on_forward, forward, backwards, straight)
    if len(loops) > 1:
        loops.sort(key=lambda lp: not lp.outer)
        # the face's loops in the same order in the sampler's list (the last ones): its boundary is
        # then one slice of all the points (`brep_records`)
        order = {id(lp): k for k, lp in enumerate(loops)}
        mine = sampler.loops[-len(loops) :]
        mine.sort(key=lambda x: order[id(x[0])])
        sampler.loops[-len(loops) :] = mine
    angular = kind in ("cylinder", "cone", "sphere", "torus"), kind in ("sphere", "torus")
    inner_v = len(breaks_v) < len(breaks_u)  # the inner rule restarts at each knot: the fewer, the cheaper
    boundary = _PendingBoundary(
        uv,
        angular,
        inner_v and kind != "plane",
        kind,
        geometry,
        -1.0 if reversed_face else 1.0,
        "v" if inner_v else "u",
        breaks_v if inner_v else breaks_u,
    )

    rec = FaceRec(index, "other", 0.0, np.zeros(3), sample, normal, loops)
    if kind == "plane":
        # The plane's outward normal: the sign of the sampled face normal (it accounts for the
        # face's orientation and a left-handed plane frame alike); here the sampled normal is the
        # frame's z or its opposite already.
        rec.kind = "plane"
        rec.axis_point = sample
        return rec, boundary
    if isinstance(geometry, Frame):  # cylinder, cone, sphere, torus: the record takes the frame's axis
        rec.kind = kind  # type: ignore[assignment]
        rec.axis_point = geometry.loc * MM
        rec.radius = geometry.radius * MM
        if kind == "sphere":
            return rec, boundary
        rec.axis_dir = geometry.z.copy()
        if kind == "cone":
            rec.half_angle = abs(geometry.angle)
            rec.apex = _pnt(adaptor.Cone().Apex()) * MM
        if kind != "torus":
            radial = sample - rec.axis_point
            radial -= (radial @ rec.axis_dir) * rec.axis_dir
            rec.concave = bool(normal @ radial < 0)
        return rec, boundary
    if stype == _REVOLUTION_SURFACE:
        ax = adaptor.AxeOfRevolution()
        rec.kind = "revolution"
        rec.axis_point = _pnt(ax.Location()) * MM
        rec.axis_dir = _dir(ax.Direction())
        return rec, boundary
    if analytic is None:
        return rec, boundary
    rec.kind, g = analytic
    face_kind = rec.kind
    if face_kind == "plane":
        n = _dir(g.Axis().Direction())
        # The plane's outward normal: the sign of the sampled face normal.
        if normal @ n < 0:
            n = -n
        rec.normal = n
        rec.axis_point = _pnt(g.Location()) * MM
        return rec, boundary
    if face_kind == "sphere":
        rec.axis_point = _pnt(g.Location()) * MM
        rec.radius = g.Radius() * MM
        return rec, boundary
    # gp_Cylinder, gp_Cone and gp_Torus all give their axis of revolution as Axis()
    ax = g.Axis()
    rec.axis_point = _pnt(ax.Location()) * MM
    rec.axis_dir = _dir(ax.Direction())
    if face_kind == "cylinder":
        rec.radius = g.Radius() * MM
    elif face_kind == "cone":
        rec.radius = g.RefRadius() * MM
        rec.half_angle = abs(g.SemiAngle())
        rec.apex = _pnt(g.Apex()) * MM
    elif face_kind == "torus":
        rec.radius = g.MajorRadius() * MM
    if face_kind in ("cylinder", "cone"):
        radial = sample - rec.axis_point
        radial -= (radial @ rec.axis_dir) * rec.axis_dir
        rec.concave = bool(normal @ radial < 0)
    return rec, boundary


def brep_records(shape: TopoDS_Shape, deflection_mm: float = 0.05) -> BrepRecords:
    """Face and edge records of a kernel shape (in kernel units) as plain numpy data in metres."""
    box = Bnd_Box()
    BRepBndLib.Add_s(shape, box, False)
    bb = np.array(box.Get()).reshape(2, 3)
    reference = 0.5 * (bb[0] + bb[1])
    sampler = _EdgeSampler(deflection_mm)
    batch = _PcurveBatch()
    faces: list[FaceRec] = []
    pending: list[_PendingBoundary] = []
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        face = TopoDS.Face_s(exp.Current())
        rec, boundary = _face_record(len(faces), face, sampler, batch)
        faces.append(rec)
        pending.append(boundary)
        exp.Next()
    batch.run()
    boundaries: list[FaceBoundary | None] = list(_finish_boundaries(pending))
    points = sampler.fill_loops()
    counts = np.zeros(len(faces), dtype=np.int64)
    at = 0
    for k, f in enumerate(faces):  # each face's boundary: its loops' points, one after the other
        n = sum(len(lp.points) for lp in f.loops)
        f.__dict__["boundary"] = points[at : at + n]  # `FaceRec.boundary`, set
        counts[k] = n
        at += n
    boxes = np.empty((len(faces), 2, 3))
    boxes[:, 0], boxes[:, 1] = np.inf, -np.inf
    some = counts > 0
    if some.any():
        starts = (np.cumsum(counts) - counts)[some]
        boxes[some, 0] = np.minimum.reduceat(points, starts, axis=0)
        boxes[some, 1] = np.maximum.reduceat(points, starts, axis=0)
    todo = [i for i, b in enumerate(boundaries) if b is not None]
    integrals = np.full((len(faces), N_TERMS), np.nan)
    if todo:
        integrals[todo] = face_integrals([boundaries[i] for i in todo], reference)  # type: ignore[misc]
    if np.isnan(integrals[:, 0]).any():
        bad = np.flatnonzero(np.isnan(integrals[:, 0]))
        raise ValueError(f"faces {bad.tolist()} have no boundary enclosing an area in their parameter space")
    area = integrals[:, 0]
    positive = area > 0
    centroids = np.tile(reference * MM, (len(faces), 1))
    centroids[positive] = (integrals[positive, 1:4] / area[positive, None] + reference) * MM
    for f, a, c in zip(faces, (area * MM * MM).tolist(), centroids, strict=True):
        f.area = a
        f.centroid = c
    edges = [sampler.records[i] for i in sorted(sampler.records)]
    bb = bb * MM
    return BrepRecords(faces, edges, float(np.linalg.norm(bb[1] - bb[0])), bb, integrals, reference, points, boxes)


def _inside_loops(xy: np.ndarray, edges: np.ndarray) -> bool:
    """Even-odd test of a 2-D point against closed polygon loops given as their edges (k, 4): the
    start (x, y) and end (x, y) of every edge of every loop."""
    y = xy[1]
    straddle = (edges[:, 1] > y) != (edges[:, 3] > y)
    if not straddle.any():
        return False
    e = edges[straddle]
    x_at = e[:, 0] + (y - e[:, 1]) * (e[:, 2] - e[:, 0]) / (e[:, 3] - e[:, 1])
    return int(np.count_nonzero(x_at > xy[0])) % 2 == 1


class SegmentProbe:
    """Does a short segment cross the part's boundary? (points in metres)

    Candidate faces come from bounding boxes. Planar faces are tested in numpy against their
    sampled outlines; a segment along a surface of revolution's own axis meets it only at a cone's
    apex; any other curved face is intersected exactly by the kernel, one face at a time.
    """

    def __init__(self, shape: TopoDS_Shape, rec: BrepRecords) -> None:
        from OCP.TopAbs import TopAbs_FACE
        from OCP.TopExp import TopExp_Explorer
        from OCP.TopoDS import TopoDS

        self._rec = rec
        self._faces = []
        exp = TopExp_Explorer(shape, TopAbs_FACE)
        while exp.More():
            self._faces.append(TopoDS.Face_s(exp.Current()))
            exp.Next()
        pad = 1e-6
        lo, hi = rec.boxes[:, 0] - pad, rec.boxes[:, 1] + pad
        # the faces' boxes by axis, (3, n): the test of a segment's box against them is 6 comparisons
        self._box_lo, self._box_hi = np.ascontiguousarray(lo.T), np.ascontiguousarray(hi.T)
        self._planar_loops: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._intersectors: dict[int, IntCurvesFace_Intersector] = {}

    def _loops2d(self, f: FaceRec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cached = self._planar_loops.get(f.index)
        if cached is None:
            from .geometry import perpendicular_basis

            u, v = perpendicular_basis(f.normal)
            loops = [lp.points for lp in f.loops if len(lp.points) >= 3]
            edges = np.zeros((0, 4))
            if loops:
                # each loop's points in the plane, and after each its successor (the loop's first
                # after its last): the edges of every loop, in one table
                xy = np.column_stack([np.concatenate([p @ u for p in loops]), np.concatenate([p @ v for p in loops])])
                sizes = np.array([len(p) for p in loops])
                successor = np.arange(1, len(xy) + 1)
                successor[np.cumsum(sizes) - 1] = np.cumsum(sizes) - sizes
                edges = np.hstack([xy, xy[successor]])
            cached = (u, v, edges)
            self._planar_loops[f.index] = cached
        return cached

    def _kernel_hits(self, index: int, start: np.ndarray, direction: np.ndarray, length: float) -> int:
        inter = self._intersectors.get(index)
        if inter is None:
            inter = IntCurvesFace_Intersector(self._faces[index], 1e-7)
            self._intersectors[index] = inter
        inter.Perform(gp_Lin(gp_Pnt(*(start / MM)), gp_Dir(*direction)), 0.0, length / MM)
        return int(inter.NbPnt()) if inter.IsDone() else 0

    def _plane_hit(self, f: FaceRec, start: np.ndarray, end: np.ndarray) -> bool:
        n = f.normal
        off = float(n @ f.centroid)
        a, b = float(n @ start) - off, float(n @ end) - off
        if a * b > 0 or a == b:
            return False
        x = start + (a / (a - b)) * (end - start)
        u, v, loops = self._loops2d(f)
        return _inside_loops(np.array([x @ u, x @ v]), loops)

    def crosses(self, start: np.ndarray, end: np.ndarray) -> bool:
        """True when the segment from `start` to `end` crosses the boundary an odd number of times."""
        lo, hi = np.minimum(start, end).tolist(), np.maximum(start, end).tolist()
        box_lo, box_hi = self._box_lo, self._box_hi
        near = (box_lo[0] <= hi[0]) & (box_hi[0] >= lo[0])
        near &= (box_lo[1] <= hi[1]) & (box_hi[1] >= lo[1])
        near &= (box_lo[2] <= hi[2]) & (box_hi[2] >= lo[2])
        hit = np.flatnonzero(near)
        seg = end - start
        seg_len = float(np.linalg.norm(seg))
        seg_dir = seg / seg_len
        count = 0
        apexes: list[np.ndarray] = []  # a drill point split into several cone faces is one crossing
        for i in hit:
            f = self._rec.faces[i]
            if f.kind == "plane":
                count += self._plane_hit(f, start, end)
                continue
            if (
                f.axis_dir is not None
                and f.kind in ("cylinder", "cone", "torus", "revolution")
                and norm(cross(f.axis_dir, seg_dir)) < 1e-6
            ):
                r = start - f.axis_point
                if norm(r - (r @ f.axis_dir) * f.axis_dir) < 1e-6:
                    if f.kind == "cone":
                        s_apex = float((f.apex - start) @ seg_dir)
                        if -1e-9 <= s_apex <= seg_len + 1e-9:
                            apexes.append(need(f.apex, "cone apex"))
                    continue
            count += self._kernel_hits(int(i), start, seg_dir, seg_len)
        if apexes:
            count += len({tuple(np.round(a / 1e-7).astype(np.int64).tolist()) for a in apexes})
        return count % 2 == 1
