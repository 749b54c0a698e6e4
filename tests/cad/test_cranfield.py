"""The Cranfield benchmark: every designed hole, polygonal hole, peg and mating plane is recovered
from the package's own STEP files, in the right place and size; no two parts interpenetrate."""

import itertools

import numpy as np
import pytest

from cadloc.cad.cranfield import CranfieldDims, cranfield_assembly, write_cranfield
from cadloc.cad.features import ExtractOptions, extract_step_bytes

MM = 1e-3
D = CranfieldDims()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return write_cranfield(tmp_path_factory.mktemp("cranfield"))


@pytest.fixture(scope="module")
def assembly(files):
    data = files["assembly"].read_bytes()
    return {p.name: p for p in extract_step_bytes(data, files["assembly"].name, ExtractOptions(mesh=False))}


def _xy(feature):
    return tuple(np.round(feature.axis.point[:2] / MM, 3))


def test_assembly_has_every_instance_with_its_designed_placement(assembly):
    design = cranfield_assembly()
    assert set(assembly) == {name for name, _, _ in design.instances}
    for name, product, pose in design.instances:
        got = assembly[name]
        assert got.product == product
        assert got.placement.position == pytest.approx(pose.position, abs=1e-12)
        assert abs(abs(got.placement.orientation @ pose.orientation) - 1) < 1e-12


def test_face_plate_holes(assembly):
    plate = assembly["plate_bottom"]
    round_holes = sorted(plate.holes, key=lambda h: h.radius)
    assert [round(2 * h.radius / MM, 6) for h in round_holes] == [D.round_hole, D.round_hole, D.shaft_hole]
    assert {_xy(h) for h in round_holes[:2]} == {(-84.16, 104.38), (84.16, 104.38)}
    assert _xy(round_holes[2]) == (0.0, 20.0)
    for h in plate.holes:
        assert h.through and h.depth == pytest.approx(D.thickness * MM)
        assert len(h.openings) == 2
        for o in h.openings:  # 3 mm x 45 degree chamfer on both faces
            assert o.countersink.radius == pytest.approx(h.radius + D.chamfer * MM)
            assert o.countersink.angle == pytest.approx(np.pi / 2)
            assert o.countersink.depth == pytest.approx(D.chamfer * MM)
    assert len(plate.polygonal_holes) == 2
    for q in plate.polygonal_holes:
        assert q.sides == 4 and q.through
        assert (q.width, q.height) == (pytest.approx(D.square_hole * MM), pytest.approx(D.square_hole * MM))
        assert q.depth == pytest.approx(D.thickness * MM)
        assert all(o.countersink.depth == pytest.approx(D.chamfer * MM) for o in q.openings)
    assert {_xy(q) for q in plate.polygonal_holes} == {(-54.0, -55.0), (54.0, -55.0)}
    assert plate.pegs == ()


def test_plate_mating_planes_and_resting(assembly):
    plate = assembly["plate_bottom"]
    faces = {tuple(np.round(p.normal, 9)): p for p in plate.planes if abs(p.normal[2]) > 0.999}
    bottom, top = faces[(0.0, 0.0, -1.0)], faces[(0.0, 0.0, 1.0)]
    assert bottom.offset == pytest.approx(0.0) and top.offset == pytest.approx(D.thickness * MM)
    assert bottom.id in plate.resting_planes and top.id in plate.resting_planes
    assert plate.planes[0].id in (bottom.id, top.id)  # the largest planes


