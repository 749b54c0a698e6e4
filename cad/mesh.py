"""Tessellation of a kernel shape into one triangle mesh (metres, outward winding, shared vertices)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .model import Mesh

if TYPE_CHECKING:
    from OCP.TopoDS import TopoDS_Shape
from .step_import import MM


def tessellate(shape: TopoDS_Shape, linear_deflection: float = 2e-4, angular_deflection: float = 0.35) -> Mesh:
    """Mesh a kernel shape; `linear_deflection` in metres, `angular_deflection` in radians.

    Vertices shared by neighbouring faces are merged, so a closed solid gives a closed mesh.
    """
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    BRepMesh_IncrementalMesh(shape, linear_deflection / MM, False, angular_deflection, True)
    verts: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    offset = 0
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        face = TopoDS.Face_s(exp.Current())
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        exp.Next()
        if tri is None:
            continue
        trsf = loc.Transformation()
        n = tri.NbNodes()
        pts = np.empty((n, 3))
        for i in range(1, n + 1):
            p = tri.Node(i).Transformed(trsf)
            pts[i - 1] = (p.X(), p.Y(), p.Z())
        t = np.empty((tri.NbTriangles(), 3), dtype=np.int64)
        for i in range(1, tri.NbTriangles() + 1):
            t[i - 1] = tri.Triangle(i).Get()
        t -= 1
        if face.Orientation() == TopAbs_REVERSED:
            t = t[:, ::-1]
        verts.append(pts * MM)
        tris.append(t + offset)
        offset += n
    if not verts:
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    v = np.vstack(verts)
    t = np.vstack(tris)
    # Merge coincident vertices (edges are discretised once and shared by both faces).
    key = np.round(v / 1e-9).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return Mesh(v[first], inverse.reshape(-1)[t])
