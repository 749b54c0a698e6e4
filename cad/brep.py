"""From a kernel B-rep to plain records: faces with their analytic surface, edges, boundary loops.

This is the one place (with `mesh.py`, `mass.py` and `step_import.py`) that talks to OpenCascade.
Every record is in metres, in the part's own frame; normals point out of the material.
B-spline faces that are in fact planes, cylinders or cones are recognised as such.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .step_import import MM

# Tolerances for recognising analytic surfaces inside B-spline faces (kernel units, mm).
_ANALYTIC_TOL_MM = 1e-4
_CIRCLE_STEP = np.pi / 18.0  # boundary sampling of circular edges


@dataclass
class EdgeRec:
    """A B-rep edge: `kind` "line" | "circle" | "other", sample `points` (k, 3) in edge order (m),
    `direction` (3,) for lines, `faces` the indices of the faces it bounds."""

    index: int
    kind: str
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

    `kind`: "plane" | "cylinder" | "cone" | "torus" | "sphere" | "revolution" | "other".
    `normal`: outward unit normal at `sample` (3,); for planes the plane's outward normal.
    For cylinders, cones, tori and revolution surfaces `axis_point` / `axis_dir` give the axis,
    `radius` the cylinder radius (or cone reference radius), `half_angle` the cone's semi-angle, and
    `concave` is True when the material is outside the surface (a hole wall rather than a pin).
    """

    index: int
    kind: str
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

    @property
    def boundary(self) -> np.ndarray:
        """All boundary sample points, (k, 3)."""
        pts = [lp.points for lp in self.loops if len(lp.points)]
        return np.vstack(pts) if pts else np.zeros((0, 3))


@dataclass
class BrepRecords:
    faces: list[FaceRec]
    edges: list[EdgeRec]
    size: float  # bounding-box diagonal (m)
    bbox: np.ndarray  # (2, 3) min, max (m)


def _pnt(p) -> np.ndarray:
    return np.array([p.X(), p.Y(), p.Z()])


def _dir(d) -> np.ndarray:
    return np.array([d.X(), d.Y(), d.Z()])


class _EdgeSampler:
    """Samples each edge once; lines by their ends, circles analytically, others by deflection."""

    def __init__(self, deflection_mm: float) -> None:
        from OCP.TopTools import TopTools_IndexedMapOfShape

        self.map = TopTools_IndexedMapOfShape()
        self.records: dict[int, EdgeRec] = {}
        self.deflection = deflection_mm

    def record(self, edge) -> EdgeRec:
        from OCP.BRep import BRep_Tool
        from OCP.BRepAdaptor import BRepAdaptor_Curve
        from OCP.GCPnts import GCPnts_QuasiUniformDeflection
        from OCP.GeomAbs import GeomAbs_Circle, GeomAbs_Line

        idx = self.map.FindIndex(edge)
        if idx == 0:
            idx = self.map.Add(edge)
        rec = self.records.get(idx)
        if rec is not None:
            return rec
        if BRep_Tool.Degenerated_s(edge):
            rec = EdgeRec(idx, "degenerate", np.zeros((0, 3)))
            self.records[idx] = rec
            return rec
        curve = BRepAdaptor_Curve(edge)
        t0, t1 = curve.FirstParameter(), curve.LastParameter()
        ctype = curve.GetType()
        if ctype == GeomAbs_Line:
            pts = np.array([_pnt(curve.Value(t0)), _pnt(curve.Value(t1))]) * MM
            d = pts[1] - pts[0]
            n = np.linalg.norm(d)
            rec = EdgeRec(idx, "line", pts, direction=d / n if n > 0 else None)
        elif ctype == GeomAbs_Circle:
            circ = curve.Circle()
            k = max(2, int(np.ceil((t1 - t0) / _CIRCLE_STEP)) + 1)
            ts = np.linspace(t0, t1, k)
            pos = circ.Position()
            c = _pnt(pos.Location())
            xd, yd = _dir(pos.XDirection()), _dir(pos.YDirection())
            r = circ.Radius()
            pts = (c + r * (np.cos(ts)[:, None] * xd + np.sin(ts)[:, None] * yd)) * MM
            # The adaptor may carry the edge's location: evaluate the ends to stay exact.
            rec = EdgeRec(idx, "circle", pts, center=c * MM, axis=_dir(pos.Direction()), radius=r * MM)
        else:
            sampler = GCPnts_QuasiUniformDeflection(curve, self.deflection, t0, t1)
            if sampler.IsDone() and sampler.NbPoints() >= 2:
                pts = np.array([_pnt(sampler.Value(i)) for i in range(1, sampler.NbPoints() + 1)]) * MM
            else:
                pts = np.array([_pnt(curve.Value(t)) for t in np.linspace(t0, t1, 9)]) * MM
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


