"""The scoring's fast forms give the bits of their plain forms (the same IEEE operations on each value):
the Euler density without the exponent floor and with every wrap of every axis and pair in one
broadcast, the position density in one expression, and the spin classes over every pair of twins."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import noise as noise_mod
from cadloc.alignment import quat, scoring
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


# ------------------------------------------------------------------ the orchestration's fast forms


def _plain_groups(keys: np.ndarray) -> np.ndarray:
    """`_groups` as rounded rows compared as tuples of floats."""
    k = keys.copy()
    k[:, :4] *= np.where(k[:, 3:4] < 0, -1.0, 1.0)
    first: dict[tuple[float, ...], int] = {}
    rows = np.round(k / scoring.ROTATION_KEY).tolist()
    return np.array([first.setdefault(tuple(row), i) for i, row in enumerate(rows)], dtype=np.int64)


def test_groups_are_the_plain_tuples() -> None:
    rng = np.random.default_rng(7)
    q = Rotation.random(6, random_state=7).as_quat()
    keys = np.vstack([q, -q[:2], q[:3] + 1e-14, q[:2] + 3e-12, np.zeros((2, 4)), -np.zeros((1, 4))])
    keys[-1, 3] = 1e-13  # rounds to -0 / +0
    keys[-2, 0] = -2e-13
    u = rng.normal(size=(len(keys), 3))
    u[[6, 7, 8, 14]] = u[[0, 1, 0, 13]]  # the same lines as rows they equal
    for more in (None, u):
        got = scoring._groups(keys, more)
        want = _plain_groups(keys if more is None else np.hstack([keys, more]))
        assert got.tolist() == want.tolist()
        assert len(set(got.tolist())) < len(keys)  # some rows grouped
    nan = keys.copy()
    nan[[1, 3], 2] = np.nan
    assert scoring._groups(nan).tolist() == _plain_groups(nan).tolist()
    assert scoring._groups(keys[:1]).tolist() == [0]


def _plain_spun_positions(
    lines: list, free: np.ndarray, pos: np.ndarray, n_spin: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The free hypotheses' twin positions on the spin grid (f, k j, 3), in rows of 3."""
    th, cos, sin = scoring._grid(n_spin)[:3]
    qu = np.array([lines[i] for i in free.tolist()], dtype=np.float64).reshape(len(free), 2, 3)
    q, u = np.ascontiguousarray(qu[:, None, None, 0]), np.ascontiguousarray(qu[:, None, None, 1])
    v = pos[free][:, None] - q
    along = (v[..., 0] * u[..., 0] + v[..., 1] * u[..., 1] + v[..., 2] * u[..., 2])[..., None] * u
    across, w = v - along, quat.cross(u, v)
    p_all = np.multiply(cos, across, out=np.empty((len(free), len(th), *v.shape[2:])))
    p_all += q + along
    p_all += sin * w
    return p_all.reshape(len(free), -1, 3), u[:, 0, 0], th


@pytest.mark.parametrize("level", ["table1", "stress-zero-mean"])
def test_spun_position_density_is_the_plain_rows(level: str) -> None:
    m = noise_model(level)
    rng = np.random.default_rng(8)
    for n, j, k in ((1, 1, 72), (5, 2, 72), (9, 8, 36), (32, 1, 7)):
        pos = rng.normal(0, 0.05, (n, j, 3))
        dirs = Rotation.random(n, random_state=n).apply([0.0, 0.0, 1.0])
        lines = [(pos[i, 0] + rng.normal(0, 0.01, 3), dirs[i]) if i % 4 != 1 else None for i in range(n)]
        free = np.array([i for i in range(n) if lines[i] is not None])
        p_obs = rng.normal(0, 0.05, 3)
        p_all, u_want, _ = _plain_spun_positions(lines, free, pos, k)
        want = m.position_log_density(p_obs, p_all.reshape(-1, 3)).reshape(len(free), k, j)
        u, _, got = scoring._spun_position_density(m, p_obs, lines, free.tolist(), pos[free], k)
        assert _same(u, u_want) and _same(got.transpose(0, 2, 1), want)
        cols = np.ascontiguousarray(p_all.reshape(-1, 3).T)
        assert _same(m.position_log_density_columns(p_obs, cols), m.position_log_density(p_obs, p_all.reshape(-1, 3)))


