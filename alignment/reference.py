"""The reference correction: the path the compiled plan replaced, kept for tests and benchmarks only.

Every correction regenerates every hypothesis of every part in the world frame from the observation
(with the position gate), snaps and merges them, scores them one at a time with the direct sum of the
noise density, and tests each candidate placement against every placed part with the mesh collider.
The compiled path (`correction.correct`) must choose the same hypotheses, with the same poses, status
and confidence (tests/alignment/test_equivalence.py). World frame, metres, radians.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import PartFeatures, Pose

from .errors import UnknownPart
from .feasibility import Collider, path_blocked, seated, supported
from .frames import compose, spin
from .graph import placement_order
from .hypotheses import (
    Candidate,
    Hypothesis,
    distinct,
    evaluate,
    generate,
    plane_only,
    round_about,
    unique,
)
from .mates import Placed, axis_mates, free_dofs, plane_mates
from .model import Assembly, Correction, Observation, PartCorrection
from .nearest import nearest_pose
from .options import (
    LOG_LIKELIHOOD_CUTOFF,
    SPIN_PUSH_BISECTIONS,
    SPIN_PUSH_STEP,
    SPIN_PUSH_STEPS,
    CorrectionOptions,
)
from .parts import PartGeometry
from .results import infeasible, part_result, residual, unobserved, unplaced
from .scene import Scene, turn_coupled
from .scoring import Noise, noise_for, position_gate
from .types import FloatArray, floats


class ReferenceCache:
    """PartGeometry and the mesh collider by part id, reused across calls."""

    def __init__(self) -> None:
        self._geoms: dict[str, PartGeometry] = {}
        self.collider = Collider()

    def get(self, features: PartFeatures) -> PartGeometry:
        g = self._geoms.get(features.id)
        if g is None:
            g = self._geoms[features.id] = PartGeometry(features)
        return g


_DEFAULT_CACHE = ReferenceCache()


def correct(
    assembly: Assembly,
    parts: Mapping[str, PartFeatures],
    poses: Mapping[str, Observation],
    options: CorrectionOptions | None = None,
    cache: ReferenceCache | None = None,
) -> Correction:
    """The reference correction of the observed world poses of an assembly's instances (see
    `correction.correct` for the arguments)."""
    options = options or CorrectionOptions()
    cache = cache or _DEFAULT_CACHE
    order = placement_order(assembly)
    for inst, ref in assembly.parts.items():
        if ref not in parts:
            raise UnknownPart(f"Instance '{inst}' names part '{ref}', whose features are not available.")
    scene = Scene(poses)
    base_obs = poses.get(assembly.base)
    base_pose = base_obs.pose if base_obs else assembly.base_pose
    bg = cache.get(parts[assembly.parts[assembly.base]])
    scene.placed[assembly.base] = Placed(assembly.base, bg, base_pose.rotation, base_pose.position)
    scene.out[assembly.base] = PartCorrection(
        "corrected", base_pose, Pose.identity(), residual(base_obs, base_pose), (), 1.0, (), None
    )
    for inst in order[1:]:
        geom = cache.get(parts[assembly.parts[inst]])
        onto = [t for t in assembly.targets(inst) if t in scene.placed]
        obs = poses.get(inst)
        if not onto:
            scene.record(inst, unplaced("infeasible", reason="none of its targets has a pose"), assembly.targets)
            continue
        targets = [scene.placed[t] for t in onto]
        if obs is None:
            pc = unobserved(targets[0], assembly.designed.get(inst))
            scene.record(inst, pc, assembly.targets)
            if pc.pose is not None:
                scene.placed[inst] = Placed(inst, geom, pc.pose.rotation, pc.pose.position)
            continue
        others = [n for n in scene.placed if n not in onto]
        pc, hyp = _correct_part(inst, geom, obs, onto, others, scene, assembly, options, cache)
        scene.record(inst, pc, assembly.targets)
        assert pc.pose is not None
        scene.placed[inst] = Placed(inst, geom, pc.pose.rotation, pc.pose.position)
        if hyp is not None:
            scene.commit_spins(inst, hyp, pc, assembly.targets)
    return Correction({n: scene.out[n] for n in order if n in scene.out})


def _correct_part(
    inst: str,
    geom: PartGeometry,
    obs: Observation,
    onto: list[str],
    others: list[str],
    scene: Scene,
    assembly: Assembly,
    options: CorrectionOptions,
    cache: ReferenceCache,
) -> tuple[PartCorrection, Hypothesis | None]:
    r_obs, p_obs = obs.pose.rotation, floats(obs.pose.position)
    noise = noise_for(obs, options.noise)
    targets = scene.view(onto, {})
    if options.method == "nearest":
        r, p = nearest_pose(geom, r_obs, p_obs, targets, assembly.gravity, options.max_clearance)
        hyp = evaluate(geom, inst, Candidate(r, p, "nearest"), targets, options.max_clearance, refine=False)
        return part_result(hyp, [hyp], targets[0], obs, options, 1.0, geom), None
    cands = generate(geom, r_obs, p_obs, targets, options.max_clearance, position_gate(noise, options.gate_sigmas))
    rel = assembly.designed.get(inst)
    if rel is not None and targets[0].spin_axis is None:  # a freely spinning target's frame is its observed spin
        t0 = targets[0]
        d = compose(Pose(t0.position, t0.rotation.as_quat()), rel)
        cands.insert(0, Candidate(d.rotation, d.position, "designed"))
    cands = distinct(geom, cands)
    hyps = []
    for c in cands:
        view = scene.view(onto, dict([c.turn])) if c.turn else targets
        hyps.append(evaluate(geom, inst, c, view, options.max_clearance, planes=False))
    hyps = unique(geom, hyps)
    hyps = [h for h in hyps if any(m.line is not None for m in h.mates)]
    if not hyps:
        hyps = plane_only(geom, inst, r_obs, p_obs, targets, assembly.gravity)
    for h in hyps:
        h.log_likelihood = _log_likelihood(noise, geom, r_obs, p_obs, h, options.spin_samples)
    hyps.sort(key=lambda h: -h.log_likelihood)
    feasible: list[Hypothesis] = []
    for h in hyps:
        if feasible and h.log_likelihood < feasible[0].log_likelihood - LOG_LIKELIHOOD_CUTOFF:
            break
        turns = dict([h.turn]) if h.turn else {}
        _check(h, geom, inst, scene.view(onto, turns), scene.view(others, turns), assembly.gravity, options, cache)
        if h.feasible:
            feasible.append(h)
    if not feasible:
        why = hyps[0].why if hyps else "no feature of it fits a feature of its targets"
        return infeasible(obs, targets[0], len(hyps), why), None
    ll = np.array([h.log_likelihood for h in feasible])
    w = np.exp(ll - ll.max())
    conf = float(w[0] / w.sum())
    best = feasible[0]
    view = scene.view(onto, dict([best.turn])) if best.turn else targets
    return part_result(best, feasible, view[0], obs, options, conf, geom, w / w.sum(), len(hyps)), best


def _log_likelihood(
    noise: Noise, geom: PartGeometry, r_obs: Rotation, p_obs: FloatArray, h: Hypothesis, n_spin: int
) -> float:
    """log p(observation | hypothesis): averaged over the part's symmetric representatives and, for a
    free spin, over the spin; a plane-only hypothesis is scored at its observed in-plane pose."""
    reps = h.rotation * geom.sym_rotations
    c = geom.sym_center
    pos = h.position + h.rotation.apply(c) - reps.apply(c)
    quats = reps.as_quat()
    if h.spin_line is not None:
        q, u = h.spin_line
        th = np.linspace(0, 2 * np.pi, n_spin, endpoint=False)
        rot = Rotation.from_rotvec(np.repeat(th, len(quats))[:, None] * u)
        r_all = rot * Rotation.from_quat(np.tile(quats, (n_spin, 1)))
        p_all = q + rot.apply(np.tile(pos, (n_spin, 1)) - q)
    else:
        r_all, p_all = Rotation.from_quat(quats), pos
    ld = noise.log_density_direct(r_obs, p_obs, r_all, p_all)
    m = ld.max()
    return float(m + np.log(np.exp(ld - m).mean()))


def _check(
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    targets: list[Placed],
    others: list[Placed],
    gravity: FloatArray,
    options: CorrectionOptions,
    cache: ReferenceCache,
) -> None:
    """Set h.feasible (and h.why): supported, no penetration, and a way along its fit's axis onto its
    pose (`feasibility.path_blocked`). A free spin that collides at its observed value is turned to the
    nearest angle that clears (the part keeps touching, not sinking)."""
    _check_pose(h, geom, inst, targets, others, gravity, options, cache)
    if h.feasible:
        part = Placed(inst, geom, h.rotation, floats(h.position))
        pen = options.penetration
        why = path_blocked(part, h.mates, targets, others, lambda a, b: cache.collider.depth(a, b) > pen, h.spin_line)
        if why:
            h.feasible, h.why = False, why


def _check_pose(
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    targets: list[Placed],
    others: list[Placed],
    gravity: FloatArray,
    options: CorrectionOptions,
    cache: ReferenceCache,
) -> None:
    """`_check` at the hypothesis's pose (and its spin pushed off a collision), without the path."""
    if not any(m.line is None for m in h.mates):
        h.mates = plane_mates(Placed(inst, geom, h.rotation, h.position), targets, least=True) + h.mates
    if not seated(h.mates, h.source):
        h.feasible, h.why = False, "no face of it would touch a face of its targets"
        return
    if not supported(h.mates, gravity):
        h.feasible, h.why = False, "it would not be supported: no upward contact and no horizontal pin"
        return
    why = _collision(h.rotation, h.position, h, geom, inst, targets, others, options, cache)
    # turn a free spin off a collision only with a part it does not mount on: against its own targets
    # a collision means the mates are wrong, not that the spin needs moving
    if (
        why
        and h.spin_line is not None
        and not round_about(geom, h.rotation, h.position, h.spin_line)
        and h.why_part not in {t.name for t in targets}
    ):
        q, u = h.spin_line
        step = SPIN_PUSH_STEP
        for k in range(1, SPIN_PUSH_STEPS + 1):
            for sgn in (1.0, -1.0):
                r, p = spin(h.rotation, h.position, q, u, sgn * k * step)
                if _collision(r[0], p[0], h, geom, inst, targets, others, options, cache):
                    continue
                lo, hi = (k - 1) * step, k * step  # refine towards the observed spin
                for _ in range(SPIN_PUSH_BISECTIONS):
                    mid = 0.5 * (lo + hi)
                    rm, pm = spin(h.rotation, h.position, q, u, sgn * mid)
                    if _collision(rm[0], pm[0], h, geom, inst, targets, others, options, cache):
                        lo = mid
                    else:
                        hi = mid
                r, p = spin(h.rotation, h.position, q, u, sgn * hi)
                moved = Placed(inst, geom, r[0], p[0])
                coupled = {t.name for t in targets if t.spin_axis is not None}
                mates = axis_mates(moved, targets, options.max_clearance, slack=2 * options.penetration)
                if free_dofs(mates, coupled)[1] is None:
                    # clear only where more features mate: that is another (constrained) hypothesis
                    h.feasible, h.why = False, why
                    return
                h.rotation, h.position, h.spin_pushed = r[0], floats(p[0]), True
                h.feasible = True
                return
    h.feasible, h.why = not why, why


def _collision(
    rotation: Rotation,
    position: FloatArray,
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    targets: list[Placed],
    others: list[Placed],
    options: CorrectionOptions,
    cache: ReferenceCache,
) -> str:
    part = Placed(inst, geom, rotation, position)
    gripped = turn_coupled(part, h.mates, {t.name: t for t in targets})
    objs = [gripped.get(t.name, t) for t in targets] + others
    objs.sort(key=lambda o: o.name != h.why_part)  # the last part hit is the likeliest to be hit again
    for o in objs:
        d = cache.collider.depth(part, o)
        if d > options.penetration:
            h.why_part = o.name
            return f"it would penetrate '{o.name}' by {d * 1e3:.1f} mm"
    return ""
