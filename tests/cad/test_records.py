"""The batched evaluation behind `brep_records`: many B-spline pcurves at once give the same bits as one
curve at a time (cad.bspline.CurveTable, cad.brep._crossings)."""

import numpy as np
import pytest

from cadloc.cad.brep import _crossings
from cadloc.cad.bspline import CurveTable, curve


def _random_curve(rng: np.random.Generator, degree: int, n_inner: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    inner = np.sort(rng.random(n_inner)) * 3.0 - 1.0
    knots = np.concatenate([[-1.0] * (degree + 1), inner, [2.0] * (degree + 1)])
    n = len(knots) - degree - 1
    return knots, rng.random((n, 2)), rng.random(n) + 0.5


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
@pytest.mark.parametrize("rational", [False, True])
def test_a_table_of_curves_matches_each_curve_to_the_bit(degree, rational):
    rng = np.random.default_rng(10 * degree + rational)
    curves = [_random_curve(rng, degree, n) for n in (0, 3, 7, 12)]  # knot vectors of different lengths
    curves.append((np.array([-1.0] * (degree + 1) + [0.5, 0.5] + [2.0] * (degree + 1)), *curves[0][1:]))
    curves[-1] = (curves[-1][0], rng.random((degree + 3, 2)), rng.random(degree + 3) + 0.5)  # a double knot
    table = CurveTable(
        [k for k, _, _ in curves], degree, [p for _, p, _ in curves], [w for _, _, w in curves] if rational else None
    )
    rows = rng.integers(0, len(curves), 400)
    t = np.concatenate([rng.random(396) * 3.0 - 1.0, [-1.0, 2.0, 0.5, 0.5]])
    pts, der = table(rows, t)
    for i, (knots, poles, weights) in enumerate(curves):
        sel = rows == i
        ref_pts, ref_der = curve(knots, degree, poles, t[sel], weights if rational else None)
        assert np.array_equal(pts[sel], ref_pts) and np.array_equal(der[sel], ref_der)


def test_crossings_of_many_curves_at_once_are_those_of_each_alone():
    rng = np.random.default_rng(3)
    curves = [_random_curve(rng, 3, n) for n in (2, 5, 9)]
    table = CurveTable([k for k, _, _ in curves], 3, [p for _, p, _ in curves], None)
    bounds = [np.array([-1.0, 0.0, 2.0]), np.array([-1.0, 2.0]), np.array([-0.5, 0.5, 1.5])]
    breaks = [(np.array([0.3, 0.5]), np.array([0.4])), (np.zeros(0), np.array([0.6])), (np.array([0.45]), np.zeros(0))]
    together = _crossings(lambda rows, t: table(rows, t)[0], bounds, breaks)
    assert sum(len(x) for x in together) > 3  # the curves do cross the breaks
    for i in range(3):
        alone = _crossings(lambda _rows, t, i=i: table(np.full(len(t), i), t)[0], [bounds[i]], [breaks[i]])[0]
        assert np.array_equal(together[i], alone)
        pts = table(np.full(len(alone), i), alone)[0]
        # every crossing lies on one of the curve's breaks
        gaps = [np.abs(pts[:, k, None] - breaks[i][k][None, :]).min(axis=1) for k in (0, 1) if len(breaks[i][k])]
        assert np.min(gaps, axis=0).max() < 1e-12
