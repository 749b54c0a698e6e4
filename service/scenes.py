"""glTF scenes (binary glTF, exported by trimesh) of a part with its features and of a Correction.

The scenes are in the contract's Z-up world, in metres. glTF is Y-up, so a root node named `world`
carries the rotation that turns Z-up into Y-up (-90 degrees about x: world z becomes glTF y); every
other node is expressed in that Z-up world below it. Node names are the interface: the viewer page and
any glTF tool find things by them.

Part scene (`part_scene`)::

    world
      <part>                       the part's mesh, in its own frame (an assembly's instances at their
        <part>/features            placements when a file holds several); a group of the features
          <part>/<plane id>        a plane group: a tinted patch over its faces
            <part>/<plane id>/resting   the marker of a resting plane: its outline as lines
          <part>/<hole id>         a round hole: its axis segment and circles of its radius
          <part>/<polygonal hole id>   its axis segment and its outline at each end
          <part>/<peg id>          a peg: its axis segment and its section at each end
          <part>/<axis id>         a revolution axis (one that no hole or peg is on): a segment

Correction scene (`correction_scene`)::

    world
      <instance>                   the mesh at the corrected pose, coloured by status and confidence
        <instance>/features        (as for a part, in the instance's frame; hidden by the page by default)
      <instance>/observed          the observed pose: a translucent ghost (when the instance was observed)
      <instance>/alternative       the runner-up hypothesis at its pose (when there is one)
      <instance>/spin              the free spin axis, a line in world coordinates (when the spin is free)

An instance without a pose (unobserved with no designed pose) is an empty node at the identity. Each
instance node carries `extras` {"instance", "status", "confidence", "part"}.
"""

from __future__ import annotations

import colorsys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
from trimesh.path import Path3D
from trimesh.path.entities import Line
from trimesh.visual.material import PBRMaterial
from trimesh.visual.texture import TextureVisuals

from cadloc.alignment.model import Correction
from cadloc.cad.model import Mesh, PartFeatures, Plane, Pose

ROOT = "world"
BASE_FRAME = "__scene__"  # trimesh's synthetic base; not written (the file's only root is `world`)
GLB_MEDIA_TYPE = "model/gltf-binary"

# glTF is Y-up: world (x, y, z) -> glTF (x, z, -y), a rotation of -90 degrees about x
Z_UP_TO_Y_UP = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
)

STATUS_COLORS: dict[str, tuple[float, float, float]] = {
    "corrected": (0.18, 0.62, 0.29),
    "low_confidence": (0.93, 0.60, 0.09),
    "infeasible": (0.83, 0.18, 0.18),
    "unobserved": (0.55, 0.57, 0.60),
}
GHOST_COLOR = (0.25, 0.45, 0.95, 0.30)
ALTERNATIVE_COLOR = (0.80, 0.20, 0.80, 0.45)
SPIN_COLOR = (0.10, 0.10, 0.10, 1.0)
PART_COLOR = (0.72, 0.74, 0.78, 1.0)
HOLE_COLOR = (0.05, 0.35, 0.85, 1.0)
POLYGON_COLOR = (0.00, 0.55, 0.55, 1.0)
PEG_COLOR = (0.85, 0.35, 0.05, 1.0)
AXIS_COLOR = (0.35, 0.35, 0.35, 1.0)
RESTING_COLOR = (0.75, 0.05, 0.05, 1.0)
CIRCLE_SEGMENTS = 32


