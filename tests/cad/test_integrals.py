"""Areas, centroids, volume and inertia from the face integrals (cad.integrals), against parts whose
figures are known in closed form: every expected value comes from the construction."""

import numpy as np
import pytest

from cadloc.cad.brep import brep_records
from cadloc.cad.bspline import basis_rows
from cadloc.cad.mass import mass_properties

MM = 1e-3
REL = 1e-9  # relative tolerance on volumes, areas and moments; positions to 1e-12 m


def _rec(shape):
    return brep_records(getattr(shape, "wrapped", shape))


def _inertia(mp):
    """The inertia tensor about the centre of mass (m^5) from the principal axes and moments."""
    return mp.principal_axes.T @ np.diag(mp.principal_moments) @ mp.principal_axes


def _check(shape, volume, com, inertia, faces=None):
    rec = _rec(shape)
    mp = mass_properties(rec)
    assert mp.volume == pytest.approx(volume, rel=REL)
    assert mp.center_of_mass == pytest.approx(com, abs=1e-12)
    scale = np.abs(inertia).max()
    assert np.abs(_inertia(mp) - inertia).max() < REL * scale
    if faces is not None:
        got = sorted((f.kind, round(f.area / MM**2, 6)) for f in rec.faces)
        assert got == sorted((k, round(a, 6)) for k, a in faces)
    return rec, mp


def _solid_cylinder_inertia(m, r, h):
    return np.diag([m * (3 * r**2 + h**2) / 12, m * (3 * r**2 + h**2) / 12, m * r**2 / 2])


def test_box_with_an_off_centre_hole():
    from build123d import Box, BuildPart, Hole, Locations

    a, b, c, r, x0 = 40.0, 20.0, 10.0, 4.0, 8.0  # mm; the hole along z at (8, 0)
    with BuildPart() as p:
        Box(a, b, c)
        with Locations((x0, 0, c / 2)):
            Hole(r)
    m_box, m_hole = a * b * c, np.pi * r**2 * c
    volume = m_box - m_hole
    cx = -m_hole * x0 / volume
    box = np.diag([m_box * (b**2 + c**2), m_box * (a**2 + c**2), m_box * (a**2 + b**2)]) / 12
    hole = _solid_cylinder_inertia(m_hole, r, c) + m_hole * np.diag([0, x0**2, x0**2])
    about_origin = box - hole
    inertia = about_origin - volume * np.diag([0, cx**2, cx**2])  # parallel axes, to the centre of mass
    rec, _ = _check(p.part, volume * MM**3, [cx * MM, 0, 0], inertia * MM**5)
    wall = [f for f in rec.faces if f.kind == "cylinder"]
    assert sum(f.area for f in wall) == pytest.approx(2 * np.pi * r * c * MM**2, rel=REL)
    top = [f for f in rec.faces if f.kind == "plane" and f.normal[2] > 0.5]
    (t,) = top
    assert t.area == pytest.approx((a * b - np.pi * r**2) * MM**2, rel=REL)
    assert t.centroid == pytest.approx(
        np.array([-np.pi * r**2 * x0 / (a * b - np.pi * r**2), 0, c / 2]) * MM, abs=1e-12
    )


