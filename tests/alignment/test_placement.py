"""Close feature pairs of a part at several poses at once (`placement._close_pairs`): at each pose, the
pairs `compile.close_pairs` finds for the part alone. The Cranfield top plate, designed onto the two
round pegs and the shaft, has by construction a coaxial pair with each of them; turned about the shaft
it keeps the shaft's pair only, and moved off by more than the clearance it has none."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.alignment.compile import close_pairs, target_axes
from cadloc.alignment.mates import ANGLE_TOL, Placed
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.parts import PartGeometry
from cadloc.alignment.placement import _close_pairs
from cadloc.cad.cranfield import cranfield_layout

CLEARANCE = CorrectionOptions().max_clearance  # m


def _plate_top_on_its_targets(cranfield_features):
    """plate_top and its targets (the round pegs and the shaft) at their designed poses, and the shaft's
    position."""
    instances, _ = cranfield_layout()
    placed = {
        name: Placed(name, PartGeometry(cranfield_features[product]), pose.rotation, pose.position)
        for name, product, pose in instances
    }
    targets = [placed[n] for n in ("round_peg_left", "shaft", "round_peg_right")]
    return placed["plate_top"], targets, targets[1].position


def test_close_pairs_at_several_poses_are_each_poses_pairs(cranfield_features):
    top, targets, shaft = _plate_top_on_its_targets(cranfield_features)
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


def _close_pairs_pair_by_pair(geom, rots, ps, stack, max_clearance):
    """The definition `_close_pairs` keeps: each parallel pair's distance from its own products."""
    gp, gd, ids = stack
    out = [set() for _ in range(len(ps))]
    mt = rots.as_matrix().reshape(-1, 3, 3).transpose(0, 2, 1)
    k, i, j = np.nonzero(np.abs((geom.axis_directions @ mt) @ gd.T) > np.cos(ANGLE_TOL))
    off = (geom.axis_points[i, None] @ mt[k])[:, 0] + ps[k] - gp[j]
    g = gd[j]
    dist = np.linalg.norm(off - np.einsum("mj,mj->m", off, g)[:, None] * g, axis=1)
    for kk, ii, jj in zip(*(x[dist < max_clearance + 1e-6].tolist() for x in (k, i, j)), strict=True):
        out[kk].add((ii, *ids[jj]))
    return out


def test_close_pairs_decide_at_the_limit_as_pair_by_pair(cranfield_features):
    """Poses whose pairs stand at the clearance limit, a hair inside and outside it, and scattered
    turns and shifts: every pose's pairs as each pair's own distance decides them."""
    top, targets, shaft = _plate_top_on_its_targets(cranfield_features)
    limit = CLEARANCE + 1e-6
    rng = np.random.default_rng(11)
    rots, ps = [], []
    for d in (0.0, -1e-8, -1e-10, -1e-12, 1e-12, 1e-10, 1e-8):
        for direction in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]):
            rots.append(top.rotation)
            ps.append(top.position + (limit + d) * np.array(direction))
    for _ in range(60):
        turn = Rotation.from_rotvec([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        rots.append(turn * top.rotation)
        ps.append(shaft + turn.apply(top.position - shaft) + rng.normal(scale=limit, size=3) * [1, 1, 0])
    r = Rotation.from_quat(np.array([x.as_quat() for x in rots]))
    stack = target_axes(targets)
    got = _close_pairs(top.geom, r, np.array(ps), stack, CLEARANCE)
    want = _close_pairs_pair_by_pair(top.geom, r, np.array(ps), stack, CLEARANCE)
    assert got == want
    assert got[3 * 2] != got[3 * 5]  # a hair inside the limit and a hair outside: the pairs differ
    assert sum(map(len, got)) > 60
