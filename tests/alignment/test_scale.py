"""Generated assemblies (`scale.py`): every part placed right, the same as the reference path, and the
work per instance that does not grow with the assembly (the times are in benchmarks/scale.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cadloc.alignment import correction, reference
from cadloc.alignment.experiment import draw_observations
from cadloc.alignment.plan import compile_plan, correct_planned

from .scale import PITCH, _grid, relative_errors, scale_assembly, scale_features, scale_layout, stations_for
from .test_equivalence import assert_equivalent

pytest.importorskip("OCP")  # the generated parts are built and read by the kernel


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scale")
    return {n: scale_features(n, tmp) for n in (19, 37, 163)}


def _work(n: int, feats, draws: int = 2) -> correction.Work:
    instances, _ = scale_layout(n)
    plan = compile_plan(scale_assembly(n), feats)
    observations = draw_observations(instances, "base", "mild", 9, draws + 2)
    for obs in observations[:2]:  # the tables of the configurations these draws meet
        correct_planned(plan, obs)
    start = dataclasses.replace(correction.WORK)
    for obs in observations[2:]:
        correct_planned(plan, obs)
    end = correction.WORK
    return correction.Work(*(getattr(end, f.name) - getattr(start, f.name) for f in dataclasses.fields(end)))


def test_a_generated_assembly_is_corrected_right_and_as_the_reference(built):
    n = 19  # the base and two stations, chains three levels deep
    instances, _ = scale_layout(n)
    asm = scale_assembly(n)
    assert len(asm.parts) == n and len(asm.sequence) == n - 1
    obs = draw_observations(instances, "base", "table1", 2, 2)
    plan = compile_plan(asm, built[n])
    for o in obs:
        c = correct_planned(plan, o)
        errors = relative_errors(asm, instances, c)
        assert all(p < 1e-6 and a < 1e-6 for p, a in errors.values()), errors
        assert_equivalent(c, reference.correct(asm, built[n], o))


def _reach(n: int) -> float:
    """The mean number of stations within a station's reach (itself and its neighbours, diagonals
    included: a part off its station by the noise can touch only those) in an n-instance assembly."""
    _, centres = _grid(stations_for(n))
    return float(np.mean([sum(math.dist(a, b) <= math.sqrt(2) * PITCH + 1e-6 for b in centres) for a in centres]))


def test_the_work_per_instance_does_not_grow_with_the_assembly(built):
    """Each part is tested only against the parts its box can reach and scores only the hypotheses near
    its observation: from 37 to 163 instances (4 and 18 whole stations), the hypotheses and checks per
    instance stay (within 30%) the same, and the parts tested for collision per instance grow at most
    as the stations within reach do (4 in a 2 x 2 grid, 6.3 on average in the larger one, 9 at most,
    whatever the size), not as the assembly (4.4 times the instances)."""
    small, large = _work(37, built[37], draws=4), _work(163, built[163], draws=4)
    for field, allowance in (
        ("hypotheses", 1.3),
        ("checks", 1.3),
        ("collision_pairs", 1.3 * _reach(163) / _reach(37)),
    ):
        per_small = getattr(small, field) / small.parts
        per_large = getattr(large, field) / large.parts
        assert per_large <= allowance * per_small, (field, per_small, per_large)


def test_the_placed_bounds_are_listed_as_floats_only_for_few_parts(built, monkeypatch):
    """The plain-float copy of the placed parts' bounds serves the loops over up to FEW_ROWS parts; a larger
    scene is read as arrays, so that no move costs a copy of every placed part (work per part that would
    grow with the assembly)."""
    from cadloc.alignment.feasibility import FEW_ROWS
    from cadloc.alignment.scene import Run

    n = 37
    assert n - 1 > FEW_ROWS
    instances, _ = scale_layout(n)
    plan = compile_plan(scale_assembly(n), built[n])
    listed = Run.bound_lists
    seen: list[tuple[int, bool]] = []

    def recorded(self):
        got = listed(self)
        seen.append((len(self.names), got is None))
        if got is not None:
            assert got == tuple(a.tolist() for a in self.bounds())
        return got

    monkeypatch.setattr(Run, "bound_lists", recorded)
    correct_planned(plan, draw_observations(instances, "base", "table1", 5, 1)[0])
    assert any(k <= FEW_ROWS for k, _ in seen) and any(k > FEW_ROWS for k, _ in seen)
    assert all(none == (k > FEW_ROWS) for k, none in seen)
