"""The PartFeatures JSON form: the contract's fields, SI units, lossless round trip."""

import json

import numpy as np
import pytest

from cadloc.cad.model import PartFeatures

from .builders import features_of, plate_with_holes

CONTRACT_KEYS = {
    "id",
    "name",
    "product",
    "units",
    "source_units",
    "placement",
    "volume",
    "center_of_mass",
    "principal_axes",
    "planes",
    "resting_planes",
    "holes",
    "polygonal_holes",
    "pegs",
    "axes",
    "symmetry",
}


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    return features_of(tmp_path_factory.mktemp("m"), plate_with_holes(), mesh=True)


def test_contract_fields_and_json_round_trip(plate):
    d = json.loads(json.dumps(plate.to_dict(mesh=True)))
    assert CONTRACT_KEYS <= set(d) and "mesh" in d and d["units"] == "m"
    assert set(d["holes"][0]) >= {"id", "axis", "radius", "depth", "through", "openings"}
    assert set(d["holes"][0]["openings"][0]) >= {"point", "direction", "counterbore", "countersink"}
    assert set(d["polygonal_holes"][0]) >= {
        "id",
        "axis",
        "sides",
        "width",
        "height",
        "x_dir",
        "corner_radius",
        "depth",
        "through",
        "openings",
    }
    assert set(d["pegs"][0]) >= {"id", "axis", "shape", "radius", "width", "height", "x_dir", "length"}
    assert set(d["planes"][0]) >= {"id", "normal", "point", "area", "outline"}
    back = PartFeatures.from_dict(d)
    assert back.to_dict(mesh=True) == d
    assert "mesh" not in plate.to_dict()


def test_principal_axes_are_a_right_handed_frame(plate):
    a = plate.mass.principal_axes
    assert a @ a.T == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(a) == pytest.approx(1.0)
    assert np.all(np.diff(plate.mass.principal_moments) >= 0)


def test_every_feature_id_is_unique_and_resolvable(plate):
    ids = [f.id for g in (plate.planes, plate.holes, plate.polygonal_holes, plate.pegs, plate.axes) for f in g]
    assert len(ids) == len(set(ids))
    assert all(plate.feature(i).id == i for i in ids)
    assert set(plate.resting_planes) <= {p.id for p in plate.planes}


def test_axes_merge_collinear_features(plate):
    # the boss's axis carries nothing else; every hole has an axis line of kind "hole"
    hole_axes = [a for a in plate.axes if a.kind == "hole"]
    assert len(hole_axes) == len(plate.holes) + len(plate.polygonal_holes)
    assert sorted(f for a in hole_axes for f in a.features) == sorted(
        [h.id for h in plate.holes] + [h.id for h in plate.polygonal_holes]
    )
    assert any(a.kind == "peg" for a in plate.axes)


# --- The value types: exact ==, hash, isclose, read-only arrays, and one codec ---------------------------

import dataclasses  # noqa: E402

from cadloc.cad.codec import CodecError  # noqa: E402
from cadloc.cad.model import (  # noqa: E402
    Axis,
    AxisLine,
    Counterbore,
    Countersink,
    MassProperties,
    Mesh,
    Opening,
    Peg,
    Plane,
    PolygonalHole,
    Pose,
    RoundHole,
    Symmetry,
    isclose,
)

R2 = 0.5**0.5


