"""Pose correction along the assembly sequence: every part placed on its already corrected targets.

For each part, in placement order: generate every discrete way it can mate with its targets
(`hypotheses.generate`), snap each onto exact mates (`_refine`), merge the ones equal under the part's
symmetry, score each by the likelihood of the observation under the vision noise model (a free spin
and the symmetry marginalised), drop the infeasible ones (interpenetration with placed parts, no
support under gravity) and keep the best. The confidence is its posterior share among the feasible
hypotheses (a uniform prior over them), so it is calibrated when the noise model is right.

Free spins chain: a part whose spin stays free (a shaft in a round hole) keeps its observed spin until a
later part grips it (a pendulum's square hole on the shaft's square) or sits on one of its features off
the spin line (a weight on the pendulum's pin): that part's observation then sets the spin of the whole
group, which turns together. World frame, metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import PartFeatures, Pose

from .errors import UnknownPart
from .feasibility import Collider, supported
from .frames import angle_between, compose, inverse, rotation_between, spin, twist_angle
from .graph import placement_order
from .hypotheses import Candidate, generate, turned
from .mates import Mate, Placed, axis_mates, free_dofs, plane_mates
from .model import Assembly, Constraint, Correction, Observation, PartCorrection
from .noise import GaussianNoise, NoiseModel, noise_model
from .parts import PartGeometry


@dataclass(frozen=True)
class CorrectionOptions:
    """`noise`: the vision noise model the likelihood uses (per-observation covariances override it);
    `max_clearance` (m): the largest radial clearance of a fit; `penetration` (m): the depth beyond
    which two parts interpenetrate; `min_confidence`: below it a placement is "low_confidence";
    `gate_sigmas`: candidates further than this many position standard deviations are not generated;
    `spin_samples`: grid over a free spin when marginalising it; `method`: "ours" or "nearest" (the
    seed paper's nearest-candidate snapping, without scores or feasibility)."""

    noise: NoiseModel = field(default_factory=lambda: noise_model("table1"))
    max_clearance: float = 2e-3
    penetration: float = 5e-4
    min_confidence: float = 0.9
    gate_sigmas: float = 8.0
    spin_samples: int = 72
    method: str = "ours"


class GeometryCache:
    """PartGeometry (and collision scenes) by part id, reused across calls."""

    def __init__(self) -> None:
        self._geoms: dict[str, PartGeometry] = {}
        self.collider = Collider()

    def get(self, features: PartFeatures) -> PartGeometry:
        g = self._geoms.get(features.id)
        if g is None:
            g = self._geoms[features.id] = PartGeometry(features)
        return g


_DEFAULT_CACHE = GeometryCache()


@dataclass
class _Hypothesis:
    rotation: Rotation
    position: np.ndarray
    mates: list[Mate]
    free: tuple[str, ...]
    spin_line: tuple | None
    turn: tuple[str, float] | None = None  # a spinning target turned by this angle (rad) for it
    log_likelihood: float = -np.inf
    feasible: bool | None = None
    why: str = ""
    spin_pushed: bool = False  # the free spin was turned off its observed value to clear a collision
    why_part: str = ""  # the part the last collision test hit


class _Scene:
    """The parts placed so far, their corrections, and the groups of parts that spin together."""

    def __init__(self) -> None:
        self.placed: dict[str, Placed] = {}
        self.out: dict[str, PartCorrection] = {}
        self.groups: dict[str, list[str]] = {}
        self.obs: dict[str, Observation] = {}

    def view(self, names, turns: dict[str, float]) -> list[Placed]:
        """The named parts, with every member of a turned part's group turned by the same angle."""
        angle = {}
        for t, a in turns.items():
            for m in self.groups.get(t, [t]):
                angle[m] = a
        return [turned(self.placed[n], angle[n]) if n in angle else self.placed[n] for n in names]

    def turn_group(self, name: str, angle: float, targets_of) -> None:
        """Turn `name`'s spin group by `angle` (rad) about its line, updating poses and corrections."""
        for m in self.groups.get(name, [name]):
            t = turned(self.placed[m], angle)
            self.placed[m] = t
            old = self.out[m]
            pose = Pose(t.position, t.rotation.as_quat())
            spin_axis = old.spin_axis
            if spin_axis is not None:
                r, p = spin(Rotation.identity(), spin_axis[0], *t.spin_axis, angle)
                spin_axis = (p[0], r[0].apply(spin_axis[1]))
            self.out[m] = PartCorrection(
                old.status,
                pose,
                old.relative_pose,
                _residual(self.obs.get(m), pose),
                old.constraints,
                old.confidence,
                old.free,
                old.alternative,
                spin_axis,
                old.hypotheses,
                old.reason,
            )
        for m in self.out:  # relative poses of everything placed on a turned part
            tg = targets_of(m)
            if tg and self.out[m].pose is not None and tg[0] in self.placed:
                old = self.out[m]
                self.out[m] = PartCorrection(
                    old.status,
                    old.pose,
                    _relative(self.placed[tg[0]], old.pose),
                    old.residual,
                    old.constraints,
                    old.confidence,
                    old.free,
                    old.alternative,
                    old.spin_axis,
                    old.hypotheses,
                    old.reason,
                )

    def join(self, name: str, group_of: str) -> None:
        g = self.groups.setdefault(group_of, [group_of])
        if name not in g:
            g.append(name)
        self.groups[name] = g
        line = self.placed[group_of].spin_axis
        p = self.placed[name]
        self.placed[name] = Placed(p.name, p.geom, p.rotation, p.position, line)


def correct(
    assembly: Assembly,
    parts: dict[str, PartFeatures],
    poses: dict[str, Observation],
    options: CorrectionOptions = CorrectionOptions(),
    cache: GeometryCache | None = None,
) -> Correction:
    """Correct the observed world poses of an assembly's instances.

    `parts` maps the assembly's part references (part ids or file names, as in `assembly.parts`) to
    features; `poses` holds the observations by instance (world frame). The base is taken as exact:
    its observation if given, else `assembly.base_pose`."""
    cache = cache or _DEFAULT_CACHE
    order = placement_order(assembly)
    for inst, ref in assembly.parts.items():
        if ref not in parts:
            raise UnknownPart(f"Instance '{inst}' names part '{ref}', whose features are not available.")
    scene = _Scene()
    scene.obs = dict(poses)
    base_obs = poses.get(assembly.base)
    base_pose = base_obs.pose if base_obs else assembly.base_pose
    bg = cache.get(parts[assembly.parts[assembly.base]])
    scene.placed[assembly.base] = Placed(assembly.base, bg, base_pose.rotation, base_pose.position)
    scene.out[assembly.base] = PartCorrection(
        "corrected", base_pose, Pose.identity(), _residual(base_obs, base_pose), (), 1.0, (), None
    )
    for inst in order[1:]:
        geom = cache.get(parts[assembly.parts[inst]])
        onto = [t for t in assembly.targets(inst) if t in scene.placed]
        obs = poses.get(inst)
        if not onto:
            scene.out[inst] = _unplaced("infeasible", reason="none of its targets has a pose")
            continue
        targets = [scene.placed[t] for t in onto]
        if obs is None:
            pc = _unobserved(inst, targets[0], assembly)
            scene.out[inst] = pc
            if pc.pose is not None:
                scene.placed[inst] = Placed(inst, geom, pc.pose.rotation, pc.pose.position)
            continue
        others = [n for n in scene.placed if n not in onto]
        pc, hyp = _correct_part(inst, geom, obs, onto, others, scene, assembly, options, cache)
        scene.out[inst] = pc
        scene.placed[inst] = Placed(inst, geom, pc.pose.rotation, pc.pose.position)
        if hyp is not None:
            _commit_spins(inst, hyp, pc, scene, assembly)
    return Correction({n: scene.out[n] for n in order if n in scene.out})


def _commit_spins(inst: str, h: _Hypothesis, pc: PartCorrection, scene: _Scene, assembly: Assembly) -> None:
    """Apply what the chosen hypothesis says about free spins: turn the group it sat on, turn a group it
    grips by a polygon, join that group, or start a group of its own about its free spin line."""
    if h.turn is not None:
        target, angle = h.turn
        scene.turn_group(target, angle, assembly.targets)
        scene.join(inst, target)
        return
    gripped = _turn_coupled(scene.placed[inst], h.mates, scene.placed)
    for name, t in gripped.items():
        q, u = scene.placed[name].spin_axis
        angle = twist_angle(t.rotation * scene.placed[name].rotation.inv(), u)
        scene.turn_group(name, angle, assembly.targets)
        scene.join(inst, name)
    if not gripped and pc.spin_axis is not None:
        p = scene.placed[inst]
        scene.placed[inst] = Placed(inst, p.geom, p.rotation, p.position, pc.spin_axis)
        scene.groups[inst] = [inst]
    first = next(t for t in assembly.targets(inst) if t in scene.placed)
    rel = _relative(scene.placed[first], pc.pose)
    old = scene.out[inst]
    scene.out[inst] = PartCorrection(
        old.status,
        old.pose,
        rel,
        old.residual,
        old.constraints,
        old.confidence,
        old.free,
        old.alternative,
        old.spin_axis,
        old.hypotheses,
        old.reason,
    )


def _residual(obs: Observation | None, pose: Pose) -> dict | None:
    if obs is None:
        return None
    return {
        "position": float(np.linalg.norm(obs.pose.position - pose.position)),
        "angle": float(angle_between(obs.pose.rotation, pose.rotation)),
    }


def _unplaced(status: str, reason: str) -> PartCorrection:
    return PartCorrection(status, None, None, None, (), 0.0, (), None, reason=reason)


def _unobserved(inst: str, target: Placed, assembly: Assembly) -> PartCorrection:
    rel = assembly.designed.get(inst)
    if rel is None:
        return _unplaced("unobserved", "no observation, and no designed pose to place it at")
    pose = compose(Pose(target.position, target.rotation.as_quat()), rel)
    return PartCorrection(
        "unobserved",
        pose,
        rel,
        None,
        (),
        0.0,
        (),
        None,
        reason="no observation: placed at its designed pose on its target",
    )


def _noise_for(obs: Observation, options: CorrectionOptions):
    return GaussianNoise(obs.covariance) if obs.covariance is not None else options.noise


def _gate(noise, sigmas: float) -> float:
    if isinstance(noise, GaussianNoise):
        return sigmas * float(np.sqrt(np.linalg.eigvalsh(noise.cov[:3, :3]).max())) * np.sqrt(3)
    return float(np.linalg.norm(np.abs(noise.position_mean) + sigmas * noise.position_std))


def _correct_part(inst, geom, obs, onto, others, scene: _Scene, assembly, options, cache):
    r_obs, p_obs = obs.pose.rotation, obs.pose.position
    noise = _noise_for(obs, options)
    targets = scene.view(onto, {})
    if options.method == "nearest":
        from .nearest import nearest_pose

        r, p = nearest_pose(geom, r_obs, p_obs, targets, assembly.gravity, options.max_clearance)
        hyp = _evaluate(geom, inst, Candidate(r, p, "nearest"), targets, options, refine=False)
        return _result(inst, hyp, [hyp], targets, obs, options, 1.0, geom), None
    cands = generate(geom, r_obs, p_obs, targets, options.max_clearance, _gate(noise, options.gate_sigmas))
    rel = assembly.designed.get(inst)
    if rel is not None:
        t0 = targets[0]
        d = compose(Pose(t0.position, t0.rotation.as_quat()), rel)
        cands.insert(0, Candidate(d.rotation, d.position, "designed"))
    cands = _distinct(geom, cands)
    hyps = []
    for c in cands:
        view = scene.view(onto, dict([c.turn])) if c.turn else targets
        hyps.append(_evaluate(geom, inst, c, view, options, planes=False))
    hyps = _unique(geom, hyps)
    hyps = [h for h in hyps if any(m.line is not None for m in h.mates)]
    if not hyps:
        hyps = _plane_only(geom, inst, r_obs, p_obs, targets, assembly.gravity)
    for h in hyps:
        h.log_likelihood = _log_likelihood(noise, geom, r_obs, p_obs, h, options.spin_samples)
    hyps.sort(key=lambda h: -h.log_likelihood)
    feasible = []
    for h in hyps:
        if feasible and h.log_likelihood < feasible[0].log_likelihood - 40:
            break
        turns = dict([h.turn]) if h.turn else {}
        _check(h, geom, inst, scene.view(onto, turns), scene.view(others, turns), assembly.gravity, options, cache)
        if h.feasible:
            feasible.append(h)
    if not feasible:
        why = hyps[0].why if hyps else "no feature of it fits a feature of its targets"
        return PartCorrection(
            "infeasible",
            obs.pose,
            _relative(targets[0], obs.pose),
            _residual(obs, obs.pose),
            (),
            0.0,
            (),
            None,
            hypotheses=len(hyps),
            reason=why,
        ), None
    ll = np.array([h.log_likelihood for h in feasible])
    w = np.exp(ll - ll.max())
    conf = float(w[0] / w.sum())
    best = feasible[0]
    view = scene.view(onto, dict([best.turn])) if best.turn else targets
    return _result(inst, best, feasible, view, obs, options, conf, geom, w / w.sum(), len(hyps)), best


def _distinct(geom, cands: list[Candidate]) -> list[Candidate]:
    """Drop raw candidates that repeat an earlier one (the same pose reached from other feature pairs)."""
    out: list[Candidate] = []
    buckets: dict[tuple, list[int]] = {}
    for c in cands:
        com = c.rotation.apply(geom.com) + c.position
        key = tuple(np.floor(com / 1e-3).astype(int))
        near = buckets.get(key, [])  # an exact repeat lands in the same cell; _unique merges the rest
        if any(
            np.linalg.norm(out[i].position - c.position) < 1e-4 and angle_between(out[i].rotation, c.rotation) < 1e-4
            for i in near
        ):
            continue
        buckets.setdefault(key, []).append(len(out))
        out.append(c)
    return out


def _evaluate(geom, inst, c: Candidate, targets, options, refine: bool = True, planes: bool = True) -> _Hypothesis:
    """The candidate snapped onto its axis mates, with its mates (plane mates only if `planes`: they
    are added by `_check` otherwise) and free degrees of freedom."""
    part = Placed(inst, geom, c.rotation, c.position)
    mates = axis_mates(part, targets, options.max_clearance)
    if refine and mates:
        part = _refine(part, mates)
        mates = axis_mates(part, targets, options.max_clearance)
    if planes:
        mates = plane_mates(part, targets) + mates
    coupled = {t.name for t in targets if t.spin_axis is not None}
    free, line = free_dofs(mates, coupled)
    return _Hypothesis(part.rotation, part.position, mates, free, line, c.turn)


def _refine(part: Placed, mates: list[Mate]) -> Placed:
    """Snap the part so its mated axes are exactly coaxial: a 2D Procrustes fit about the first mate's
    direction (rotation only with two or more distinct mated axes), keeping the plane contact."""
    u = mates[0].line[1]
    ms = [m for m in mates if abs(m.line[1] @ u) > np.cos(1e-3)]
    feats = {f.id: f for f in part.geom.axes}
    x = np.array([part.to_world(feats[m.feature].point) for m in ms])
    y = np.array([m.line[0] for m in ms])
    x = x - np.outer(x @ u, u)
    y = y - np.outer(y @ u, u)
    cx, cy = x.mean(0), y.mean(0)
    theta = 0.0
    if np.linalg.norm(x - cx, axis=1).max() > 1e-4:
        a, b = x - cx, y - cy
        theta = float(
            np.arctan2(np.einsum("ij,ij->", np.cross(a, b), np.tile(u, (len(a), 1))), np.einsum("ij,ij->", a, b))
        )
    r, p = spin(part.rotation, part.position, cx, u, theta)
    return Placed(part.name, part.geom, r[0], p[0] + (cy - cx))


def _same(geom: PartGeometry, a: _Hypothesis, b: _Hypothesis) -> bool:
    """Whether two hypotheses are one placement under the part's symmetry (and, with a free spin,
    up to that spin: same line, same tilt, same centre of mass height and distance from the line)."""
    ca = a.rotation.apply(geom.com) + a.position
    cb = b.rotation.apply(geom.com) + b.position
    if (a.spin_line is None) != (b.spin_line is None):
        return False
    reps = a.rotation * geom.sym_rotations
    if a.spin_line is None:
        return bool(np.linalg.norm(ca - cb) < 1e-6 and np.min(angle_between(reps, b.rotation)) < 1e-5)
    (qa, ua), (qb, ub) = a.spin_line, b.spin_line
    d = qa - qb
    if abs(ua @ ub) < np.cos(1e-5) or np.linalg.norm(d - (d @ ub) * ub) > 1e-6:
        return False
    ra, rb = ca - qb, cb - qb
    ha, hb = ra @ ub, rb @ ub
    if abs(ha - hb) > 1e-6 or abs(np.linalg.norm(ra - ha * ub) - np.linalg.norm(rb - hb * ub)) > 1e-6:
        return False
    # the same tilt: the part-frame direction of the line maps to it under some symmetric representative
    d_part = b.rotation.inv().apply(ub)
    return bool(np.min(np.linalg.norm(reps.apply(d_part) - ub, axis=1)) < 1e-5)


_NEIGHBOURS = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]


