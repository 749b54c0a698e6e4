"""Snapping again all of a part's free-spin hypotheses in one pass (`placement.resolve_all`) gives, bit
for bit, what snapping each alone gives (`placement.resolve`): the same hypotheses, poses, mates and
twins, and the same rows of the placements. Checked on every part of Cranfield corrections (the top
plate hangs on its pegs in several ways, with ties broken by the members' turns), at two noise levels,
and once more with the frames in another memory layout (the one-at-a-time path)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import correction, placement, quat
from cadloc.alignment.compile import ANCHOR_FRAME
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.hypotheses import Hypothesis, turned
from cadloc.alignment.mates import Mate
from cadloc.alignment.noise import noise_model
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import compile_plan, correct_planned
from cadloc.cad.cranfield import cranfield_layout


def _bits(x: object) -> object:
    """Everything of a result that can differ, as comparable plain values (arrays by their bytes)."""
    if isinstance(x, np.ndarray):
        return ("array", x.shape, x.tobytes())
    if isinstance(x, Hypothesis):
        return (
            _bits(x.rotation.as_quat()),
            _bits(x.position),
            _bits(x.mates),
            x.free,
            _bits(x.spin_line),
            x.turn,
            x.source,
            x.index,
            _bits(x.twins),
        )
    if isinstance(x, Mate):
        return ("mate", _bits(vars(x)))
    if isinstance(x, dict):
        return {k: _bits(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_bits(v) for v in x]
    return x


def _one_by_one(args: tuple[object, ...]) -> dict[int, Hypothesis]:
    run, table, where, geom, inst, onto, perms, r_obs, p_obs, gate, config_key = args
    out: dict[int, Hypothesis] = {}
    tilts: dict[tuple[bytes, bytes], np.ndarray] = {}
    for r, i in enumerate(where.index.tolist()):
        if table.members[i] is not None:
            found = placement.resolve(
                run, table, i, r, where, geom, inst, onto, perms, r_obs, p_obs, gate, config_key, tilts
            )
            if found is not None:
                out[i] = found
    return out


def _rows(where: placement.Placements) -> object:
    return _bits([where.quat, where.pos, where.lines])


@pytest.mark.parametrize("noise", ["table1", "mild"])
def test_all_at_once_is_each_alone(cranfield_features, monkeypatch, noise):
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, cranfield_features, CorrectionOptions(noise=noise_model(noise)))
    batched = placement.resolve_all
    seen = {"rows": 0, "found": 0, "tied": 0}
    ties = placement._member_turns

    def counted(*a, **k):
        out = ties(*a, **k)
        seen["tied"] += len(out)
        return out

    def check(run, table, where, *rest):
        args = (run, table, where, *rest)
        alone = copy.copy(where)
        alone.quat, alone.pos, alone.lines = where.quat.copy(), where.pos.copy(), list(where.lines)
        expected = _one_by_one((run, table, alone, *rest))
        skewed = copy.copy(where)  # frames in Fortran order: resolve_all takes them one at a time
        skewed.quat, skewed.pos, skewed.lines = where.quat.copy(), where.pos.copy(), list(where.lines)
        skewed.frames = [(q, np.asfortranarray(m), p) for q, m, p in where.frames]
        assert _bits(batched(run, table, skewed, *rest)) == _bits(_one_by_one((run, table, skewed, *rest)))
        got = batched(*args)
        assert _bits(got) == _bits(expected)
        assert _rows(where) == _rows(alone)
        seen["rows"] += sum(table.members[i] is not None for i in where.index.tolist())
        seen["found"] += len(got)
        return got

    monkeypatch.setattr(correction, "resolve_all", check)
    monkeypatch.setattr(placement, "_member_turns", counted)
    for obs in draw_observations(instances, asm.base, noise, 5, 6):
        correct_planned(plan, obs)
    assert seen["found"] > 20  # the case is exercised: many hypotheses snapped again,
    assert seen["tied"] > 0  # with ties broken by the members' turns


def test_mates_and_twins_at_once_are_each_alone(cranfield_features, monkeypatch):
    """Every hypothesis's world mates (`compile.mates_to_world`) and twins (`placement.table_twins`) met
    in Cranfield corrections, as one mate or twin at a time gives them; also in a frame turned at random
    and with its matrix in Fortran order."""
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, cranfield_features, CorrectionOptions(noise=noise_model("table1")))
    to_world, twins_of = placement.mates_to_world, placement.table_twins
    rng = np.random.default_rng(4)
    seen = {"mates": 0, "twins": 0}

    def mates(mates, fm, fp, onto, perms):
        other = np.asfortranarray(Rotation.random(random_state=rng.integers(1 << 30)).as_matrix())
        for m, p in ((fm, fp), (other, fp + 0.01), (np.ascontiguousarray(other), fp)):
            assert _bits(to_world(mates, m, p, onto, perms)) == _bits([t.to_world(m, p, onto, perms) for t in mates])
        seen["mates"] += len(mates)
        return to_world(mates, fm, fp, onto, perms)

    def twins(table, i, where):
        fq, fm, fp = where.frames[where.row[i]]
        plain = [(quat.mul(fq, q), fm @ p + fp) for q, p in table.twins[i]]
        got = twins_of(table, i, where)
        assert _bits(got) == _bits(plain)
        seen["twins"] += len(got)
        return got

    monkeypatch.setattr(placement, "mates_to_world", mates)
    monkeypatch.setattr(correction, "table_twins", twins)
    for obs in draw_observations(instances, asm.base, "table1", 8, 4):
        correct_planned(plan, obs)
    assert seen["mates"] > 100 and seen["twins"] > 10


def _place_plainly(table, index, config, targets, onto, r_obs, p_obs):
    """`placement.place` as it was, one turned target and one free line at a time (the reference)."""
    out = placement.Placements(index)
    n = len(index)
    aq, am = config.rotation.as_quat(), config.rotation.as_matrix()
    frames = [(aq, am, config.position)] * n
    fq = np.broadcast_to(aq, (n, 4)).copy()
    fm = np.broadcast_to(am, (n, 3, 3)).copy()
    fp = np.broadcast_to(config.position, (n, 3)).copy()
    frame = table.frame[index]
    for r in np.nonzero(frame != ANCHOR_FRAME)[0].tolist():
        i, k = int(index[r]), int(frame[r])
        t, spec = targets[k], table.turn[i]
        if spec is not None and t.spin_axis is not None:
            q, u = t.spin_axis
            gp = t.to_world(spec.target_point)
            xf = r_obs.apply(spec.part_point) + p_obs
            a, b = gp - q - ((gp - q) @ u) * u, xf - q - ((xf - q) @ u) * u
            if np.linalg.norm(a) > 1e-6 and np.linalg.norm(b) > 1e-6:
                ang = float(np.arctan2(u @ quat.cross(a, b), a @ b))
                t = turned(t, ang)
                out.turns[r] = (onto[k], ang)
        frames[r] = (t.quat, t.matrix, t.position)
        fq[r], fm[r], fp[r] = t.quat, t.matrix, t.position
    out.frames = frames
    out.quat = quat.mul(fq, table.quat[index])
    out.pos = np.einsum("nij,nj->ni", fm, table.pos[index]) + fp
    has = table.has_line[index]
    if has.any():
        rows = np.nonzero(has)[0]
        lp = np.matmul(fm[rows], table.line_points[index[rows], :, None])[..., 0] + fp[rows]
        ld = np.matmul(fm[rows], table.line_directions[index[rows], :, None])[..., 0]
        for j, r in enumerate(rows.tolist()):
            out.lines[r] = (lp[j], ld[j])
    free = np.nonzero(table.from_obs[index])[0]
    if len(free):
        lines = [out.lines[r] for r in free]
        u = np.array([ln[1] for ln in lines if ln is not None])
        q = np.array([ln[0] for ln in lines if ln is not None])
        qe = quat.mul(r_obs.as_quat(), quat.conj(out.quat[free]))
        s = quat.about(u, quat.twist(qe, u))
        out.quat[free] = quat.mul(s, out.quat[free])
        out.pos[free] = q + quat.rotate(s, out.pos[free] - q)
    return out


def test_placed_as_plainly(cranfield_features, monkeypatch):
    """`placement.place` (targets turned once for the hypotheses that share a turn, free lines taken from
    the lines placed) places every part of Cranfield corrections as the plain form does, bit for bit."""
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    plan = compile_plan(asm, cranfield_features, CorrectionOptions(noise=noise_model("table1")))
    place = placement.place
    seen = {"shared": 0, "free": 0}

    def check(table, index, *rest):
        got, want = place(table, index, *rest), _place_plainly(table, index, *rest)
        for a, b in ((got, want), (want, got)):
            assert _bits([a.index, a.quat, a.pos, a.lines, a.turns, a.frames]) == _bits(
                [b.index, b.quat, b.pos, b.lines, b.turns, b.frames]
            )
        turns = [t for t in got.turns if t is not None]
        seen["shared"] += len(turns) - len(set(turns))
        seen["free"] += int(table.from_obs[index].sum())
        return got

    monkeypatch.setattr(correction, "place", check)
    for obs in draw_observations(instances, asm.base, "table1", 9, 4):
        correct_planned(plan, obs)
    assert seen["shared"] > 0 and seen["free"] > 0
