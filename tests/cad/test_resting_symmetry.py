"""Resting planes and rotational symmetry on parts whose answers follow from their construction."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from .builders import features_of


def _rest_normals(pf):
    return sorted(tuple(np.round(pf.feature(i).normal, 6)) for i in pf.resting_planes)


def test_a_box_rests_on_its_six_faces_and_has_the_symmetry_of_a_brick(tmp_path):
    from build123d import Box

    pf = features_of(tmp_path, Box(40, 30, 20))
    assert len(pf.resting_planes) == 6
    assert pf.symmetry.continuous is None and pf.symmetry.order == 4  # D2: three two-fold axes


def test_a_cube_has_24_rotations(tmp_path):
    from build123d import Box

    assert features_of(tmp_path, Box(25, 25, 25)).symmetry.order == 24


def test_a_tall_thin_wedge_cannot_stand_on_its_small_end(tmp_path):
    from build123d import Box, BuildPart, Locations

    # an L: a 60 x 10 foot with a 10 x 10 x 80 post at one end; standing on the post's top, the
    # centre of mass (over the foot) is outside the post's 10 x 10 top face
    with BuildPart() as p:
        Box(60, 10, 10)
        with Locations((25, 0, 45)):
            Box(10, 10, 80)
    pf = features_of(tmp_path, p.part)
    normals = _rest_normals(pf)
    assert (0.0, 0.0, -1.0) in normals  # the foot's underside
    assert (0.0, 0.0, 1.0) not in normals  # the post's top
    assert pf.symmetry.order == 1


def test_symmetry_rotations_map_the_part_onto_itself(tmp_path):
    from build123d import Box, BuildPart, Hole, Locations

    # a square plate with four holes on a square pattern: four-fold about z, flips about x, y, diagonals
    with BuildPart() as p:
        Box(50, 50, 8)
        with Locations((15, 15, 4), (-15, 15, 4), (-15, -15, 4), (15, -15, 4)):
            Hole(3)
    pf = features_of(tmp_path, p.part)
    assert pf.symmetry.order == 8
    centres = np.array([h.axis.point - np.dot(h.axis.point, [0, 0, 1]) * np.array([0, 0, 1]) for h in pf.holes])
    for q in pf.symmetry.rotations:
        moved = Rotation.from_quat(q).apply(centres - pf.symmetry.center) + pf.symmetry.center
        moved[:, 2] = 0
        assert all(np.min(np.linalg.norm(centres - m, axis=1)) < 1e-9 for m in moved)
    # one hole off the pattern breaks all of it but the identity
    with BuildPart() as q:
        Box(50, 50, 8)
        with Locations((15, 15, 4), (-15, 15, 4), (-15, -15, 4), (14, -15, 4)):
            Hole(3)
    assert features_of(tmp_path, q.part, name="q").symmetry.order == 1


def test_a_pin_is_continuous_with_a_flip(tmp_path):
    from build123d import Cylinder

    s = features_of(tmp_path, Cylinder(5, 40)).symmetry
    assert s.continuous is not None and abs(s.continuous.direction @ [0, 0, 1]) == pytest.approx(1.0)
    assert len(s.rotations) == 2
    flip = Rotation.from_quat(s.rotations[1])
    assert flip.magnitude() == pytest.approx(np.pi)
    assert abs(flip.as_rotvec() @ [0, 0, 1]) < 1e-6
