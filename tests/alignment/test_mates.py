"""Axis mates against several targets at once (`mates.axis_mates` over `mates.stack_axes`): the same
mates, in the same order (target by target), as asking each target alone. The Cranfield layout's top
plate rests on the two round pegs and the shaft: by construction it mates with each of them."""

from __future__ import annotations

import numpy as np

from cadloc.alignment.mates import Placed, axis_mates, stack_axes
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.parts import PartGeometry
from cadloc.cad.cranfield import cranfield_layout

CLEARANCE = CorrectionOptions().max_clearance  # m


def _layout(cranfield_features) -> dict[str, Placed]:
    instances, _ = cranfield_layout()
    return {
        name: Placed(name, PartGeometry(cranfield_features[product]), pose.rotation, pose.position)
        for name, product, pose in instances
    }


def _key(m) -> tuple[object, ...]:
    assert m.line is not None
    return (m.kind, m.feature, m.target, m.target_feature, m.clearance, *m.line[0], *m.line[1])


def test_mates_with_several_targets_are_each_targets_mates_in_turn(cranfield_features):
    placed = _layout(cranfield_features)
    top = placed["plate_top"]
    for order in (
        ["round_peg_left", "shaft", "round_peg_right"],
        ["shaft", "round_peg_right", "round_peg_left", "plate_bottom"],
    ):
        targets = [placed[n] for n in order]
        together = [_key(m) for m in axis_mates(top, targets, CLEARANCE)]
        alone = [_key(m) for t in targets for m in axis_mates(top, [t], CLEARANCE)]
        assert together == alone
        assert together == [_key(m) for m in axis_mates(top, targets, CLEARANCE, stack=stack_axes(targets))]
        # every peg and the shaft holds the plate, in the order asked
        seen = list(dict.fromkeys(k[2] for k in together))
        assert seen == [n for n in order if n != "plate_bottom"]


def test_a_pose_off_the_axes_has_no_mates_and_the_stack_keeps_every_axis(cranfield_features):
    placed = _layout(cranfield_features)
    top = placed["plate_top"]
    targets = [placed[n] for n in ("round_peg_left", "shaft", "round_peg_right")]
    moved = Placed(top.name, top.geom, top.rotation, top.position + np.array([0.004, 0.0, 0.0]))
    assert axis_mates(moved, targets, CLEARANCE) == []
    s = stack_axes(targets)
    assert len(s.owner) == sum(len(t.geom.axes) for t in targets) == len(s.points)
    for k, t in enumerate(targets):
        rows = [r for r, o in enumerate(s.owner) if o == k]
        assert np.array_equal(s.points[rows], t.world_axes[0]) and [s.local[r] for r in rows] == list(range(len(rows)))
