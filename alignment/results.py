"""What a correction reports for one part: its pose (the symmetric twin nearest the observation, a free
spin at its observed value), the relative pose in its first target's frame, the residual, the mates,
the confidence and the runner-up. World frame, metres, radians."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import Pose

from . import quat
from .frames import angle_between, compose
from .hypotheses import Hypothesis
from .mates import Placed
from .model import Constraint, Observation, PartCorrection
from .options import CorrectionOptions, Status
from .parts import PartGeometry
from .types import FloatArray, floats


def residual(obs: Observation | None, pose: Pose) -> dict[str, float] | None:
    """How far the corrected pose is from the observation: position (m) and geodesic angle (rad)."""
    if obs is None:
        return None
    return {
        "position": float(np.linalg.norm(obs.pose.position - pose.position)),
        "angle": float(angle_between(obs.pose.rotation, pose.rotation)),
    }


def unplaced(status: Status, reason: str) -> PartCorrection:
    return PartCorrection(status, None, None, None, (), 0.0, (), None, reason=reason)


def unobserved(target: Placed, rel: Pose | None) -> PartCorrection:
    """A part without an observation: at its designed relative pose `rel` on its target, if it has one."""
    if rel is None:
        return unplaced("unobserved", "no observation, and no designed pose to place it at")
    pose = compose(Pose(target.position, target.rotation.as_quat()), rel)
    reason = "no observation: placed at its designed pose on its target"
    return PartCorrection("unobserved", pose, rel, None, (), 0.0, (), None, reason=reason)


def relative(target: Placed, pose: Pose) -> Pose:
    """`pose` (world) in the target's frame."""
    qi = quat.conj(target.quat)  # compose(inverse(target), pose), without the Poses between
    pi = -quat.rotate(qi, floats(target.position))
    return Pose(pi + quat.rotate(qi, floats(pose.position)), quat.mul(qi, floats(pose.orientation)))


def constraints(h: Hypothesis) -> tuple[Constraint, ...]:
    return tuple(Constraint(m.kind, m.feature, m.target, m.target_feature) for m in h.mates)


def output_pose(geom: PartGeometry, h: Hypothesis, r_obs: Rotation) -> tuple[Rotation, FloatArray]:
    """The representative of the hypothesis nearest the observation, among the symmetric twins of every
    candidate merged into it; a free spin keeps its observed value. Every twin's rotation takes part in
    the choice, only the chosen one's position is made (one rotation gives the same bits as many)."""
    members = [(floats(h.rotation.as_quat()), h.position)] + ([] if h.spin_pushed else h.twins)
    qm = floats(np.array([q for q, _ in members])).reshape(-1, 1, 4)
    k = len(geom.sym_quats)
    twins = qm if geom.sym_identity else quat.mul(qm, geom.sym_quats.reshape(1, -1, 4))
    reps = twins.reshape(-1, 4)  # member-major, then twin: the reference's order
    q_obs = floats(r_obs.as_quat())
    line = h.spin_line if not h.spin_pushed else None
    if line is not None:
        s = quat.about(line[1], quat.twist(quat.mul(q_obs, quat.conj(reps)), line[1]))
        reps = quat.mul(s, reps)
    best = int(np.argmin(quat.angle(quat.mul(reps, quat.conj(q_obs))))) if len(reps) > 1 else 0
    qb, pb = members[best // k]
    rc = quat.rotate(qb, geom.sym_center)
    # q * identity == q exactly: one rotation of the centre serves both terms
    pos = floats(pb) + rc - (rc if geom.sym_identity else quat.rotate(twins[best // k, best % k], geom.sym_center))
    if line is not None:
        pos = line[0] + quat.rotate(s[best], pos - line[0])
    return Rotation.from_quat(reps[best]), floats(pos)


def part_result(
    h: Hypothesis,
    feasible: list[Hypothesis],
    target: Placed,
    obs: Observation,
    options: CorrectionOptions,
    conf: float,
    geom: PartGeometry,
    probs: FloatArray | None = None,
    n_hyp: int = 1,
) -> PartCorrection:
    """The PartCorrection of the chosen hypothesis `h` (the runner-up is `feasible[1]`), relative to
    `target` (the first target, as the hypothesis saw it)."""
    r, p = output_pose(geom, h, obs.pose.rotation)
    pose = Pose(p, r.as_quat())
    alt: dict[str, object] | None = None
    if len(feasible) > 1:
        a = feasible[1]
        ar, ap = output_pose(geom, a, obs.pose.rotation)
        alt = {
            "pose": Pose(ap, ar.as_quat()).to_dict(),
            "log_likelihood": a.log_likelihood,
            "probability": float(probs[1]) if probs is not None else None,
            "constraints": [c.to_dict() for c in constraints(a)],
            "free": list(a.free),
        }
    plane_only = "in_plane_x" in h.free
    status: Status = "corrected" if conf >= options.min_confidence and not plane_only else "low_confidence"
    if options.method == "nearest":
        status = "corrected"
    spin_axis = None
    if h.spin_line is not None:
        spin_axis = (floats(h.spin_line[0]).copy(), floats(h.spin_line[1]).copy())
    return PartCorrection(
        status,
        pose,
        relative(target, pose),
        residual(obs, pose),
        constraints(h),
        conf,
        h.free,
        alt,
        spin_axis,
        n_hyp,
    )


def infeasible(obs: Observation, target: Placed, n_hyp: int, why: str) -> PartCorrection:
    """No hypothesis survived: the observation is reported as is, with the reason."""
    return PartCorrection(
        "infeasible",
        obs.pose,
        relative(target, obs.pose),
        residual(obs, obs.pose),
        (),
        0.0,
        (),
        None,
        hypotheses=n_hyp,
        reason=why,
    )
