"""A part's table hypotheses in the world, for one observation: placed by their frames' world poses (a
spinning target turned to face the part where a hypothesis turns it, a free spin turned to its observed
value), snapped again from their members where a free spin changes the mates (as the reference
evaluates such a candidate), and gated by their distance from the observation. World frame, metres,
radians.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from . import quat
from .compile import (
    ANCHOR_FRAME,
    AxesStack,
    Configuration,
    Member,
    Origin,
    PartTable,
    close_pairs,
    mates_to_world,
    target_axes,
)
from .frames import rotation_between
from .hypotheses import Candidate, Hypothesis, evaluate, turned
from .mates import ANGLE_TOL, Mate, Placed, free_dofs
from .options import CorrectionOptions
from .parts import PartGeometry
from .scene import Run
from .types import FloatArray, IntArray, Line, floats


class Placements:
    """The world poses of some of a table's hypotheses (`index`, table indices) for one observation (see
    `_place`): orientations `quat` (n, 4), positions (n, 3), free spin lines, the turn of a spinning
    target each needs, and the world pose of each one's frame (quaternion, matrix, position). `row`
    maps a table index to its row."""

    def __init__(self, index: IntArray) -> None:
        n = len(index)
        self.index = index
        self.row = {i: r for r, i in enumerate(index.tolist())}
        self.quat = np.zeros((n, 4))
        self.pos = np.zeros((n, 3))
        self.lines: list[Line | None] = [None] * n
        self.turns: list[tuple[str, float] | None] = [None] * n
        self.frames: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        self.gravity: dict[int, tuple[int, ...]] = {}  # the gravity in each frame, by id of its matrix


def place(
    table: PartTable,
    index: IntArray,
    config: Configuration,
    targets: list[Placed],
    onto: list[str],
    r_obs: Rotation,
    p_obs: FloatArray,
) -> Placements:
    """The table's hypotheses `index` in the world: anchor-frame ones by the anchor's pose, the others
    by their target's, turned to face the observation where the hypothesis turns it; a free spin taken
    from the observation is turned to its observed value (zero twist from the observed rotation)."""
    out = Placements(index)
    n = len(index)
    aq, am = floats(config.rotation.as_quat()), floats(config.rotation.as_matrix())
    anchor = (aq, am, config.position)
    frames = [anchor] * n
    fq = np.broadcast_to(aq, (n, 4)).copy()
    fm = np.broadcast_to(am, (n, 3, 3)).copy()
    fp = np.broadcast_to(config.position, (n, 3)).copy()
    frame = table.frame[index]
    faced: dict[tuple[int, bytes, bytes], tuple[Placed, tuple[str, float] | None]] = {}
    for r in np.nonzero(frame != ANCHOR_FRAME)[0].tolist():
        i = int(index[r])
        k = int(frame[r])
        t = targets[k]
        spec = table.turn[i]
        if spec is not None and t.spin_axis is not None:
            memo = (k, spec.part_point.tobytes(), spec.target_point.tobytes())  # hypotheses often share one
            found = faced.get(memo)
            if found is None:
                turn = None
                q, u = t.spin_axis
                gp = t.to_world(spec.target_point)
                xf = r_obs.apply(spec.part_point) + p_obs
                a, b = gp - q - ((gp - q) @ u) * u, xf - q - ((xf - q) @ u) * u
                if np.linalg.norm(a) > 1e-6 and np.linalg.norm(b) > 1e-6:
                    ang = float(np.arctan2(u @ quat.cross(a, b), a @ b))
                    t = turned(t, ang)
                    turn = (onto[k], ang)
                found = faced[memo] = (t, turn)
            t, out.turns[r] = found
        frames[r] = (t.quat, t.matrix, t.position)
        fq[r], fm[r], fp[r] = t.quat, t.matrix, t.position
    out.frames = frames
    out.quat = quat.mul(fq, table.quat[index])
    out.pos = floats(np.einsum("nij,nj->ni", fm, table.pos[index]) + fp)
    has = table.has_line[index]
    if not has.any():
        return out
    rows = np.nonzero(has)[0]
    lp = np.matmul(fm[rows], table.line_points[index[rows], :, None])[..., 0] + fp[rows]
    ld = np.matmul(fm[rows], table.line_directions[index[rows], :, None])[..., 0]
    for j, r in enumerate(rows.tolist()):
        out.lines[r] = (lp[j], ld[j])
    free = np.nonzero(table.from_obs[index])[0]
    if len(free):  # each has a line (its spin is free): its rows of lp and ld
        assert has[free].all()
        at = np.searchsorted(rows, free)
        u, q = ld[at], lp[at]
        qe = quat.mul(floats(r_obs.as_quat()), quat.conj(out.quat[free]))
        s = quat.about(u, quat.twist(qe, u))
        out.quat[free] = quat.mul(s, out.quat[free])
        out.pos[free] = q + quat.rotate(s, out.pos[free] - q)
    return out


def resolve(
    run: Run,
    table: PartTable,
    i: int,
    r: int,
    where: Placements,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    perms: list[dict[str, str]],
    r_obs: Rotation,
    p_obs: FloatArray,
    gate: float,
    config_key: object = None,
    tilts: dict[tuple[bytes, bytes], FloatArray] | None = None,
) -> Hypothesis | None:
    """Hypothesis i snapped again from its members, each at its observed spin, as the reference does
    for a free spin whose mates depend on the spin: the first member with the most axis mates wins
    (None if no member is within the gate or has an axis mate). Row r of `where` becomes its pose.
    `tilts`: `member_turn`'s memo, shared by every hypothesis of one observation."""
    members = table.members[i]
    assert members is not None
    fq, fm, fp = where.frames[r]
    mq, mp, spun, lp, ld = table.member_arrays(i)
    qs = quat.mul(fq, mq)  # (k, 4): every member's world pose, as one product (the same operations)
    ps = np.matmul(fm, mp[..., None])[..., 0] + fp
    if len(spun):  # those whose spin is the observation's: turned to it about their line
        q_obs = floats(r_obs.as_quat())
        lq, lu = np.matmul(fm, lp[..., None])[..., 0] + fp, np.matmul(fm, ld[..., None])[..., 0]
        s = quat.about(lu, quat.twist(quat.mul(q_obs, quat.conj(qs[spun])), lu))
        qs[spun], ps[spun] = quat.mul(s, qs[spun]), lq + quat.rotate(s, ps[spun] - lq)
    # only the members within the gate are tried, so only their generation order matters: a member's
    # turn breaks a tie of its order with another tried member's, and those tie in both sets alike
    ox, oy, oz = p_obs.tolist()  # numpy's norm of a 3-vector sums its squares in this order
    near = [
        n
        for n, (x, y, z) in enumerate(ps.tolist())
        if math.sqrt((ox - x) * (ox - x) + (oy - y) * (oy - y) + (oz - z) * (oz - z)) <= gate
    ]
    if not near:
        return None
    turn = where.turns[r]
    view = run.scene.view(onto, dict([turn]) if turn is not None else {})
    keys: list[tuple[float, ...]] = []
    for n in near:
        memo = (i, n, config_key)
        key = table.orders.get(memo)  # where it is generated does not change with the spin
        if key is None:
            q, p = qs[n], ps[n]
            key = min(
                (generation_order(o, q, p, fm, view, perms) for o in members[n].origins),
                default=(-1, -1, -1, -1, 0.0),
            )
            if config_key is not None:
                table.orders[memo] = key
        keys.append(key)
    if len(set(keys)) < len(keys):  # members of one pair, direction and position: ordered by their turn
        memo_t = tilts if tilts is not None else {}  # r1 by (feature direction, line): shared by repeats
        keys = [
            (*k, member_turn(members[n], qs[n], fm, r_obs, memo_t)) if keys.count(k) > 1 else (*k, 0.0)
            for k, n in zip(keys, near, strict=True)
        ]
    tried = [n for _, n in sorted(zip(keys, near, strict=True), key=lambda x: x[0])]
    rots = Rotation.from_quat(qs[tried])  # normalised row by row, as one at a time
    unit_q = floats(rots.as_quat())
    options = run.plan.options
    close: list[set[tuple[int, int, str]]] | None = None
    twins: list[tuple[FloatArray, FloatArray]] = []
    best: tuple[int, int, Hypothesis | None] | None = None
    plain = not any(perms)
    for j, n in enumerate(tried):
        m, p = members[n], ps[n]
        same = m.spin_free
        if not same:
            if close is None:
                close = _close_pairs(geom, rots, ps[tried], target_axes(view), options.max_clearance)
            same = (m.close if plain else {(a, k, perms[k].get(g, g)) for a, k, g in m.close}) == close[j]
        h: Hypothesis | None = None
        if same and not any(t.kind == "polygon" for t in m.mates):
            count = len(m.mates)  # its mates are the table's (made world ones below, for the best only)
            twins.append((unit_q[j], p))
        else:
            c = Candidate(rots[j], p, m.source, turn)
            h = evaluate(geom, inst, c, view, options.max_clearance, planes=False)
            count = len(h.mates)
            twins.append((floats(h.rotation.as_quat()), h.position))
        if best is None or count > best[0]:
            best = (count, j, h)
    assert best is not None
    _, j, found = best
    if found is None:
        m = members[tried[j]]
        found = _member_hypothesis(m, rots[j], ps[tried[j]], fm, fp, onto, view, perms, turn)
    if not any(mt.line is not None for mt in found.mates):
        return None
    found.twins = twins
    found.index = i
    where.quat[r], where.pos[r], where.lines[r] = floats(found.rotation.as_quat()), found.position, found.spin_line
    return found


