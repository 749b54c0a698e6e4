"""Pose correction along the assembly sequence: every part placed on its already corrected targets.

For each part, in placement order, with the compiled plan (`plan`): look up the hypothesis table of
its targets' configuration (`compile`), place every hypothesis in the world (a free spin turned to its
observed value, a spinning target turned to face the part), keep those within the position gate,
score them all in one vectorised call (`scoring`), and test them for feasibility in order of
likelihood (`feasibility`: support under gravity, no interpenetration with the placed parts) until the
rest are too unlikely to matter. The best feasible one is the placement; the confidence is its
posterior share among the feasible hypotheses (a uniform prior over them), so it is calibrated when the
noise model is right. Free spins chain through the spin groups of `scene`. World frame, metres, radians.

`correct` is the one-call form: it compiles the assembly (cached by content) and corrects.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from cadloc.cad.model import PartFeatures, Pose

from . import quat
from .compile import ANCHOR_FRAME, Configuration, Member, Origin, PartTable, close_pairs, configure
from .feasibility import BroadPhase, Collisions, supported
from .frames import rotation_between, spin
from .hypotheses import Candidate, Hypothesis, evaluate, plane_only, round_about, turned
from .mates import Mate, Placed, axis_mates, free_dofs, plane_mates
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
from .plan import AssemblyPlan, compile_plan, features_digest, plan_key
from .results import infeasible, part_result, residual, unobserved, unplaced
from .scene import Scene, turn_coupled
from .scoring import confidence, log_likelihoods, noise_for, position_gate
from .types import FloatArray, IntArray, Line, floats

COLLISIONS = Collisions()  # per process: depths by relative pose, shared by every plan


@dataclass
class Work:
    """What the corrections of this process did, for the scale test and the benchmarks: parts placed,
    hypotheses placed in the world, feasibility tests, and parts tested for collision with a part."""

    parts: int = 0
    hypotheses: int = 0
    checks: int = 0
    collision_pairs: int = 0


WORK = Work()


class PlanCache:
    """Compiled plans by content key (the most recent `size`), and part geometries by part id."""

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self._plans: OrderedDict[str, AssemblyPlan] = OrderedDict()
        self._geoms: dict[str, PartGeometry] = {}
        self._digests: dict[int, tuple[PartFeatures, str]] = {}

    def get(self, features: PartFeatures) -> PartGeometry:
        """The geometry arrays of a part (built once per part id)."""
        g = self._geoms.get(features.id)
        if g is None:
            g = self._geoms[features.id] = PartGeometry(features)
        return g

    def digest(self, features: PartFeatures) -> str:
        found = self._digests.get(id(features))
        if found is None or found[0] is not features:
            if len(self._digests) > 4096:
                self._digests.clear()
            found = self._digests[id(features)] = (features, features_digest(features))
        return found[1]

    def plan(
        self, assembly: Assembly, features: Mapping[str, PartFeatures], options: CorrectionOptions
    ) -> AssemblyPlan:
        """The compiled plan of this assembly, these features and options (compiled on a miss)."""
        refs = {ref: features[ref] for ref in assembly.parts.values() if ref in features}
        key = plan_key(assembly, refs, options, digest=self.digest)
        plan = self._plans.get(key)
        if plan is None:
            plan = compile_plan(assembly, features, options)
            self._plans[key] = plan
            while len(self._plans) > self.size:
                self._plans.popitem(last=False)
        else:
            self._plans.move_to_end(key)
        return plan


GeometryCache = PlanCache  # the name callers used before the plan existed

_DEFAULT_CACHE = PlanCache()


def correct(
    assembly: Assembly,
    parts: Mapping[str, PartFeatures],
    poses: Mapping[str, Observation],
    options: CorrectionOptions | None = None,
    cache: PlanCache | None = None,
) -> Correction:
    """Correct the observed world poses of an assembly's instances.

    `parts` maps the assembly's part references (part ids or file names, as in `assembly.parts`) to
    features; `poses` holds the observations by instance (world frame). The base is taken as exact:
    its observation if given, else `assembly.base_pose`. The compiled plan is cached by content."""
    plan = (cache or _DEFAULT_CACHE).plan(assembly, parts, options or CorrectionOptions())
    return correct_planned(plan, poses)


def correct_many(
    assembly: Assembly,
    parts: Mapping[str, PartFeatures],
    many: Sequence[Mapping[str, Observation]],
    options: CorrectionOptions | None = None,
    cache: PlanCache | None = None,
) -> list[Correction]:
    """`correct` for several sets of observations of one assembly (one plan for all)."""
    plan = (cache or _DEFAULT_CACHE).plan(assembly, parts, options or CorrectionOptions())
    return [correct_planned(plan, obs) for obs in many]


class _Run:
    """One correction: the scene, and the broad phase over the placed parts' boxes."""

    def __init__(self, plan: AssemblyPlan, observations: Mapping[str, Observation]) -> None:
        self.plan = plan
        self.scene = Scene(observations)
        self.scene.on_move = self.moved
        self.broad = BroadPhase(plan.cell)
        self.boxes: dict[str, tuple[FloatArray, FloatArray]] = {}
        self.pending: dict[int, tuple[Placed, list[Placed], dict[str, float]]] = {}  # for `_reason`, by id(h)

    def put(self, name: str, placed: Placed) -> None:
        self.scene.placed[name] = placed
        self.moved(name)

    def moved(self, name: str) -> None:
        old = self.boxes.get(name)
        if old is not None:
            self.broad.remove(name, *old)
        box = BroadPhase.world_box(self.scene.placed[name], self.plan.shape(name))
        self.boxes[name] = box
        self.broad.add(name, *box)


