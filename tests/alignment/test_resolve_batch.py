"""Snapping again all of a part's free-spin hypotheses in one pass (`placement.resolve_all`) gives, bit
for bit, what snapping each alone gives (`placement.resolve`): the same hypotheses, poses, mates and
twins, and the same rows of the placements. Checked on every part of Cranfield corrections (the top
plate hangs on its pegs in several ways, with ties broken by the members' turns), at two noise levels,
and once more with the frames in another memory layout (the one-at-a-time path)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from cadloc.alignment import correction, placement
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.hypotheses import Hypothesis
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
            [_bits(vars(m)) for m in x.mates],
            x.free,
            _bits(x.spin_line),
            x.turn,
            x.source,
            x.index,
            _bits(x.twins),
        )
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
