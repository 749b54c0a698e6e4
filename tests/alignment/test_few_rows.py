"""The broad-phase bounds over few parts (plain floats) and over many (arrays) find the same parts: the
near rows are exactly the parts whose boxes and spheres meet, and the sweep's intervals agree, either
way, on scenes of both sizes."""

from __future__ import annotations

import numpy as np
import pytest

from cadloc.alignment import feasibility
from cadloc.alignment.feasibility import FEW_ROWS, near_rows, sweep_spans, world_box
from cadloc.alignment.mates import Placed

from .test_paths import _arrays, _meet, _random_scene

LOOPS, ARRAYS = 10**6, -1  # FEW_ROWS for each path whatever the scene's size


def _scene(cranfield_features, rng, n):
    """A random scene of n parts, a part among them at a random position, the scene's bound arrays and
    the part's box and sphere."""
    geoms, shapes, placed = _random_scene(cranfield_features, rng, n)
    g = geoms[rng.choice(list(geoms))]
    part = Placed("part", g, placed[0].rotation, rng.normal(0, 0.08, 3))
    return g, shapes, placed, part, _arrays(placed, shapes), (world_box(part, shapes[g.id]), (part.world_com, g.radius))


@pytest.mark.parametrize("n", [9, FEW_ROWS + 20])
def test_the_near_rows_are_the_same_over_plain_floats_and_arrays(cranfield_features, monkeypatch, n):
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(15):
        g, shapes, placed, part, (boxes, spheres), (box, sphere) = _scene(cranfield_features, rng, n)
        want = [r for r, o in enumerate(placed) if _meet(part, shapes[g.id], o, shapes[o.geom.id])]
        for few in (LOOPS, ARRAYS):
            monkeypatch.setattr(feasibility, "FEW_ROWS", few)
            rows = near_rows(box, sphere, boxes, spheres)
            assert rows.dtype == np.int64 and rows.tolist() == want, few
        found += len(want)
    assert found > 0


@pytest.mark.parametrize("n", [9, FEW_ROWS + 20])
def test_the_sweep_spans_are_the_same_over_plain_floats_and_arrays(cranfield_features, monkeypatch, n):
    rng = np.random.default_rng(12)
    met = 0
    for _ in range(15):
        g, shapes, placed, part, (boxes, spheres), (box, sphere) = _scene(cranfield_features, rng, n)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        spans = []
        for few in (LOOPS, ARRAYS):
            monkeypatch.setattr(feasibility, "FEW_ROWS", few)
            spans.append(sweep_spans(box, sphere, u, boxes, spheres))
        loops, arrays = spans
        assert [r for r, _, _ in loops] == [r for r, _, _ in arrays]
        for (_, lo, hi), (_, alo, ahi) in zip(loops, arrays, strict=True):
            assert lo == pytest.approx(alo, abs=1e-12) and hi == pytest.approx(ahi, abs=1e-12)
        for t in np.linspace(-0.3, 0.3, 61):  # and they hold every pose where the boxes and spheres meet
            moved = Placed("part", g, part.rotation, part.position + t * u)
            by_row = {r: (lo, hi) for r, lo, hi in loops}
            for r, o in enumerate(placed):
                if _meet(moved, shapes[g.id], o, shapes[o.geom.id]):
                    met += 1
                    assert r in by_row and by_row[r][0] <= t <= by_row[r][1], (r, t)
    assert met > 0