def correct_planned(plan: AssemblyPlan, observations: Mapping[str, Observation]) -> Correction:
    """Correct one set of observations (world poses by instance) with a compiled plan."""
    asm = plan.assembly
    run = _Run(plan, observations)
    scene = run.scene
    base_obs = observations.get(asm.base)
    base_pose = base_obs.pose if base_obs else asm.base_pose
    run.put(asm.base, Placed(asm.base, plan.geometry(asm.base), base_pose.rotation, base_pose.position))
    scene.out[asm.base] = PartCorrection(
        "corrected", base_pose, Pose.identity(), residual(base_obs, base_pose), (), 1.0, (), None
    )
    for inst in plan.order[1:]:
        geom = plan.geometry(inst)
        onto = [t for t in asm.targets(inst) if t in scene.placed]
        obs = observations.get(inst)
        if not onto:
            scene.record(inst, unplaced("infeasible", reason="none of its targets has a pose"), asm.targets)
            continue
        if obs is None:
            pc = unobserved(scene.placed[onto[0]], asm.designed.get(inst))
            scene.record(inst, pc, asm.targets)
            if pc.pose is not None:
                run.put(inst, Placed(inst, geom, pc.pose.rotation, pc.pose.position))
            continue
        pc, hyp = _correct_part(run, inst, geom, obs, onto)
        scene.record(inst, pc, asm.targets)
        assert pc.pose is not None
        run.put(inst, Placed(inst, geom, pc.pose.rotation, pc.pose.position))
        if hyp is not None:
            scene.commit_spins(inst, hyp, pc, asm.targets)
    return Correction({n: scene.out[n] for n in plan.order if n in scene.out})


# ----------------------------------------------------------------------------------------- a part


class _Placements:
    """The world poses of some of a table's hypotheses (`index`, table indices) for one observation (see
    `_place`): orientations `quat` (n, 4), positions (n, 3), free spin lines, the turn of a spinning
    target each needs, and the world pose of each one's frame (quaternion, matrix, position). `row`
    maps a table index to its row."""

    def __init__(self, index: IntArray) -> None:
        n = len(index)
        self.index = index
        self.row = {int(i): r for r, i in enumerate(index)}
        self.quat = np.zeros((n, 4))
        self.pos = np.zeros((n, 3))
        self.lines: list[Line | None] = [None] * n
        self.turns: list[tuple[str, float] | None] = [None] * n
        self.frames: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        self.gravity: dict[int, tuple[int, ...]] = {}  # the gravity in each frame, by id of its matrix


