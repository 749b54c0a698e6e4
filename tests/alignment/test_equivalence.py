"""The compiled path chooses what the reference path chooses, on fixed draws of the Cranfield assembly
and of the constructed test assemblies: the same hypothesis, with poses within 1e-9, the same status,
mates and free degrees of freedom, and the confidence to 1e-6."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import reference
from cadloc.alignment.correction import correct
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.model import Assembly, Correction
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CONFIDENCE_TOLERANCE, CorrectionOptions
from cadloc.cad.cranfield import cranfield_layout
from cadloc.cad.model import Pose

from .builders import pose

POSE_TOL = 1e-9  # m and rad
CONFIDENCE_TOL = 1e-6


def _pose_diff(a: Pose, b: Pose) -> tuple[float, float]:
    return (
        float(np.abs(a.position - b.position).max()),
        float((a.rotation * b.rotation.inv()).magnitude()),
    )


def assert_equivalent(ours: Correction, ref: Correction) -> None:
    assert list(ours.parts) == list(ref.parts)
    for name, r in ref.parts.items():
        o = ours.parts[name]
        assert o.status == r.status, (name, o.status, r.status, o.reason, r.reason)
        assert abs(o.confidence - r.confidence) <= CONFIDENCE_TOL, (name, o.confidence, r.confidence)
        assert (o.pose is None) == (r.pose is None), name
        if r.pose is None or o.pose is None:
            assert o.reason == r.reason, name
            continue
        dp, da = _pose_diff(o.pose, r.pose)
        assert dp <= POSE_TOL and da <= POSE_TOL, (name, dp, da)
        assert o.relative_pose is not None and r.relative_pose is not None
        dp, da = _pose_diff(o.relative_pose, r.relative_pose)
        assert dp <= POSE_TOL and da <= POSE_TOL, (name, "relative", dp, da)
        assert o.free == r.free, name
        assert set(o.constraints) == set(r.constraints), name
        assert o.reason == r.reason, name
        # the compiled path stops testing once the rest could not move a share by CONFIDENCE_TOLERANCE:
        # a runner-up it does not report is one the reference gives a share no larger than that
        if o.alternative is None and r.alternative is not None:
            assert r.alternative["probability"] <= CONFIDENCE_TOLERANCE, (name, r.alternative["probability"])
        else:
            assert (o.alternative is None) == (r.alternative is None), name
        if o.alternative is not None and r.alternative is not None:  # (of runners-up tied, either may come)
            assert abs(o.alternative["probability"] - r.alternative["probability"]) <= CONFIDENCE_TOL, name


CASES = [  # (simulated noise, told, seed, draws)
    ("table1", "matched", 3, 3),
    ("table1", "zero-mean", 4, 2),
    ("stress", "matched", 5, 2),
    ("stress", "zero-mean", 6, 2),
]


@pytest.mark.parametrize(("noise", "told", "seed", "draws"), CASES)
def test_cranfield_draws(cranfield_features, noise, told, seed, draws):
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    model = noise_model(noise)
    options = CorrectionOptions(noise=model if told == "matched" else model.zero_mean())
    for obs in draw_observations(instances, asm.base, noise, seed, draws):
        assert_equivalent(
            correct(asm, cranfield_features, obs, options), reference.correct(asm, cranfield_features, obs, options)
        )


def test_tolerance_stops_the_tests_within_it(cranfield_features, monkeypatch):
    """The tests stop once the untested hypotheses could not move a share by CONFIDENCE_TOLERANCE: fewer
    hypotheses are tested than when only the 40-nat cut-off stops them, and every confidence and
    runner-up's share stays within the tolerance of what the cut-off alone gives."""
    from cadloc.alignment import correction
    from cadloc.alignment.checks import WORK
    from cadloc.alignment.plan import compile_plan, correct_planned

    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, cranfield_features, CorrectionOptions())
    draws = draw_observations(instances, asm.base, "table1", 8, 4)

    def run() -> tuple[list[Correction], int]:
        before = WORK.tested
        out = [correct_planned(plan, obs) for obs in draws]
        return out, WORK.tested - before

    fast, tested = run()
    monkeypatch.setattr(correction, "_LOG_TOLERANCE", -np.inf)
    slow, tested_all = run()
    assert tested < 0.8 * tested_all, (tested, tested_all)
    lost = 0
    for a, b in zip(fast, slow, strict=True):
        for name, pa in a.parts.items():
            pb = b.parts[name]
            assert pa.pose == pb.pose and pa.status == pb.status and pa.constraints == pb.constraints, name
            assert abs(pa.confidence - pb.confidence) <= CONFIDENCE_TOLERANCE, name
            if pb.alternative is not None:
                if pa.alternative is None:
                    lost += 1
                    assert pb.alternative["probability"] <= CONFIDENCE_TOLERANCE, name
                else:
                    assert pa.alternative["pose"] == pb.alternative["pose"], name
                    assert abs(pa.alternative["probability"] - pb.alternative["probability"]) <= CONFIDENCE_TOLERANCE
    assert lost > 0  # the draws include runners-up too unlikely to look for


