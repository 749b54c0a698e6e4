"""STEP bytes -> PartFeatures: the whole extraction for every part (solid or assembly instance).

Runs in the calling process; `cad.sandbox` runs the same in a child process with limits.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .brep import BrepRecords, SegmentProbe, brep_records
from .collector import cyclic_gc_paused
from .errors import CadError, FeatureExtractionError
from .geometry import canonical, cluster_lines
from .holes import HoleCandidate, Probe, material_beyond, probe_offset, round_holes
from .mass import mass_properties
from .mesh import tessellate
from .model import Axis, AxisKind, AxisLine, Countersink, Opening, PartFeatures, Peg, Plane, PolygonalHole, RoundHole
from .planes import plane_groups, resting_planes
from .prisms import Ring, chamfer_faces, prism_rings
from .revolution import Segment, revolution_segments
from .step_import import StepDocument, StepInstance, read_step_bytes
from .symmetry import symmetry

if TYPE_CHECKING:
    from OCP.TopoDS import TopoDS_Shape

#: every part id matches this: URL-safe (RFC 3986 unreserved characters and ":"), at most 128 long
PART_ID_PATTERN = re.compile(r"^[A-Za-z0-9._:~-]{1,128}$")


def part_id(sha256: str, path: str) -> str:
    """A part's id: the first 16 hex digits of its file's SHA-256, ":", and its instance path
    ("0", "0.2.1", "0:1" for the second solid of a lone shape), e.g. `3f2a9c0d4e5b6a71:0.2.1`."""
    pid = f"{sha256[:16]}:{path}"
    if not PART_ID_PATTERN.match(pid):
        raise ValueError(f"part id {pid!r} is not URL-safe or longer than 128 characters")
    return pid


@dataclass(frozen=True)
class ExtractOptions:
    """`mesh`: also tessellate; `mesh_deflection`: chordal deflection of that mesh (m)."""

    mesh: bool = True
    mesh_deflection: float = 2e-4


def length_tolerance(rec: BrepRecords) -> float:
    """Tolerance for comparing lengths of this part (m): tight, but above the kernel's own noise."""
    return max(2e-6, 1e-5 * rec.size)


def extract_step_bytes(
    data: bytes, source: str = "<bytes>", options: ExtractOptions = ExtractOptions()
) -> list[PartFeatures]:
    """Read STEP bytes and extract the features of every part, in file order.

    Raises a `CadError` subclass for bad input. Repeated instances of one product are extracted once.
    """
    doc = read_step_bytes(data, source)
    return extract_document(doc, source, options)


def extract_document(doc: StepDocument, source: str, options: ExtractOptions = ExtractOptions()) -> list[PartFeatures]:
    cache: dict[int, PartFeatures] = {}
    out = []
    with cyclic_gc_paused():
        for inst in doc.instances:
            proto = cache.get(inst.prototype_key)
            try:
                if proto is None:
                    proto = extract_shape(inst.shape, options)
                    cache[inst.prototype_key] = proto
            except CadError:
                raise
            except Exception as exc:  # a kernel algorithm failing on odd geometry
                raise FeatureExtractionError(source, f"feature extraction failed on part {inst.name!r}: {exc}") from exc
            out.append(_instance_features(proto, inst, doc))
    return out


def _instance_features(proto: PartFeatures, inst: StepInstance, doc: StepDocument) -> PartFeatures:
    return replace(
        proto,
        id=part_id(doc.sha256, inst.path),
        name=inst.name,
        product=inst.product,
        source_units=doc.source_units,
        placement=inst.placement,
    )


def extract_shape(shape: TopoDS_Shape, options: ExtractOptions = ExtractOptions()) -> PartFeatures:
    """Features of one kernel shape in its own frame (id, name and placement left to the caller)."""
    from .model import Pose

    rec = brep_records(shape)
    tol = length_tolerance(rec)
    probe = SegmentProbe(shape, rec)
    segments = revolution_segments(rec, tol)
    rings = prism_rings(rec, tol)
    mass = mass_properties(rec)
    groups = plane_groups(rec, tol)

    planes = tuple(Plane(f"plane{k}", g.normal, g.point, g.area, g.loops, g.face_loops) for k, g in enumerate(groups))
    resting = tuple(planes[k].id for k in resting_planes(groups, rec, mass.center_of_mass, tol))
    holes = _name_holes(round_holes(segments, probe, tol))
    poly_holes = _polygonal_holes(rec, [r for r in rings if r.concave], probe, tol)
    pegs = _pegs(segments, [r for r in rings if not r.concave], probe, tol)
    axes = _axes(holes, poly_holes, pegs, segments, tol)
    sym = symmetry(mass, groups, segments, rec, tol)
    mesh = tessellate(shape, options.mesh_deflection) if options.mesh else None
    return PartFeatures(
        id="",
        name="",
        product="",
        source_units="mm",
        placement=Pose.identity(),
        mass=mass,
        planes=planes,
        resting_planes=resting,
        holes=holes,
        polygonal_holes=poly_holes,
        pegs=pegs,
        axes=axes,
        symmetry=sym,
        mesh=mesh,
    )