def _place(
    table: PartTable,
    index: IntArray,
    config: Configuration,
    targets: list[Placed],
    onto: list[str],
    r_obs: Rotation,
    p_obs: FloatArray,
) -> _Placements:
    """The table's hypotheses `index` in the world: anchor-frame ones by the anchor's pose, the others
    by their target's, turned to face the observation where the hypothesis turns it; a free spin taken
    from the observation is turned to its observed value (zero twist from the observed rotation)."""
    out = _Placements(index)
    anchor = (floats(config.rotation.as_quat()), floats(config.rotation.as_matrix()), config.position)
    frames = [anchor] * len(index)
    frame = table.frame[index]
    for r in np.nonzero(frame != ANCHOR_FRAME)[0].tolist():
        i = int(index[r])
        k = int(frame[r])
        t = targets[k]
        spec = table.turn[i]
        if spec is not None and t.spin_axis is not None:
            q, u = t.spin_axis
            gp = t.to_world(spec.target_point)
            xf = r_obs.apply(spec.part_point) + p_obs
            a, b = gp - q - ((gp - q) @ u) * u, xf - q - ((xf - q) @ u) * u
            if np.linalg.norm(a) > 1e-6 and np.linalg.norm(b) > 1e-6:
                ang = float(np.arctan2(u @ np.cross(a, b), a @ b))
                t = turned(t, ang)
                out.turns[r] = (onto[k], ang)
        frames[r] = (t.quat, t.matrix, t.position)
    out.frames = frames
    fq = np.array([f[0] for f in frames]).reshape(-1, 4)
    fm = np.array([f[1] for f in frames]).reshape(-1, 3, 3)
    fp = np.array([f[2] for f in frames]).reshape(-1, 3)
    out.quat = quat.mul(fq, table.quat[index])
    out.pos = floats(np.einsum("nij,nj->ni", fm, table.pos[index]) + fp)
    for r, ti in enumerate(index.tolist()):
        line = table.lines[ti]
        if line is not None:
            out.lines[r] = (floats(fm[r] @ line[0] + fp[r]), floats(fm[r] @ line[1]))
    free = np.nonzero(table.from_obs[index])[0]
    if len(free):
        lines = [out.lines[r] for r in free]
        u = np.array([ln[1] for ln in lines if ln is not None])
        q = np.array([ln[0] for ln in lines if ln is not None])
        qe = quat.mul(floats(r_obs.as_quat()), quat.conj(out.quat[free]))
        s = quat.about(u, quat.twist(qe, u))
        out.quat[free] = quat.mul(s, out.quat[free])
        out.pos[free] = q + quat.rotate(s, out.pos[free] - q)
    return out


def _resolve(
    run: _Run,
    table: PartTable,
    i: int,
    r: int,
    where: _Placements,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    perms: list[dict[str, str]],
    r_obs: Rotation,
    p_obs: FloatArray,
    gate: float,
    config_key: object = None,
) -> Hypothesis | None:
    """Hypothesis i snapped again from its members, each at its observed spin, as the reference does
    for a free spin whose mates depend on the spin: the first member with the most axis mates wins
    (None if no member is within the gate or has an axis mate). Row r of `where` becomes its pose."""
    members = table.members[i]
    assert members is not None
    fq, fm, fp = where.frames[r]
    q_obs = floats(r_obs.as_quat())
    turn = where.turns[r]
    view = run.scene.view(onto, dict([turn]) if turn is not None else {})
    best: Hypothesis | None = None
    twins: list[tuple[FloatArray, FloatArray]] = []
    placed: list[tuple[tuple[float, ...], FloatArray, FloatArray, Member]] = []
    for n, m in enumerate(members):
        q, p = quat.mul(fq, m.quat), floats(fm @ m.pos + fp)
        if m.from_obs and m.origins:
            line = m.origins[0].line
            lq, lu = floats(fm @ line[0] + fp), floats(fm @ line[1])
            s = quat.about(lu, float(quat.twist(quat.mul(q_obs, quat.conj(q)), lu)))
            q, p = quat.mul(s, q), floats(lq + quat.rotate(s, p - lq))
        memo = (i, n, config_key)
        key = table.orders.get(memo)  # where it is generated does not change with the spin
        if key is None:
            key = min((_order(o, q, p, fm, view, perms) for o in m.origins), default=(-1, -1, -1, -1, 0.0))
            if config_key is not None:
                table.orders[memo] = key
        placed.append((key, q, p, m))
    keys = [k for k, *_ in placed]
    if len(set(keys)) < len(keys):  # members of one pair, direction and position: ordered by their turn
        placed = [
            ((*k, _turn(m, q, fm, r_obs)), q, p, m) if keys.count(k) > 1 else ((*k, 0.0), q, p, m)
            for k, q, p, m in placed
        ]
    for _, q, p, m in sorted(placed, key=lambda x: x[0]):
        if np.linalg.norm(p_obs - p) > gate:
            continue
        h = _member_hypothesis(m, q, p, fm, fp, geom, inst, onto, view, perms, where.turns[r], run.plan.options)
        twins.append((floats(h.rotation.as_quat()), h.position))
        if best is None or len(h.mates) > len(best.mates):
            best = h
    if best is None or not any(m.line is not None for m in best.mates):
        return None
    best.twins = twins
    best.index = i
    where.quat[r], where.pos[r], where.lines[r] = floats(best.rotation.as_quat()), best.position, best.spin_line
    return best