def resolve_all(
    run: Run,
    table: PartTable,
    where: Placements,
    geom: PartGeometry,
    inst: str,
    onto: list[str],
    perms: list[dict[str, str]],
    r_obs: Rotation,
    p_obs: FloatArray,
    gate: float,
    config_key: object = None,
) -> dict[int, Hypothesis]:
    """`resolve` of every row of `where` whose hypothesis has members, by table index (those it finds):
    the same results, with the members of all of them posed, ordered and tested for close pairs in one
    pass. Every batched step is a row-by-row operation on C-ordered stacks (numpy's matmul of a stack
    gives each item the bits of that item alone, as its elementwise ufuncs do), so each row gets the
    bits `resolve` gives it."""
    rows = [(r, i) for r, i in enumerate(where.index.tolist()) if table.members[i] is not None]
    if not rows:
        return {}
    frames = [where.frames[r] for r, _ in rows]
    if not all(fm.flags.c_contiguous for _, fm, _ in frames):  # another layout may round otherwise
        each: dict[int, Hypothesis] = {}
        tilts: dict[tuple[bytes, bytes], FloatArray] = {}
        for r, i in rows:
            one = resolve(run, table, i, r, where, geom, inst, onto, perms, r_obs, p_obs, gate, config_key, tilts)
            if one is not None:
                each[i] = one
        return each
    arrays = [table.member_arrays(i) for _, i in rows]
    sizes = [len(a[0]) for a in arrays]
    starts = np.cumsum([0, *sizes]).tolist()
    owner = np.repeat(np.arange(len(rows)), sizes)  # each member's row in `rows`
    fq_all = floats(np.array([f[0] for f in frames])).reshape(-1, 4)
    fm_all = floats(np.array([f[1] for f in frames])).reshape(-1, 3, 3)
    fp_all = floats(np.array([f[2] for f in frames])).reshape(-1, 3)
    fm = fm_all[owner]  # (N, 3, 3), C-ordered
    fp = fp_all[owner]
    qs = quat.mul(fq_all[owner], np.concatenate([a[0] for a in arrays]))
    ps = np.matmul(fm, np.concatenate([a[1] for a in arrays])[..., None])[..., 0] + fp
    spun = np.concatenate([a[2] + s for a, s in zip(arrays, starts, strict=False)]).astype(np.int64)
    if len(spun):
        q_obs = floats(r_obs.as_quat())
        fs = fm[spun]
        lp = np.concatenate([a[3] for a in arrays])
        ld = np.concatenate([a[4] for a in arrays])
        lq, lu = np.matmul(fs, lp[..., None])[..., 0] + fp[spun], np.matmul(fs, ld[..., None])[..., 0]
        s = quat.about(lu, quat.twist(quat.mul(q_obs, quat.conj(qs[spun])), lu))
        qs[spun], ps[spun] = quat.mul(s, qs[spun]), lq + quat.rotate(s, ps[spun] - lq)
    ox, oy, oz = p_obs.tolist()  # numpy's norm of a 3-vector sums its squares in this order
    inside = [
        math.sqrt((ox - x) * (ox - x) + (oy - y) * (oy - y) + (oz - z) * (oz - z)) <= gate for x, y, z in ps.tolist()
    ]
    views: dict[tuple[str, float] | None, list[Placed]] = {}
    # (resolve's memo, by (i, n) for this configuration's perms: kept with the table if it is kept)
    orders = table.orders_by_perms.setdefault(config_key, {}) if config_key is not None else {}
    # every row's members in the gate and their generation order (see `resolve`); ties noted for turns
    todo: list[tuple[int, list[int], list[tuple[float, ...]]]] = []  # (row in rows, near, keys)
    tied: list[tuple[int, int, int]] = []  # (row in rows, member, global member) needing member_turn
    for h, (r, i) in enumerate(rows):
        s0 = starts[h]
        near = [n for n in range(sizes[h]) if inside[s0 + n]]
        if not near:
            continue
        members = table.members[i]
        assert members is not None
        turn = where.turns[r]
        view = views.get(turn)
        if view is None:
            view = views[turn] = run.scene.view(onto, dict([turn]) if turn is not None else {})
        keys: list[tuple[float, ...]] = []
        for n in near:
            memo = (i, n)
            key = orders.get(memo)
            if key is None:
                key = min(
                    (
                        generation_order(o, qs[s0 + n], ps[s0 + n], frames[h][1], view, perms)
                        for o in members[n].origins
                    ),
                    default=(-1, -1, -1, -1, 0.0),
                )
                orders[memo] = key
            keys.append(key)
        if len(set(keys)) < len(keys):
            tied += [(h, n, s0 + n) for k, n in zip(keys, near, strict=True) if keys.count(k) > 1]
        todo.append((h, near, keys))
    turns = _member_turns(table, rows, tied, qs, fm_all, r_obs)
    # the members tried, in order, for every row: their rotations in one stack, as `resolve` makes them
    tried_of: list[list[int]] = []
    for h, near, keys in todo:
        if len(set(keys)) < len(keys):
            keys = [(*k, turns[(h, n)]) if keys.count(k) > 1 else (*k, 0.0) for k, n in zip(keys, near, strict=True)]
        tried_of.append([n for _, n in sorted(zip(keys, near, strict=True), key=lambda x: x[0])])
    if not todo:
        return {}
    flat = [starts[h] + n for (h, _, _), tried in zip(todo, tried_of, strict=True) for n in tried]
    rots = Rotation.from_quat(qs[flat])
    unit_q = floats(rots.as_quat())
    t0 = np.cumsum([0, *(len(t) for t in tried_of)]).tolist()
    options = run.plan.options
    # close pairs for every row with a member whose spin may change them, grouped by view
    close: dict[int, list[set[tuple[int, int, str]]]] = {}
    groups: dict[tuple[str, float] | None, list[int]] = {}
    for x, ((h, _, _), tried) in enumerate(zip(todo, tried_of, strict=True)):
        facts = table.member_facts(rows[h][1])
        if not all(facts[n][0] for n in tried):
            groups.setdefault(where.turns[rows[h][0]], []).append(x)
    mats = floats(rots.as_matrix()).reshape(-1, 3, 3) if groups else np.zeros((0, 3, 3))
    for turn, xs in groups.items():
        sel = [t for x in xs for t in range(t0[x], t0[x + 1])]
        stack = target_axes(views[turn])
        pairs = _close_pairs_at(geom, mats[sel], ps[[flat[t] for t in sel]], stack, options.max_clearance)
        at = 0
        for x in xs:
            close[x] = pairs[at : at + t0[x + 1] - t0[x]]
            at += t0[x + 1] - t0[x]
    plain = not any(perms)
    out: dict[int, Hypothesis] = {}
    for x, ((h, _, _), tried) in enumerate(zip(todo, tried_of, strict=True)):
        r, i = rows[h]
        members = table.members[i]
        assert members is not None
        turn = where.turns[r]
        view = views[turn]
        _, fm_h, fp_h = frames[h]
        s0 = starts[h]
        twins: list[tuple[FloatArray, FloatArray]] = []
        best: tuple[int, int, Hypothesis | None] | None = None
        facts = table.member_facts(i)
        for j, n in enumerate(tried):
            m, p = members[n], ps[s0 + n]
            spin_free, count, polygon = facts[n]
            same = spin_free
            if not same:
                same = (m.close if plain else {(a, k, perms[k].get(g, g)) for a, k, g in m.close}) == close[x][j]
            hyp: Hypothesis | None = None
            if same and not polygon:
                twins.append((unit_q[t0[x] + j], p))
            else:
                c = Candidate(rots[t0[x] + j], p, m.source, turn)
                hyp = evaluate(geom, inst, c, view, options.max_clearance, planes=False)
                count = len(hyp.mates)
                twins.append((floats(hyp.rotation.as_quat()), hyp.position))
            if best is None or count > best[0]:
                best = (count, j, hyp)
        assert best is not None
        _, j, found = best
        if found is None:
            n = tried[j]
            found = _member_hypothesis(members[n], rots[t0[x] + j], ps[s0 + n], fm_h, fp_h, onto, view, perms, turn)
        if not any(mt.line is not None for mt in found.mates):
            continue
        found.twins = twins
        found.index = i
        where.quat[r], where.pos[r], where.lines[r] = floats(found.rotation.as_quat()), found.position, found.spin_line
        out[i] = found
    return out