def _unique(geom, hyps: list[_Hypothesis]) -> list[_Hypothesis]:
    """Merge hypotheses equal under the part's symmetry (bucketed by centre of mass), keeping the one
    with the most mates."""
    out: list[_Hypothesis] = []
    buckets: dict[tuple, list[int]] = {}
    for h in hyps:
        com = h.rotation.apply(geom.com) + h.position
        if h.spin_line is not None:  # spin-invariant: height along the line and distance from it
            q, u = h.spin_line
            r = com - q
            com = np.array([r @ u, np.linalg.norm(r - (r @ u) * u), 1.0])
        key = tuple(np.floor(com / 1e-4).astype(int))
        near = sorted({i for d in _NEIGHBOURS for i in buckets.get(tuple(np.add(key, d)), [])})
        for i in near:
            if _same(geom, h, out[i]):
                if len(h.mates) > len(out[i].mates):
                    out[i] = h
                break
        else:
            buckets.setdefault(key, []).append(len(out))
            out.append(h)
    return out


def _plane_only(geom, inst, r_obs, p_obs, targets, gravity) -> list[_Hypothesis]:
    """Fallback when no axis mate is possible: rest a part plane on an upward target plane, keeping
    the observed in-plane position and rotation."""
    up = -gravity
    out = []
    n = r_obs.apply(geom.normals)
    for t in targets:
        m = t.rotation.apply(t.geom.normals)
        xb = t.to_world(t.geom.points)
        for b in np.nonzero(m @ up > np.cos(np.deg2rad(60)))[0]:
            for a in range(len(n)):
                r = rotation_between(n[a], -m[b]) * r_obs
                xa = r.apply(geom.points[a]) + p_obs
                p = p_obs + ((xb[b] - xa) @ m[b]) * m[b]
                part = Placed(inst, geom, r, p)
                mates = [mt for mt in plane_mates(part, [t]) if mt.kind == "plane"]
                if mates:
                    out.append(_Hypothesis(r, p, mates, ("in_plane_x", "in_plane_y", "in_plane_rotation"), None))
    return _unique(geom, out)