def _member_hypothesis(
    m: Member,
    q: FloatArray,
    p: FloatArray,
    fm: FloatArray,
    fp: FloatArray,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    view: list[Placed],
    perms: list[dict[str, str]],
    turn: tuple[str, float] | None,
    options: CorrectionOptions,
) -> Hypothesis:
    """A member evaluated at its pose (q, p) as the reference evaluates a candidate: its axis mates, from
    the table when the same feature pairs are near coaxial as when it was compiled (the usual case: the
    spin does not bring another feature onto another axis), else found and snapped again."""
    part = Placed(inst, geom, Rotation.from_quat(q), p)
    same = m.spin_free or {(i, k, perms[k].get(g, g)) for i, k, g in m.close} == close_pairs(
        part, view, options.max_clearance
    )
    if same and not any(t.kind == "polygon" for t in m.mates):
        mates = [t.to_world(fm, fp, onto, perms) for t in m.mates]
        coupled = {t.name for t in view if t.spin_axis is not None}
        free, line = free_dofs(mates, coupled)
        return Hypothesis(part.rotation, p, mates, free, line, turn, source=m.source)
    return evaluate(geom, inst, Candidate(part.rotation, p, m.source, turn), view, options.max_clearance, planes=False)


def _order(
    o: Origin, q: FloatArray, p: FloatArray, fm: FloatArray, view: list[Placed], perms: list[dict[str, str]]
) -> tuple[float, ...]:
    """Where the reference generates a candidate from this origin, for the pose (q, p): part feature,
    target and target feature (as placed), direction along it, position along it."""
    lu = floats(fm @ o.line[1])
    t = view[o.target]
    g_id = perms[o.target].get(o.target_feature, o.target_feature)
    gi = next(k for k, a in enumerate(t.geom.axes) if a.id == g_id)
    sign = 0 if lu @ (t.matrix @ t.geom.axes[gi].direction) > 0 else 1
    along = round(float((quat.rotate(q, o.point) + p) @ lu), 9)
    return (o.feature, o.target, gi, sign, along)


def _turn(m: Member, q: FloatArray, fm: FloatArray, r_obs: Rotation) -> float:
    """The member's turn about its line from the observation's (the order the reference generates its
    turns in); 0 for a turn taken from the observation."""
    if m.from_obs or not m.origins:
        return 0.0
    o = m.origins[0]
    lu = floats(fm @ o.line[1])
    r1 = floats((rotation_between(r_obs.apply(o.direction), lu) * r_obs).as_quat())
    return round(float(quat.twist(quat.mul(q, quat.conj(r1)), lu)), 7)


