"""The vision noise model: the sampler draws what shared/cranfield.md says, the density ranks errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment.errors import InvalidNoise
from cadloc.alignment.experiment import wilson
from cadloc.alignment.noise import GaussianNoise, noise_model


def test_table1_sampler_matches_its_definition():
    m = noise_model("table1")
    rad, dp = m.sample_angles(np.random.default_rng(0), 20000)
    assert np.allclose(dp.mean(0), -0.01, atol=3e-4) and np.allclose(dp.std(0), 0.01, atol=3e-4)
    angles = np.degrees(rad)
    # every axis gets each of the three pairs a third of the time: the mean of each angle is 20 deg
    assert np.allclose(angles.mean(0), 20.0, atol=1.0)
    # and the three angles of one draw are one of each pair: their sum has mean 60 deg
    assert abs(angles.sum(1).mean() - 60.0) < 1.5
    # and the rotations are those angles applied in the world frame
    e, _ = m.sample(np.random.default_rng(7), 5)
    few, _ = m.sample_angles(np.random.default_rng(7), 5)
    assert np.allclose(e.as_matrix(), Rotation.from_euler("xyz", few).as_matrix())


def test_stress_doubles_the_orientation_errors_only():
    t, s = noise_model("table1"), noise_model("stress")
    assert np.allclose(s.angle_pairs, 2 * t.angle_pairs)
    assert np.allclose(s.position_mean, t.position_mean) and np.allclose(s.position_std, t.position_std)


def test_zero_mean_model_has_the_same_spread():
    z = noise_model("table1-zero-mean")
    assert np.allclose(z.position_mean, 0) and np.allclose(z.position_std, np.hypot(0.01, 0.01))
    assert np.allclose(z.angle_pairs[:, 0], 0)
    assert np.allclose(z.angle_pairs[:, 1], np.radians([30, 20, 10]) * np.sqrt(2))


def test_density_prefers_the_biased_error_it_was_told_about():
    m = noise_model("table1")
    r_obs = Rotation.from_euler("xyz", [30, 20, 10], degrees=True)
    truths = Rotation.concatenate([Rotation.identity(), r_obs])  # errors: typical, and none
    ld = m.log_density(r_obs, np.full(3, -0.01), truths, np.zeros((2, 3)))
    assert ld[0] > ld[1]
    # the zero-mean model ranks them the other way
    ld0 = m.zero_mean().log_density(r_obs, np.full(3, -0.01), truths, np.zeros((2, 3)))
    assert ld0[1] > ld0[0]


def test_density_is_a_density_on_rotations():
    """Monte Carlo: the mean of p(E) / q(E) over E drawn from q (uniform on SO(3)) is the integral of p."""
    m = noise_model("table1")
    rng = np.random.default_rng(1)
    e = Rotation.random(60000, random_state=2)
    lp = m.log_density(Rotation.identity(), np.zeros(3), e.inv(), np.zeros((len(e), 3)))
    lpos = -0.5 * 3 * (0.01 / 0.01) ** 2 - 3 * np.log(0.01) - 1.5 * np.log(2 * np.pi)  # p(dp = 0)
    haar_volume = 8 * np.pi**2  # the Euler-angle measure of SO(3): |cos b| da db dc integrates to 8 pi^2
    integral = np.exp(lp - lpos).mean() * haar_volume
    assert abs(integral - 1.0) < 0.08
    del rng


def test_gaussian_noise_and_unknown_levels():
    g = GaussianNoise(np.diag([1e-4] * 3 + [1e-2] * 3))
    ld = g.log_density(
        Rotation.identity(), np.zeros(3), Rotation.from_rotvec([[0, 0, 0], [0, 0, 0.3]]), np.zeros((2, 3))
    )
    assert ld[0] - ld[1] == pytest.approx(0.5 * 0.09 / 1e-2)
    with pytest.raises(InvalidNoise, match="Unknown noise level 'loud'"):
        noise_model("loud")


def test_wilson_interval():
    lo, hi = wilson(0, 1000)
    assert lo < 1e-12 and 0.003 < hi < 0.004
    lo, hi = wilson(500, 1000)
    assert lo < 0.5 < hi and hi - lo < 0.07


@pytest.mark.parametrize("level", ["table1", "stress", "mild", "table1-zero-mean", "stress-zero-mean"])
def test_the_factorised_density_is_the_direct_sum(level):
    """The per-axis wrapped normals and the permanent over the assignments give the sum over the 54
    Euler solutions and the 6 assignments term by term."""
    m = noise_model(level)
    r = Rotation.random(2000, random_state=3)
    p = np.random.default_rng(4).normal(0, 0.02, (2000, 3))
    obs = Rotation.from_euler("xyz", [25, 15, 5], degrees=True)
    fast = m.log_density(obs, np.zeros(3), r, p)
    direct = m.log_density_direct(obs, np.zeros(3), r, p)
    assert np.abs(fast - direct).max() < 1e-10