def _wire_loop(wire, face, sampler: _EdgeSampler, outer: bool) -> LoopRec:
    from OCP.BRepTools import BRepTools_WireExplorer
    from OCP.TopAbs import TopAbs_REVERSED

    edges: list[int] = []
    chunks: list[np.ndarray] = []
    exp = BRepTools_WireExplorer(wire, face)
    while exp.More():
        edge = exp.Current()
        rec = sampler.record(edge)
        edges.append(rec.index)
        pts = rec.points
        if len(pts):
            if exp.Orientation() == TopAbs_REVERSED:
                pts = pts[::-1]
            chunks.append(pts[:-1] if len(pts) > 1 else pts)
        exp.Next()
    points = np.vstack(chunks) if chunks else np.zeros((0, 3))
    return LoopRec(outer, edges, points)


def _as_analytic(surface):
    """A B-spline / offset surface converted to its analytic form when it is one, else None."""
    from OCP.GeomConvert import GeomConvert_SurfToAnaSurf
    from OCP.GeomLib import GeomLib_IsPlanarSurface

    planar = GeomLib_IsPlanarSurface(surface, _ANALYTIC_TOL_MM)
    if planar.IsPlanar():
        return "plane", planar.Plan()
    conv = GeomConvert_SurfToAnaSurf(surface)
    analytic = conv.ConvertToAnalytical(_ANALYTIC_TOL_MM)
    if analytic is None:
        return None
    from OCP.GeomAbs import GeomAbs_Cone, GeomAbs_Cylinder, GeomAbs_Plane, GeomAbs_Sphere, GeomAbs_Torus
    from OCP.GeomAdaptor import GeomAdaptor_Surface

    ad = GeomAdaptor_Surface(analytic)
    t = ad.GetType()
    if t == GeomAbs_Plane:
        return "plane", ad.Plane()
    if t == GeomAbs_Cylinder:
        return "cylinder", ad.Cylinder()
    if t == GeomAbs_Cone:
        return "cone", ad.Cone()
    if t == GeomAbs_Torus:
        return "torus", ad.Torus()
    if t == GeomAbs_Sphere:
        return "sphere", ad.Sphere()
    return None