def _distance(where: _Placements, geom: PartGeometry, p_obs: FloatArray) -> FloatArray:
    """How far each placed hypothesis is from the observed position: the nearest of its symmetric twins'
    origins (the reference generates every twin and gates each; a placement is in if one of them is)."""
    qs = floats(geom.sym_rotations.as_quat()).reshape(1, -1, 4)
    qh = where.quat[:, None]
    c = geom.sym_center
    pos = where.pos[:, None] + quat.rotate(qh, c) - quat.rotate(quat.mul(qh, qs), c)
    return floats(np.linalg.norm(p_obs - pos, axis=2).min(1)) if len(pos) else np.zeros(0)


def _correct_part(
    run: _Run, inst: str, geom: PartGeometry, obs: Observation, onto: list[str]
) -> tuple[PartCorrection, Hypothesis | None]:
    plan, scene = run.plan, run.scene
    options, asm = plan.options, plan.assembly
    r_obs, p_obs = obs.pose.rotation, floats(obs.pose.position)
    noise = noise_for(obs, options.noise)
    targets = scene.view(onto, {})
    if options.method == "nearest":
        r, p = nearest_pose(geom, r_obs, p_obs, targets, asm.gravity, options.max_clearance)
        hyp = evaluate(geom, inst, Candidate(r, p, "nearest"), targets, options.max_clearance, refine=False)
        return part_result(hyp, [hyp], targets[0], obs, options, 1.0, geom), None
    designed = asm.designed.get(inst)
    config = configure(asm.parts[inst], designed, targets, scene.groups, scene.placed[asm.base], options.max_clearance)
    observed = None
    if config.key is None:
        fr = config.rotation.inv()
        observed = (fr * r_obs, floats(fr.apply(p_obs - config.position)))
    table = plan.table(config, geom, designed, observed)
    gate = position_gate(noise, options.gate_sigmas)
    local = floats(config.rotation.inv().apply(p_obs - config.position))
    where = _place(table, table.near(local, gate), config, targets, onto, r_obs, p_obs)
    WORK.parts += 1
    WORK.hypotheses += len(where.index)
    resolved: dict[int, Hypothesis] = {}
    for r, i in enumerate(where.index):  # free spins whose mates depend on the spin: snapped again here
        if table.members[i] is not None:
            found = _resolve(
                run, table, int(i), r, where, geom, inst, onto, config.perms, r_obs, p_obs, gate, config.perm_key
            )
            if found is not None:
                resolved[int(i)] = found
    rows = np.nonzero(_distance(where, geom, p_obs) <= gate)[0]
    rows = rows[[table.members[where.index[r]] is None or int(where.index[r]) in resolved for r in rows]]
    hyps: list[Hypothesis]
    if len(rows):
        ll = log_likelihoods(
            noise,
            r_obs,
            p_obs,
            where.quat[rows],
            where.pos[rows],
            [where.lines[r] for r in rows],
            geom.sym_rotations,
            geom.sym_center,
            options.spin_samples,
        )
        rank = np.argsort(-ll, kind="stable")
        order, lls = where.index[rows[rank]], ll[rank]
        hyps = []
    else:
        hyps = plane_only(geom, inst, r_obs, p_obs, targets, asm.gravity)
        lls = log_likelihoods(
            noise,
            r_obs,
            p_obs,
            np.array([h.rotation.as_quat() for h in hyps]).reshape(-1, 4),
            np.array([h.position for h in hyps]).reshape(-1, 3),
            [None] * len(hyps),
            geom.sym_rotations,
            geom.sym_center,
            options.spin_samples,
        )
        rank = np.argsort(-lls, kind="stable")
        hyps, lls = [hyps[i] for i in rank], lls[rank]
        order = np.arange(len(hyps))
    n_hyp = len(order)
    feasible: list[Hypothesis] = []
    first: Hypothesis | None = None
    gravity = floats(plan.assembly.gravity)
    for j, i in enumerate(order):
        if feasible and lls[j] < feasible[0].log_likelihood - LOG_LIKELIHOOD_CUTOFF:
            break
        if hyps:
            h = hyps[j]
            h.log_likelihood = float(lls[j])
            _check(run, h, geom, inst, onto, dict([h.turn]) if h.turn else {}, options, verdict_only=first is not None)
        elif int(i) in resolved:
            h = resolved[int(i)]
            h.log_likelihood = float(lls[j])
            _check(run, h, geom, inst, onto, dict([h.turn]) if h.turn else {}, options, verdict_only=first is not None)
        else:
            h = _hypothesis(table, int(i), where, onto, config.perms, mates=False)
            h.log_likelihood = float(lls[j])
            _check_planned(run, table, int(i), where, config, h, geom, inst, onto, gravity, options)
        first = first or h
        if h.feasible:
            feasible.append(h)
    if not feasible:
        why = "no feature of it fits a feature of its targets"
        if first is not None:
            mates = _mates(table, first.index, where, onto, config.perms) if first.index >= 0 else None
            why = _reason(run, first, options.penetration, mates)
        return infeasible(obs, targets[0], n_hyp, why), None
    conf, probs = confidence(np.array([h.log_likelihood for h in feasible]))
    best = feasible[0]
    for h in feasible[:2]:  # the mates they report, and the twins their pose is chosen from
        if not hyps and h.index not in resolved:
            h.mates = h.mates or _mates(table, h.index, where, onto, config.perms)
            h.twins = _twins(table, h.index, where)
    view = scene.view(onto, dict([best.turn])) if best.turn else targets
    return part_result(best, feasible, view[0], obs, options, conf, geom, probs, n_hyp), best


