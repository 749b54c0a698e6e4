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