def _face_record(index: int, face, sampler: _EdgeSampler) -> FaceRec:
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.BRepGProp import BRepGProp
    from OCP.BRepLProp import BRepLProp_SLProps
    from OCP.BRepTools import BRepTools
    from OCP.GeomAbs import (
        GeomAbs_BezierSurface,
        GeomAbs_BSplineSurface,
        GeomAbs_Cone,
        GeomAbs_Cylinder,
        GeomAbs_OffsetSurface,
        GeomAbs_Plane,
        GeomAbs_Sphere,
        GeomAbs_SurfaceOfRevolution,
        GeomAbs_Torus,
    )
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_REVERSED, TopAbs_WIRE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    adaptor = BRepAdaptor_Surface(face, True)
    u0, u1, v0, v1 = BRepTools.UVBounds_s(face)
    props = BRepLProp_SLProps(adaptor, 0.5 * (u0 + u1), 0.5 * (v0 + v1), 1, 1e-9)
    sample = _pnt(props.Value()) * MM
    normal = _dir(props.Normal()) if props.IsNormalDefined() else np.zeros(3)
    if face.Orientation() == TopAbs_REVERSED:
        normal = -normal

    gp = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, gp)
    area = gp.Mass() * MM * MM
    centroid = _pnt(gp.CentreOfMass()) * MM

    outer_wire = BRepTools.OuterWire_s(face)
    loops: list[LoopRec] = []
    exp = TopExp_Explorer(face, TopAbs_WIRE)
    while exp.More():
        wire = TopoDS.Wire_s(exp.Current())
        loops.append(_wire_loop(wire, face, sampler, wire.IsSame(outer_wire)))
        exp.Next()
    loops.sort(key=lambda lp: not lp.outer)
    for lp in loops:
        for e in lp.edges:
            faces = sampler.records[e].faces
            if not faces or faces[-1] != index:
                faces.append(index)

    rec = FaceRec(index, "other", area, centroid, sample, normal, loops)
    stype = adaptor.GetType()
    geom = None
    if stype == GeomAbs_Plane:
        geom = ("plane", adaptor.Plane())
    elif stype == GeomAbs_Cylinder:
        geom = ("cylinder", adaptor.Cylinder())
    elif stype == GeomAbs_Cone:
        geom = ("cone", adaptor.Cone())
    elif stype == GeomAbs_Torus:
        geom = ("torus", adaptor.Torus())
    elif stype == GeomAbs_Sphere:
        geom = ("sphere", adaptor.Sphere())
    elif stype in (GeomAbs_BSplineSurface, GeomAbs_BezierSurface, GeomAbs_OffsetSurface):
        geom = _as_analytic(BRep_Tool.Surface_s(face))
    elif stype == GeomAbs_SurfaceOfRevolution:
        ax = adaptor.AxeOfRevolution()
        rec.kind = "revolution"
        rec.axis_point = _pnt(ax.Location()) * MM
        rec.axis_dir = _dir(ax.Direction())
        return rec
    if geom is None:
        return rec
    kind, g = geom
    rec.kind = kind
    if kind == "plane":
        n = _dir(g.Axis().Direction())
        # The plane's outward normal: the sign of the sampled face normal (it accounts for the
        # face's orientation and a left-handed plane frame alike).
        if normal @ n < 0:
            n = -n
        rec.normal = n
        rec.axis_point = _pnt(g.Location()) * MM
        return rec
    if kind == "sphere":
        rec.axis_point = _pnt(g.Location()) * MM
        rec.radius = g.Radius() * MM
        return rec
    ax = g.Axis() if kind != "torus" else g.Axis()
    rec.axis_point = _pnt(ax.Location()) * MM
    rec.axis_dir = _dir(ax.Direction())
    if kind == "cylinder":
        rec.radius = g.Radius() * MM
    elif kind == "cone":
        rec.radius = g.RefRadius() * MM
        rec.half_angle = abs(g.SemiAngle())
        rec.apex = _pnt(g.Apex()) * MM
    elif kind == "torus":
        rec.radius = g.MajorRadius() * MM
    if kind in ("cylinder", "cone"):
        radial = sample - rec.axis_point
        radial -= (radial @ rec.axis_dir) * rec.axis_dir
        rec.concave = bool(normal @ radial < 0)
    return rec


def brep_records(shape, deflection_mm: float = 0.05) -> BrepRecords:
    """Face and edge records of a kernel shape (in kernel units) as plain numpy data in metres."""
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    sampler = _EdgeSampler(deflection_mm)
    faces: list[FaceRec] = []
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        faces.append(_face_record(len(faces), TopoDS.Face_s(exp.Current()), sampler))
        exp.Next()
    edges = [sampler.records[i] for i in sorted(sampler.records)]
    box = Bnd_Box()
    BRepBndLib.Add_s(shape, box, False)
    bb = np.array(box.Get()).reshape(2, 3) * MM
    return BrepRecords(faces, edges, float(np.linalg.norm(bb[1] - bb[0])), bb)


