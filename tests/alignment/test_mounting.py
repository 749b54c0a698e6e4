"""Sequence inference from assembly STEP files built with cadquery (`assembly_builders`): rods through
brackets, bolts through a stack with nuts below, a pin in a side wall, a bolt + nut sub-assembly
instanced three times; all fits zero clearance. Every expected sequence follows from the construction;
each is then corrected from Table-1-noisy observations and judged relative to its first target."""

from __future__ import annotations

import re

import numpy as np
import pytest

from cadloc.alignment.correction import correct
from cadloc.alignment.errors import NoPathToBase
from cadloc.alignment.experiment import draw_observations, relative_error
from cadloc.alignment.frames import compose, inverse
from cadloc.alignment.parts import PartGeometry
from cadloc.alignment.seed import assembly_from_parts
from cadloc.cad.features import ExtractOptions, extract_step_bytes

from . import assembly_builders as ab

BUILDS = {
    "rod_brackets": lambda: ab.rod_brackets(),
    "rod_collars": lambda: ab.rod_brackets(collars=True),
    "bolted": lambda: ab.bolted(),
    "nested": lambda: ab.bolted(nested=True),
    "side_pin": lambda: ab.side_pin(),
    "nut_alone": lambda: ab.nut_under_plate(),
}


@pytest.fixture(scope="module")
def steps(tmp_path_factory):
    """Each assembly's STEP file, read back into features (with meshes), built once for the module."""
    d = tmp_path_factory.mktemp("assemblies")
    out = {}
    for name, build in BUILDS.items():
        path = ab.write(build(), d / f"{name}.step")
        out[name] = extract_step_bytes(path.read_bytes(), path.name, ExtractOptions(mesh=True))
    return out


ROD_SEQUENCE = (
    ("bracket_left", ("plate",)),
    ("bracket_right", ("plate",)),
    ("rod", ("bracket_left", "bracket_right")),
    ("nut_left", ("rod", "bracket_left")),
    ("nut_right", ("rod", "bracket_right")),
)


def _bolted_sequence(bolts, nuts):
    return (
        ("bracket", ("plate",)),
        *((b, ("bracket", "plate")) for b in bolts),
        *((n, (b, "plate")) for b, n in zip(bolts, nuts, strict=True)),
    )


EXPECTED = {
    "rod_brackets": ROD_SEQUENCE,
    "rod_collars": ROD_SEQUENCE,
    "bolted": _bolted_sequence(["bolt1", "bolt2", "bolt3"], ["nut1", "nut2", "nut3"]),
    "nested": _bolted_sequence(["bolt", "bolt_2", "bolt_3"], ["nut", "nut_2", "nut_3"]),
    "side_pin": (("pin", ("frame",)),),
}


@pytest.mark.parametrize("name", list(EXPECTED))
def test_the_sequence_is_read_off_the_assembly(steps, name):
    asm = assembly_from_parts(steps[name])
    assert asm.base == ("frame" if name == "side_pin" else "plate")
    assert asm.sequence == EXPECTED[name]
    # the designed relative poses are in the first target's frame
    by_name = {p.name: p for p in steps[name]}
    for part, onto in asm.sequence:
        want = compose(inverse(by_name[onto[0]].placement), by_name[part].placement)
        assert np.allclose(asm.designed[part].position, want.position, atol=1e-12)


def test_sub_assembly_instances_are_flattened_with_readable_unique_names(steps):
    parts = steps["nested"]
    names = [p.name for p in parts]
    assert names == ["plate", "bracket", "bolt", "nut", "bolt_2", "nut_2", "bolt_3", "nut_3"]
    ids = [p.id for p in parts]
    assert len(set(ids)) == len(ids)
    for p, path in zip(parts, ["0.0", "0.1", "0.2.0", "0.2.1", "0.3.0", "0.3.1", "0.4.0", "0.4.1"], strict=True):
        assert re.fullmatch(r"[0-9a-f]{16}:" + re.escape(path), p.id), p.id
    assert {p.product for p in parts if p.name.startswith("bolt")} == {"bolt"}
    # each instance of the sub-assembly sits where it was put
    xy = ab.BOLT_XY
    for k, suffix in enumerate(["", "_2", "_3"]):
        bolt = next(p for p in parts if p.name == "bolt" + suffix)
        nut = next(p for p in parts if p.name == "nut" + suffix)
        assert np.allclose(bolt.placement.position, np.array([*xy[k], ab.PLATE_T + ab.FLANGE_T]) * 1e-3, atol=1e-9)
        assert np.allclose(nut.placement.position, np.array([*xy[k], -ab.NUT_T]) * 1e-3, atol=1e-9)