def constructed_part() -> PartFeatures:
    """A part built by hand, with every type and every optional field in use."""
    z = Axis([0, 0, 0.01], [0, 0, 2])  # the direction is normalised
    return PartFeatures(
        id="0123456789abcdef:0.1",
        name="pin_2",
        product="pin",
        source_units="inch",
        placement=Pose([0.1, 0.2, 0.3], [0, 0, R2, R2]),
        mass=MassProperties(2e-6, [0, 0, 0.005], np.eye(3), [1e-12, 1e-12, 2e-12]),
        planes=(
            Plane(
                "plane0",
                [0, 0, 1],
                [0, 0, 0.01],
                1e-4,
                ([[0, 0, 0.01], [0.01, 0, 0.01], [0.01, 0.01, 0.01]], [[0.002, 0.002, 0.01]]),
                (2,),
            ),
        ),
        resting_planes=("plane0",),
        holes=(
            RoundHole(
                "hole0",
                z,
                0.002,
                0.01,
                True,
                (
                    Opening([0, 0, 0.01], [0, 0, 1], Counterbore(0.003, 0.001), None),
                    Opening([0, 0, 0], [0, 0, -1], None, Countersink(0.004, np.pi / 2, 0.002)),
                ),
            ),
        ),
        polygonal_holes=(
            PolygonalHole(
                "polyhole0", z, 4, 0.01, 0.008, [1, 0, 0], 0.0, 0.006, False, (Opening([0, 0, 0.01], [0, 0, 1]),)
            ),
        ),
        pegs=(
            Peg("peg0", z, "round", radius=0.003, length=0.02),
            Peg(
                "peg1", z, "polygon", width=0.01, height=0.01, x_dir=[0, 1, 0], length=0.03, sides=4, corner_radius=0.0
            ),
        ),
        axes=(AxisLine("axis0", [0, 0, 0], [0, 0, 1], "hole", ("hole0", "polyhole0")),),
        symmetry=Symmetry([0, 0, 0.005], Axis([0, 0, 0.005], [0, 0, 1]), [[0, 0, 0, 1], [1, 0, 0, 0]]),
        mesh=Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]),
    )


Z_AXIS = {"point": [0.0, 0.0, 0.01], "direction": [0.0, 0.0, 1.0]}

#: the contract's PartFeatures document of `constructed_part()`, written out by hand, keys in order
DOCUMENT = {
    "id": "0123456789abcdef:0.1",
    "name": "pin_2",
    "product": "pin",
    "units": "m",
    "source_units": "inch",
    "placement": {"position": [0.1, 0.2, 0.3], "orientation": [0.0, 0.0, R2, R2]},
    "volume": 2e-6,
    "center_of_mass": [0.0, 0.0, 0.005],
    "principal_axes": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    "principal_moments": [1e-12, 1e-12, 2e-12],
    "planes": [
        {
            "id": "plane0",
            "normal": [0.0, 0.0, 1.0],
            "point": [0.0, 0.0, 0.01],
            "area": 1e-4,
            "outline": [[[0.0, 0.0, 0.01], [0.01, 0.0, 0.01], [0.01, 0.01, 0.01]], [[0.002, 0.002, 0.01]]],
            "face_loops": [2],
        }
    ],
    "resting_planes": ["plane0"],
    "holes": [
        {
            "id": "hole0",
            "axis": Z_AXIS,
            "radius": 0.002,
            "depth": 0.01,
            "through": True,
            "openings": [
                {
                    "point": [0.0, 0.0, 0.01],
                    "direction": [0.0, 0.0, 1.0],
                    "counterbore": {"radius": 0.003, "depth": 0.001},
                    "countersink": None,
                },
                {
                    "point": [0.0, 0.0, 0.0],
                    "direction": [0.0, 0.0, -1.0],
                    "counterbore": None,
                    "countersink": {"radius": 0.004, "angle": np.pi / 2, "depth": 0.002},
                },
            ],
        }
    ],
    "polygonal_holes": [
        {
            "id": "polyhole0",
            "axis": Z_AXIS,
            "sides": 4,
            "width": 0.01,
            "height": 0.008,
            "x_dir": [1.0, 0.0, 0.0],
            "corner_radius": 0.0,
            "depth": 0.006,
            "through": False,
            "openings": [
                {"point": [0.0, 0.0, 0.01], "direction": [0.0, 0.0, 1.0], "counterbore": None, "countersink": None}
            ],
        }
    ],
    "pegs": [
        {
            "id": "peg0",
            "axis": Z_AXIS,
            "shape": "round",
            "radius": 0.003,
            "width": None,
            "height": None,
            "x_dir": None,
            "length": 0.02,
            "sides": None,
            "corner_radius": None,
        },
        {
            "id": "peg1",
            "axis": Z_AXIS,
            "shape": "polygon",
            "radius": None,
            "width": 0.01,
            "height": 0.01,
            "x_dir": [0.0, 1.0, 0.0],
            "length": 0.03,
            "sides": 4,
            "corner_radius": 0.0,
        },
    ],
    "axes": [
        {
            "id": "axis0",
            "point": [0.0, 0.0, 0.0],
            "direction": [0.0, 0.0, 1.0],
            "kind": "hole",
            "features": ["hole0", "polyhole0"],
        }
    ],
    "symmetry": {
        "center": [0.0, 0.0, 0.005],
        "continuous": {"point": [0.0, 0.0, 0.005], "direction": [0.0, 0.0, 1.0]},
        "rotations": [[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]],
        "order": 0,
    },
}
MESH = {"vertices": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], "triangles": [[0, 1, 2]]}