def _assembly(parts, instances: dict[str, str], base: str, sequence) -> tuple[Assembly, dict]:
    asm = Assembly("test", {i: parts[p].id for i, p in instances.items()}, base, tuple(sequence))
    return asm, {parts[p].id: parts[p] for p in instances.values()}


SMALL = {  # name: (instances, base, sequence, designed world poses in mm)
    "pins and bracket": (
        {"plate": "plate2", "pin_a": "pin", "pin_b": "pin", "bracket": "bracket"},
        "plate",
        [("pin_a", ("plate",)), ("pin_b", ("plate",)), ("bracket", ("pin_a", "pin_b"))],
        {"pin_a": (-30, 0, 0), "pin_b": (30, 0, 0), "bracket": (0, 0, 12)},
    ),
    "square peg": ({"plate": "plate_sq", "peg": "square_peg"}, "plate", [("peg", ("plate",))], {"peg": (20, 0, 0)}),
    "keyed block": (
        {"plate": "plate_keyed", "block": "keyed"},
        "plate",
        [("block", ("plate",))],
        {"block": (0, 0, 10)},
    ),
    "two pins, near holes": (
        {"plate": "plate_near", "a": "pin", "b": "pin"},
        "plate",
        [("a", ("plate",)), ("b", ("plate",))],
        {"a": (0, 0, 0), "b": (30, 0, 0)},
    ),
    "blind hole": ({"plate": "plate_blind", "pin": "plain_pin"}, "plate", [("pin", ("plate",))], {"pin": (0, 0, 10)}),
}


@pytest.mark.parametrize("case", sorted(SMALL))
@pytest.mark.parametrize("noise", ["table1", "stress"])
def test_constructed_assemblies(parts, case, noise):
    instances, base, sequence, designed = SMALL[case]
    asm, feats = _assembly(parts, instances, base, sequence)
    layout = [(base, "", Pose.identity())] + [(n, "", pose(*xyz)) for n, xyz in designed.items()]
    for obs in draw_observations(layout, base, noise, 7, 3):
        assert_equivalent(correct(asm, feats, obs), reference.correct(asm, feats, obs))


def test_hand_picked_observations(parts):
    """The observations of test_correction.py, including the coin toss between two holes."""
    from cadloc.alignment.model import Observation

    from .builders import observe

    asm, feats = _assembly(parts, *SMALL["pins and bracket"][:3])
    obs = {
        "pin_a": observe(pose(-30, 0, 0), (4, -3, 6), Rotation.from_euler("xyz", [15, -10, 40], degrees=True)),
        "pin_b": observe(pose(30, 0, 0), (-5, 2, -4), Rotation.from_euler("xyz", [-8, 20, -70], degrees=True)),
        "bracket": observe(pose(0, 0, 12), (-6, -9, 3), Rotation.from_euler("xyz", [12, 25, 30], degrees=True)),
    }
    assert_equivalent(correct(asm, feats, obs), reference.correct(asm, feats, obs))
    asm, feats = _assembly(parts, {"plate": "plate_pair", "pin": "pin"}, "plate", [("pin", ("plate",))])
    coin = {"pin": Observation(pose(0, 0, 0), np.diag([1e-4] * 3 + [0.05] * 3))}
    ours, ref = correct(asm, feats, coin).parts["pin"], reference.correct(asm, feats, coin).parts["pin"]
    assert abs(ours.confidence - ref.confidence) <= CONFIDENCE_TOL and 0.4 < ours.confidence < 0.6
    assert ours.alternative is not None and ref.alternative is not None
    # a true coin toss: either hole may come first, the pair is the same
    xs = sorted([ours.pose.position[0], Pose.from_dict(ours.alternative["pose"]).position[0]])
    assert np.allclose(xs, [-0.015, 0.015], atol=1e-9)