def _point_key(p: np.ndarray) -> tuple[float, ...]:
    return tuple(float(x) for x in np.round(np.asarray(p), 7))


def _name_holes(cands: list[HoleCandidate]) -> tuple[RoundHole, ...]:
    cands = sorted(cands, key=lambda h: (round(h.radius, 7), _point_key(h.axis.point)))
    return tuple(RoundHole(f"hole{k}", h.axis, h.radius, h.depth, h.through, h.openings) for k, h in enumerate(cands))


def _ends_in_material(
    center: np.ndarray, d: np.ndarray, t0: float, t1: float, size: float, probe: Probe, start_in_material: bool
) -> tuple[bool, bool]:
    """Whether there is material just beyond the t1 end and the t0 end of a feature on the line
    (center, d); `start_in_material` says what is inside the feature (a peg's material or a hole's air)."""
    eps = probe_offset(size)
    return (
        material_beyond(probe, center + t1 * d, d, eps, start_in_material),
        material_beyond(probe, center + t0 * d, -d, eps, start_in_material),
    )


def _polygonal_holes(rec: BrepRecords, rings: list[Ring], probe: Probe, tol: float) -> tuple[PolygonalHole, ...]:
    items = []
    for ring in rings:
        d = ring.direction
        closed_hi, closed_lo = _ends_in_material(
            ring.center, d, ring.t0, ring.t1, min(ring.width, ring.height) / 2, probe, False
        )
        if closed_hi and closed_lo:
            continue
        openings, t_hi, t_lo = [], ring.t1, ring.t0
        for sense, closed in ((+1, closed_hi), (-1, closed_lo)):
            if closed:
                continue
            t_end = ring.t1 if sense > 0 else ring.t0
            countersink = None
            chamfers = chamfer_faces(rec, ring, sense, tol)
            if chamfers:
                t = np.concatenate([f.boundary @ d for f in chamfers])
                depth = float(t.max() - t_end) if sense > 0 else float(t_end - t.min())
                tilt = float(np.median([np.arccos(min(1.0, abs(f.normal @ d))) for f in chamfers]))
                lateral = depth * np.tan(np.pi / 2 - tilt)
                countersink = Countersink(ring.width / 2 + lateral, 2 * (np.pi / 2 - tilt), depth)
                t_end = t_end + sense * depth
            if sense > 0:
                t_hi = t_end
            else:
                t_lo = t_end
            openings.append(Opening(ring.center + t_end * d, sense * d, None, countersink))
        first = openings[0]
        items.append((ring, first, t_hi - t_lo, not (closed_hi or closed_lo), tuple(openings)))
    items.sort(key=lambda x: (round(x[0].width, 7), round(x[0].height, 7), _point_key(x[1].point)))
    return tuple(
        PolygonalHole(
            f"polyhole{k}",
            Axis(first.point, first.direction),
            ring.sides,
            ring.width,
            ring.height,
            ring.x_dir,
            ring.corner_radius,
            float(depth),
            through,
            openings,
        )
        for k, (ring, first, depth, through, openings) in enumerate(items)
    )


def _peg_direction(d: np.ndarray, attached_hi: bool, attached_lo: bool) -> np.ndarray:
    if attached_lo and not attached_hi:
        return d
    if attached_hi and not attached_lo:
        return -d
    return canonical(d)