def _close_pairs(
    geom: PartGeometry, rots: Rotation, ps: FloatArray, stack: AxesStack, max_clearance: float
) -> list[set[tuple[int, int, str]]]:
    """`compile.close_pairs` of the part at each of k poses (rots, positions ps (k, 3)), in one pass:
    its axes in the world as `Placed.world_axes` puts them, against the targets' (`stack`)."""
    return _close_pairs_at(geom, floats(rots.as_matrix()).reshape(-1, 3, 3), ps, stack, max_clearance)


def _close_pairs_at(
    geom: PartGeometry, mats: FloatArray, ps: FloatArray, stack: AxesStack, max_clearance: float
) -> list[set[tuple[int, int, str]]]:
    """`_close_pairs` with the poses' rotation matrices (k, 3, 3), C-ordered."""
    gp, gd, ids = stack
    out: list[set[tuple[int, int, str]]] = [set() for _ in range(len(ps))]
    if not geom.axes or not ids:
        return out
    mt = mats.transpose(0, 2, 1)
    fd = geom.axis_directions @ mt  # (k, a, 3)
    # the distance only of the parallel pairs (few): each is the same sums of products as over all pairs
    k, i, j = np.nonzero(np.abs(fd @ gd.T) > _COS_ANGLE)
    if not len(k):
        return out
    limit = max_clearance + 1e-6
    # every axis point at every pose in one product, which rounds otherwise than the product of each
    # pair's own (below, the distance the decision is defined by): it decides every pair farther than
    # _MARGIN from the limit, and only the others are measured pair by pair
    a = len(geom.axes)
    wp = (geom.axis_points @ mats.transpose(2, 0, 1).reshape(3, -1)).reshape(a, -1, 3)
    off = wp[i, k] + ps[k] - gp[j]  # (m, 3)
    g = gd[j]
    dist = np.linalg.norm(off - np.einsum("mj,mj->m", off, g)[:, None] * g, axis=1)
    close = dist < limit
    near = np.nonzero(np.abs(dist - limit) <= _MARGIN)[0]
    if len(near):
        kn, jn = k[near], j[near]
        off = (geom.axis_points[i[near], None] @ mt[kn])[:, 0] + ps[kn] - gp[jn]
        g = gd[jn]
        close[near] = np.linalg.norm(off - np.einsum("mj,mj->m", off, g)[:, None] * g, axis=1) < limit
    for kk, ii, jj in zip(*(x[close].tolist() for x in (k, i, j)), strict=True):
        out[kk].add((ii, *ids[jj]))
    return out