def _inside_loops(xy: np.ndarray, loops: list[np.ndarray]) -> bool:
    """Even-odd test of a 2-D point against closed polygon loops (each (k, 2))."""
    crossings = 0
    for loop in loops:
        a = loop
        b = np.roll(loop, -1, axis=0)
        straddle = (a[:, 1] > xy[1]) != (b[:, 1] > xy[1])
        if not straddle.any():
            continue
        a, b = a[straddle], b[straddle]
        x_at = a[:, 0] + (xy[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        crossings += int(np.count_nonzero(x_at > xy[0]))
    return crossings % 2 == 1


class SegmentProbe:
    """Does a short segment cross the part's boundary? (points in metres)

    Candidate faces come from bounding boxes. Planar faces are tested in numpy against their
    sampled outlines; a segment along a surface of revolution's own axis meets it only at a cone's
    apex; any other curved face is intersected exactly by the kernel, one face at a time.
    """

    def __init__(self, shape, rec: BrepRecords) -> None:
        from OCP.TopAbs import TopAbs_FACE
        from OCP.TopExp import TopExp_Explorer
        from OCP.TopoDS import TopoDS

        self._rec = rec
        self._faces = []
        exp = TopExp_Explorer(shape, TopAbs_FACE)
        while exp.More():
            self._faces.append(TopoDS.Face_s(exp.Current()))
            exp.Next()
        bounds = [f.boundary for f in rec.faces]
        pad = 1e-6
        self._lo = np.array([b.min(axis=0) if len(b) else np.full(3, np.inf) for b in bounds]) - pad
        self._hi = np.array([b.max(axis=0) if len(b) else np.full(3, -np.inf) for b in bounds]) + pad
        self._planar_loops: dict[int, tuple] = {}
        self._intersectors: dict[int, object] = {}

    def _loops2d(self, f: FaceRec) -> tuple:
        cached = self._planar_loops.get(f.index)
        if cached is None:
            from .geometry import perpendicular_basis

            u, v = perpendicular_basis(f.normal)
            loops = [np.column_stack([lp.points @ u, lp.points @ v]) for lp in f.loops if len(lp.points) >= 3]
            cached = (u, v, loops)
            self._planar_loops[f.index] = cached
        return cached

    def _kernel_hits(self, index: int, start: np.ndarray, direction: np.ndarray, length: float) -> int:
        from OCP.gp import gp_Dir, gp_Lin, gp_Pnt
        from OCP.IntCurvesFace import IntCurvesFace_Intersector

        inter = self._intersectors.get(index)
        if inter is None:
            inter = IntCurvesFace_Intersector(self._faces[index], 1e-7)
            self._intersectors[index] = inter
        inter.Perform(gp_Lin(gp_Pnt(*(start / MM)), gp_Dir(*direction)), 0.0, length / MM)
        return inter.NbPnt() if inter.IsDone() else 0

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
        lo, hi = np.minimum(start, end), np.maximum(start, end)
        hit = np.flatnonzero(np.all((self._lo <= hi) & (self._hi >= lo), axis=1))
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
                and np.linalg.norm(np.cross(f.axis_dir, seg_dir)) < 1e-6
            ):
                r = start - f.axis_point
                if np.linalg.norm(r - (r @ f.axis_dir) * f.axis_dir) < 1e-6:
                    if f.kind == "cone":
                        s_apex = float((f.apex - start) @ seg_dir)
                        if -1e-9 <= s_apex <= seg_len + 1e-9:
                            apexes.append(f.apex)
                    continue
            count += self._kernel_hits(i, start, seg_dir, seg_len)
        if apexes:
            count += len(np.unique(np.round(np.array(apexes) / 1e-7).astype(np.int64), axis=0))
        return count % 2 == 1