def test_grid_errors_are_quat_mul() -> None:
    for n_l, c, k in ((1, 1, 72), (2, 2, 72), (3, 5, 7)):
        e0 = Rotation.random(n_l * c, random_state=k + c).as_quat().reshape(n_l, c, 4)
        e0[0, 0] *= -1
        u = Rotation.random(n_l, random_state=c).apply([0.0, 1.0, 0.0])
        half_sin, half_cos = scoring._grid(k)[3:]
        back = np.empty((n_l, k, 1, 4))
        np.multiply(half_sin, u[:, None, None, :], out=back[..., :3])
        back[..., 3:] = half_cos
        want = quat.mul(e0[:, None], back)
        got = np.full((n_l, k, c, 4), np.nan)
        scoring._grid_errors(e0, u, k, got)
        assert _same(got, want)
        assert not _same(got[:, :, ::-1] if c > 1 else got[:, ::-1], want)  # the layout is checked


def _plain_log_likelihoods(noise, r_obs, p_obs, quats, positions, lines, sym_rotations, sym_center, n_spin):
    """`log_likelihoods` (Euler models) as it was before the component-major forms: rows of 3 and 4, the
    twins' densities gathered through every class, the blocks concatenated."""
    n = len(lines)
    quats = np.asarray(quats, dtype=np.float64).reshape(n, 4)
    qh = quats.reshape(n, 1, 4)
    qs, identity = scoring._sym_quats(sym_rotations)
    j = qs.shape[1]
    c = np.asarray(sym_center, dtype=np.float64)
    rc = quat.rotate(qh, c)
    if identity:
        reps = qh
        pos = positions.reshape(n, 1, 3) + rc - rc
    else:
        reps = quat.mul(qh, qs)
        pos = positions.reshape(n, 1, 3) + rc - quat.rotate(reps, c)
    q_obs = r_obs.as_quat()
    spinning = np.array([ln is not None for ln in lines])
    fixed, free = np.nonzero(~spinning)[0], np.nonzero(spinning)[0]
    out = np.empty(n)
    errs = []
    if len(fixed):
        group = _plain_groups(quats[fixed])
        lead = np.flatnonzero(group == np.arange(len(group)))
        errs.append(quat.mul(q_obs, quat.conj(reps[fixed][lead].reshape(-1, 4))))
    if len(free):
        p_free, u, th = _plain_spun_positions(lines, free, pos, n_spin)
        fgroup = _plain_groups(np.hstack([quats[free], u]))
        flead = np.flatnonzero(fgroup == np.arange(len(fgroup)))
        lead_reps = reps[free][flead]
        rep, shift = _spin_classes(lead_reps, u[flead], th)
        cls = np.unique(rep)
        e0 = quat.mul(q_obs, quat.conj(lead_reps[:, cls]))[:, None]
        half_sin, half_cos = scoring._grid(n_spin)[3:]
        back = np.empty((len(flead), len(th), 1, 4))
        np.multiply(half_sin, u[flead][:, None, None, :], out=back[..., :3])
        back[..., 3:] = half_cos
        errs.append(quat.mul(e0, back).reshape(-1, 4))
    dens = noise.rotation_log_density(np.concatenate(errs))
    at = 0
    if len(fixed):
        m = len(lead) * j
        rot = np.empty((len(fixed), j))
        rot[lead] = dens[:m].reshape(len(lead), j)
        ld = noise.position_log_density(p_obs, pos[fixed].reshape(-1, 3)).reshape(-1, j) + rot[group]
        out[fixed] = _log_mean_exp(ld)
        at = m
    if len(free):
        k = len(th)
        d = dens[at:].reshape(len(flead), k, len(cls))
        col = np.searchsorted(cls, rep)
        spins = (np.arange(k)[None, :, None] + shift[:, None, :]) % k
        rot = np.empty((len(free), k, j))
        rot[flead] = d[np.arange(len(flead))[:, None, None], spins, col[:, None, :]]
        rot = rot[fgroup].reshape(len(free), -1)
        ld = noise.position_log_density(p_obs, p_free.reshape(-1, 3)).reshape(len(free), -1) + rot
        out[free] = _log_mean_exp(ld)
    return out