def _mates(table: PartTable, i: int, where: _Placements, onto: list[str], perms: list[dict[str, str]]) -> list[Mate]:
    """Hypothesis i's mates in the world (plane contacts first, as the reference lists them)."""
    _, fm, fp = where.frames[where.row[i]]
    mates = [m.to_world(fm, fp, onto, perms) for m in table.plane_mates(i)]
    return mates + [m.to_world(fm, fp, onto, perms) for m in table.axis[i]]


def _hypothesis(
    table: PartTable, i: int, where: _Placements, onto: list[str], perms: list[dict[str, str]], mates: bool = True
) -> Hypothesis:
    """Hypothesis i in the world (its mates now, or when needed)."""
    r = where.row[i]
    h = Hypothesis(
        Rotation.from_quat(where.quat[r]),
        where.pos[r].copy(),
        _mates(table, i, where, onto, perms) if mates else [],
        table.free[i],
        where.lines[r],
        where.turns[r],
        index=i,
    )
    return h


def _twins(table: PartTable, i: int, where: _Placements) -> list[tuple[FloatArray, FloatArray]]:
    """The world poses of the candidates merged into hypothesis i (for the pose it reports)."""
    fq, fm, fp = where.frames[where.row[i]]
    return [(quat.mul(fq, q), floats(fm @ p + fp)) for q, p in table.twins[i]]


def _check_planned(
    run: _Run,
    table: PartTable,
    i: int,
    where: _Placements,
    config: Configuration,
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    gravity: FloatArray,
    options: CorrectionOptions,
) -> None:
    """`_check` for a table hypothesis, with what holds for every correction of this configuration
    remembered by the table: whether it has a plane contact and is supported (by the gravity in its
    frame), and whether it penetrates a target placed exactly as in the table (for a fixed pose)."""
    _, fm, _ = where.frames[where.row[i]]
    g = where.gravity.get(id(fm))
    if g is None:  # the gravity in this hypothesis's frame (most share the anchor's)
        g = where.gravity[id(fm)] = tuple(np.round(fm.T @ gravity / 1e-9).astype(np.int64).tolist())
    key = ("support", i, *g)
    ok = table.memo.get(key)
    if ok is None:
        h.mates = _mates(table, i, where, onto, config.perms)
        has_plane = any(m.kind == "plane" for m in h.mates)
        table.memo[("plane", i)] = has_plane
        ok = has_plane and supported(h.mates, gravity)
        table.memo[key] = ok
    if not ok:
        h.feasible = False
        if table.memo[("plane", i)]:
            h.why = "it would not be supported: no upward contact and no horizontal pin"
        else:
            h.why = "no face of it would touch a face of its targets"
        return
    fixed = int(table.frame[i]) == ANCHOR_FRAME
    if fixed and h.spin_line is not None:  # a free spin about the part's own axis of revolution changes nothing
        fixed = table.memo.get(("round", i))  # type: ignore[assignment]
        if fixed is None:
            fixed = table.memo[("round", i)] = round_about(geom, h.rotation, h.position, h.spin_line)
    known = {}
    if fixed:
        for k, name in enumerate(onto):
            v = table.memo.get(("target", i, k)) if config.exact[k] else None
            if v is not None:
                known[name] = v
    if not h.mates and (set(onto) - set(known)):
        h.mates = _mates(table, i, where, onto, config.perms)
    turns = dict([h.turn]) if h.turn else {}
    remember: dict[str, tuple[object, ...]] = {
        name: ("target", i, k) for k, name in enumerate(onto) if fixed and config.exact[k]
    }
    _check(run, h, geom, inst, onto, turns, options, known=known, remember=(table.memo, remember), structure=True)