def test_pegs_and_shaft(assembly):
    rp = assembly["round_peg_left"]
    assert sorted((p.shape, round(2 * p.radius / MM, 6), round(p.length / MM, 6)) for p in rp.pegs) == [
        ("round", D.round_end, 30.0)
    ] * 2 + [("round", D.round_collar, 30.0)]
    sq = assembly["square_peg_left"]
    assert sorted((p.shape, round(p.width / MM, 6), round(p.height / MM, 6)) for p in sq.pegs) == [
        ("polygon", D.square_end, D.square_end)
    ] * 2 + [("polygon", D.square_collar, D.square_collar)]
    ends = [p for p in sq.pegs if p.width < D.square_collar * MM]
    assert sorted(p.axis.direction[2] for p in ends) == [-1.0, 1.0]  # each end points to its free end
    sh = assembly["shaft"]
    (square,) = [p for p in sh.pegs if p.shape == "polygon"]
    assert square.width == pytest.approx(D.shaft_square * MM) and square.corner_radius == pytest.approx(
        D.square_corner * MM
    )
    assert sorted(round(2 * p.radius / MM, 6) for p in sh.pegs if p.shape == "round") == [D.shaft_end] * 2


def test_separator_pendulum_head(assembly):
    sep = assembly["separator"]
    assert len(sep.polygonal_holes) == 2 and sep.holes == ()
    assert {_xy(q) for q in sep.polygonal_holes} == {(-54.0, 0.0), (54.0, 0.0)}
    assert all(q.width == pytest.approx(D.separator_hole * MM) and q.through for q in sep.polygonal_holes)
    pen = assembly["pendulum"]
    (sq,) = pen.polygonal_holes
    assert sq.width == pytest.approx(D.pendulum_hole * MM) and sq.corner_radius == pytest.approx(D.square_corner * MM)
    assert pen.holes == ()  # the rounded corners are not round holes
    (pin,) = [p for p in pen.pegs if p.shape == "round"]
    assert pin.radius == pytest.approx(D.pin_diameter / 2 * MM) and pin.length == pytest.approx(D.pin_length * MM)
    assert pin.axis.direction == pytest.approx([0, 1, 0])
    head = assembly["pendulum_head"]
    (h,) = head.holes
    assert not h.through and h.depth == pytest.approx(D.head_hole_depth * MM)
    assert h.radius == pytest.approx(D.pin_diameter / 2 * MM)
    assert h.openings[0].countersink.radius == pytest.approx((D.pin_diameter / 2 + D.head_countersink) * MM)


def test_symmetries(assembly):
    assert assembly["round_peg_left"].symmetry.continuous is not None
    assert len(assembly["round_peg_left"].symmetry.rotations) == 2  # identity and the end-over-end flip
    assert assembly["square_peg_left"].symmetry.order == 8
    assert assembly["shaft"].symmetry.order == 8
    assert assembly["plate_bottom"].symmetry.order == 2
    assert assembly["separator"].symmetry.order == 2
    assert assembly["pendulum"].symmetry.order == 2
    head = assembly["pendulum_head"].symmetry
    assert head.continuous is not None and len(head.rotations) == 1  # the blind hole forbids a flip


def test_no_two_parts_interpenetrate():
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    from cadloc.cad.step_export import _location

    design = cranfield_assembly()
    placed = {name: design.products[product].Moved(_location(pose)) for name, product, pose in design.instances}
    overlaps = {}
    for a, b in itertools.combinations(placed, 2):
        common = BRepAlgoAPI_Common(placed[a], placed[b])
        props = GProp_GProps()
        BRepGProp.VolumeProperties_s(common.Shape(), props)
        overlaps[(a, b)] = props.Mass()  # mm^3
    assert max(overlaps.values()) < 1e-3, {k: v for k, v in overlaps.items() if v >= 1e-3}


def test_remake_figures_do_interpenetrate():
    """The check above can fail: with the remake's D90 hub, pendulum and separator overlap."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    from cadloc.cad.step_export import _location

    design = cranfield_assembly(CranfieldDims(hub_diameter=90.0))
    shapes = {n: design.products[p].Moved(_location(pose)) for n, p, pose in design.instances}
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(BRepAlgoAPI_Common(shapes["pendulum"], shapes["separator"]).Shape(), props)
    assert props.Mass() > 100.0