def test_a_part_held_only_from_above_is_named_with_the_reason(steps):
    with pytest.raises(NoPathToBase) as e:
        assembly_from_parts(steps["nut_alone"])
    msg = str(e.value)
    assert "'nut'" in msg and "'plate'" in msg and "from above or the side" in msg and "give the sequence" in msg


def test_a_base_held_above_what_it_stands_on_names_the_part_below(steps):
    with pytest.raises(NoPathToBase, match=r"'plate' is not held by what leads to the base 'bracket_left'"):
        assembly_from_parts(steps["rod_brackets"], base="bracket_left")


def test_a_part_touching_nothing_is_named(steps):
    parts = steps["side_pin"]
    moved = [p if p.name != "pin" else _moved(p, [0.0, 0.0, 0.2]) for p in parts]
    with pytest.raises(NoPathToBase, match=r"'pin' touches no other part"):
        assembly_from_parts(moved)


def _moved(p, d):
    from dataclasses import replace

    from cadloc.cad.model import Pose

    return replace(p, placement=Pose(p.placement.position + np.asarray(d), p.placement.orientation))


CORRECTED = ["rod_brackets", "rod_collars", "nested", "side_pin"]


@pytest.mark.parametrize("name", CORRECTED)
def test_noisy_observations_are_corrected_onto_the_inferred_sequence(steps, name):
    parts = steps[name]
    asm = assembly_from_parts(parts)
    features = {p.id: p for p in parts}
    instances = [(p.name, p.id, p.placement) for p in parts]
    truth = {p.name: p.placement for p in parts}
    geoms = {p.name: PartGeometry(p) for p in parts}
    for obs in draw_observations(instances, asm.base, "table1", 1, 1 if name == "nested" else 2):
        c = correct(asm, features, obs)
        for part, onto in asm.sequence:
            pc, t0 = c.parts[part], onto[0]
            assert pc.pose is not None and pc.status in ("corrected", "low_confidence"), (part, pc.reason)
            true_rel = compose(inverse(truth[t0]), truth[part])
            err = relative_error(pc, c.parts[t0], true_rel, geoms[part], geoms[t0])
            assert err.position < 1e-6 and err.angle < 1e-6, (part, err)
            before = np.linalg.norm(obs[part].pose.position - truth[part].position)
            assert before > 1e-3  # the observation was off: the correction did the work
            if part.startswith(("bolt", "nut", "rod", "pin")):
                assert pc.free == ("spin",), (part, pc.free)  # fasteners keep their spin about their axis


@pytest.mark.parametrize(
    ("name", "a", "b"),
    [
        ("rod_collars", "rod", "bracket_left"),
        ("rod_collars", "nut_left", "rod"),
        ("nested", "bolt", "bracket"),
        ("nested", "bolt", "plate"),
        ("nested", "nut", "bolt"),
        ("side_pin", "pin", "frame"),
    ],
)
def test_equal_radii_do_not_read_as_interpenetration(steps, name, a, b):
    from cadloc.alignment.feasibility import Collider
    from cadloc.alignment.mates import Placed
    from cadloc.alignment.options import CorrectionOptions

    by = {p.name: p for p in steps[name]}
    pa, pb = (Placed(n, PartGeometry(by[n]), by[n].placement.rotation, by[n].placement.position) for n in (a, b))
    depth = Collider().depth(pa, pb)
    assert depth < 1e-5 < CorrectionOptions().penetration  # a shank in its hole: surfaces shared, no overlap
    # and a real overlap of the same pair still reads as one: the shank 2 mm off its hole's axis
    off = Placed(a, pa.geom, pa.rotation, pa.position + np.array([0.0, 2e-3, 0.0]))
    assert Collider().depth(off, pb) > CorrectionOptions().penetration


