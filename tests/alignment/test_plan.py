"""The compiled plan: a content key, bytes and pickle that carry it to another process, corrections
that do not depend on how the plan travelled, and the list form for many observations."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from cadloc.alignment.correction import PlanCache, correct, correct_many
from cadloc.alignment.errors import InvalidAssembly, UnknownPart
from cadloc.alignment.experiment import cranfield_assembly_doc, draw_observations
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import (
    CODE_VERSION,
    AssemblyPlan,
    StalePlan,
    compile_plan,
    correct_planned,
    correct_planned_many,
)
from cadloc.cad.cranfield import cranfield_layout


@pytest.fixture(scope="module")
def cranfield(cranfield_features):
    instances, sequence = cranfield_layout()
    asm = cranfield_assembly_doc(instances, sequence)
    return asm, cranfield_features, draw_observations(instances, asm.base, "table1", 21, 3)


def _same(a, b) -> None:
    assert a.to_dict() == b.to_dict()


def test_the_key_names_the_content(cranfield):
    asm, feats, _ = cranfield
    plan = compile_plan(asm, feats, CorrectionOptions())
    assert plan.key == compile_plan(asm, feats, CorrectionOptions()).key
    moved = dataclasses.replace(asm, name="other")
    assert compile_plan(moved, feats).key != plan.key
    assert compile_plan(asm, feats, CorrectionOptions(min_confidence=0.8)).key != plan.key
    mesh = feats["pendulum"].mesh
    assert mesh is not None
    other = dict(feats)
    v = np.array(mesh.vertices)
    v[0, 0] += 1e-6  # one vertex a micrometre off
    other["pendulum"] = dataclasses.replace(feats["pendulum"], mesh=dataclasses.replace(mesh, vertices=v))
    assert compile_plan(asm, other).key != plan.key


def test_bytes_and_pickle_carry_the_plan(cranfield):
    asm, feats, draws = cranfield
    plan = compile_plan(asm, feats)
    first = correct_planned(plan, draws[0])  # the plan learns this configuration's tables
    data = plan.to_bytes()
    assert len(data) < 2_000_000  # small enough to ship to a worker with every job
    back = AssemblyPlan.from_bytes(data)
    assert back.key == plan.key and len(back.tables) == len(plan.tables)
    _same(correct_planned(back, draws[0]), first)
    again = pickle.loads(pickle.dumps(plan))
    for obs in draws:
        _same(correct_planned(again, obs), correct_planned(plan, obs))
    with pytest.raises(StalePlan, match="made by other code"):  # never unpickled
        AssemblyPlan.from_bytes(b"0" * len(CODE_VERSION) + data[len(CODE_VERSION) :])
    with pytest.raises(InvalidAssembly, match="not a compiled plan"):
        AssemblyPlan.from_bytes(CODE_VERSION.encode() + b"garbage")


def test_the_list_form_and_the_one_call_form_agree(cranfield):
    asm, feats, draws = cranfield
    plan = compile_plan(asm, feats)
    many = correct_planned_many(plan, draws)
    assert len(many) == len(draws)
    cache = PlanCache()
    for obs, c in zip(draws, many, strict=True):
        _same(correct(asm, feats, obs, cache=cache), c)
    for a, b in zip(correct_many(asm, feats, draws, cache=cache), many, strict=True):
        _same(a, b)
    assert cache.plan(asm, feats, CorrectionOptions()) is cache.plan(asm, feats, CorrectionOptions())


def test_an_assembly_with_designed_poses_compiles_its_tables(parts):
    from cadloc.alignment.model import Assembly

    from .builders import pose

    asm = Assembly(
        "designed",
        {"plate": parts["plate2"].id, "pin": parts["pin"].id},
        "plate",
        (("pin", ("plate",)),),
        designed={"pin": pose(-30, 0, 0)},
    )
    feats = {parts["plate2"].id: parts["plate2"], parts["pin"].id: parts["pin"]}
    plan = compile_plan(asm, feats)
    assert plan.tables  # compiled by correcting the designed poses
    with pytest.raises(UnknownPart, match="whose features are not available"):
        compile_plan(asm, {parts["pin"].id: parts["pin"]})


def test_sample_clusters_keep_every_sample_that_can_reach_the_other_part(cranfield):
    """The clustered near-sample search returns exactly the samples the brute-force test keeps (inside
    the other part's box and sphere), over poses from far apart to overlapping."""
    from scipy.spatial.transform import Rotation

    from cadloc.alignment.feasibility import Collisions, CollisionShape
    from cadloc.alignment.mates import Placed
    from cadloc.alignment.parts import PartGeometry

    _, feats, _ = cranfield
    gx, gy = PartGeometry(feats["face_plate"]), PartGeometry(feats["round_peg"])
    sx, sy = CollisionShape(gx), CollisionShape(gy)
    assert len(sx.clusters.start) > 2 and sx.clusters.start[-1] == len(sx.samples)
    rng = np.random.default_rng(5)
    kept = 0
    for _ in range(200):
        x = Placed("x", gx, Rotation.random(random_state=rng), rng.normal(0, 0.06, 3))
        y = Placed("y", gy, Rotation.random(random_state=rng), rng.normal(0, 0.06, 3))
        got = Collisions._near(x, sx, y, sy)
        pts = sx.samples @ (y.matrix.T @ x.matrix).T + y.matrix.T @ (x.position - y.position)
        pts = pts[(np.abs(pts - sy.center) <= sy.half + 1e-9).all(1)]
        want = pts[((pts - sy.com) ** 2).sum(1) <= sy.radius**2]
        assert len(got) == len(want)
        assert np.allclose(np.sort(got, axis=0), np.sort(want, axis=0), atol=1e-12)
        kept += len(got)
    assert kept > 0  # some poses do overlap
