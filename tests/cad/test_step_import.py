"""Units, assemblies and instance placements through real STEP files."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.cad.features import PART_ID_PATTERN, ExtractOptions, extract_step_bytes
from cadloc.cad.model import Pose
from cadloc.cad.step_import import unique_names

from .builders import features_of, plate_with_holes, to_step

MM = 1e-3


def test_part_written_in_inches_comes_out_in_metres(tmp_path):
    from build123d import Box, BuildPart, Hole, Locations

    # 2 x 1 x 0.5 inch block with a 0.25 inch through hole: values chosen in inches
    inch = 25.4
    with BuildPart() as p:
        Box(2 * inch, 1 * inch, 0.5 * inch)
        with Locations((0.5 * inch, 0, 0.25 * inch)):
            Hole(0.125 * inch)
    path = to_step(tmp_path, p.part, unit="inch")
    assert b"INCH" in path.read_bytes()
    (pf,) = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=False))
    assert pf.source_units == "inch" and pf.units == "m"
    (h,) = pf.holes
    assert h.radius == pytest.approx(0.125 * 0.0254, abs=1e-9)
    assert h.depth == pytest.approx(0.5 * 0.0254, abs=1e-9)
    assert h.axis.point[0] == pytest.approx(0.5 * 0.0254, abs=1e-9)
    assert pf.mass.volume == pytest.approx((2 * 1 * 0.5 - np.pi * 0.125**2 * 0.5) * 0.0254**3, rel=1e-6)


def test_assembly_instances_names_products_and_placements(tmp_path):
    from build123d import Box, BuildPart, Cylinder, Hole, Locations

    with BuildPart() as plate:
        Box(80, 40, 10)
        with Locations((-20, 0, 5), (20, 0, 5)):
            Hole(4)
    pin = Cylinder(3.9, 30)
    rot = Rotation.from_euler("xyz", [90, 0, 30], degrees=True)
    instances = [
        ("base", "plate", Pose([0, 0, 0], [0, 0, 0, 1])),
        ("pin_a", "pin", Pose(np.array([-20, 0, 10]) * MM, [0, 0, 0, 1])),
        ("pin_b", "pin", Pose(np.array([20, 0, 10]) * MM, rot.as_quat())),
    ]
    path = to_step(tmp_path, {"plate": plate.part, "pin": pin}, name="asm", instances=instances)
    parts = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=False))
    assert [p.name for p in parts] == ["base", "pin_a", "pin_b"]
    assert [p.product for p in parts] == ["plate", "pin", "pin"]
    assert len({p.id for p in parts}) == 3
    by = {p.name: p for p in parts}
    assert by["pin_b"].placement.position == pytest.approx([0.02, 0, 0.01], abs=1e-12)
    got = Rotation.from_quat(by["pin_b"].placement.orientation)
    assert (got * rot.inv()).magnitude() < 1e-9
    # features stay in the part's own frame: both pins are the same
    assert by["pin_a"].pegs[0].to_dict() == by["pin_b"].pegs[0].to_dict()
    assert by["pin_a"].pegs[0].radius == pytest.approx(3.9 * MM)
    assert len(by["base"].holes) == 2


def test_nested_subassemblies_are_flattened_with_composed_placements(tmp_path):
    import cadquery as cq

    inner = cq.Assembly(name="sub")
    inner.add(cq.Workplane().box(10, 20, 30), name="block", loc=cq.Location((100, 0, 0)))
    top = cq.Assembly(name="top")
    top.add(inner, name="subA", loc=cq.Location((0, 0, 10), (0, 0, 1), 90))
    top.add(cq.Workplane().cylinder(40, 5), name="cyl", loc=cq.Location((0, 50, 0)))
    path = tmp_path / "nested.step"
    top.export(str(path))
    parts = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=False))
    by = {p.name: p for p in parts}
    assert set(by) == {"block", "cyl"}
    # block: rotated 90 degrees about z by its parent, then moved: (100, 0, 0) -> (0, 100, 10)
    assert by["block"].placement.position == pytest.approx([0, 0.1, 0.01], abs=1e-9)
    assert by["block"].mass.volume == pytest.approx(10 * 20 * 30 * MM**3, rel=1e-9)
    assert by["cyl"].placement.position == pytest.approx([0, 0.05, 0], abs=1e-9)
    assert by["block"].id.endswith(":0.0.0")
    assert all(PART_ID_PATTERN.match(p.id) for p in parts)


def test_nested_repeats_are_named_in_file_order(tmp_path):
    import cadquery as cq

    def sub(name):
        a = cq.Assembly(name=name)
        a.add(cq.Workplane().box(10, 20, 30), name="bolt", loc=cq.Location((100, 0, 0)))
        a.add(cq.Workplane().box(5, 5, 5), name="nut", loc=cq.Location((0, 0, 50)))
        return a

    top = cq.Assembly(name="top")
    top.add(sub("subA"), name="subA", loc=cq.Location((0, 0, 10)))
    top.add(sub("subB"), name="subB", loc=cq.Location((0, 200, 10)))
    top.add(cq.Workplane().cylinder(40, 5), name="cyl")
    path = tmp_path / "nested2.step"
    top.export(str(path))
    parts = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=False))
    assert [p.id.split(":", 1)[1] for p in parts] == ["0.0.0", "0.0.1", "0.1.0", "0.1.1", "0.2"]
    assert [(p.name, p.product) for p in parts] == [
        ("bolt", "bolt"),
        ("nut", "nut"),
        ("bolt_2", "bolt"),
        ("nut_2", "nut"),
        ("cyl", "cyl"),
    ]
    assert [tuple(np.round(p.placement.position / MM, 9)) for p in parts[:4]] == [
        (100, 0, 10),
        (0, 0, 60),
        (100, 200, 10),
        (0, 200, 60),
    ]


def test_unnamed_instances_take_their_products_name(tmp_path):
    from build123d import Box, Cylinder

    instances = [
        ("", "plate", Pose.identity()),
        ("", "pin", Pose([0.05, 0, 0], [0, 0, 0, 1])),
        ("", "pin", Pose([-0.05, 0, 0], [0, 0, 0, 1])),
        ("pin_2", "pin", Pose([0, 0.05, 0], [0, 0, 0, 1])),  # a name of its own that a repeat must not take
    ]
    path = to_step(tmp_path, {"plate": Box(80, 40, 10), "pin": Cylinder(3, 30)}, name="asm", instances=instances)
    parts = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=False))
    assert [p.name for p in parts] == ["plate", "pin", "pin_3", "pin_2"]
    assert [p.product for p in parts] == ["plate", "pin", "pin", "pin"]
    assert not any("=>" in p.name for p in parts)


def test_unique_names_rule():
    assert unique_names([]) == []
    assert unique_names(["a", "b", "a", "a", "b"]) == ["a", "b", "a_2", "a_3", "b_2"]
    assert unique_names(["bolt", "bolt", "bolt_2"]) == ["bolt", "bolt_3", "bolt_2"]
    assert unique_names(["x_2", "x", "x"]) == ["x_2", "x", "x_3"]


def test_lone_shape_with_several_solids_gives_one_part_per_solid(tmp_path):
    from build123d import Box, Compound, Location

    a = Box(10, 10, 10)
    b = Box(5, 5, 5).moved(Location((50, 0, 0)))
    parts = extract_step_bytes(
        to_step(tmp_path, Compound([a, b]), name="two").read_bytes(), "two.step", ExtractOptions(mesh=False)
    )
    assert sorted(round(p.mass.volume / MM**3) for p in parts) == [125, 1000]
    assert len({p.id for p in parts}) == 2
    assert [p.id.split(":", 1)[1] for p in parts] == ["0:0", "0:1"]
    assert [p.name for p in parts] == ["two", "two_2"] and {p.product for p in parts} == {"two"}


def test_mesh_is_closed_and_in_metres(tmp_path):
    import trimesh

    pf = features_of(tmp_path, plate_with_holes(), mesh=True)
    m = trimesh.Trimesh(pf.mesh.vertices, pf.mesh.triangles, process=False)
    assert m.is_watertight
    assert m.volume == pytest.approx(pf.mass.volume, rel=2e-3)
    assert np.ptp(pf.mesh.vertices[:, 0]) == pytest.approx(0.1, abs=1e-9)


def test_part_ids_are_url_safe_or_refused():
    from cadloc.cad.features import part_id

    assert part_id("ab" * 32, "0.2.1") == "abababababababab:0.2.1"
    with pytest.raises(ValueError, match="URL-safe"):
        part_id("ab" * 32, "0/2/1")
    with pytest.raises(ValueError, match="128"):
        part_id("ab" * 32, ".".join(["7"] * 60))
