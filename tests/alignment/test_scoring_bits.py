"""The scoring's fast forms give the bits of their plain forms (the same IEEE operations on each value):
the Euler density without the exponent floor and with every wrap of every axis and pair in one
broadcast, the position density in one expression, and the spin classes over every pair of twins."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import noise as noise_mod
from cadloc.alignment import quat
from cadloc.alignment.noise import noise_model
from cadloc.alignment.scoring import SPIN_CLASS_TOL, _log_mean_exp, _spin_classes

LEVELS = ["table1", "stress", "mild", "table1-zero-mean", "stress-zero-mean"]


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    return x.shape == y.shape and np.array_equal(x.view(np.int64), y.view(np.int64))


def _plain_density(q: np.ndarray, pairs: np.ndarray, permute: bool) -> np.ndarray:
    """The factorised Euler density as one broadcast over (axis, pair, wrap, n, solution), no floor."""
    n = len(q)
    e = noise_mod._euler_xyz_quats(q)
    alt = np.empty((3, n, 2))
    alt[:, :, 0] = e.T
    alt[0, :, 1] = (e[:, 0] + 2 * np.pi) % (2 * np.pi) - np.pi
    alt[1, :, 1] = (2 * np.pi - e[:, 1]) % (2 * np.pi) - np.pi
    alt[2, :, 1] = (e[:, 2] + 2 * np.pi) % (2 * np.pi) - np.pi
    wraps = np.array([0.0, -2 * np.pi, 2 * np.pi]).reshape(1, 1, 3, 1, 1)
    d = alt[:, None, None] - pairs[:, 0].reshape(1, 3, 1, 1, 1) + wraps
    qd = -0.5 * (d * (1.0 / pairs[:, 1]).reshape(1, 3, 1, 1, 1)) ** 2
    q0, qm, qp = qd[:, :, 0], qd[:, :, 1], qd[:, :, 2]
    top = np.maximum(np.maximum(q0, qm), qp)
    w = top + np.log(np.exp(q0 - top) + np.exp(qm - top) + np.exp(qp - top)) - np.log(pairs[:, 1]).reshape(1, 3, 1, 1)
    p = noise_mod._PERMS if permute else noise_mod._PERMS[:1]
    terms = (w[0, p[:, 0]] + w[1, p[:, 1]] + w[2, p[:, 2]]).transpose(0, 2, 1).reshape(-1, n)
    tt = terms.max(0)
    offset = float(np.log(len(p)) + 1.5 * noise_mod._LOG_2PI)
    total = tt + np.log(np.exp(terms - tt).sum(0)) - offset
    return total - np.log(np.maximum(np.abs(np.cos(e[:, 1])), 1e-9))


def _quats(n: int, seed: int) -> np.ndarray:
    """Near-identity errors (most of the density's work), a few far ones, some at gimbal lock."""
    rng = np.random.default_rng(seed)
    q = Rotation.from_rotvec(rng.normal(0, 0.4, (n, 3))).as_quat()
    q[: n // 5] = rng.normal(size=(n // 5, 4))
    locked = rng.uniform(-np.pi, np.pi, (n // 10, 3))
    locked[:, 1] = np.pi / 2
    q[n // 5 : n // 5 + n // 10] = Rotation.from_euler("xyz", locked).as_quat()
    return q


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("permute", [True, False])
def test_rotation_density_bits_are_the_plain_forms(level: str, permute: bool) -> None:
    m = noise_model(level)
    for n, seed in ((1, 0), (7, 1), (150, 2), (3000, 3)):
        q = _quats(max(n, 10), seed)[:n]
        got = noise_mod._euler_log_density_quats(q, noise_mod._constants(m.angle_pairs, permute))
        assert _same(got, _plain_density(q, m.angle_pairs, permute))


def test_the_floor_is_reached() -> None:
    """The inputs above raise exponents to the floor (so the test sees it), and their sums' logs stay
    the unfloored ones."""
    m = noise_model("mild")
    e = noise_mod._euler_xyz_quats(_quats(3000, 3))
    d = e[:, :, None] - m.angle_pairs[:, 0] - 2 * np.pi
    assert (-0.5 * (d / m.angle_pairs[:, 1]) ** 2 < noise_mod._FLOOR).any()


@pytest.mark.parametrize("level", LEVELS)
def test_position_density_bits_are_the_plain_form(level: str) -> None:
    m = noise_model(level)
    rng = np.random.default_rng(4)
    for n in (1, 3, 500):
        p_obs, p_hyp = rng.normal(0, 0.02, 3), rng.normal(0, 0.02, (n, 3))
        z = (p_obs - p_hyp - m.position_mean) / m.position_std
        want = -0.5 * (z**2).sum(-1) - np.log(m.position_std).sum() - 1.5 * noise_mod._LOG_2PI
        assert _same(m.position_log_density(p_obs, p_hyp), want)


def test_log_mean_exp_bits_are_the_plain_form() -> None:
    ld = np.random.default_rng(5).normal(0, 30, (9, 144))
    m = ld.max(1)
    want = m + np.log(np.exp(ld - m[:, None]).mean(1))
    assert _same(_log_mean_exp(ld.copy()), want)


def _plain_spin_classes(reps: np.ndarray, u: np.ndarray, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`_spin_classes` over every (twin, twin) pair."""
    n_l, j = reps.shape[:2]
    k = len(th)
    g = quat.mul(reps[:, :, None], quat.conj(reps[:, None, :]))
    g = g * np.where(g[..., 3:4] < 0, -1.0, 1.0)
    along = np.einsum("ljmi,li->ljm", g[..., :3], u)
    across = g[..., :3] - along[..., None] * u[:, None, None, :]
    steps = 2 * np.arctan2(along, g[..., 3]) / (2 * np.pi / k)
    whole = np.round(steps)
    same = (np.abs(across).max(-1) <= SPIN_CLASS_TOL) & (np.abs(steps - whole) <= SPIN_CLASS_TOL)
    same |= np.eye(j, dtype=bool)
    rep = same.argmax(2)
    return rep, np.take_along_axis(whole, rep[..., None], 2)[..., 0].astype(np.int64) % k


def test_spin_classes_are_the_plain_forms() -> None:
    turns = Rotation.from_euler("z", np.arange(4) * np.pi / 2)
    syms = [Rotation.concatenate([turns, Rotation.from_euler("x", np.pi) * turns]), turns[[0, 2]]]
    syms.append(Rotation.from_euler("z", np.arange(6) * np.pi / 3))
    rng = np.random.default_rng(6)
    for sym in syms:
        for trial in range(30):
            r0 = Rotation.random(5, random_state=trial)
            reps = np.stack([(r0[i] * sym).as_quat() for i in range(5)]) * rng.choice([-1.0, 1.0], (5, len(sym), 1))
            u = r0.apply([0.0, 0.0, 1.0]) if trial % 2 else r0.apply([1.0, 0.0, 0.0])
            for k in (72, 7, 36):
                th = np.linspace(0, 2 * np.pi, k, endpoint=False)
                rep, shift = _spin_classes(reps, u, th)
                want_rep, want_shift = _plain_spin_classes(reps, u, th)
                assert rep.tolist() == want_rep.tolist() and shift.tolist() == want_shift.tolist()


@pytest.mark.parametrize("noise", ["table1", "gaussian"])
def test_an_asymmetric_part_scores_as_its_one_twin(noise: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A part whose only symmetry is the identity skips the product with it and the second rotation of
    the centre: the same bits as the general form (forced by saying its twins are not the identity)."""
    from cadloc.alignment import scoring
    from cadloc.alignment.noise import GaussianNoise

    rng = np.random.default_rng(4)
    n = 24
    quats = Rotation.from_rotvec(rng.normal(0, 1.0, (n, 3))).as_quat()
    quats[:3] = [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -np.sqrt(0.5), np.sqrt(0.5)], [1.0, 0.0, 0.0, 0.0]]
    positions = rng.normal(0, 0.05, (n, 3))
    positions[0] = 0.0
    lines = [None if k % 3 else (positions[k] + 0.01, np.array([0.0, 0.0, 1.0])) for k in range(n)]
    r_obs, p_obs = Rotation.from_rotvec([0.2, -0.1, 0.3]), np.array([0.01, -0.02, 0.0])
    model = noise_model("table1") if noise == "table1" else GaussianNoise(np.diag([1e-4] * 3 + [0.05] * 3))
    sym = Rotation.identity(1)
    calls = []
    for center in (np.zeros(3), np.array([0.0, 0.0, 0.02]), np.array([0.013, -0.007, 0.021])):
        fast = scoring.log_likelihoods(model, r_obs, p_obs, quats, positions, lines, sym, center, 72)
        calls.append((center, fast))
    assert scoring._sym_quats(sym)[1]  # the fast form was taken
    monkeypatch.setattr(scoring, "_sym_quats", lambda r: (np.array([[[0.0, 0.0, 0.0, 1.0]]]), False))
    for center, fast in calls:
        plain = scoring.log_likelihoods(model, r_obs, p_obs, quats, positions, lines, sym, center, 72)
        assert np.isfinite(plain).all()
        assert _same(fast, plain)