def _rod_scene(parts, nut_shift):
    """The rod_brackets parts before the nuts at their designed poses, and nut_left moved by `nut_shift`
    (m, world) from its designed pose."""
    from cadloc.alignment.mates import Placed

    by = {p.name: p for p in parts}
    placed = {
        n: Placed(n, PartGeometry(by[n]), by[n].placement.rotation, by[n].placement.position)
        for n in ("plate", "bracket_left", "bracket_right", "rod")
    }
    nut = by["nut_left"]
    part = Placed("nut_left", PartGeometry(nut), nut.placement.rotation, nut.placement.position + np.asarray(nut_shift))
    return part, placed


@pytest.mark.parametrize("collider", ["reference", "compiled"])
def test_a_nut_against_the_inner_face_of_the_wall_cannot_be_slid_onto_the_rod(steps, collider):
    from cadloc.alignment.feasibility import Collider, Collisions, CollisionShape, path_blocked
    from cadloc.alignment.mates import axis_mates, plane_mates
    from cadloc.alignment.options import CorrectionOptions

    options = CorrectionOptions()
    pen = options.penetration
    ref, fast, shapes = Collider(), Collisions(), {}

    def penetrates(a, b):
        if collider == "reference":
            return ref.depth(a, b) > pen
        for p in (a, b):
            shapes.setdefault(p.name, CollisionShape(p.geom))
        return fast.penetrates(a, shapes[a.name], b, shapes[b.name], pen)

    # outer face (designed, x = -64 mm) and inner face (the nut 16 mm further in: the wall is 8 mm, the
    # nut 8 mm): both touch the wall and fit over the rod, both clear of everything at their pose
    results = {}
    for face, shift in (("outer", 0.0), ("inner", 2 * ab.WALL_T * 1e-3)):
        part, placed = _rod_scene(steps["rod_brackets"], [shift, 0.0, 0.0])
        targets = [placed["rod"], placed["bracket_left"]]
        others = [placed["plate"], placed["bracket_right"]]
        mates = plane_mates(part, targets) + axis_mates(part, targets, options.max_clearance)
        assert any(m.kind == "plane" and m.target == "bracket_left" for m in mates), face
        assert any(m.line is not None and m.target == "rod" for m in mates), face
        assert not any(penetrates(part, o) for o in targets + others), face
        results[face] = path_blocked(part, mates, targets, others, penetrates)
    assert results["outer"] == ""
    # slid in from the rod's near end it crosses its own bracket's wall, from the far end the other's
    ways = re.fullmatch(
        r"it could not be slid onto its axis: the way along it is blocked by '(\w+)' one way and '(\w+)' the other",
        results["inner"],
    )
    assert ways is not None, results["inner"]
    assert set(ways.groups()) == {"bracket_left", "bracket_right"}


def test_only_parts_the_sweep_can_reach_are_asked_and_the_answer_is_the_same(steps):
    from cadloc.alignment.feasibility import Collider, path_blocked, path_reach
    from cadloc.alignment.mates import Placed, axis_mates, plane_mates
    from cadloc.alignment.options import CorrectionOptions

    options = CorrectionOptions()
    ref = Collider()

    def penetrates(a, b):
        return ref.depth(a, b) > options.penetration

    part, placed = _rod_scene(steps["rod_brackets"], [2 * ab.WALL_T * 1e-3, 0.0, 0.0])  # the inner face
    targets = [placed["rod"], placed["bracket_left"]]
    b = placed["bracket_right"]
    aside = Placed("aside", b.geom, b.rotation, b.position + [0.0, 1.0, 0.0])  # 1 m off the rod's axis
    beyond = Placed("beyond", b.geom, b.rotation, b.position + [1.0, 0.0, 0.0])  # 1 m further along it
    others = [placed["plate"], b, aside, beyond]
    mates = plane_mates(part, targets) + axis_mates(part, targets, options.max_clearance)
    centres = np.array([o.world_com for o in others])
    radii = np.array([o.geom.radius for o in others])
    reach = path_reach(part, mates, targets, centres, radii)
    assert reach.tolist()[1:] == [True, False, True]  # the wall ahead and the far one along the axis
    assert not path_reach(part, [], targets, centres, radii).any()  # no fit, no sweep
    kept = [o for o, r in zip(others, reach, strict=True) if r]
    answer = path_blocked(part, mates, targets, others, penetrates)
    assert answer.startswith("it could not be slid onto its axis")
    assert path_blocked(part, mates, targets, kept, penetrates) == answer
