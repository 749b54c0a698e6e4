"""The vectorised scoring against its definitions: scipy's Euler angles, the per-axis density, and the
likelihood as the plain mean over every spin of the grid and every twin."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import noise as noise_mod
from cadloc.alignment.noise import GaussianNoise, noise_model
from cadloc.alignment.scoring import _spin_classes, log_likelihoods


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def test_euler_angles_are_scipys_including_gimbal_lock():
    locked = Rotation.from_euler("xyz", [[0.3, np.pi / 2, 0.2], [0.1, -np.pi / 2, 0.5], [1, np.pi / 2 - 1e-8, 2]])
    q = np.vstack([_random_quats(5000), locked.as_quat(), -locked.as_quat()])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = Rotation.from_quat(q).as_euler("xyz")
    mine = noise_mod._euler_xyz_quats(q)
    diff = (mine - ref + np.pi) % (2 * np.pi) - np.pi  # the same angle modulo a turn
    assert np.abs(diff).max() < 1e-12


@pytest.mark.parametrize("level", ["table1", "stress", "mild", "table1-zero-mean"])
def test_broadcast_density_is_the_per_axis_one(level):
    m = noise_model(level)
    q = _random_quats(3000, 1)
    per_axis = noise_mod._euler_log_density(Rotation.from_quat(q), m.angle_pairs, m.permute)
    assert np.allclose(m.rotation_log_density(q), per_axis, rtol=1e-13, atol=1e-12)


def _square_peg_symmetry() -> Rotation:
    """The 8 rotations of a square section about z (4 turns, and each flipped about x)."""
    turns = Rotation.from_euler("z", np.arange(4) * np.pi / 2)
    flips = Rotation.from_euler("x", np.pi) * turns
    return Rotation.concatenate([turns, flips])


def _brute(noise, r_obs, p_obs, q, p, line, sym, center, n_spin):
    """log mean over every grid spin (spin-major) and twin of p(obs | pose), pose by pose."""
    r_h = Rotation.from_quat(q)
    poses_r, poses_p = [], []
    th = np.linspace(0, 2 * np.pi, n_spin, endpoint=False) if line is not None else [0.0]
    for t in th:
        s = Rotation.from_rotvec(line[1] * t) if line is not None else Rotation.identity()
        for k in range(len(sym)):
            r = r_h * sym[k]
            pos = p + r_h.apply(center) - r.apply(center)
            if line is not None:
                pos = line[0] + s.apply(pos - line[0])
            poses_r.append((s * r).as_quat())
            poses_p.append(pos)
    ld = noise.log_density(r_obs, p_obs, Rotation.from_quat(np.array(poses_r)), np.array(poses_p))
    top = ld.max()
    return top + np.log(np.exp(ld - top).mean())


@pytest.mark.parametrize(
    "noise", [noise_model("table1"), noise_model("stress"), GaussianNoise(np.diag([1e-4] * 3 + [0.1] * 3))]
)
def test_likelihoods_are_the_plain_mean_over_spins_and_twins(noise):
    sym = _square_peg_symmetry()
    center = np.array([0.0, 0.0, 0.03])
    rng = np.random.default_rng(3)
    r0 = Rotation.from_euler("xyz", [0.2, -0.1, 0.4])
    base = np.array([0.1, 0.05, 0.0])
    up = r0.apply([0.0, 0.0, 1.0])
    side = r0.apply([1.0, 0.0, 0.0])
    quats = np.array([r0.as_quat(), r0.as_quat(), (r0 * Rotation.from_euler("y", 0.3)).as_quat(), r0.as_quat()])
    positions = np.array([base, base + [0.02, 0, 0], base, base])
    lines = [
        (base + r0.apply(center), up),  # along the symmetry axis through its centre: quarter turns are grid steps
        (base + [0.02, 0, 0] + r0.apply(center), up),
        None,
        (base, side),  # across it: no twin is another turned
    ]
    r_obs = Rotation.from_rotvec(rng.normal(0, 0.3, 3)) * r0
    p_obs = base + rng.normal(0, 0.01, 3)
    ll = log_likelihoods(noise, r_obs, p_obs, quats, positions, lines, sym, center, 72)
    want = [_brute(noise, r_obs, p_obs, quats[i], positions[i], lines[i], sym, center, 72) for i in range(4)]
    assert np.allclose(ll, want, rtol=0, atol=1e-9)


def test_spin_classes_find_the_quarter_turns_only_about_the_symmetry_axis():
    sym = _square_peg_symmetry()
    r0 = Rotation.from_euler("xyz", [0.2, -0.1, 0.4])
    reps = (r0 * sym).as_quat()[None]
    th = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    rep, shift = _spin_classes(reps, r0.apply([0.0, 0.0, 1.0])[None], th)
    assert rep.tolist() == [[0, 0, 0, 0, 4, 4, 4, 4]]
    assert sorted(shift[0, :4].tolist()) == [0, 18, 36, 54]
    rep, _ = _spin_classes(reps, r0.apply([0.0, 0.0, 1.0])[None], np.linspace(0, 2 * np.pi, 7, endpoint=False))
    assert rep.tolist() == [list(range(8))]  # a quarter turn is no whole number of 7 steps
    rep, _ = _spin_classes(reps, r0.apply([1.0, 0.0, 0.0])[None], th)
    assert rep[0, :4].tolist() == [0, 1, 2, 3]