def test_document_of_a_constructed_part_is_the_one_written_by_hand():
    part = constructed_part()
    assert json.dumps(part.to_dict()) == json.dumps(DOCUMENT)  # the same keys, in the same order
    assert json.dumps(part.to_dict(mesh=True)) == json.dumps({**DOCUMENT, "mesh": MESH})
    assert PartFeatures.from_dict(DOCUMENT) == part  # == leaves the mesh out
    back = PartFeatures.from_dict(json.loads(json.dumps({**DOCUMENT, "mesh": MESH})))
    assert back.mesh == part.mesh and back.mesh.triangles.dtype == np.int64
    assert PartFeatures.from_dict(DOCUMENT).mesh is None


def test_reading_fills_the_extensions_a_document_may_leave_out():
    doc = json.loads(json.dumps(DOCUMENT))
    del doc["principal_moments"], doc["units"], doc["planes"][0]["face_loops"], doc["axes"][0]["features"]
    del doc["holes"][0]["openings"][1]["countersink"]["depth"]
    doc["symmetry"].pop("order")
    doc["unknown"] = {"an": "extension"}
    part = PartFeatures.from_dict(doc)
    assert part.units == "m" and part.planes[0].face_loops == (2,) and part.axes[0].features == ()
    assert part.holes[0].openings[1].countersink == Countersink(0.004, np.pi / 2, 0.0)
    assert np.array_equal(part.mass.principal_moments, np.zeros(3))


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda d: d.pop("placement"), "placement is missing"),
        (lambda d: d["pegs"][1].update(shape="square"), "pegs[1].shape must be one of 'round', 'polygon'"),
        (lambda d: d["axes"][0].update(kind="slot"), "axes[0].kind must be one of"),
        (lambda d: d["holes"][0].update(through="yes"), "holes[0].through must be true or false"),
        (lambda d: d["holes"][0].update(radius="2"), "holes[0].radius must be a number"),
        (lambda d: d["polygonal_holes"][0].update(sides=4.5), "polygonal_holes[0].sides must be an integer"),
        (lambda d: d["planes"][0].update(outline=[[[0, 0]]]), "planes[0] is not a valid Plane"),
        (lambda d: d["placement"].update(position=[0, 0]), "placement is not a valid Pose"),
        (lambda d: d["placement"].update(position=None), "placement.position must not be null"),
        (lambda d: d.update(units="mm"), "units must be one of 'm'"),
        (lambda d: d.update(holes={}), "holes must be an array"),
    ],
)
def test_reading_a_bad_document_names_the_field(change, words):
    doc = json.loads(json.dumps(DOCUMENT))
    change(doc)
    with pytest.raises(CodecError) as err:
        PartFeatures.from_dict(doc)
    assert words in str(err.value)


def test_equality_is_exact_never_raises_and_agrees_with_hash():
    a, b = Pose([1, 2, 3], [0, 0, 0, 1]), Pose([1, 2, 3], [0, 0, 0, 1])
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != Pose([1, 2, 3.0000001], [0, 0, 0, 1])
    assert a != Pose([1, 2, 3], [0, 0, 0, -1])  # the same rotation, other numbers: isclose says so
    assert Pose([0, 0, 0], [0, 0, 0, 1]) == Pose([-0.0, 0, 0], [0, 0, 0, 1])
    assert hash(Pose([0, 0, 0], [0, 0, 0, 1])) == hash(Pose([-0.0, 0, 0], [0, 0, 0, 1]))
    nan = Pose([np.nan, 0, 0], [0, 0, 0, 1])
    assert nan != nan  # as a float NaN is unequal to itself
    assert a != "a pose" and a != Axis([1, 2, 3], [0, 0, 1])
    part = constructed_part()
    assert part == constructed_part() and hash(part) == hash(constructed_part())
    assert part == dataclasses.replace(part, mesh=None)  # the mesh is not compared
    assert part != dataclasses.replace(part, name="pin")
    holes = Plane("p", [0, 0, 1], [0, 0, 0], 1.0, ([[0, 0, 0]],))
    assert holes != Plane("p", [0, 0, 1], [0, 0, 0], 1.0, ([[0, 0, 0], [1, 0, 0]],))  # shapes differ: no raise