def _hypotheses(sym: Rotation, n: int, free_every: int, seed: int):
    """n hypotheses of a part with symmetry `sym`: a few orientations shared by several positions (some
    as -q), lines along the part's z (its square section's axis) or across it, some fixed."""
    rng = np.random.default_rng(seed)
    base = Rotation.random(3, random_state=seed)
    pick = rng.integers(0, 3, n)
    quats = base[pick].as_quat() * rng.choice([-1.0, 1.0], (n, 1))
    positions = rng.normal(0, 0.05, (n, 3))
    positions[1::3] = positions[::3][: len(positions[1::3])]
    lines = []
    for i in range(n):
        if free_every and i % free_every == 0:
            lines.append(None)
        else:
            axis = [0.0, 0.0, 1.0] if i % 2 == 0 or pick[i] == 0 else [1.0, 0.0, 0.0]
            lines.append((positions[i] + rng.normal(0, 0.01, 3), base[pick[i]].apply(axis)))
    return quats, positions, lines


def test_log_likelihoods_are_the_plain_orchestration() -> None:
    """Every path: j = 1, twins each their own class, twins in classes (a square section's quarter turns
    about its free line), all free, some fixed, shared leads; against the plain form bit for bit."""
    turns = Rotation.from_euler("z", np.arange(4) * np.pi / 2)
    syms = [
        Rotation.identity(1),
        Rotation.concatenate([turns, Rotation.from_euler("x", np.pi) * turns]),
        turns[[0, 2]],
        Rotation.from_euler("x", [0.0, np.pi]),
    ]
    rng = np.random.default_rng(10)
    paths = set()
    for level in ("table1", "stress"):
        m = noise_model(level)
        for s, sym in enumerate(syms):
            for n, free_every in ((1, 0), (6, 0), (13, 3), (5, 1), (20, 4)):
                quats, positions, lines = _hypotheses(sym, n, free_every, 11 * s + n)
                r_obs = Rotation.from_rotvec(rng.normal(0, 0.3, 3)) * Rotation.from_quat(quats[0])
                p_obs = positions[0] + rng.normal(0, 0.01, 3)
                center = np.array([0.003, -0.002, 0.02])
                got = scoring.log_likelihoods(m, r_obs, p_obs, quats, positions, lines, sym, center, 72)
                want = _plain_log_likelihoods(m, r_obs, p_obs, quats, positions, lines, sym, center, 72)
                assert np.isfinite(got).all() and _same(got, want)
                free = [i for i in range(n) if lines[i] is not None]
                if free and len(sym) > 1:
                    _, u, th = _plain_spun_positions(lines, np.array(free), np.zeros((n, 1, 3)), 72)
                    rep, _ = _spin_classes(quat.mul(quats[free][:, None], scoring._sym_quats(sym)[0]), u, th)
                    paths.add("classes" if (rep != np.arange(len(sym))).any() else "own")
    assert paths == {"classes", "own"}  # both gathers were taken


def test_class_gather_is_the_plain_index() -> None:
    rng = np.random.default_rng(12)
    for n_l, j, k in ((1, 8, 72), (2, 4, 72), (3, 2, 7)):
        rep = np.minimum(rng.integers(0, j, (n_l, j)), np.arange(j))
        shift = np.where(rep == np.arange(j), 0, rng.integers(0, k, (n_l, j)))
        cls = np.unique(rep)
        d = rng.normal(size=(n_l, k, len(cls)))
        col = np.searchsorted(cls, rep)
        spins = (np.arange(k)[None, :, None] + shift[:, None, :]) % k
        want = d[np.arange(n_l)[:, None, None], spins, col[:, None, :]]
        for _ in range(2):  # computed, then cached
            got_cls, gather = scoring._class_gather(rep.tolist(), shift.tolist(), k)
            assert got_cls.tolist() == cls.tolist() and _same(d.reshape(-1)[gather], want)