def test_cylinder_cone_sphere_and_torus():
    from build123d import Cone, Cylinder, Sphere, Torus

    r, h = 5.0, 20.0
    m = np.pi * r**2 * h
    _check(
        Cylinder(r, h),
        m * MM**3,
        [0, 0, 0],
        _solid_cylinder_inertia(m, r, h) * MM**5,
        faces=[("cylinder", 2 * np.pi * r * h), ("plane", np.pi * r**2), ("plane", np.pi * r**2)],
    )

    big, small = 6.0, 2.0  # a frustum, z from -h/2 (radius big) to h/2 (radius small)
    hc = 12.0
    volume = np.pi * hc / 3 * (big**2 + big * small + small**2)
    zc = hc / 4 * (big**2 + 2 * big * small + 3 * small**2) / (big**2 + big * small + small**2) - hc / 2
    slant = np.hypot(hc, big - small)
    rec = _rec(Cone(big, small, hc))
    mp = mass_properties(rec)
    assert mp.volume == pytest.approx(volume * MM**3, rel=REL)
    assert mp.center_of_mass == pytest.approx([0, 0, zc * MM], abs=1e-12)
    # the moment about the axis: integral of r^2 over the section, r linear in z
    izz = np.pi / 10 * hc * (big**5 - small**5) / (big - small)
    assert _inertia(mp)[2, 2] == pytest.approx(izz * MM**5, rel=REL)
    (side,) = [f for f in rec.faces if f.kind == "cone"]
    assert side.area == pytest.approx(np.pi * (big + small) * slant * MM**2, rel=REL)

    rs = 7.0
    ms = 4 / 3 * np.pi * rs**3
    _check(
        Sphere(rs), ms * MM**3, [0, 0, 0], np.eye(3) * 0.4 * ms * rs**2 * MM**5, faces=[("sphere", 4 * np.pi * rs**2)]
    )

    major, minor = 10.0, 3.0
    mt = 2 * np.pi**2 * major * minor**2
    it = np.diag([mt * (major**2 / 2 + 5 * minor**2 / 8)] * 2 + [mt * (major**2 + 3 * minor**2 / 4)])
    _check(Torus(major, minor), mt * MM**3, [0, 0, 0], it * MM**5, faces=[("torus", 4 * np.pi**2 * major * minor)])


def test_half_sphere_through_its_poles_and_seam():
    from build123d import Sphere

    r = 9.0
    half = Sphere(r, arc_size1=0, align=None)  # z >= 0, centred on the origin
    m = 2 / 3 * np.pi * r**3
    zc = 3 * r / 8
    about_base = np.diag([0.4 * m * r**2] * 3)
    inertia = about_base - m * np.diag([zc**2, zc**2, 0])
    _check(
        half, m * MM**3, [0, 0, zc * MM], inertia * MM**5, faces=[("sphere", 2 * np.pi * r**2), ("plane", np.pi * r**2)]
    )


def test_rotated_and_moved_part_moves_its_figures():
    from build123d import Box, Location

    a, b, c = 30.0, 12.0, 8.0
    loc = Location((11.0, -7.0, 3.0), (20.0, 35.0, -50.0))
    rec, mp = _check(
        Box(a, b, c).moved(loc),
        a * b * c * MM**3,
        np.array(tuple(loc.position)) * MM,
        _rotated(loc, np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2]) * a * b * c / 12) * MM**5,
    )
    assert sorted(round(f.area / MM**2, 9) for f in rec.faces) == sorted([a * b] * 2 + [a * c] * 2 + [b * c] * 2)


def _rotated(loc, inertia):
    trsf = loc.wrapped.Transformation()
    m = np.array([[trsf.Value(i, j) for j in (1, 2, 3)] for i in (1, 2, 3)])
    return m @ inertia @ m.T


def test_b_spline_faces_of_an_exact_nurbs_cylinder():
    """The NURBS form of a cylinder and a box (rational B-spline faces) integrate like the original."""
    from build123d import Box, Cylinder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_NurbsConvert

    r, h = 5.0, 20.0
    m = np.pi * r**2 * h
    nurbs = BRepBuilderAPI_NurbsConvert(Cylinder(r, h).wrapped, True).Shape()
    rec, _ = _check(nurbs, m * MM**3, [0, 0, 0], _solid_cylinder_inertia(m, r, h) * MM**5)
    assert sum(f.area for f in rec.faces) == pytest.approx((2 * np.pi * r * h + 2 * np.pi * r**2) * MM**2, rel=REL)
    box = BRepBuilderAPI_NurbsConvert(Box(10, 20, 30).wrapped, True).Shape()
    _check(box, 6000 * MM**3, [0, 0, 0], np.diag([20**2 + 30**2, 10**2 + 30**2, 10**2 + 20**2]) * 500 * MM**5)


