"""Areas, centroids, volume and inertia from the face integrals (cad.integrals), against parts whose
figures are known in closed form: every expected value comes from the construction."""

import numpy as np
import pytest

from cadloc.cad.brep import brep_records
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
