"""Round and polygonal holes and pegs on parts built with known features (expected values from the
construction, in metres)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from .builders import PLATE, features_of, plate_with_holes

MM = 1e-3
TOL = 1e-7


def _hole_at(pf, x, y):
    matches = [h for h in pf.holes if np.allclose(h.axis.point[:2], np.array([x, y]) * MM, atol=1e-6)]
    assert len(matches) == 1, f"expected one hole at ({x}, {y}), found {len(matches)}"
    return matches[0]


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    return features_of(tmp_path_factory.mktemp("plate"), plate_with_holes())


def test_every_round_hole_is_found_once(plate):
    assert sorted(round(h.radius / MM, 6) for h in plate.holes) == [3.0, 4.0, 4.0, 5.0]


def test_through_hole(plate):
    h = _hole_at(plate, -35, 0)
    t = PLATE[2]
    assert h.through and len(h.openings) == 2
    assert h.radius == pytest.approx(5 * MM, abs=TOL)
    assert h.depth == pytest.approx(t * MM, abs=TOL)
    zs = sorted(o.point[2] for o in h.openings)
    assert zs == pytest.approx([-t / 2 * MM, t / 2 * MM], abs=TOL)
    for o in h.openings:  # openings point out of the hole, away from the part
        assert o.direction == pytest.approx([0, 0, np.sign(o.point[2])])
        assert o.counterbore is None and o.countersink is None


def test_counterbored_hole(plate):
    h = _hole_at(plate, 35, 0)
    assert h.through and h.radius == pytest.approx(4 * MM, abs=TOL)
    top = max(h.openings, key=lambda o: o.point[2])
    bottom = min(h.openings, key=lambda o: o.point[2])
    assert top.counterbore.radius == pytest.approx(7 * MM, abs=TOL)
    assert top.counterbore.depth == pytest.approx(5 * MM, abs=TOL)
    assert bottom.counterbore is None
    assert h.depth == pytest.approx(PLATE[2] * MM, abs=TOL)


def test_countersunk_blind_hole(plate):
    h = _hole_at(plate, 0, 18)
    assert not h.through and len(h.openings) == 1
    o = h.openings[0]
    assert o.direction == pytest.approx([0, 0, 1])
    assert o.point[2] == pytest.approx(PLATE[2] / 2 * MM, abs=TOL)
    assert h.radius == pytest.approx(3 * MM, abs=TOL)
    assert h.depth == pytest.approx(12 * MM, abs=1e-6)
    assert o.countersink.radius == pytest.approx(6 * MM, abs=1e-6)
    assert o.countersink.angle == pytest.approx(np.pi / 2, abs=1e-6)
    # the axis starts at the opening and points out of it
    assert h.axis.direction == pytest.approx([0, 0, 1])


def test_blind_hole(plate):
    h = _hole_at(plate, 0, -18)
    assert not h.through and h.depth == pytest.approx(8 * MM, abs=TOL)
    assert h.openings[0].direction == pytest.approx([0, 0, 1])


def test_boss_is_a_peg_and_never_a_hole(plate):
    assert not any(np.allclose(h.axis.point[:2], 0, atol=1e-6) for h in plate.holes)
    bosses = [p for p in plate.pegs if p.shape == "round"]
    assert len(bosses) == 1
    boss = bosses[0]
    assert boss.radius == pytest.approx(6 * MM, abs=TOL)
    assert boss.length == pytest.approx(15 * MM, abs=TOL)
    assert boss.axis.direction == pytest.approx([0, 0, 1])  # towards its free end
    assert boss.axis.point == pytest.approx([0, 0, (PLATE[2] / 2 + 7.5) * MM], abs=TOL)


def test_square_through_hole_and_pocket(plate):
    assert len(plate.polygonal_holes) == 2
    through = [h for h in plate.polygonal_holes if h.through]
    pocket = [h for h in plate.polygonal_holes if not h.through]
    assert len(through) == 1 and len(pocket) == 1
    sq = through[0]
    assert sq.sides == 4 and sq.width == pytest.approx(10 * MM) and sq.height == pytest.approx(10 * MM)
    assert sq.depth == pytest.approx(PLATE[2] * MM) and sq.corner_radius == 0.0
    assert sq.axis.point[:2] == pytest.approx(np.array([-35, 20]) * MM)
    pk = pocket[0]
    assert (pk.width, pk.height) == (pytest.approx(12 * MM), pytest.approx(8 * MM))
    assert abs(pk.x_dir @ [1, 0, 0]) == pytest.approx(1.0)  # the width runs along x
    assert pk.depth == pytest.approx(6 * MM) and len(pk.openings) == 1
    assert pk.openings[0].direction == pytest.approx([0, 0, 1])
    # no plate outline and no corner counts as a peg or round hole
    assert not [p for p in plate.pegs if p.shape == "polygon"]


def test_holes_on_an_arbitrarily_rotated_part(tmp_path):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Transform
    from OCP.gp import gp_Quaternion, gp_Trsf, gp_Vec

    rot = Rotation.from_euler("xyz", [31, -47, 112], degrees=True)
    shift = np.array([12.0, -7.0, 33.0])  # mm
    trsf = gp_Trsf()
    trsf.SetRotation(gp_Quaternion(*rot.as_quat()))
    trsf.SetTranslationPart(gp_Vec(*shift))
    part = plate_with_holes()
    moved = BRepBuilderAPI_Transform(part.wrapped, trsf, True).Shape()  # geometry really moved
    pf = features_of(tmp_path, moved)
    ref = features_of(tmp_path, part, name="ref")
    assert pf.placement.position == pytest.approx([0, 0, 0])
    assert len(pf.holes) == len(ref.holes) == 4
    for h in ref.holes:
        expect_p = rot.apply(np.array(h.axis.point)) + shift * MM
        match = [g for g in pf.holes if np.allclose(g.axis.point, expect_p, atol=1e-6)]
        assert len(match) == 1
        g = match[0]
        assert g.axis.direction == pytest.approx(rot.apply(np.array(h.axis.direction)), abs=1e-6)
        assert (g.radius, g.depth, g.through) == (pytest.approx(h.radius), pytest.approx(h.depth), h.through)
    assert sorted((round(h.width / MM, 6), h.through) for h in pf.polygonal_holes) == [(10.0, True), (12.0, False)]
    assert pf.mass.volume == pytest.approx(ref.mass.volume, rel=1e-9)
    assert pf.mass.center_of_mass == pytest.approx(rot.apply(np.array(ref.mass.center_of_mass)) + shift * MM, abs=1e-9)


def test_a_located_part_keeps_its_own_frame_and_gets_a_placement(tmp_path):
    from build123d import Location

    moved = plate_with_holes().moved(Location((12, -7, 33), (0, 0, 90)))
    pf = features_of(tmp_path, moved)
    assert pf.placement.position == pytest.approx(np.array([12, -7, 33]) * MM)
    assert Rotation.from_quat(pf.placement.orientation).as_euler("xyz", degrees=True) == pytest.approx([0, 0, 90])
    assert _hole_at(pf, -35, 0).radius == pytest.approx(5 * MM)


def _split_hole_plate():
    """Two halves of a 60 x 40 x 10 block, each with half of a D16 through hole at the origin, fused
    without merging faces: the hole wall is two half-cylinder faces, the top and bottom two faces."""
    from build123d import Box, BuildPart, Cylinder, Locations, Mode
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Fuse

    halves = []
    for sx in (-1, 1):
        with BuildPart() as p:
            with Locations((sx * 15, 0, 0)):
                Box(30, 40, 10)
            Cylinder(8, 10, mode=Mode.SUBTRACT)
        halves.append(p.part.wrapped)
    fuse = BRepAlgoAPI_Fuse(halves[0], halves[1])
    fuse.Build()
    return fuse.Shape()


def test_hole_split_in_two_faces_is_one_hole(tmp_path):
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Cylinder
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    shape = _split_hole_plate()
    cylinders = 0
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        cylinders += BRepAdaptor_Surface(TopoDS.Face_s(exp.Current())).GetType() == GeomAbs_Cylinder
        exp.Next()
    assert cylinders == 2  # the construction really splits the wall
    pf = features_of(tmp_path, shape)
    assert len(pf.holes) == 1
    h = pf.holes[0]
    assert h.radius == pytest.approx(8 * MM) and h.through and h.depth == pytest.approx(10 * MM)
    top = [p for p in pf.planes if p.normal @ [0, 0, 1] > 0.999]
    assert len(top) == 1 and top[0].area == pytest.approx((60 * 40 - np.pi * 64) * MM**2, rel=1e-6)
    assert top[0].face_loops == (1, 1)  # two faces, each bounded by one loop around its half hole


def test_holes_in_bspline_form(tmp_path):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_NurbsConvert

    conv = BRepBuilderAPI_NurbsConvert(plate_with_holes().wrapped, True)
    pf = features_of(tmp_path, conv.Shape())
    assert sorted(round(h.radius / MM, 4) for h in pf.holes) == [3.0, 4.0, 4.0, 5.0]
    h = _hole_at(pf, 35, 0)
    top = max(h.openings, key=lambda o: o.point[2])
    assert top.counterbore.radius == pytest.approx(7 * MM, abs=1e-6)
    assert len(pf.polygonal_holes) == 2
    assert len([p for p in pf.pegs if p.shape == "round"]) == 1


def test_rounded_square_hole_corners_are_not_round_holes(tmp_path):
    from build123d import Box, BuildPart, BuildSketch, Mode, Plane, RectangleRounded, extrude

    with BuildPart() as p:
        Box(80, 80, 15)
        with BuildSketch(Plane.XY.offset(-7.5)):
            RectangleRounded(30, 20, 4)
        extrude(amount=15, mode=Mode.SUBTRACT)
    pf = features_of(tmp_path, p.part)
    assert pf.holes == ()
    assert len(pf.polygonal_holes) == 1
    h = pf.polygonal_holes[0]
    assert h.corner_radius == pytest.approx(4 * MM)
    assert (h.width, h.height) == (pytest.approx(30 * MM), pytest.approx(20 * MM))
    assert h.through and h.depth == pytest.approx(15 * MM)


def test_stable_ids(tmp_path):
    from cadloc.cad.features import ExtractOptions, extract_step_bytes

    from .builders import to_step

    data = to_step(tmp_path, plate_with_holes()).read_bytes()
    (a,) = extract_step_bytes(data, "a.step", ExtractOptions(mesh=False))
    (b,) = extract_step_bytes(data, "b.step", ExtractOptions(mesh=False))
    assert a.id == b.id and a.id.startswith(__import__("hashlib").sha256(data).hexdigest()[:16])
    for group in ("planes", "holes", "polygonal_holes", "pegs", "axes"):
        assert [f.to_dict() for f in getattr(a, group)] == [f.to_dict() for f in getattr(b, group)]
