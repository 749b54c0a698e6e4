"""The seed paper's experiment on the Cranfield assembly, small: the full-size figures come from
`cadloc experiment cranfield --runs 1000` (see the issue notes)."""

from __future__ import annotations

import numpy as np

from cadloc.alignment.correction import correct
from cadloc.alignment.experiment import ExperimentConfig, draw_observations, run_experiment
from cadloc.alignment.seed import assembly_from_parts
from cadloc.cad.cranfield import cranfield_layout
from cadloc.cad.features import ExtractOptions
from cadloc.cad.sandbox import extract_file


def _run(features, **kw):
    instances, sequence = cranfield_layout()
    return run_experiment(features, instances, sequence, ExperimentConfig(**kw))


def test_ours_places_every_part_exactly_and_beats_nearest_on_the_same_draws(cranfield_features):
    ours = _run(cranfield_features, runs=8, seed=11)
    nearest = _run(cranfield_features, runs=8, seed=11, method="nearest")
    o = ours["overall"]
    assert o["placements"] == 8 * 9
    assert o["correct_rate"] == 1.0 and o["confident_wrong_rate"] == 0.0
    assert o["max_error_right"]["position"] < 1e-6 and o["max_error_right"]["angle"] < 1e-6
    assert nearest["overall"]["correct_rate"] < 0.9
    # the same draws: the before errors are identical
    for name, part in ours["parts"].items():
        assert part["before"] == nearest["parts"][name]["before"]
        assert part["after"]["position"]["max"] < 1e-6
    # every run judged; the pendulum's swing and the shaft's spin stay free
    assert ours["parts"]["pendulum"]["correct_rate"] == 1.0


def test_contract_document_and_other_noise_levels(cranfield_features):
    res = _run(cranfield_features, runs=2, seed=5, noise="stress", told="zero-mean")
    assert res["runs"] == 2 and res["seed"] == 5 and res["method"] == "ours"
    assert res["noise"]["name"] == "stress" and res["noise"]["told"]["name"] == "stress-zero-mean"
    part = res["parts"]["separator"]
    assert set(part) >= {"correct_rate", "confident_wrong_rate", "before", "after"}
    assert set(part["before"]["position"]) == {"median", "p95", "max"}
    lo, hi = res["overall"]["correct_rate_95"]
    assert 0.0 <= lo <= res["overall"]["correct_rate"] <= hi <= 1.0


def test_draws_are_reproducible_and_follow_the_noise_definition():
    instances, _ = cranfield_layout()
    a = draw_observations(instances, "plate_bottom", "table1", 4, 3)
    b = draw_observations(instances, "plate_bottom", "table1", 4, 3)
    for x, y in zip(a, b, strict=True):
        for name in x:
            assert np.allclose(x[name].pose.position, y[name].pose.position)
    truth = {n: p for n, _, p in instances}
    assert np.allclose(a[0]["plate_bottom"].pose.position, truth["plate_bottom"].position)
    assert not np.allclose(a[0]["shaft"].pose.position, truth["shaft"].position)


def test_an_assembly_step_seeds_the_assembly(cranfield_step):
    parts = extract_file(cranfield_step["assembly"], ExtractOptions(mesh=True))
    asm = assembly_from_parts(parts)
    _, sequence = cranfield_layout()
    assert asm.base == "plate_bottom"
    seeded = dict(asm.sequence)
    for part, onto in sequence:  # every designed target is found (the top plate also touches more)
        assert set(onto) <= set(seeded[part]), (part, onto, seeded[part])
    assert set(seeded["pendulum"]) == {"plate_bottom", "shaft"}
    # the designed relative poses are tested first: observations near the design correct onto it
    instances = [(p.name, p.id, p.placement) for p in parts]
    obs = draw_observations(instances, "plate_bottom", "mild", 2, 1)[0]
    c = correct(asm, {p.id: p for p in parts}, obs)
    for p in parts:
        pc = c.parts[p.name]
        assert pc.status in ("corrected", "low_confidence")
        d = np.linalg.norm(pc.pose.position - p.placement.position)
        # exact up to the free spins (which move off-axis origins): the relative pose is the design
        assert d < 1e-6 or pc.free, (p.name, d)
