"""Reading STEP bytes with the OpenCascade kernel (XDE reader): parts, assembly instances, units.

The kernel converts the file's length unit to its session unit on transfer; we pin that session unit
to millimetres and scale millimetres to metres once, when geometry leaves the kernel (`MM`).
Kernel (OCP) types stay inside `cad/`.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from .errors import EmptyStepFile, NoSolidError, NotStepFile, StepReadError, TruncatedStepFile
from .model import Pose

#: metres per kernel length unit (the session unit is pinned to millimetres below)
MM = 1e-3

_MAGIC = b"ISO-10303-21"
_TRAILER = b"END-ISO-10303-21"
#: the names XDE makes up for unnamed components when auto-naming is on (it is off while we read)
_AUTO_NAME = re.compile(r"=>\[[0-9:]*\]")


@dataclass
class StepInstance:
    """One part to extract: a kernel shape in its own frame, placed in the file's world frame.

    `path` is the instance path in the assembly tree, component indices joined by "." ("0" for a lone
    part, "0.2.1" nested; a lone shape split into its solids adds ":<solid>"). `name` is the instance's
    own name, else its product's name, made unique in file order (see `unique_names`);
    `placement` is in metres; `shape` is an OCP TopoDS_Shape in kernel units (mm).
    """

    path: str
    name: str
    product: str
    placement: Pose
    shape: object
    prototype_key: int


@dataclass
class StepDocument:
    """What a STEP file holds: its SHA-256, its declared length unit, and the parts to extract."""

    sha256: str
    source_units: str
    instances: list[StepInstance]


@contextmanager
def quiet_stdout():
    """Send what the kernel prints to stdout (transfer statistics) to stderr for the duration."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def sniff(data: bytes, source: str) -> None:
    """Reject what is plainly not a complete STEP file before the kernel sees it.

    This looks only at the ISO-10303-21 framing (header magic and trailer), never at entities.
    """
    if not data.strip():
        raise EmptyStepFile(source)
    head = data[:4096].lstrip()
    if not head.startswith(_MAGIC):
        raise NotStepFile(source)
    if _TRAILER not in data[-4096:]:
        raise TruncatedStepFile(source)


def _unit_name(raw: str) -> str:
    raw = raw.strip().lower()
    table = {
        "millimetre": "mm",
        "millimeter": "mm",
        "mm": "mm",
        "metre": "m",
        "meter": "m",
        "m": "m",
        "centimetre": "cm",
        "centimeter": "cm",
        "inch": "inch",
        "in": "inch",
        "foot": "ft",
        "feet": "ft",
        "ft": "ft",
        "micrometre": "um",
        "micron": "um",
    }
    return table.get(raw, raw or "mm")


def _label_name(label) -> str:
    """The label's own name, or "" when it has none (a kernel auto-name such as `=>[0:1:1:2]` is none)."""
    from OCP.TDataStd import TDataStd_Name

    attr = TDataStd_Name()
    # FindAttribute crashes the process on a label without the attribute: ask first.
    if not label.IsAttribute(TDataStd_Name.GetID_s()) or not label.FindAttribute(TDataStd_Name.GetID_s(), attr):
        return ""
    name = attr.Get().ToExtString().strip()
    return "" if _AUTO_NAME.fullmatch(name) else name


def _location_pose(loc) -> Pose:
    trsf = loc.Transformation()
    m = np.eye(4)
    for i in range(3):
        for j in range(4):
            m[i, j] = trsf.Value(i + 1, j + 1)
    m[:3, 3] *= MM
    return Pose.from_matrix(m)


def _solids(shape) -> list:
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer

    out = []
    exp = TopExp_Explorer(shape, TopAbs_SOLID)
    while exp.More():
        out.append(exp.Current())
        exp.Next()
    return out


def _init_kernel_units() -> None:
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_Controller

    STEPControl_Controller.Init_s()
    # Other code in the process (cadquery's exporter, for one) may leave this static changed.
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")


def read_step_bytes(data: bytes, source: str = "<bytes>") -> StepDocument:
    """Read STEP bytes into parts to extract, in the file's world frame, lengths converted to metres.

    Raises EmptyStepFile, NotStepFile, TruncatedStepFile, StepReadError or NoSolidError.
    """
    sniff(data, source)
    fd, tmp = tempfile.mkstemp(suffix=".step")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        return _read_path(tmp, data, source)
    finally:
        os.unlink(tmp)