def _log_likelihood(noise, geom, r_obs, p_obs, h: _Hypothesis, n_spin: int) -> float:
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
    ld = noise.log_density(r_obs, p_obs, r_all, p_all)
    m = ld.max()
    return float(m + np.log(np.exp(ld - m).mean()))


def _check(h: _Hypothesis, geom, inst, targets, others, gravity, options, cache) -> None:
    """Set h.feasible (and h.why): supported, and no penetration. A free spin that collides at its
    observed value is turned to the nearest angle that clears (the part keeps touching, not sinking)."""
    if not any(m.line is None for m in h.mates):
        h.mates = plane_mates(Placed(inst, geom, h.rotation, h.position), targets) + h.mates
    if not any(m.kind == "plane" for m in h.mates):
        h.feasible, h.why = False, "no face of it would touch a face of its targets"
        return
    if not supported(h.mates, gravity):
        h.feasible, h.why = False, "it would not be supported: no upward contact and no horizontal pin"
        return
    why = _collision(h.rotation, h.position, h, geom, inst, targets, others, options, cache)
    # turn a free spin off a collision only with a part it does not mount on: against its own targets
    # a collision means the mates are wrong, not that the spin needs moving
    if why and h.spin_line is not None and not _round_about(geom, h) and h.why_part not in {t.name for t in targets}:
        q, u = h.spin_line
        step = np.deg2rad(10.0)
        for k in range(1, 19):
            for sgn in (1.0, -1.0):
                r, p = spin(h.rotation, h.position, q, u, sgn * k * step)
                if _collision(r[0], p[0], h, geom, inst, targets, others, options, cache):
                    continue
                lo, hi = (k - 1) * step, k * step  # refine towards the observed spin
                for _ in range(6):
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
                h.rotation, h.position, h.spin_pushed = r[0], p[0], True
                h.feasible = True
                return
    h.feasible, h.why = not why, why


