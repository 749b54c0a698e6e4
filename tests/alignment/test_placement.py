"""Close feature pairs of a part at several poses at once (`placement._close_pairs`): at each pose, the
pairs `compile.close_pairs` finds for the part alone. The Cranfield top plate, designed onto the two
round pegs and the shaft, has by construction a coaxial pair with each of them; turned about the shaft
it keeps the shaft's pair only, and moved off by more than the clearance it has none."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.alignment.compile import close_pairs, target_axes
from cadloc.alignment.mates import Placed
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.parts import PartGeometry
from cadloc.alignment.placement import _close_pairs
from cadloc.cad.cranfield import cranfield_layout

CLEARANCE = CorrectionOptions().max_clearance  # m


def test_close_pairs_at_several_poses_are_each_poses_pairs(cranfield_features):
    instances, _ = cranfield_layout()
    placed = {
        name: Placed(name, PartGeometry(cranfield_features[product]), pose.rotation, pose.position)
        for name, product, pose in instances
    }
    top = placed["plate_top"]
    targets = [placed[n] for n in ("round_peg_left", "shaft", "round_peg_right")]
    shaft = targets[1].position
    turn = Rotation.from_rotvec([0.0, 0.0, 0.3])
    poses = [
        (top.rotation, top.position),  # as designed: a pair with each target
        (turn * top.rotation, shaft + turn.apply(top.position - shaft)),  # turned about the shaft
        (top.rotation, top.position + [0.0, 0.0, 0.5 * CLEARANCE]),  # slid along the axes: the same pairs
        (top.rotation, top.position + [3 * CLEARANCE, 0.0, 0.0]),  # off every axis
        (Rotation.from_rotvec([0.4, 0.0, 0.0]) * top.rotation, top.position),  # tilted: nothing parallel
    ]
    alone = [close_pairs(Placed(top.name, top.geom, r, p), targets, CLEARANCE) for r, p in poses]
    rots = Rotation.from_quat(np.array([r.as_quat() for r, _ in poses]))
    together = _close_pairs(top.geom, rots, np.array([p for _, p in poses]), target_axes(targets), CLEARANCE)
    assert together == alone
    assert {k for _, k, _ in alone[0]} == {0, 1, 2}
    assert {k for _, k, _ in alone[1]} == {1}
    assert alone[2] == alone[0]
    assert alone[3] == alone[4] == set()
