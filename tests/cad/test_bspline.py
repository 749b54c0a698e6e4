"""The numpy B-spline basis (cad.bspline) against scipy's BSpline, rational curves by their homogeneous form."""

import numpy as np
import pytest
from scipy.interpolate import BSpline

from cadloc.cad.bspline import basis, curve


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_curves_and_derivatives_match_scipy(degree):
    rng = np.random.default_rng(degree)
    inner = np.sort(rng.random(6))
    knots = np.concatenate(
        [[0.0] * (degree + 1), np.sort(np.append(inner, inner[2])), [1.0] * (degree + 1)]
    )  # a double knot
    n = len(knots) - degree - 1
    poles, weights = rng.random((n, 2)), rng.random(n) + 0.5
    t = np.concatenate([rng.random(200), [0.0, 1.0], inner])
    pts, der = curve(knots, degree, poles, t)
    ref = BSpline(knots, poles, degree)
    assert np.abs(pts - ref(t)).max() < 1e-13 and np.abs(der - ref(t, nu=1)).max() < 1e-11
    h = BSpline(knots, np.column_stack([poles * weights[:, None], weights]), degree)
    hv, dh = h(t), h(t, nu=1)
    rational = hv[:, :2] / hv[:, 2:]
    pts, der = curve(knots, degree, poles, t, weights)
    assert np.abs(pts - rational).max() < 1e-13
    assert np.abs(der - (dh[:, :2] - rational * dh[:, 2:]) / hv[:, 2:]).max() < 1e-10


def test_basis_is_a_partition_of_unity_with_zero_derivative_sum():
    knots = np.array([0, 0, 0, 0, 0.3, 0.5, 0.5, 0.8, 1, 1, 1, 1.0])
    t = np.linspace(0, 1, 101)
    first, values, deriv = basis(knots, 3, t)
    assert values.sum(axis=1) == pytest.approx(np.ones_like(t))
    assert np.abs(deriv.sum(axis=1)).max() < 1e-10
    assert first.min() == 0 and first.max() == len(knots) - 4 - 4