# ----------------------------------------------------------------------------------- feasibility


def _check(
    run: _Run,
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    turns: dict[str, float],
    options: CorrectionOptions,
    known: dict[str, bool] | None = None,
    remember: tuple[dict[tuple[object, ...], bool], dict[str, tuple[object, ...]]] | None = None,
    structure: bool = False,
    verdict_only: bool = False,
) -> None:
    """Set h.feasible (and h.why): supported, and no penetration. A free spin that collides at its
    observed value is turned to the nearest angle that clears (the part keeps touching, not sinking).
    `structure`: the plane contact and the support are already known to hold; `known`: verdicts on
    targets already known; `remember`: where to keep the verdicts on some targets (memo, keys);
    `verdict_only`: only h.feasible will be read (h.why is reported for the first hypothesis tested
    alone), so the cheap test that decides most of them, penetrating a target, goes first."""
    scene = run.scene
    targets = scene.view(onto, turns)
    if verdict_only and not structure:
        hit = _target_hit(run, h, geom, inst, targets, options.penetration)
        if hit is not None:
            h.feasible, h.why, h.why_part = False, COLLIDES, hit
            return
    if not structure:
        if not any(m.line is None for m in h.mates):
            h.mates = plane_mates(Placed(inst, geom, h.rotation, h.position), targets, least=True) + h.mates
        if not any(m.kind == "plane" for m in h.mates):
            h.feasible, h.why = False, "no face of it would touch a face of its targets"
            return
        if not supported(h.mates, run.plan.assembly.gravity):
            h.feasible, h.why = False, "it would not be supported: no upward contact and no horizontal pin"
            return
    why = _collision(run, h.rotation, h.position, h, geom, inst, onto, targets, turns, options, True, known, remember)
    # turn a free spin off a collision only with a part it does not mount on: against its own targets
    # a collision means the mates are wrong, not that the spin needs moving
    if (
        why
        and h.spin_line is not None
        and not round_about(geom, h.rotation, h.position, h.spin_line)
        and h.why_part not in set(onto)
    ):
        q, u = h.spin_line
        step = SPIN_PUSH_STEP
        for k in range(1, SPIN_PUSH_STEPS + 1):
            for sgn in (1.0, -1.0):
                r, p = spin(h.rotation, h.position, q, u, sgn * k * step)
                if _collision(run, r[0], p[0], h, geom, inst, onto, targets, turns, options):
                    continue
                lo, hi = (k - 1) * step, k * step  # refine towards the observed spin
                for _ in range(SPIN_PUSH_BISECTIONS):
                    mid = 0.5 * (lo + hi)
                    rm, pm = spin(h.rotation, h.position, q, u, sgn * mid)
                    if _collision(run, rm[0], pm[0], h, geom, inst, onto, targets, turns, options):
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


def _target_hit(
    run: _Run, h: Hypothesis, geom: PartGeometry, inst: str, targets: list[Placed], penetration: float
) -> str | None:
    """The first target the part at h's pose penetrates (gripped targets turned to the grip), if any:
    such a hypothesis is infeasible whatever its support, and its spin is not pushed off a target."""
    part = Placed(inst, geom, h.rotation, floats(h.position))
    shape = run.plan.shape(inst)
    gripped = turn_coupled(part, h.mates, {t.name: t for t in targets})
    for t in targets:
        o = gripped.get(t.name, t)
        if COLLISIONS.penetrates(part, shape, o, run.plan.shape(o.name), penetration):
            return o.name
    return None


