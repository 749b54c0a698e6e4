"""Feasibility of one hypothesis in the scene being built: a plane contact, support under gravity
(`feasibility.supported`), and no interpenetration with its targets or with the placed parts its box
and sphere reach (`feasibility.Collisions`, `feasibility.near_rows`); a free spin that collides with a part it
does not mount on is turned off the collision. What holds for every correction of one configuration is
remembered by the part's table. The reason a hypothesis fails is put into words only when it is
reported (`reason`). World frame, metres, radians.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .compile import ANCHOR_FRAME, Configuration, PartTable
from .feasibility import (
    Box,
    Collisions,
    insertion_axes,
    near_list,
    path_blocked,
    path_reach,
    seated,
    supported,
    sweep_clear,
    world_box,
)
from .frames import spin
from .hypotheses import Hypothesis, round_about
from .mates import Mate, Placed, axis_mates, flush_mates, free_dofs, plane_mates
from .options import SPIN_PUSH_BISECTIONS, SPIN_PUSH_STEP, SPIN_PUSH_STEPS, CorrectionOptions
from .parts import PartGeometry
from .placement import Placements, table_mates
from .scene import Run, turn_coupled
from .types import FloatArray, floats

if TYPE_CHECKING:
    from .plan import AssemblyPlan

COLLISIONS = Collisions()  # per process: depths by relative pose, shared by every plan

LAST_HIT: dict[tuple[str, int], str] = {}
"""Per process: the part that the last collision test of a hypothesis hit, by (instance, table index). It
is tested first the next time (a free spin meets a new relative pose at every observation, so its tests
are rarely cached, and it usually hits what it hit before). Only the order of the tests changes: each
answer is the same in any order (see `collision`)."""
LAST_HIT_LIMIT = 100_000  # entries kept (all dropped when full: they are only hints)


def _hinted(objs: list[Placed], key: tuple[str, int]) -> list[Placed]:
    """`objs` with the one the hypothesis `key` last hit (`LAST_HIT`) moved to the front, if it is there."""
    name = LAST_HIT.get(key)
    if name is None or not objs or objs[0].name == name:
        return objs
    at = next((k for k, o in enumerate(objs) if o.name == name), None)
    return objs if at is None else [objs[at], *objs[:at], *objs[at + 1 :]]


def _note_hit(key: tuple[str, int], name: str) -> None:
    if len(LAST_HIT) >= LAST_HIT_LIMIT:
        LAST_HIT.clear()
    LAST_HIT[key] = name


@dataclass
class Work:
    """What the corrections of this process did, for the scale test and the benchmarks: parts placed,
    hypotheses placed in the world, hypotheses tested for feasibility, feasibility tests, and parts
    tested for collision with a part."""

    parts: int = 0
    hypotheses: int = 0
    tested: int = 0
    checks: int = 0
    collision_pairs: int = 0


WORK = Work()


def check_planned(
    run: Run,
    table: PartTable,
    i: int,
    where: Placements,
    config: Configuration,
    h: Hypothesis,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    gravity: FloatArray,
    options: CorrectionOptions,
) -> None:
    """`check` for a table hypothesis, with what holds for every correction of this configuration
    remembered by the table: whether it has a plane contact and is supported (by the gravity in its
    frame), and whether it penetrates a target placed exactly as in the table (for a fixed pose)."""
    key = _support_key(where, i, gravity)
    ok = table.memo.get(key)
    if ok is None:
        h.mates = table_mates(table, i, where, onto, config.perms)
        has_plane = seated(h.mates, h.source)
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
    turns = dict([h.turn]) if h.turn else {}
    remember: dict[str, tuple[object, ...]] = {
        name: ("target", i, k) for k, name in enumerate(onto) if fixed and config.exact[k]
    }

    def mates() -> list[Mate]:  # the collision test needs them for the targets not known, the path test always
        return table_mates(table, i, where, onto, config.perms)

    check(
        run,
        h,
        geom,
        inst,
        onto,
        turns,
        options,
        known=known,
        remember=(table.memo, remember),
        structure=True,
        mates=None if h.mates else mates,
    )


def _support_key(where: Placements, i: int, gravity: FloatArray) -> tuple[object, ...]:
    """The table memo's key of hypothesis i's plane contact and support: its index and the gravity in its
    frame (most share the anchor's), to the nanometre per metre."""
    _, fm, _ = where.frames[where.row[i]]
    g = where.gravity.get(id(fm))
    if g is None:
        g = where.gravity[id(fm)] = tuple(np.round(fm.T @ gravity / 1e-9).astype(np.int64).tolist())
    return ("support", i, *g)


def known_unsupported(table: PartTable, i: int, where: Placements, gravity: FloatArray) -> bool:
    """Whether table hypothesis i is known, from an earlier test on this configuration, to have no plane
    contact or no support (`check_planned`'s first test): infeasible whatever the observation."""
    return table.memo.get(_support_key(where, i, gravity)) is False


def _with_mates(h: Hypothesis, mates: Callable[[], list[Mate]] | None) -> None:
    """h.mates made by `mates` (`check`'s), if they are not yet."""
    if mates is not None and not h.mates:
        h.mates = mates()


def check(
    run: Run,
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
    mates: Callable[[], list[Mate]] | None = None,
) -> None:
    """Set h.feasible (and h.why): supported, and no penetration. A free spin that collides at its
    observed value is turned to the nearest angle that clears (the part keeps touching, not sinking).
    `structure`: the plane contact and the support are already known to hold; `known`: verdicts on
    targets already known; `remember`: where to keep the verdicts on some targets (memo, keys);
    `verdict_only`: only h.feasible will be read (h.why is reported for the first hypothesis tested
    alone), so the cheap test that decides most of them, penetrating a target, goes first. A hypothesis
    feasible at its pose must also have a way along its fit's axis onto it (`feasibility.path_blocked`).
    `mates`: what makes h.mates, if they are left to be made when a test needs them (a target known to be
    penetrated decides without them)."""
    part = Placed(inst, geom, h.rotation, floats(h.position))  # one for every test at h's pose
    targets = run.scene.view(onto, turns)
    box, flush = _check_pose(
        run, h, part, onto, targets, turns, options, known, remember, structure, verdict_only, mates
    )
    if h.feasible:
        _with_mates(h, mates)
        if flush is not None:  # its flush pairs, among its contacts as `plane_mates` orders them
            _add_flush(h, *flush)
        if h.rotation is not part.rotation:  # its spin was pushed off a collision
            part = Placed(inst, geom, h.rotation, floats(h.position))
            box = None
        if box is None:
            box = world_box(part, run.plan.shape(inst))
        why = path(run, h, part, box, onto, targets, turns, options.penetration)
        if why:
            h.feasible, h.why = False, why


def path(
    run: Run,
    h: Hypothesis,
    part: Placed,
    box: Box,
    onto: list[str],
    targets: list[Placed],
    turns: dict[str, float],
    penetration: float,
) -> str:
    """Why the part (`part` at h's pose, `box` its `world_box`) could not be slid along its fit's axis onto
    h's pose among the parts placed (the `targets`, `onto`, and the others, turned as the collision test
    sees them), or "" if it could."""
    scene, plan, inst = run.scene, run.plan, part.name
    axes = insertion_axes(part, h.mates, targets)
    if not axes:
        return ""
    # most ways are clear of every placed part's box and sphere (those of a turned group as turned)
    lo, hi, centres, radii = run.bounds()
    if not turns:
        if sweep_clear(part, box, axes, run.rows, (lo, hi), (centres, radii), run.bound_lists()):
            return ""
    else:
        tlo, thi, tcentres, tradii = turned_bounds(run, turns)
        lists = (tlo.tolist(), thi.tolist(), tcentres.tolist(), tradii.tolist())
        if sweep_clear(part, box, axes, run.rows, (tlo, thi), (tcentres, tradii), lists):
            return ""
    # only the parts whose bounding spheres the sweeps reach (the others cannot block the way), and the
    # turned ones (their spheres move with the turn): the cost of a test does not grow with the assembly
    rows = set(np.flatnonzero(path_reach(part, h.mates, targets, centres, radii, h.spin_line, axes)).tolist())
    for t in turns:
        rows.update(run.rows[m] for m in scene.groups.get(t, [t]) if m in run.rows)
    exclude = {*onto, inst}
    names = [run.names[r] for r in sorted(rows) if run.names[r] not in exclude]

    def penetrates(a: Placed, b: Placed) -> bool:
        return COLLISIONS.penetrates(a, plan.shape(a.name), b, plan.shape(b.name), penetration)

    return path_blocked(part, h.mates, targets, scene.view(names, turns), penetrates, h.spin_line, axes)


def turned_bounds(run: Run, turns: dict[str, float]) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """`run.bounds()` with the members of each turned spin group as `scene.view` turns them (copies):
    their world boxes (`world_box`) and bounding spheres' centres, as `Run.moved` would keep them."""
    scene = run.scene
    lo, hi, centres, radii = (a.copy() for a in run.bounds())
    names = [m for m in dict.fromkeys(m for t in turns for m in scene.groups.get(t, [t])) if m in run.rows]
    for o in scene.view(names, turns):
        row = run.rows[o.name]
        lo[:, row], hi[:, row] = world_box(o, run.plan.shape(o.name))
        centres[row] = o.world_com
    return lo, hi, centres, radii


def _add_flush(h: Hypothesis, part: Placed, targets: list[Placed], axis: list[Mate]) -> None:
    """h.mates (the contacts of `part`, h's pose as tested, with `targets`, then the `axis` mates) with the
    flush pairs: `plane_mates(part, targets, least=True) + axis`."""
    contacts: dict[str, list[Mate]] = {}
    for m in h.mates[: len(h.mates) - len(axis)]:
        contacts.setdefault(m.target, []).append(m)
    h.mates = [m for t in targets for m in (*contacts.get(t.name, ()), *flush_mates(part, t))] + axis


def _check_pose(
    run: Run,
    h: Hypothesis,
    part: Placed,
    onto: list[str],
    targets: list[Placed],
    turns: dict[str, float],
    options: CorrectionOptions,
    known: dict[str, bool] | None,
    remember: tuple[dict[tuple[object, ...], bool], dict[str, tuple[object, ...]]] | None,
    structure: bool,
    verdict_only: bool,
    make_mates: Callable[[], list[Mate]] | None = None,
) -> tuple[Box | None, tuple[Placed, list[Placed], list[Mate]] | None]:
    """`check` at the hypothesis's pose (`part`; and its spin pushed off a collision), without the path.
    `targets`: the parts `onto`, turned by `turns`; `make_mates`: `check`'s `mates`. The part's `world_box`
    if it was made (only the collision test with the placed parts needs it), and, when the plane contacts
    were added to h.mates, what `_add_flush` needs to add the flush pairs (which decide nothing: they are
    made only for a feasible hypothesis, whose mates are reported)."""
    geom, inst = part.geom, part.name
    if verdict_only and not structure:
        hit = target_hit(run, h, part, targets, options.penetration)
        if hit is not None:
            h.feasible, h.why, h.why_part = False, COLLIDES, hit
            return None, None
        known = {**(known or {}), **{t.name: False for t in targets}}  # each was just tested at this pose
    flush = None
    if not structure:
        if not any(m.line is None for m in h.mates):
            flush = (part, targets, h.mates)
            h.mates = plane_mates(part, targets, least=True, flush=False) + h.mates
        if not seated(h.mates, h.source):
            h.feasible, h.why = False, "no face of it would touch a face of its targets"
            return None, None
        if not supported(h.mates, run.plan.assembly.gravity):
            h.feasible, h.why = False, "it would not be supported: no upward contact and no horizontal pin"
            return None, None
    found = next((t.name for t in targets if known.get(t.name)), None) if known else None
    if found is not None:  # `collision`'s answer, without the box and the mates it does not need
        run.pending[id(h)] = (part, list(targets), turns)
        h.feasible, h.why, h.why_part = False, COLLIDES, found
        return None, flush
    if not known or not all(t.name in known for t in targets):
        _with_mates(h, make_mates)  # the targets left to test may be gripped (`turn_coupled`)
    box = world_box(part, run.plan.shape(inst))
    why = collision(run, part, box, h, onto, targets, turns, options, True, known, remember)
    # turn a free spin off a collision only with a part it does not mount on: against its own targets
    # a collision means the mates are wrong, not that the spin needs moving
    if (
        why
        and h.spin_line is not None
        and not round_about(geom, h.rotation, h.position, h.spin_line)
        and h.why_part not in set(onto)
    ):
        _with_mates(h, make_mates)
        q, u = h.spin_line
        step = SPIN_PUSH_STEP
        for k in range(1, SPIN_PUSH_STEPS + 1):
            for sgn in (1.0, -1.0):
                if _collides_spun(run, part, h, sgn * k * step, onto, targets, turns, options):
                    continue
                lo, hi = (k - 1) * step, k * step  # refine towards the observed spin
                for _ in range(SPIN_PUSH_BISECTIONS):
                    mid = 0.5 * (lo + hi)
                    if _collides_spun(run, part, h, sgn * mid, onto, targets, turns, options):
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
                    return box, flush
                h.rotation, h.position, h.spin_pushed = r[0], floats(p[0]), True
                h.feasible = True
                return box, flush
    h.feasible, h.why = not why, why
    return box, flush


def _collides_spun(
    run: Run,
    part: Placed,
    h: Hypothesis,
    angle: float,
    onto: list[str],
    targets: list[Placed],
    turns: dict[str, float],
    options: CorrectionOptions,
) -> bool:
    """Whether the part (`part` at h's pose) turned by `angle` (rad) about h's free spin line would collide."""
    assert h.spin_line is not None
    r, p = spin(h.rotation, h.position, *h.spin_line, angle)
    moved = Placed(part.name, part.geom, r[0], floats(p[0]))
    return bool(collision(run, moved, world_box(moved, run.plan.shape(part.name)), h, onto, targets, turns, options))


def target_hit(run: Run, h: Hypothesis, part: Placed, targets: list[Placed], penetration: float) -> str | None:
    """A target the part at h's pose (`part`) penetrates (gripped targets turned to the grip), if any: such a
    hypothesis is infeasible whatever its support, and its spin is not pushed off a target. Only the
    verdict is read (`check`'s verdict_only), so the targets whose verdicts are cached by relative pose
    are tested first: those that do not spin, or are round about their spin (a spinning part that is not
    round meets a new relative pose at each observed spin)."""
    plan = run.plan
    shape = plan.shape(part.name)
    gripped = turn_coupled(part, h.mates, {t.name: t for t in targets})
    tested = [gripped.get(t.name, t) for t in targets]
    key = (part.name, h.index)
    for o in _hinted(_cheap_first(tested, plan), key):  # only the verdict is read: any order will do
        WORK.collision_pairs += 1  # (`collision` then takes the targets as tested)
        if COLLISIONS.penetrates(part, shape, o, plan.shape(o.name), penetration):
            _note_hit(key, o.name)
            return o.name
    return None


COLLIDES = "\x00collides"  # h.why until the sentence is needed (`reason`): its depth takes a mesh query


def collision(
    run: Run,
    part: Placed,
    box: Box,
    h: Hypothesis,
    onto: list[str],
    targets: list[Placed],
    turns: dict[str, float],
    options: CorrectionOptions,
    record: bool = False,
    known: dict[str, bool] | None = None,
    remember: tuple[dict[tuple[object, ...], bool], dict[str, tuple[object, ...]]] | None = None,
) -> str:
    """COLLIDES if the part at this pose (`box` its `world_box`) would penetrate a target or a placed
    part, else "". The placed parts tested are those whose world boxes and spheres its own reach, plus
    any turned with a target's spin group.
    h.why_part becomes the part penetrated; with `record`, a target if any target is penetrated (the
    reference tests targets first), and what the sentence needs is kept for `reason`."""
    plan, scene = run.plan, run.scene
    shape = plan.shape(part.name)
    if record:  # what the sentence needs: every target (as the test sees it), then the placed parts
        run.pending[id(h)] = (part, list(targets), turns)
    if known:
        found = next((t.name for t in targets if known.get(t.name)), None)
        if found is not None:
            h.why_part = found
            return COLLIDES
        targets = [t for t in targets if t.name not in known]  # the rest are known to be clear
    gripped = turn_coupled(part, h.mates, {t.name: t for t in targets}) if targets else {}
    exclude = set(onto)
    lo, hi, centres, radii = run.bounds()
    rows = near_list(box, (part.world_com, part.geom.radius), (lo, hi), (centres, radii), run.bound_lists())
    names = run.names
    near = [names[r] for r in rows if names[r] not in exclude]
    if turns:
        turned_names = {m for t in turns for m in scene.groups.get(t, [t])} - exclude
        if turned_names - set(near):
            pos = {n: i for i, n in enumerate(scene.placed)}
            near = sorted(set(near) | turned_names, key=pos.__getitem__)
    tested = [gripped.get(t.name, t) for t in targets] if gripped else targets
    others = scene.view(near, turns)
    WORK.checks += record
    WORK.collision_pairs += len(tested) + len(others)
    # any order gives the same verdict; only the first test must tell a target from a placed part (and
    # which target or which placed part is hit is not read), so the one hit last time goes first
    key = (part.name, h.index)
    groups = (
        [_hinted(_cheap_first(tested, plan), key), _hinted(_cheap_first(others, plan), key)]
        if record
        else [_hinted(_cheap_first(tested + others, plan), key)]
    )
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
    _note_hit(key, hit.name)
    return COLLIDES


def _cheap_first(objs: list[Placed], plan: AssemblyPlan) -> list[Placed]:
    """`objs` stably sorted by whether they are costly to test (`sorted` by that key): a spinning part that
    is not round goes last, its depths are rarely cached."""
    costly = [o.spin_axis is not None and plan.shape(o.name).axis is None for o in objs]
    if not any(costly):
        return objs
    return [o for o, c in zip(objs, costly, strict=True) if not c] + [o for o, c in zip(objs, costly, strict=True) if c]


def reason(run: Run, h: Hypothesis, penetration: float, mates: list[Mate] | None = None) -> str:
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