def test_isclose_within_tolerances_and_rotations_up_to_sign():
    a = Pose([1, 2, 3], [0, 0, R2, R2])
    assert isclose(a, Pose([1, 2, 3 + 1e-10], [0, 0, -R2, -R2]))
    assert not isclose(a, Pose([1, 2, 3 + 1e-6], [0, 0, R2, R2]))
    assert isclose(a, Pose([1, 2, 3 + 1e-6], [0, 0, R2, R2]), atol=1e-5)
    tilted = Pose([1, 2, 3], np.r_[np.sin(1e-7) * np.array([1, 0, 0]), np.cos(1e-7)])  # 2e-7 rad about x
    assert not isclose(Pose.identity(), dataclasses.replace(tilted, position=[0, 0, 0]))
    assert isclose(Pose.identity(), dataclasses.replace(tilted, position=[0, 0, 0]), angle_tol=3e-7)
    assert not isclose(a, Axis([1, 2, 3], [0, 0, 1])) and not isclose(a, None)
    part = constructed_part()
    moved = dataclasses.replace(part, holes=(dataclasses.replace(part.holes[0], radius=0.002 + 1e-12),))
    assert moved != part and isclose(moved, part) and not isclose(moved, part, atol=1e-13)
    assert not isclose(part, dataclasses.replace(part, resting_planes=()))
    assert not isclose(Pose([np.nan, 0, 0], [0, 0, 0, 1]), Pose([np.nan, 0, 0], [0, 0, 0, 1]))


def test_arrays_of_frozen_values_are_read_only_copies():
    source = np.array([1.0, 2.0, 3.0])
    pose = Pose(source, [0, 0, 0, 1])
    source[0] = 5.0
    assert pose.position[0] == 1.0  # a copy
    with pytest.raises(ValueError, match="read-only"):
        pose.position[0] = 5.0
    part = constructed_part()
    for array in (
        part.mass.principal_axes,
        part.planes[0].outline[0],
        part.holes[0].axis.direction,
        part.pegs[1].x_dir,
        part.symmetry.rotations,
        part.mesh.vertices,
        part.mesh.triangles,
    ):
        assert not array.flags.writeable
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.position = np.zeros(3)
    # a writable copy is the way to change one
    moved = np.array(pose.position)
    moved[0] = 5.0
    assert Pose(moved, pose.orientation).position[0] == 5.0


def test_scipy_takes_the_read_only_quaternions():
    """`Pose.rotation` hands scipy its read-only quaternion: scipy 1.17.1 takes those, but not read-only
    vectors in `Rotation.apply` or `from_rotvec` (scipy issue 24751), so callers copy vectors first."""
    pose = Pose([1, 0, 0], [0, 0, R2, R2])
    assert pose.rotation.apply(np.array(pose.position)) == pytest.approx([0, 1, 0])
    assert pose.matrix()[:3, 3] == pytest.approx([1, 0, 0]) and pose.matrix().flags.writeable


def test_docs_features_names_every_key_of_the_document():
    from pathlib import Path

    from cadloc.cad.features import PART_ID_PATTERN
    from cadloc.cad.mass import DEGENERATE

    text = (Path(__file__).resolve().parents[2] / "docs" / "features.md").read_text()
    doc = constructed_part().to_dict(mesh=True)
    nested = {k for v in doc.values() if isinstance(v, list) and v and isinstance(v[0], dict) for k in v[0]}
    for key in set(doc) | nested | set(doc["symmetry"]) | {"counterbore", "countersink"}:
        assert f"`{key}`" in text or f'"{key}"' in text, key
    assert PART_ID_PATTERN.pattern.strip("^$") in text
    assert DEGENERATE == 1e-8 and "to 1e-8 of the largest" in text