COLLIDES = "\x00collides"  # h.why until the sentence is needed (`_reason`): its depth takes a mesh query


def _collision(
    run: _Run,
    rotation: Rotation,
    position: FloatArray,
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    targets: list[Placed],
    turns: dict[str, float],
    options: CorrectionOptions,
    record: bool = False,
    known: dict[str, bool] | None = None,
    remember: tuple[dict[tuple[object, ...], bool], dict[str, tuple[object, ...]]] | None = None,
) -> str:
    """COLLIDES if the part at this pose would penetrate a target or a placed part, else "". The placed
    parts tested are those whose boxes its box reaches, plus any turned with a target's spin group.
    h.why_part becomes a target if any target is penetrated (the reference tests targets first), else
    the part penetrated; with `record`, what the sentence needs is kept for `_reason`."""
    plan, scene = run.plan, run.scene
    part = Placed(inst, geom, rotation, floats(position))
    shape = plan.shape(inst)
    known = known or {}
    if record:  # what the sentence needs: every target (as the test sees it), then the placed parts
        run.pending[id(h)] = (part, list(targets), turns)
    if any(known.get(t.name) for t in targets):
        h.why_part = next(t.name for t in targets if known.get(t.name))
        return COLLIDES
    targets = [t for t in targets if t.name not in known]  # the rest are known to be clear
    gripped = turn_coupled(part, h.mates, {t.name: t for t in targets}) if targets else {}
    lo, hi = BroadPhase.world_box(part, shape)
    exclude = set(onto)
    near = [n for n in run.broad.near(lo, hi) if n not in exclude]
    turned_names = {m for t in turns for m in scene.groups.get(t, [t])} - exclude
    if turned_names - set(near):
        pos = {n: i for i, n in enumerate(scene.placed)}
        near = sorted(set(near) | turned_names, key=pos.__getitem__)
    tested = [gripped.get(t.name, t) for t in targets]
    others = scene.view(near, turns)
    objs = tested + others
    WORK.checks += record
    WORK.collision_pairs += len(objs)

    def costly(o: Placed) -> bool:  # a spinning part that is not round: its depths are rarely cached
        return o.spin_axis is not None and plan.shape(o.name).axis is None

    # any order gives the same verdict; only the first test must tell a target from a placed part
    groups = [sorted(tested, key=costly), sorted(others, key=costly)] if record else [sorted(objs, key=costly)]
    pen = options.penetration
    memo, keys = remember if remember is not None else ({}, {})
    hit = None
    for g in groups:
        for o in g:
            v = COLLISIONS.penetrates(part, shape, o, plan.shape(o.name), pen)
            if o.name in keys:
                memo[keys[o.name]] = v
            if v:
                hit = o
                break
        if hit is not None:
            break
    if hit is None:
        return ""
    h.why_part = hit.name
    return COLLIDES


def _reason(run: _Run, h: Hypothesis, penetration: float, mates: list[Mate] | None = None) -> str:
    """h.why as a sentence: for a collision, the first part penetrated in the reference's order
    (targets, gripped ones turned to the grip, then placed parts in placement order) and by how much.
    `mates`: the hypothesis's mates, if h.mates was left empty."""
    if h.why != COLLIDES:
        return h.why
    part, targets, turns = run.pending[id(h)]
    gripped = turn_coupled(part, mates if mates is not None else h.mates, {t.name: t for t in targets})
    onto = {t.name for t in targets}
    others = [n for n in run.scene.placed if n not in onto and n != part.name]
    objs = [gripped.get(t.name, t) for t in targets] + run.scene.view(others, turns)
    shape = run.plan.shape(part.name)
    for o in objs:
        d = COLLISIONS.depth(part, shape, o, run.plan.shape(o.name))
        if d > penetration:
            return f"it would penetrate '{o.name}' by {d * 1e3:.1f} mm"
    return "it would penetrate a placed part"  # pragma: no cover - the verdict and the depth agree