def test_torus_record_carries_its_axis_of_revolution():
    """brep.py once read a torus's axis through a branch that did the same either way: it is Axis()."""
    from build123d import Location, Torus

    loc = Location((3.0, 4.0, 5.0), (30.0, 40.0, 0.0))
    rec = _rec(Torus(10.0, 3.0).moved(loc))
    (face,) = rec.faces
    trsf = loc.wrapped.Transformation()
    axis = np.array([trsf.Value(i, 3) for i in (1, 2, 3)])  # the moved z axis
    assert face.kind == "torus" and face.radius == pytest.approx(10.0 * MM)
    assert abs(face.axis_dir @ axis) == pytest.approx(1.0, abs=1e-12)
    assert face.axis_point == pytest.approx(np.array([3.0, 4.0, 5.0]) * MM, abs=1e-12)


def _walked(monkeypatch):
    """Record, per face, whether its boundary was walked from its 3-D edges (no pcurves)."""
    from cadloc.cad import brep

    seen = []
    walk = brep._walk_boundary

    def spy(uv, kind, frame, uses, sampler):
        done = walk(uv, kind, frame, uses, sampler)
        seen.append((kind, done))
        return done

    monkeypatch.setattr(brep, "_walk_boundary", spy)
    return seen


def test_cone_closed_by_its_apex_is_walked_and_exact(monkeypatch):
    """A full cone (its apex a degenerate edge) integrates from its 3-D edges, to rounding."""
    from build123d import Cone, Location

    r, h = 6.0, 15.0
    m = np.pi * r**2 * h / 3
    zc = -h / 2 + h / 4  # build123d centres the cone's height on the origin: the base at z = -h/2
    ixx = m * (3 * r**2 / 20 + 3 * h**2 / 80)  # about a transverse axis through the centre of mass
    loc = Location((2.0, -3.0, 4.0), (25.0, -40.0, 10.0))
    seen = _walked(monkeypatch)
    _check(
        Cone(r, 0.0, h).moved(loc),
        m * MM**3,
        _moved_point(loc, [0, 0, zc]) * MM,
        _rotated(loc, np.diag([ixx, ixx, 0.3 * m * r**2])) * MM**5,
    )
    assert ("cone", True) in seen and ("cone", False) not in seen


def test_blind_hole_with_a_drill_point_is_walked_and_exact(monkeypatch):
    """A box with a blind drilled hole ending in a 118-degree point: volume, centre of mass and the
    moment about the hole's axis in closed form; the point's cone is walked from its edges."""
    from build123d import Box, BuildPart, Cone, Cylinder, Locations, Mode

    a, b, c, r, depth = 30.0, 20.0, 16.0, 3.0, 9.0  # the hole along -z from the top face, at (x0, 0)
    x0 = 5.0
    tip = r / np.tan(np.radians(59.0))
    with BuildPart() as p:
        Box(a, b, c)
        with Locations((x0, 0, c / 2 - depth / 2)):
            Cylinder(r, depth, mode=Mode.SUBTRACT)
        with Locations((x0, 0, c / 2 - depth - tip / 2)):
            Cone(0.0, r, tip, mode=Mode.SUBTRACT)  # apex down
    m_box, m_cyl, m_cone = a * b * c, np.pi * r**2 * depth, np.pi * r**2 * tip / 3
    volume = m_box - m_cyl - m_cone
    z_cyl = c / 2 - depth / 2
    z_cone = c / 2 - depth - tip / 4  # a cone's centre of mass: a quarter of its height from its base
    com = np.array([-(m_cyl + m_cone) * x0, 0.0, -(m_cyl * z_cyl + m_cone * z_cone)]) / volume
    # moment about the vertical line through the centre of mass, by parallel axes
    i_box = m_box * (a**2 + b**2) / 12 + m_box * com[0] ** 2
    i_hole = (m_cyl * r**2 / 2 + 0.3 * m_cone * r**2) + (m_cyl + m_cone) * (x0 - com[0]) ** 2
    seen = _walked(monkeypatch)
    mp = mass_properties(_rec(p.part))
    assert mp.volume == pytest.approx(volume * MM**3, rel=REL)
    assert mp.center_of_mass == pytest.approx(com * MM, abs=1e-12)
    assert _inertia(mp)[2, 2] == pytest.approx((i_box - i_hole) * MM**5, rel=REL)
    assert ("cone", True) in seen and ("cone", False) not in seen


