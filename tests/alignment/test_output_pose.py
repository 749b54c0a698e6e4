"""The reported pose of a hypothesis (`results.output_pose`) makes only the chosen twin's position: the
same bits as making every twin's position and choosing among them, for symmetric and asymmetric parts,
with and without a free spin, from one member up to more than the plain-float paths of `quat` take."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import quat
from cadloc.alignment.hypotheses import Hypothesis
from cadloc.alignment.parts import PartGeometry
from cadloc.alignment.results import output_pose
from cadloc.alignment.types import FloatArray, floats


def _every_twin(geom: PartGeometry, h: Hypothesis, r_obs: Rotation) -> tuple[Rotation, FloatArray]:
    """`output_pose` as it was: every twin's position made, then the one nearest the observation taken."""
    members = [(floats(h.rotation.as_quat()), h.position)] + ([] if h.spin_pushed else h.twins)
    qm = floats(np.array([q for q, _ in members])).reshape(-1, 1, 4)
    pm = floats(np.array([p for _, p in members])).reshape(-1, 1, 3)
    c = geom.sym_center
    if geom.sym_identity:
        reps = qm.reshape(-1, 4)
        rc = quat.rotate(qm, c)
        pos = (pm + rc - rc).reshape(-1, 3)
    else:
        twins = quat.mul(qm, geom.sym_quats.reshape(1, -1, 4))
        reps = twins.reshape(-1, 4)
        pos = (pm + quat.rotate(qm, c) - quat.rotate(twins, c)).reshape(-1, 3)
    q_obs = floats(r_obs.as_quat())
    if h.spin_line is not None and not h.spin_pushed:
        q, u = h.spin_line
        s = quat.about(u, quat.twist(quat.mul(q_obs, quat.conj(reps)), u))
        reps = quat.mul(s, reps)
        pos = q + quat.rotate(s, pos - q)
    best = int(np.argmin(quat.angle(quat.mul(reps, quat.conj(q_obs)))))
    return Rotation.from_quat(reps[best]), floats(pos[best])


@pytest.mark.parametrize("symmetric", [False, True])
def test_the_chosen_twin_is_made_with_the_same_bits(cranfield_features, symmetric):
    geoms = [PartGeometry(f) for f in cranfield_features.values()]
    chosen = [g for g in geoms if g.sym_identity != symmetric]
    assert chosen, "the Cranfield parts have both kinds"
    rng = np.random.default_rng(21)
    picked = set()
    for k in range(120):
        geom = chosen[k % len(chosen)]
        rot = Rotation.random(random_state=rng)
        r_obs = rot * Rotation.from_rotvec(rng.normal(0, 0.3, 3))
        twins = [
            (floats((Rotation.from_rotvec(rng.normal(0, 0.5, 3)) * rot).as_quat()), rng.normal(0, 0.1, 3))
            for _ in range(int(rng.choice([0, 1, 3, 12, 25])))
        ]
        u = rng.normal(size=3)
        line = (rng.normal(0, 0.05, 3), u / np.linalg.norm(u)) if k % 3 else None
        h = Hypothesis(rot, rng.normal(0, 0.1, 3), [], (), line, twins=twins, spin_pushed=k % 7 == 0)
        r, p = output_pose(geom, h, r_obs)
        want_r, want_p = _every_twin(geom, h, r_obs)
        assert r.as_quat().tobytes() == want_r.as_quat().tobytes(), k
        assert p.tobytes() == want_p.tobytes(), k
        picked.add(bool(np.array_equal(want_r.as_quat(), Rotation.from_quat(h.rotation.as_quat()).as_quat())))
    assert picked == {True, False}  # the chosen twin is not always the hypothesis's own pose