def _round_about(geom, h: _Hypothesis) -> bool:
    """Whether the part is a solid of revolution about its free spin line (turning it changes nothing)."""
    if geom.sym_axis is None:
        return False
    u = h.rotation.apply(geom.sym_axis)
    c = h.rotation.apply(geom.sym_center) + h.position
    q, v = h.spin_line
    d = c - q
    return abs(u @ v) > np.cos(1e-4) and np.linalg.norm(d - (d @ v) * v) < 1e-6


def _collision(rotation, position, h, geom, inst, targets, others, options, cache) -> str:
    part = Placed(inst, geom, rotation, position)
    gripped = _turn_coupled(part, h.mates, {t.name: t for t in targets})
    objs = [gripped.get(t.name, t) for t in targets] + others
    objs.sort(key=lambda o: o.name != h.why_part)  # the last part hit is the likeliest to be hit again
    for o in objs:
        d = cache.collider.depth(part, o)
        if d > options.penetration:
            h.why_part = o.name
            return f"it would penetrate '{o.name}' by {d * 1e3:.1f} mm"
    return ""


def _output_pose(geom, h: _Hypothesis, r_obs: Rotation) -> tuple[Rotation, np.ndarray]:
    """The representative of the hypothesis nearest the observation; a free spin keeps its observed value."""
    reps = h.rotation * geom.sym_rotations
    c = geom.sym_center
    pos = h.position + h.rotation.apply(c) - reps.apply(c)
    best = None
    for i in range(len(reps)):
        r, p = reps[i], pos[i]
        if h.spin_line is not None and not h.spin_pushed:
            q, u = h.spin_line
            rr, pp = spin(r, p, q, u, twist_angle(r_obs * r.inv(), u))
            r, p = rr[0], pp[0]
        a = float(angle_between(r, r_obs))
        if best is None or a < best[0]:
            best = (a, r, p)
    return best[1], best[2]