def _is_polygon_peg(r: Ring, hi: bool, lo: bool, probe: Probe, tol: float) -> bool:
    """A convex prismatic ring is a peg when it protrudes from a shoulder (material beyond one end,
    just outside its section), when it is a collar (more material under its section beyond both
    ends), or when it is a free square or rectangular bar at least twice as long as it is wide."""
    if hi and lo:
        return True
    y_dir = np.cross(r.direction, r.x_dir)
    reach = 0.5 * np.array([r.width, r.height]) + min(2e-3, 0.1 * min(r.width, r.height))
    eps = probe_offset(min(r.width, r.height) / 2)
    for t, sense in ((r.t1, 1.0), (r.t0, -1.0)):
        base = r.center + t * r.direction
        for side in (reach[0] * r.x_dir, -reach[0] * r.x_dir, reach[1] * y_dir, -reach[1] * y_dir):
            if material_beyond(probe, base + side, sense * r.direction, eps, False):
                return True
    return not hi and not lo and r.full_extent and r.sides == 4 and r.length >= 2 * max(r.width, r.height) - tol


def _pegs(segments: list[Segment], rings: list[Ring], probe: Probe, tol: float) -> tuple[Peg, ...]:
    pegs: list[tuple[tuple[str, float, float, tuple[float, ...]], Peg]] = []  # (sort key, peg without its id)
    for s in segments:
        if s.concave or not s.full or s.kind != "cylinder":
            continue
        hi, lo = _ends_in_material(s.axis_point, s.axis_dir, s.t0, s.t1, s.radius, probe, True)
        mid = s.axis_point + 0.5 * (s.t0 + s.t1) * s.axis_dir
        axis = Axis(mid, _peg_direction(s.axis_dir, hi, lo))
        pegs.append(
            (
                ("round", round(s.radius, 7), 0.0, _point_key(mid)),
                Peg("", axis, "round", radius=s.radius, length=s.length),
            )
        )
    for r in rings:
        hi, lo = _ends_in_material(r.center, r.direction, r.t0, r.t1, min(r.width, r.height) / 2, probe, True)
        if not _is_polygon_peg(r, hi, lo, probe, tol):
            continue  # the outline of a plate, not a protrusion
        mid = r.center + 0.5 * (r.t0 + r.t1) * r.direction
        peg = Peg(
            "",
            Axis(mid, _peg_direction(r.direction, hi, lo)),
            "polygon",
            width=r.width,
            height=r.height,
            x_dir=r.x_dir,
            length=r.length,
            sides=r.sides,
            corner_radius=r.corner_radius,
        )
        pegs.append((("polygon", round(r.width, 7), round(r.height, 7), _point_key(mid)), peg))
    pegs.sort(key=lambda p: p[0])
    return tuple(replace(p, id=f"peg{k}") for k, (_, p) in enumerate(pegs))


def _axes(
    holes: tuple[RoundHole, ...],
    poly_holes: tuple[PolygonalHole, ...],
    pegs: tuple[Peg, ...],
    segments: list[Segment],
    tol: float,
) -> tuple[AxisLine, ...]:
    lines: list[tuple[np.ndarray, np.ndarray, AxisKind, str | None]] = []  # point, direction, kind, feature id
    every_hole: list[RoundHole | PolygonalHole] = [*holes, *poly_holes]
    for hole in every_hole:
        lines.append((hole.axis.point, hole.axis.direction, "hole", hole.id))
    for peg in pegs:
        lines.append((peg.axis.point, peg.axis.direction, "peg", peg.id))
    for s in segments:
        if s.span >= np.pi - 1e-6:
            lines.append((s.axis_point + 0.5 * (s.t0 + s.t1) * s.axis_dir, s.axis_dir, "revolution", None))
    if not lines:
        return ()
    labels = cluster_lines(np.array([x[0] for x in lines]), np.array([x[1] for x in lines]), tol)
    rank: dict[AxisKind, int] = {"hole": 0, "peg": 1, "revolution": 2}
    out: list[tuple[AxisKind, np.ndarray, np.ndarray, tuple[str, ...]]] = []
    order = np.argsort(labels, kind="stable")
    for group in np.split(order, np.flatnonzero(np.diff(labels[order])) + 1):
        members = [lines[i] for i in group.tolist()]
        d = canonical(members[0][1])
        pts = np.array([m[0] for m in members])
        p = members[0][0]
        t = (pts - p) @ d
        point = p + t.mean() * d
        kind = min((m[2] for m in members), key=rank.__getitem__)
        out.append((kind, point, d, tuple(sorted({m[3] for m in members if m[3] is not None}))))
    out.sort(key=lambda x: (rank[x[0]], _point_key(x[1]), _point_key(x[2])))
    return tuple(AxisLine(f"axis{k}", p, d, kind, feats) for k, (kind, p, d, feats) in enumerate(out))