class SceneError(ValueError):
    """The inputs cannot make a scene (a missing part or mesh, a name that collides with another node)."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


@dataclass(frozen=True)
class Placement:
    """What the correction scene draws of one instance (world frame, metres)."""

    status: str
    confidence: float
    pose: Pose | None
    alternative: Pose | None
    spin_axis: tuple[np.ndarray, np.ndarray] | None


def status_color(status: str, confidence: float) -> tuple[float, float, float, float]:
    """The instance colour (RGBA in 0..1): the status's hue, paler as the confidence falls (at 0 it is
    a third of the way from white to the hue, at 1 the hue itself)."""
    base = np.array(STATUS_COLORS.get(status, STATUS_COLORS["unobserved"]))
    k = 1.0 / 3.0 + 2.0 / 3.0 * float(np.clip(confidence, 0.0, 1.0))
    rgb = 1.0 - k * (1.0 - base)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def placements(correction: Correction | Mapping[str, Any]) -> dict[str, Placement]:
    """The drawable content of a Correction (the object, or its contract document), by instance."""
    if isinstance(correction, Correction):
        out = {}
        for name, pc in correction.parts.items():
            alt = pc.alternative.get("pose") if pc.alternative else None
            ghost = Pose.from_dict(alt) if isinstance(alt, Mapping) else None
            out[name] = Placement(pc.status, pc.confidence, pc.pose, ghost, pc.spin_axis)
        return out
    parts = correction.get("parts") if isinstance(correction, Mapping) else None
    if not isinstance(parts, Mapping):
        raise SceneError('The correction must be a Correction document {"parts": {"<instance>": {...}}}.')
    out = {}
    for name, d in parts.items():
        try:
            alt = (d.get("alternative") or {}).get("pose")
            spin = d.get("spin_axis")
            out[str(name)] = Placement(
                str(d["status"]),
                float(d.get("confidence") or 0.0),
                Pose.from_dict(d["pose"]) if d.get("pose") else None,
                Pose.from_dict(alt) if alt else None,
                (np.array(spin["point"], float), np.array(spin["direction"], float)) if spin else None,
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SceneError(f"The correction of '{name}' is not a valid Correction entry ({exc}).") from None
    return out


def part_scene(parts: PartFeatures | Sequence[PartFeatures]) -> trimesh.Scene:
    """The scene of one part in its own frame, or of several (an assembly file's instances) each at its
    `placement`, with their features as named nodes (see the module's docstring)."""
    items = [parts] if isinstance(parts, PartFeatures) else list(parts)
    many = len(items) > 1 or not isinstance(parts, PartFeatures)
    if not items:
        raise SceneError("There is no part to draw.")
    builder = _Builder({"kind": "part", "parts": [p.id for p in items]})
    for pf in items:
        transform = pf.placement.matrix() if many else np.eye(4)
        builder.node(pf.name, ROOT, transform, _mesh(pf, PART_COLOR), {"part": pf.id, "name": pf.name})
        _features(builder, pf, pf.name)
    return builder.scene


def correction_scene(
    correction: Correction | Mapping[str, Any],
    parts: Mapping[str, PartFeatures],
    observed: Mapping[str, Pose] | None = None,
    features: bool = True,
) -> trimesh.Scene:
    """The scene of a Correction: every instance at its corrected pose coloured by `status_color`, the
    `observed` poses (world, by instance) as translucent ghosts, the alternative hypotheses and the free
    spin axes; `parts` gives each instance's PartFeatures (with its mesh)."""
    placed = placements(correction)
    observed = observed or {}
    missing = sorted(set(placed) - set(parts))
    if missing:
        raise SceneError(f"No part features for instance(s) {', '.join(repr(m) for m in missing)}.")
    builder = _Builder({"kind": "correction", "instances": list(placed)})
    for name, pl in placed.items():
        pf = parts[name]
        extras = {"instance": name, "status": pl.status, "confidence": pl.confidence, "part": pf.id}
        if pl.pose is None:
            builder.node(name, ROOT, np.eye(4), None, {**extras, "placed": False})
        else:
            builder.node(name, ROOT, pl.pose.matrix(), _mesh(pf, status_color(pl.status, pl.confidence)), extras)
            if features:
                _features(builder, pf, name)
    for name, pl in placed.items():
        pf = parts[name]
        if name in observed:
            builder.node(f"{name}/observed", ROOT, observed[name].matrix(), _mesh(pf, GHOST_COLOR, ghost=True))
        if pl.alternative is not None:
            builder.node(f"{name}/alternative", ROOT, pl.alternative.matrix(), _mesh(pf, ALTERNATIVE_COLOR, ghost=True))
        if pl.spin_axis is not None:
            q, u = pl.spin_axis
            half = max(_size(pf), 1e-3)
            builder.node(f"{name}/spin", ROOT, np.eye(4), _lines([np.array([q - half * u, q + half * u])], SPIN_COLOR))
    return builder.scene


def to_glb(scene: trimesh.Scene) -> bytes:
    """The binary glTF (GLB) of a scene."""
    return bytes(scene.export(file_type="glb"))  # type: ignore[no-untyped-call]  # trimesh is untyped


class _Builder:
    """A trimesh scene whose only written root is `world`, with unique node names."""

    def __init__(self, extras: dict[str, Any]) -> None:
        self.scene = trimesh.Scene(base_frame=BASE_FRAME, metadata={"cadloc": {"up": "z", "units": "m", **extras}})
        self.scene.graph.update(frame_to=ROOT, frame_from=BASE_FRAME, matrix=Z_UP_TO_Y_UP)
        self.names = {ROOT, BASE_FRAME}

    def node(
        self,
        name: str,
        parent: str,
        transform: np.ndarray,
        geometry: trimesh.Trimesh | Path3D | None,
        extras: dict[str, Any] | None = None,
    ) -> None:
        if name in self.names:
            raise SceneError(f"The name '{name}' is used twice (or is reserved) in the scene.")
        self.names.add(name)
        if geometry is None:
            self.scene.graph.update(frame_to=name, frame_from=parent, matrix=transform, metadata=extras or {})
            return
        self.scene.add_geometry(
            geometry, node_name=name, geom_name=name, parent_node_name=parent, transform=transform, metadata=extras
        )
        if extras:  # on the node (glTF node extras), not only on the mesh
            self.scene.graph.update(frame_to=name, frame_from=parent, matrix=transform, metadata=extras)


def _material(rgba: Sequence[float], ghost: bool = False, double: bool = False) -> PBRMaterial:
    return PBRMaterial(  # type: ignore[no-untyped-call]  # trimesh is untyped
        baseColorFactor=[float(c) for c in rgba],
        metallicFactor=0.0,
        roughnessFactor=0.85,
        alphaMode="BLEND" if ghost else "OPAQUE",
        doubleSided=ghost or double,
    )


def _trimesh(vertices: np.ndarray, triangles: np.ndarray, material: PBRMaterial) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices=vertices, faces=triangles, process=False)
    mesh.visual = TextureVisuals(material=material)  # type: ignore[no-untyped-call]  # trimesh is untyped
    return mesh


def _mesh(pf: PartFeatures, rgba: Sequence[float], ghost: bool = False) -> trimesh.Trimesh | None:
    m: Mesh | None = pf.mesh
    if m is None or not len(m.triangles):
        return None
    return _trimesh(m.vertices, m.triangles, _material(rgba, ghost))


def _size(pf: PartFeatures) -> float:
    """The part's extent (m): the diagonal of its mesh's bounding box, else of its features' points."""
    if pf.mesh is not None and len(pf.mesh.vertices):
        pts = pf.mesh.vertices
    else:
        pts = np.array([p.point for p in pf.planes] + [pf.mass.center_of_mass])
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def _lines(polylines: Iterable[np.ndarray], rgba: Sequence[float]) -> Path3D:
    """Open polylines ((k, 3) arrays, k >= 2) as one Path3D of one colour."""
    vertices, entities, start = [], [], 0
    for pl in polylines:
        pts = np.asarray(pl, float).reshape(-1, 3)
        vertices.append(pts)
        entities.append(Line(np.arange(start, start + len(pts))))  # type: ignore[no-untyped-call]  # untyped
        start += len(pts)
    path = Path3D(entities=entities, vertices=np.vstack(vertices), process=False)
    path.colors = np.tile((np.asarray(rgba) * 255).round().astype(np.uint8), (len(entities), 1))
    return path


def _frame(direction: np.ndarray, x_dir: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (x, y) spanning the plane normal to `direction` (x along `x_dir` if given)."""
    d = direction / np.linalg.norm(direction)
    x = None if x_dir is None else np.asarray(x_dir, float) - (np.asarray(x_dir, float) @ d) * d
    if x is None or np.linalg.norm(x) < 1e-9:
        x = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    x = x / np.linalg.norm(x)
    return x, np.cross(d, x)


def _circle(center: np.ndarray, direction: np.ndarray, radius: float) -> np.ndarray:
    x, y = _frame(direction)
    t = np.linspace(0.0, 2.0 * np.pi, CIRCLE_SEGMENTS + 1)
    return center + radius * (np.outer(np.cos(t), x) + np.outer(np.sin(t), y))


def _polygon(
    center: np.ndarray, direction: np.ndarray, x_dir: np.ndarray | None, sides: int, width: float, height: float
) -> np.ndarray:
    """A section outline: a width x height rectangle for four sides, else a regular polygon across
    `width` (flats), closed."""
    x, y = _frame(direction, x_dir)
    if sides == 4:
        corners = [(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)]
        return np.array([center + 0.5 * (sx * width * x + sy * height * y) for sx, sy in corners])
    n = max(int(sides), 3)
    r = 0.5 * width / float(np.cos(np.pi / n))
    t = np.pi / n + 2.0 * np.pi * np.arange(n + 1) / n
    return center + r * (np.outer(np.cos(t), x) + np.outer(np.sin(t), y))


def _plane_patch(pf: PartFeatures, plane: Plane, rgba: Sequence[float]) -> trimesh.Trimesh | None:
    """The mesh triangles of a plane group (coplanar, with its outward normal), lifted off the surface
    by a hair so that the tint is not lost to depth fighting."""
    if pf.mesh is None or not len(pf.mesh.triangles):
        return None
    v, f = pf.mesh.vertices, pf.mesh.triangles
    tri = v[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    ok = lengths > 0
    unit = np.zeros_like(normals)
    unit[ok] = normals[ok] / lengths[ok, None]
    size = max(_size(pf), 1e-6)
    dist = np.abs((tri.mean(axis=1) - plane.point) @ plane.normal)
    sel = ok & (unit @ plane.normal > 1.0 - 1e-6) & (dist < 1e-6 + 1e-5 * size)
    if not sel.any():
        return None
    used, inverse = np.unique(f[sel], return_inverse=True)
    lifted = v[used] + plane.normal * (2e-4 * size)
    return _trimesh(lifted, inverse.reshape(-1, 3), _material(rgba, double=True))


def _plane_tint(index: int) -> tuple[float, float, float, float]:
    """Distinct light tints, one per plane group (golden-ratio hue steps)."""
    r, g, b = colorsys.hls_to_rgb((index * 0.618033988749895) % 1.0, 0.62, 0.55)
    return (r, g, b, 1.0)


def _features(builder: _Builder, pf: PartFeatures, owner: str) -> None:
    """`owner`/features and one node per feature below the owner's node, in the part's frame."""
    group = f"{owner}/features"
    builder.node(group, owner, np.eye(4), None, {"features": pf.id})
    eye = np.eye(4)
    resting = set(pf.resting_planes)
    for i, plane in enumerate(pf.planes):
        name = f"{owner}/{plane.id}"
        extras = {"feature": plane.id, "kind": "plane", "resting": plane.id in resting}
        builder.node(name, group, eye, _plane_patch(pf, plane, _plane_tint(i)), extras)
        if plane.id in resting and plane.outline:
            loops = [np.vstack([loop, loop[:1]]) for loop in plane.outline if len(loop) >= 2]
            if loops:
                builder.node(f"{name}/resting", name, eye, _lines(loops, RESTING_COLOR), {"feature": plane.id})
    for h in pf.holes:
        a, d = h.axis.point, h.axis.direction
        bottom = a - h.depth * d
        geo = _lines([np.array([a, bottom]), _circle(a, d, h.radius), _circle(bottom, d, h.radius)], HOLE_COLOR)
        extras = {"feature": h.id, "kind": "hole", "radius": h.radius, "depth": h.depth, "through": h.through}
        builder.node(f"{owner}/{h.id}", group, eye, geo, extras)
    for ph in pf.polygonal_holes:
        a, d = ph.axis.point, ph.axis.direction
        bottom = a - ph.depth * d
        outline = [_polygon(c, d, ph.x_dir, ph.sides, ph.width, ph.height) for c in (a, bottom)]
        extras = {"feature": ph.id, "kind": "polygonal_hole", "sides": ph.sides, "width": ph.width}
        extras.update(height=ph.height, depth=ph.depth, through=ph.through)
        builder.node(f"{owner}/{ph.id}", group, eye, _lines([np.array([a, bottom]), *outline], POLYGON_COLOR), extras)
    for p in pf.pegs:
        c, d = p.axis.point, p.axis.direction
        ends = (c - 0.5 * p.length * d, c + 0.5 * p.length * d)
        if p.shape == "round" and p.radius:
            sections = [_circle(e, d, p.radius) for e in ends]
        elif p.width and p.height:
            sections = [_polygon(e, d, p.x_dir, p.sides or 4, p.width, p.height) for e in ends]
        else:
            sections = []
        extras = {"feature": p.id, "kind": "peg", "shape": p.shape, "length": p.length, "radius": p.radius}
        builder.node(f"{owner}/{p.id}", group, eye, _lines([np.array(ends), *sections], PEG_COLOR), extras)
    half = 0.5 * max(_size(pf), 1e-3)
    for ax in pf.axes:
        if ax.features:  # drawn with its holes and pegs
            continue
        seg = np.array([ax.point - half * ax.direction, ax.point + half * ax.direction])
        builder.node(f"{owner}/{ax.id}", group, eye, _lines([seg], AXIS_COLOR), {"feature": ax.id, "kind": ax.kind})