def _read_path(path: str, data: bytes, source: str) -> StepDocument:
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TColStd import TColStd_SequenceOfAsciiString
    from OCP.TDF import TDF_LabelSequence
    from OCP.TDocStd import TDocStd_Document
    from OCP.UnitsMethods import UnitsMethods_LengthUnit
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    _init_kernel_units()
    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    XCAFDoc_DocumentTool.SetLengthUnit_s(doc, 1.0, UnitsMethods_LengthUnit.UnitsMethods_LengthUnit_Millimeter)
    reader = STEPCAFControl_Reader()
    reader.SetNameMode(True)
    reader.SetColorMode(False)
    reader.SetLayerMode(False)
    reader.SetPropsMode(False)
    reader.SetGDTMode(False)
    reader.SetMatMode(False)
    reader.SetViewMode(False)
    if reader.ReadFile(path) != IFSelect_RetDone:
        raise StepReadError(source, "the STEP kernel could not parse the file")
    lengths, angles, solid_angles = (TColStd_SequenceOfAsciiString() for _ in range(3))
    reader.Reader().FileUnits(lengths, angles, solid_angles)
    units = [lengths.Value(i).ToCString() for i in range(1, lengths.Length() + 1)]
    if not _transfer_without_auto_names(reader, doc):
        raise StepReadError(source, "the STEP kernel could not transfer the file's geometry")

    id_names = _unnamed_occurrence_ids(reader)
    shape_tool = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    free = TDF_LabelSequence()
    shape_tool.GetFreeShapes(free)
    sha = hashlib.sha256(data).hexdigest()
    stem = os.path.splitext(os.path.basename(source))[0] or "part"
    instances: list[StepInstance] = []
    for i in range(1, free.Length() + 1):
        _walk(free.Value(i), None, str(i - 1), "", stem, id_names, instances)
    if not instances:
        raise NoSolidError(source)
    for inst, name in zip(instances, unique_names([inst.name for inst in instances]), strict=True):
        inst.name = name
    return StepDocument(sha, _unit_name(units[0]) if units else "mm", instances)


def _transfer_without_auto_names(reader, doc) -> bool:
    """Transfer with XDE's auto-naming off, so that an unnamed component or shape stays unnamed
    (instead of `=>[0:1:1:2]` or `SOLID`) and our naming rule can apply."""
    from OCP.XCAFDoc import XCAFDoc_ShapeTool

    saved = XCAFDoc_ShapeTool.AutoNaming_s()
    XCAFDoc_ShapeTool.SetAutoNaming_s(False)
    try:
        return bool(reader.Transfer(doc))
    finally:
        XCAFDoc_ShapeTool.SetAutoNaming_s(saved)


def _unnamed_occurrence_ids(reader) -> set[str]:
    """The ids of the file's assembly usage occurrences (NAUO) that have neither a description nor a
    name: the kernel names such an instance by its id (`NAUO3`, `14`), which is no name."""
    from OCP.StepRepr import StepRepr_NextAssemblyUsageOccurrence

    entities = reader.Reader().StepModel().Entities()
    entities.SelectType(StepRepr_NextAssemblyUsageOccurrence.get_type_descriptor_s(), True)
    ids = set()
    entities.Start()
    while entities.More():
        nauo = entities.Value()
        entities.Next()
        description = nauo.Description().ToCString() if nauo.HasDescription() else ""
        if not description.strip() and not nauo.Name().ToCString().strip():
            ids.add(nauo.Id().ToCString().strip())
    return ids


def _walk(
    label, location, path: str, own_name: str, product_hint: str, id_names: set[str], out: list[StepInstance]
) -> None:
    """Flatten the assembly tree below `label`, composing locations.

    `own_name` is the name of the component that instantiates `label` ("" for none, or when it is
    only the occurrence's id, one of `id_names`); `product_hint`
    is the product name to use when `label` has no name of its own: the nearest named assembly above
    it (XDE models a product whose representation holds unnamed solids as an assembly of them), else
    the file's stem.
    """
    from OCP.TDF import TDF_Label, TDF_LabelSequence
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_ShapeTool

    location = location if location is not None else TopLoc_Location()
    if XCAFDoc_ShapeTool.IsAssembly_s(label):
        hint = _label_name(label) or product_hint
        components = TDF_LabelSequence()
        XCAFDoc_ShapeTool.GetComponents_s(label, components, False)
        for k in range(1, components.Length() + 1):
            comp = components.Value(k)
            ref = TDF_Label()
            XCAFDoc_ShapeTool.GetReferredShape_s(comp, ref)
            loc = location.Multiplied(XCAFDoc_ShapeTool.GetLocation_s(comp))
            name = _label_name(comp)
            _walk(ref, loc, f"{path}.{k - 1}", "" if name in id_names else name, hint, id_names, out)
        return
    shape = XCAFDoc_ShapeTool.GetShape_s(label)
    product = _label_name(label) or product_hint
    # The label's own shape may carry a location of its own: keep the geometry in the product's
    # frame and move that location into the placement.
    own = shape.Location()
    placement_loc = location.Multiplied(own)
    proto = shape.Located(TopLoc_Location())
    solids = _solids(proto)
    if not solids:
        return
    if own_name or len(solids) == 1:
        out.append(
            StepInstance(path, own_name or product, product, _location_pose(placement_loc), proto, _shape_key(proto))
        )
        return
    # A lone shape made of several solids: one part per solid, each named for the product.
    for s, solid in enumerate(solids):
        out.append(
            StepInstance(f"{path}:{s}", product, product, _location_pose(placement_loc), solid, _shape_key(solid))
        )


def _shape_key(shape) -> int:
    """Identity of the underlying geometry, so that repeated instances of a product share extraction."""
    return shape.TShape().__hash__()


def unique_names(names: list[str]) -> list[str]:
    """Make names unique in order: the first of a name keeps it, its repeats get `_2`, `_3`, ...

    A suffixed name never takes a name that occurs in `names` itself (it skips to the next number),
    so `["bolt", "bolt", "bolt_2"]` gives `["bolt", "bolt_3", "bolt_2"]`.
    """
    taken = set(names)
    seen: set[str] = set()
    out = []
    for name in names:
        if name not in seen:
            seen.add(name)
            out.append(name)
            continue
        k = 2
        while f"{name}_{k}" in taken:
            k += 1
        unique = f"{name}_{k}"
        taken.add(unique)
        out.append(unique)
    return out
