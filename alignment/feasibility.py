"""Geometric feasibility of a hypothesis: no interpenetration with the parts already placed (on the
parts' meshes, with open3d's signed distance), and support under gravity (from the mates)."""

from __future__ import annotations

import numpy as np

from .mates import Mate, Placed
from .parts import PartGeometry

SUPPORT_COS = np.cos(np.deg2rad(60.0))


class Collider:
    """Penetration depth between placed parts; one raycasting scene per part id, built on first use."""

    def __init__(self) -> None:
        self._scenes: dict[str, object] = {}
        self._samples: dict[str, np.ndarray] = {}

    def samples(self, geom: PartGeometry, depth: float = 1e-3) -> np.ndarray:
        """Surface samples and interior points at least `depth` (m) inside the part (part frame): the
        interior points catch a part lying exactly where another one is."""
        pts = self._samples.get(geom.id)
        if pts is None:
            v = geom.features.mesh.vertices
            lo, hi = v.min(0), v.max(0)
            size = hi - lo
            step = max(size.min() / 4, (np.prod(size) / 2000) ** (1 / 3))
            axes = [np.arange(lo[i] + step / 2, hi[i], step) for i in range(3)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            inside = grid[self._signed(geom, grid) < -depth] if len(grid) else grid
            pts = self._samples[geom.id] = np.vstack([geom.surface_samples, inside])
        return pts

    def _scene(self, geom: PartGeometry):
        scene = self._scenes.get(geom.id)
        if scene is None:
            import open3d as o3d

            mesh = geom.features.mesh
            tm = o3d.t.geometry.TriangleMesh()
            tm.vertex.positions = o3d.core.Tensor(mesh.vertices.astype(np.float32))
            tm.triangle.indices = o3d.core.Tensor(mesh.triangles.astype(np.int32))
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(tm)
            self._scenes[geom.id] = scene
        return scene

    def _signed(self, geom: PartGeometry, local: np.ndarray) -> np.ndarray:
        import open3d as o3d

        if not len(local):
            return np.zeros(0)
        scene = self._scene(geom)
        inside = scene.compute_occupancy(o3d.core.Tensor(local.astype(np.float32)), nsamples=3).numpy() > 0.5
        out = np.zeros(len(local))
        if inside.any():  # the (slower) closest-point distance only for the points inside
            pts = o3d.core.Tensor(local[inside].astype(np.float32))
            out[inside] = -scene.compute_distance(pts).numpy()
        return out

    def depth(self, a: Placed, b: Placed) -> float:
        """How deep (m) either part's surface reaches into the other; 0 if they only touch or are apart."""
        if a.geom.features.mesh is None or b.geom.features.mesh is None:
            return 0.0
        ca, cb = a.to_world(a.geom.com), b.to_world(b.geom.com)
        if np.linalg.norm(ca - cb) > a.geom.radius + b.geom.radius:
            return 0.0
        worst = 0.0
        for x, y in ((a, b), (b, a)):
            pts = y.to_local(x.to_world(self.samples(x.geom)))
            # only points inside y's bounding sphere can be inside y
            near = np.linalg.norm(pts - y.geom.com, axis=1) <= y.geom.radius
            if near.any():
                worst = max(worst, float(-min(0.0, self._signed(y.geom, pts[near]).min())))
        return worst


def supported(mates: list[Mate], gravity: np.ndarray) -> bool:
    """A part is supported if it rests on an upward-facing contact, or hangs on a pin or in a hole whose
    axis is far from vertical."""
    up = -np.asarray(gravity, float)
    for m in mates:
        if m.kind == "plane" and m.normal is not None and m.normal @ up >= SUPPORT_COS:
            return True
        if m.line is not None and abs(m.line[1] @ up) < SUPPORT_COS:
            return True
    return False
