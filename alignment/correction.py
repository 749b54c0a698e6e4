"""Pose correction along the assembly sequence: every part placed on its already corrected targets.

For each part, in placement order, with the compiled plan (`plan`): look up the hypothesis table of
its targets' configuration (`compile`), place every hypothesis in the world (`placement`: a free spin turned
to its observed value, a spinning target turned to face the part), keep those within the position gate,
score them all in one vectorised call (`scoring`), and test them for feasibility in order of
likelihood (`checks`: support under gravity, no interpenetration with the placed parts) until the
rest are too unlikely to matter. The best feasible one is the placement; the confidence is its
posterior share among the feasible hypotheses (a uniform prior over them), so it is calibrated when the
noise model is right. Free spins chain through the spin groups of `scene`. World frame, metres, radians.

`correct` is the one-call form: it compiles the assembly (cached by content) and corrects.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from weakref import WeakKeyDictionary

import numpy as np

from cadloc.cad.collector import cyclic_gc_paused
from cadloc.cad.model import PartFeatures, Pose

from .checks import WORK, Work, check, check_planned, known_unsupported, reason
from .compile import Configuration, configure
from .hypotheses import Candidate, Hypothesis, evaluate, plane_only
from .mates import Placed
from .model import Assembly, Correction, Observation, PartCorrection
from .nearest import nearest_pose
from .options import CONFIDENCE_TOLERANCE, LOG_LIKELIHOOD_CUTOFF, CorrectionOptions
from .parts import PartGeometry
from .placement import gate_distance, place, resolve_all, table_hypothesis, table_mates, table_twins
from .plan import AssemblyPlan, compile_plan, features_digest, plan_key
from .results import infeasible, part_result, residual, unobserved, unplaced
from .scene import Run
from .scoring import confidence, log_likelihoods, noise_for, position_gate
from .types import floats

__all__ = ["WORK", "PlanCache", "Work", "correct", "correct_many", "correct_planned"]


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
_LOG_TOLERANCE = float(np.log(CONFIDENCE_TOLERANCE))
_CONFIGS: WeakKeyDictionary[AssemblyPlan, dict[tuple[object, ...], Configuration]] = WeakKeyDictionary()
"""Each plan's configurations by the exact poses of their targets (`compile.configure`'s memo)."""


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


@cyclic_gc_paused()
def correct_planned(plan: AssemblyPlan, observations: Mapping[str, Observation]) -> Correction:
    """Correct one set of observations (world poses by instance) with a compiled plan.

    The cyclic garbage collector is paused meanwhile (`cadloc.cad.collector`): a correction allocates
    thousands of short-lived objects, which would otherwise set off collections of the whole heap."""
    asm = plan.assembly
    run = Run(plan, observations)
    scene = run.scene
    base_obs = observations.get(asm.base)
    base_pose = base_obs.pose if base_obs else asm.base_pose
    run.put(asm.base, Placed(asm.base, plan.geometry(asm.base), base_pose.rotation, base_pose.position))
    scene.out[asm.base] = PartCorrection(
        "corrected", base_pose, Pose.identity(), residual(base_obs, base_pose), (), 1.0, (), None
    )
    for inst in plan.order[1:]:
        geom = plan.geometry(inst)
        onto = [t for t in plan.targets(inst) if t in scene.placed]
        obs = observations.get(inst)
        if not onto:
            scene.record(inst, unplaced("infeasible", reason="none of its targets has a pose"), plan.targets)
            continue
        if obs is None:
            pc = unobserved(scene.placed[onto[0]], asm.designed.get(inst))
            scene.record(inst, pc, plan.targets)
            if pc.pose is not None:
                run.put(inst, Placed(inst, geom, pc.pose.rotation, pc.pose.position))
            continue
        pc, hyp = _correct_part(run, inst, geom, obs, onto)
        scene.record(inst, pc, plan.targets)
        assert pc.pose is not None
        run.put(inst, Placed(inst, geom, pc.pose.rotation, pc.pose.position))
        if hyp is not None:
            scene.commit_spins(inst, hyp, pc, plan.targets)
    return Correction({n: scene.out[n] for n in plan.order if n in scene.out})


def _correct_part(
    run: Run, inst: str, geom: PartGeometry, obs: Observation, onto: list[str]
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
    memo = _CONFIGS.get(plan)
    if memo is None:
        memo = _CONFIGS[plan] = {}
    base = scene.placed[asm.base]
    config = configure(asm.parts[inst], designed, targets, scene.groups, base, options.max_clearance, memo)
    observed = None
    if config.key is None:
        fr = config.rotation.inv()
        observed = (fr * r_obs, floats(fr.apply(p_obs - config.position)))
    table = plan.table(config, geom, designed, observed)
    gate = position_gate(noise, options.gate_sigmas)
    local = floats(config.rotation.inv().apply(p_obs - config.position))
    where = place(table, table.near(local, gate), config, targets, onto, r_obs, p_obs)
    WORK.parts += 1
    WORK.hypotheses += len(where.index)
    # free spins whose mates depend on the spin: snapped again here, all in one pass
    resolved = resolve_all(run, table, where, geom, inst, onto, config.perms, r_obs, p_obs, gate, config.perm_key)
    rows = np.nonzero(gate_distance(where, geom, p_obs) <= gate)[0]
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
    tail = np.logaddexp.accumulate(lls[::-1])[::-1]  # the log-likelihood of hypotheses j and after together
    for j, i in enumerate(order):
        if feasible and (
            lls[j] < feasible[0].log_likelihood - LOG_LIKELIHOOD_CUTOFF
            or tail[j] - feasible[0].log_likelihood <= _LOG_TOLERANCE
        ):
            break
        WORK.tested += 1
        if hyps:
            h = hyps[j]
            h.log_likelihood = float(lls[j])
            check(run, h, geom, inst, onto, dict([h.turn]) if h.turn else {}, options, verdict_only=first is not None)
        elif int(i) in resolved:
            h = resolved[int(i)]
            h.log_likelihood = float(lls[j])
            check(run, h, geom, inst, onto, dict([h.turn]) if h.turn else {}, options, verdict_only=first is not None)
        else:
            if first is not None and known_unsupported(table, int(i), where, gravity):
                continue  # infeasible, and not the first tested (whose reason is reported)
            h = table_hypothesis(table, int(i), where, onto, config.perms, mates=False)
            h.log_likelihood = float(lls[j])
            check_planned(run, table, int(i), where, config, h, geom, inst, onto, gravity, options)
        first = first or h
        if h.feasible:
            feasible.append(h)
    if not feasible:
        why = "no feature of it fits a feature of its targets"
        if first is not None:
            mates = table_mates(table, first.index, where, onto, config.perms) if first.index >= 0 else None
            why = reason(run, first, options.penetration, mates)
        return infeasible(obs, targets[0], n_hyp, why), None
    conf, probs = confidence(np.array([h.log_likelihood for h in feasible]))
    best = feasible[0]
    for h in feasible[:2]:  # the mates they report, and the twins their pose is chosen from
        if not hyps and h.index not in resolved:
            h.mates = h.mates or table_mates(table, h.index, where, onto, config.perms)
            h.twins = table_twins(table, h.index, where)
    view = scene.view(onto, dict([best.turn])) if best.turn else targets
    return part_result(best, feasible, view[0], obs, options, conf, geom, probs, n_hyp), best
