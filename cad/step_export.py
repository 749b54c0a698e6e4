"""Writing parts and assemblies to STEP through the kernel's XDE writer (names, shared products,
placements, and the file's length unit)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .model import Pose

if TYPE_CHECKING:  # the kernel's types, for annotations only
    from OCP.TDF import TDF_Label
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS_Shape
from .step_import import quiet_stdout

_UNITS = {"mm": "MM", "m": "M", "cm": "CM", "inch": "INCH", "ft": "FT"}


def _location(pose: Pose) -> TopLoc_Location:
    from OCP.gp import gp_Quaternion, gp_Trsf, gp_Vec
    from OCP.TopLoc import TopLoc_Location

    trsf = gp_Trsf()
    x, y, z, w = (float(c) for c in pose.orientation)
    trsf.SetRotation(gp_Quaternion(x, y, z, w))
    trsf.SetTranslationPart(gp_Vec(*(float(c) * 1e3 for c in pose.position)))
    return TopLoc_Location(trsf)


def _set_name(label: TDF_Label, name: str) -> None:
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name

    TDataStd_Name.Set_s(label, TCollection_ExtendedString(name))


def write_step(
    path: str | Path,
    products: dict[str, TopoDS_Shape],
    instances: list[tuple[str, str, Pose]] | None = None,
    unit: str = "mm",
    assembly_name: str = "assembly",
) -> Path:
    """Write kernel shapes (in mm) to a STEP file.

    `products` maps a product name to its shape. Without `instances`, every product is written as a
    free part; with them, one assembly named `assembly_name` holds each `(instance name, product,
    placement)` (placement in metres), the products shared between their instances. `unit` is the
    length unit the file declares (the geometry is converted to it).
    """
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Controller
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    path = Path(path)
    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    labels = {}
    for name, shape in products.items():
        label = tool.AddShape(shape, False, False)
        _set_name(label, name)
        labels[name] = label
    if instances:
        asm = tool.NewShape()
        _set_name(asm, assembly_name)
        for inst_name, product, pose in instances:
            comp = tool.AddComponent(asm, labels[product], _location(pose))
            _set_name(comp, inst_name)
        tool.UpdateAssemblies()
    STEPControl_Controller.Init_s()
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    Interface_Static.SetCVal_s("write.step.unit", _UNITS[unit])
    try:
        with quiet_stdout():
            writer = STEPCAFControl_Writer()
            writer.SetNameMode(True)
            if not writer.Transfer(doc, STEPControl_AsIs):
                raise RuntimeError(f"could not transfer the shapes for {path}")
            path.parent.mkdir(parents=True, exist_ok=True)
            if writer.Write(str(path)) != IFSelect_RetDone:
                raise RuntimeError(f"could not write {path}")
    finally:
        Interface_Static.SetCVal_s("write.step.unit", "MM")
    return path