_MARGIN = 1e-9
"""m: far more than the two products' rounding can differ by (a few ulps of a point's coordinates: under
1e-12 m for points within a kilometre), far less than a clearance."""


_COS_ANGLE = float(np.cos(ANGLE_TOL))


def _member_hypothesis(
    m: Member,
    rotation: Rotation,
    p: FloatArray,
    fm: FloatArray,
    fp: FloatArray,
    onto: list[str],
    view: list[Placed],
    perms: list[dict[str, str]],
    turn: tuple[str, float] | None,
) -> Hypothesis:
    """A member whose mates are the table's, at its world pose (rotation, p): its mates in the world."""
    mates = mates_to_world(m.mates, fm, fp, onto, perms)
    coupled = {t.name for t in view if t.spin_axis is not None}
    free, line = free_dofs(mates, coupled)
    return Hypothesis(rotation, p, mates, free, line, turn, source=m.source)


def member_hypothesis(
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
    stack: AxesStack | None = None,
) -> Hypothesis:
    """A member evaluated at its pose (q, p) as the reference evaluates a candidate: its axis mates, from
    the table when the same feature pairs are near coaxial as when it was compiled (the usual case: the
    spin does not bring another feature onto another axis), else found and snapped again. `stack`: the
    view's axes (`compile.target_axes`)."""
    rotation = Rotation.from_quat(q)
    same = m.spin_free or {(i, k, perms[k].get(g, g)) for i, k, g in m.close} == close_pairs(
        Placed(inst, geom, rotation, p), view, options.max_clearance, stack
    )
    if same and not any(t.kind == "polygon" for t in m.mates):
        return _member_hypothesis(m, rotation, p, fm, fp, onto, view, perms, turn)
    return evaluate(geom, inst, Candidate(rotation, p, m.source, turn), view, options.max_clearance, planes=False)