def _moved_point(loc, p):
    trsf = loc.wrapped.Transformation()
    m = np.array([[trsf.Value(i, j) for j in (1, 2, 3, 4)] for i in (1, 2, 3)])
    return m[:, :3] @ np.asarray(p, dtype=float) + m[:, 3]


def test_face_boundaries_are_their_loops_outer_first():
    """Each face's boundary is its loops' points, the outer loop first, whatever order the kernel
    gives the wires in; every loop closes on its edges (a plate with two holes: faces of 1 to 3 loops);
    the part's points are the faces' boundaries in order, and each face's box bounds its own."""
    from build123d import Box, BuildPart, Hole, Locations

    with BuildPart() as p:
        Box(40.0, 20.0, 10.0)
        with Locations((-10.0, 0.0, 5.0), (10.0, 0.0, 5.0)):
            Hole(3.0)
    rec = _rec(p.part)
    assert sorted(len(f.loops) for f in rec.faces if f.kind == "plane") == [1, 1, 1, 1, 3, 3]
    for f in rec.faces:
        assert f.loops[0].outer and not any(lp.outer for lp in f.loops[1:])
        assert np.array_equal(f.boundary, np.vstack([lp.points for lp in f.loops]))
        for lp in f.loops:
            # consecutive points are on the loop's edges: no jump longer than a side of the box
            assert np.linalg.norm(np.diff(lp.points, axis=0), axis=1).max() <= 40.0 * MM + 1e-12
    assert np.array_equal(rec.points, np.vstack([f.boundary for f in rec.faces]))
    for f, box in zip(rec.faces, rec.boxes, strict=True):
        assert np.array_equal(box, [f.boundary.min(axis=0), f.boundary.max(axis=0)])
    top = next(f for f in rec.faces if f.kind == "plane" and f.normal[2] > 0.5)
    assert top.area == pytest.approx((40.0 * 20.0 - 2 * np.pi * 3.0**2) * MM**2, rel=REL)
    outer = top.loops[0].points
    assert np.ptp(outer[:, 0]) == pytest.approx(40.0 * MM) and np.ptp(outer[:, 1]) == pytest.approx(20.0 * MM)


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_one_piece_basis_is_the_general_basis_to_the_bit(degree):
    # a single polynomial piece takes the shortcut (no span search); the same piece inside a longer
    # knot vector takes the general path, with the same knots about every parameter
    rng = np.random.default_rng(degree)
    a, b = sorted(rng.uniform(-3.0, 3.0, 2))
    piece = np.array([a] * (degree + 1) + [b] * (degree + 1))
    longer = np.concatenate([piece, [b + 1.0] * (degree + 1)])
    t = np.concatenate([[a], rng.uniform(a, b, 200)])
    first, values, deriv = basis_rows(piece, degree, t)
    first_l, values_l, deriv_l = basis_rows(longer, degree, t)
    assert values.shape == deriv.shape == (degree + 1, len(t))
    assert np.array_equal(first, first_l) and np.array_equal(values, values_l) and np.array_equal(deriv, deriv_l)
    np.testing.assert_allclose(values.sum(axis=0), 1.0, rtol=1e-14)
