"""Pose correction on constructed parts: every expected pose follows from how the parts were built."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.alignment.correction import CorrectionOptions, correct
from cadloc.alignment.evaluation import pose_error
from cadloc.alignment.model import Assembly, Observation
from cadloc.alignment.parts import PartGeometry
from cadloc.cad.model import Pose

from .builders import observe, pose

R = Rotation.from_euler


def _assembly(parts, instances: dict[str, str], base: str, sequence) -> tuple[Assembly, dict]:
    asm = Assembly("test", {i: parts[p].id for i, p in instances.items()}, base, tuple(sequence))
    return asm, {parts[p].id: parts[p] for p in instances.values()}


def _exact(pc, true: Pose, pf, tol=1e-7):
    """Exact in the constrained degrees of freedom (1e-7: polygon directions come from sampled edges)."""
    err = pose_error(pc.pose, true, PartGeometry(pf), [pc.spin_axis] if pc.spin_axis else [])
    assert err.position < tol and err.angle < tol, (err.position, err.angle)


def test_pins_in_a_plate_and_a_bracket_over_them(parts):
    asm, feats = _assembly(
        parts,
        {"plate": "plate2", "pin_a": "pin", "pin_b": "pin", "bracket": "bracket"},
        "plate",
        [("pin_a", ("plate",)), ("pin_b", ("plate",)), ("bracket", ("pin_a", "pin_b"))],
    )
    truth = {"pin_a": pose(-30, 0, 0), "pin_b": pose(30, 0, 0), "bracket": pose(0, 0, 12)}
    obs = {
        "pin_a": observe(truth["pin_a"], (4, -3, 6), R("xyz", [15, -10, 40], degrees=True)),
        "pin_b": observe(truth["pin_b"], (-5, 2, -4), R("xyz", [-8, 20, -70], degrees=True)),
        "bracket": observe(truth["bracket"], (-6, -9, 3), R("xyz", [12, 25, 30], degrees=True)),
    }
    c = correct(asm, feats, obs)
    for name in ("pin_a", "pin_b"):
        pc = c.parts[name]
        assert pc.status == "corrected" and pc.free == ("spin",)
        _exact(pc, truth[name], parts["pin"])
        kinds = {k.kind for k in pc.constraints}
        assert {"plane", "hole"} <= kinds
        # the free spin keeps the observed value: the spin about the axis is the observation's
        twist = (obs[name].pose.rotation * pc.pose.rotation.inv()).as_rotvec()
        assert abs(twist[2]) < 1e-9
    b = c.parts["bracket"]
    assert b.status == "corrected" and b.free == () and b.confidence > 0.99
    _exact(b, truth["bracket"], parts["bracket"])
    assert {(k.target_instance, k.kind) for k in b.constraints} >= {
        ("pin_a", "hole"),
        ("pin_b", "hole"),
        ("pin_a", "plane"),
        ("pin_b", "plane"),
    }
    rel = b.relative_pose  # in pin_a's frame: 30 mm right of its axis, 12 mm up
    assert np.allclose(c.parts["pin_a"].pose.rotation.apply(np.array(rel.position)), [0.03, 0, 0.012], atol=1e-9)


def test_square_peg_in_a_square_hole(parts):
    asm, feats = _assembly(parts, {"plate": "plate_sq", "peg": "square_peg"}, "plate", [("peg", ("plate",))])
    true = pose(20, 0, 0)
    c = correct(asm, feats, {"peg": observe(true, (-7, 5, 8), R("xyz", [8, -12, 25], degrees=True))})
    pc = c.parts["peg"]
    assert pc.status == "corrected" and pc.free == () and pc.confidence > 0.99
    assert "polygon" in {k.kind for k in pc.constraints}
    _exact(pc, true, parts["square_peg"])


def test_the_mating_plane_is_not_the_one_nearest_in_the_observation(parts):
    """Tilted 55 degrees, the peg's side face is nearest to facing down: the nearest-candidate snap
    rests it on its side; the scored hypotheses find its end in the hole."""
    asm, feats = _assembly(parts, {"plate": "plate_sq", "peg": "square_peg"}, "plate", [("peg", ("plate",))])
    true = pose(20, 0, 0)
    obs = {"peg": observe(true, (-8, -6, -12), R("xyz", [55, 15, 10], degrees=True))}
    ours = correct(asm, feats, obs).parts["peg"]
    _exact(ours, true, parts["square_peg"])
    nearest = correct(asm, feats, obs, CorrectionOptions(method="nearest")).parts["peg"]
    err = pose_error(nearest.pose, true, PartGeometry(parts["square_peg"]))
    assert err.angle > np.deg2rad(80)


def test_symmetric_equivalents_are_one_hypothesis(parts):
    """Turned 80 degrees, the square peg is 10 degrees from a symmetric twin of its true pose: the
    twins are one placement, so the confidence stays high and the pose is exact modulo symmetry."""
    asm, feats = _assembly(parts, {"plate": "plate_sq", "peg": "square_peg"}, "plate", [("peg", ("plate",))])
    true = pose(20, 0, 0)
    pc = correct(asm, feats, {"peg": observe(true, (-9, -11, -8), R("xyz", [20, 5, 80], degrees=True))}).parts["peg"]
    assert pc.confidence > 0.99 and pc.alternative is None or pc.alternative["probability"] < 0.01
    _exact(pc, true, parts["square_peg"])
    # the reported pose is the twin nearest the observation: a quarter turn from the design
    assert abs(abs(pc.pose.rotation.as_euler("xyz", degrees=True)[2]) - 90) < 1e-4


def test_a_part_that_fits_only_one_way_round(parts):
    """Observed turned 160 degrees, the keyed block still goes on the one way its pegs fit the holes
    (its D5.8 peg is 2.1 mm radially smaller than the D10 hole: more than the largest clearance)."""
    asm, feats = _assembly(parts, {"plate": "plate_keyed", "block": "keyed"}, "plate", [("block", ("plate",))])
    true = pose(0, 0, 10)
    pc = correct(asm, feats, {"block": observe(true, (-10, -5, -9), R("xyz", [10, 20, 160], degrees=True))}).parts[
        "block"
    ]
    _exact(pc, true, parts["keyed"])
    assert pc.free == ()
    if pc.alternative:  # whatever else was considered, it is not the reversed block
        alt = Pose.from_dict(pc.alternative["pose"])
        assert pose_error(alt, pose(0, 0, 10, R("z", 180, degrees=True)), PartGeometry(parts["keyed"])).angle > 0.1


def test_an_ambiguous_observation_gets_a_low_confidence(parts):
    """A pin seen exactly between two equal holes (zero-mean Gaussian noise): a coin toss, and said so."""
    asm, feats = _assembly(parts, {"plate": "plate_pair", "pin": "pin"}, "plate", [("pin", ("plate",))])
    cov = np.diag([1e-4] * 3 + [0.05] * 3)
    o = Observation(pose(0, 0, 0), cov)
    pc = correct(asm, feats, {"pin": o}).parts["pin"]
    assert pc.status == "low_confidence"
    assert 0.4 < pc.confidence < 0.6
    assert pc.alternative is not None and 0.4 < pc.alternative["probability"] < 0.6
    xs = sorted([pc.pose.position[0], Pose.from_dict(pc.alternative["pose"]).position[0]])
    assert np.allclose(xs, [-0.015, 0.015], atol=1e-9)


def test_a_pin_over_a_hole_of_its_own_size_falls_in(parts):
    """Observed standing on the plate over its hole, the plain pin touches nothing there: it sits at
    the bottom of the blind hole."""
    asm, feats = _assembly(parts, {"plate": "plate_blind", "pin": "plain_pin"}, "plate", [("pin", ("plate",))])
    true = pose(0, 0, 10)
    over = pose(0, 0, 20)
    pc = correct(asm, feats, {"pin": observe(over, (2, -1, 0), R("xyz", [5, -4, 0], degrees=True))}).parts["pin"]
    _exact(pc, true, parts["plain_pin"])


def test_two_pins_cannot_share_a_hole(parts):
    asm, feats = _assembly(
        parts, {"plate": "plate_near", "a": "pin", "b": "pin"}, "plate", [("a", ("plate",)), ("b", ("plate",))]
    )
    c = correct(
        asm, feats, {"a": observe(pose(0, 0, 0), (-10, -10, -10)), "b": observe(pose(5, 0, 0), (-10, -10, -10))}
    )
    assert np.allclose(c.parts["a"].pose.position, [0, 0, 0], atol=1e-9)
    assert np.allclose(c.parts["b"].pose.position, [0.03, 0, 0], atol=1e-9)
    assert c.parts["b"].confidence > 0.99


def test_unobserved_and_designed_poses(parts):
    asm, feats = _assembly(parts, {"plate": "plate_sq", "peg": "square_peg"}, "plate", [("peg", ("plate",))])
    c = correct(asm, feats, {})
    assert c.parts["peg"].status == "unobserved" and c.parts["peg"].pose is None
    designed = Assembly(asm.name, asm.parts, asm.base, asm.sequence, designed={"peg": pose(20, 0, 0)})
    pc = correct(designed, feats, {}).parts["peg"]
    assert pc.status == "unobserved" and np.allclose(pc.pose.position, [0.02, 0, 0])


def test_the_cyclic_gc_is_paused_while_correcting_and_restored(parts, monkeypatch):
    import gc

    from cadloc.alignment import correction

    asm, feats = _assembly(parts, {"plate": "plate2", "pin": "pin"}, "plate", [("pin", ("plate",))])
    obs = {"pin": observe(pose(-30, 0, 0), (4, -3, 6), R("xyz", [15, -10, 40], degrees=True))}
    seen = []
    inner = correction._correct_part

    def spy(*args):
        seen.append(gc.isenabled())
        return inner(*args)

    monkeypatch.setattr(correction, "_correct_part", spy)
    assert gc.isenabled()
    assert correct(asm, feats, obs).parts["pin"].status == "corrected"
    assert seen == [False] and gc.isenabled()