def _relative(target: Placed, pose: Pose) -> Pose:
    return compose(inverse(Pose(target.position, target.rotation.as_quat())), pose)


def _constraints(h: _Hypothesis) -> tuple[Constraint, ...]:
    return tuple(Constraint(m.kind, m.feature, m.target, m.target_feature) for m in h.mates)


def _result(inst, h, feasible, targets, obs, options, conf, geom, probs=None, n_hyp=1):
    r, p = _output_pose(geom, h, obs.pose.rotation)
    pose = Pose(p, r.as_quat())
    alt = None
    if len(feasible) > 1:
        a = feasible[1]
        ar, ap = _output_pose(geom, a, obs.pose.rotation)
        alt = {
            "pose": Pose(ap, ar.as_quat()).to_dict(),
            "log_likelihood": a.log_likelihood,
            "probability": float(probs[1]) if probs is not None else None,
            "constraints": [c.to_dict() for c in _constraints(a)],
            "free": list(a.free),
        }
    plane_only = "in_plane_x" in h.free
    status = "corrected" if conf >= options.min_confidence and not plane_only else "low_confidence"
    if options.method == "nearest":
        status = "corrected"
    spin_axis = None
    if h.spin_line is not None:
        spin_axis = (np.asarray(h.spin_line[0], float), np.asarray(h.spin_line[1], float))
    return PartCorrection(
        status,
        pose,
        _relative(targets[0], pose),
        _residual(obs, pose),
        _constraints(h),
        conf,
        h.free,
        alt,
        spin_axis,
        n_hyp,
    )


def _turn_coupled(part: Placed, mates: list[Mate], placed: dict[str, Placed]) -> dict[str, Placed]:
    """Targets whose spin is free and which the part grips by a polygon mate, turned (about their free
    axis, by the smallest angle) so that the polygon sections line up with the part's."""
    out = {}
    for m in mates:
        t = placed.get(m.target)
        if m.kind != "polygon" or t is None or t.spin_axis is None or m.target in out:
            continue
        f = next(a for a in part.geom.axes if a.id == m.feature)
        g = next(a for a in t.geom.axes if a.id == m.target_feature)
        q, u = t.spin_axis
        fx, gx = part.rotation.apply(f.x_dir), t.rotation.apply(g.x_dir)
        ang = np.arctan2(u @ np.cross(gx, fx), gx @ fx)
        step = 2 * np.pi / max(g.sides, 1) if abs(g.width - g.height) < 1e-9 else np.pi
        ang = (ang + step / 2) % step - step / 2
        out[m.target] = turned(t, ang)
    return out