def generation_order(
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


def member_turn(
    m: Member,
    q: FloatArray,
    fm: FloatArray,
    r_obs: Rotation,
    memo: dict[tuple[bytes, bytes], FloatArray] | None = None,
) -> float:
    """The member's turn about its line from the observation's (the order the reference generates its
    turns in); 0 for a turn taken from the observation. `memo`: the observation tilted onto each line, by
    (feature direction, line direction), for one observation and frame."""
    if m.from_obs or not m.origins:
        return 0.0
    o = m.origins[0]
    lu = floats(fm @ o.line[1])
    key = (o.direction.tobytes(), lu.tobytes())
    r1 = memo.get(key) if memo is not None else None
    if r1 is None:
        r1 = floats((rotation_between(r_obs.apply(o.direction), lu) * r_obs).as_quat())
        if memo is not None:
            memo[key] = r1
    return round(float(quat.twist(quat.mul(q, quat.conj(r1)), lu)), 7)


def _member_turns(
    table: PartTable,
    rows: list[tuple[int, int]],
    tied: list[tuple[int, int, int]],
    qs: FloatArray,
    fm_all: FloatArray,
    r_obs: Rotation,
) -> dict[tuple[int, int], float]:
    """`member_turn` of each tied member (row h of `rows`, member n, its row in `qs`), by (h, n): the
    lines of all of them in one stacked product, their twists in one call (the same bits, row by row)."""
    out: dict[tuple[int, int], float] = {}
    todo: list[tuple[int, int, int, Origin]] = []
    for h, n, g in tied:
        members = table.members[rows[h][1]]
        assert members is not None
        m = members[n]
        if m.from_obs or not m.origins:
            out[(h, n)] = 0.0
        else:
            todo.append((h, n, g, m.origins[0]))
    if not todo:
        return out
    lines = floats(np.array([o.line[1] for *_, o in todo]))
    lu = np.matmul(fm_all[[h for h, *_ in todo]], lines[..., None])[..., 0]
    memo: dict[tuple[bytes, bytes], FloatArray] = {}
    r1 = np.empty((len(todo), 4))
    for t, (*_, o) in enumerate(todo):
        key = (o.direction.tobytes(), lu[t].tobytes())
        found = memo.get(key)
        if found is None:
            found = memo[key] = floats((rotation_between(r_obs.apply(o.direction), lu[t]) * r_obs).as_quat())
        r1[t] = found
    tw = quat.twist(quat.mul(qs[[g for _, _, g, _ in todo]], quat.conj(r1)), lu).tolist()
    for (h, n, _, _), x in zip(todo, tw, strict=True):
        out[(h, n)] = round(x, 7)
    return out


def gate_distance(where: Placements, geom: PartGeometry, p_obs: FloatArray) -> FloatArray:
    """How far each placed hypothesis is from the observed position: the nearest of its symmetric twins'
    origins (the reference generates every twin and gates each; a placement is in if one of them is)."""
    qh = where.quat[:, None]
    c = geom.sym_center
    rc = quat.rotate(qh, c)
    if geom.sym_identity:  # q * identity == q exactly: one rotation of the centre serves both terms
        pos = where.pos[:, None] + rc - rc
    else:
        pos = where.pos[:, None] + rc - quat.rotate(quat.mul(qh, geom.sym_quats.reshape(1, -1, 4)), c)
    return floats(np.linalg.norm(p_obs - pos, axis=2).min(1)) if len(pos) else np.zeros(0)


def table_mates(
    table: PartTable, i: int, where: Placements, onto: list[str], perms: list[dict[str, str]]
) -> list[Mate]:
    """Hypothesis i's mates in the world (plane contacts first, as the reference lists them)."""
    _, fm, fp = where.frames[where.row[i]]
    return mates_to_world([*table.plane_mates(i), *table.axis[i]], fm, fp, onto, perms)


def table_hypothesis(
    table: PartTable, i: int, where: Placements, onto: list[str], perms: list[dict[str, str]], mates: bool = True
) -> Hypothesis:
    """Hypothesis i in the world (its mates now, or when needed)."""
    r = where.row[i]
    h = Hypothesis(
        Rotation.from_quat(where.quat[r]),
        where.pos[r].copy(),
        table_mates(table, i, where, onto, perms) if mates else [],
        table.free[i],
        where.lines[r],
        where.turns[r],
        index=i,
        source=table.source[i],
    )
    return h


def table_twins(table: PartTable, i: int, where: Placements) -> list[tuple[FloatArray, FloatArray]]:
    """The world poses of the candidates merged into hypothesis i (for the pose it reports)."""
    fq, fm, fp = where.frames[where.row[i]]
    twins = table.twins[i]
    if len(twins) < 2:
        return [(quat.mul(fq, q), floats(fm @ p + fp)) for q, p in twins]
    # all at once: the same products, row by row (quat.mul's rows; matmul's stack, as `fm @ p` each)
    qs = quat.mul(fq, floats(np.array([q for q, _ in twins])))
    ps = np.matmul(fm, floats(np.array([p for _, p in twins]))[..., None])[..., 0] + fp
    return list(zip(qs, ps, strict=True))
