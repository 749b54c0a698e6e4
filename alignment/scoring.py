"""Scoring hypotheses: the log-likelihood of one observation under every hypothesis of a part, in one
vectorised call.

For each hypothesis the likelihood is averaged over the part's symmetric representatives (the twins
of a symmetric part are one placement) and, when its spin is free, over a grid of `n_spin` spins
about its free line starting at the hypothesis's own spin: p(obs | h) = mean over (spin, twin) of
p(obs | pose). World frame, metres, radians; log-likelihoods in nats.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
from scipy.spatial.transform import Rotation

from . import quat
from .model import Observation
from .noise import GaussianNoise, NoiseModel
from .types import FloatArray, IntArray, Line, floats

Noise = NoiseModel | GaussianNoise


def noise_for(obs: Observation, told: NoiseModel) -> Noise:
    """The model an observation is scored under: its own covariance if it has one, else the told model."""
    return GaussianNoise(obs.covariance) if obs.covariance is not None else told


def position_gate(noise: Noise, sigmas: float) -> float:
    """How far (m) a hypothesis may be from the observation and still be considered (computed once per
    model object and `sigmas`: the models are frozen)."""
    found = _GATES.get(id(noise))
    if found is not None and found[0] is noise and found[1] == sigmas:
        return found[2]
    if isinstance(noise, GaussianNoise):
        gate = float(sigmas * np.sqrt(np.linalg.eigvalsh(noise.cov[:3, :3]).max()) * np.sqrt(3))
    else:
        gate = float(np.linalg.norm(np.abs(noise.position_mean) + sigmas * noise.position_std))
    if len(_GATES) > 256:
        _GATES.clear()
    _GATES[id(noise)] = (noise, sigmas, gate)
    return gate


_GATES: dict[int, tuple[Noise, float, float]] = {}


ROTATION_KEY = 1e-12  # quaternion units: hypotheses this close in orientation share their rotation densities


def log_likelihoods(
    noise: Noise,
    r_obs: Rotation,
    p_obs: FloatArray,
    quats: FloatArray,
    positions: FloatArray,
    lines: Sequence[Line | None],
    sym_rotations: Rotation,
    sym_center: FloatArray,
    n_spin: int,
) -> FloatArray:
    """(H,) log p(observation | hypothesis) for H hypotheses (world orientations `quats` (H, 4) and
    `positions` (H, 3), and each one's free spin line or None), marginalised over the twins and spins.

    Under a noise model whose rotation and position errors are independent (the Euler models), the
    rotation density depends on the orientation alone: hypotheses that differ only in position (a pin
    in one hole or another, at one height or another) share it, and it is computed once for them; and
    a twin that is another twin turned about the free line by a whole number of grid steps (a square
    peg's quarter turns) has the same rotations on the grid, shifted (`_spin_classes`). Every rotation
    density left is computed in one vectorised call."""
    n = len(lines)
    if n == 0:
        return np.zeros(0)
    quats = floats(quats).reshape(n, 4)
    qh = quats.reshape(n, 1, 4)
    qs, identity = _sym_quats(sym_rotations)
    j = qs.shape[1]
    c = floats(sym_center)
    if identity:  # q * identity == q exactly: the twin is the hypothesis, one rotation of the centre
        reps = qh
        rc = quat.rotate(quats, c).reshape(n, 1, 3)
        pos = floats(positions).reshape(n, 1, 3) + rc - rc  # (n, 1, 3)
    else:
        reps = quat.mul(qh, qs)  # (n, j, 4)
        # the centre turned by each hypothesis and by each of its twins, in one call
        turned = quat.rotate(np.concatenate([quats, reps.reshape(-1, 4)]), c)
        pos = floats(positions).reshape(n, 1, 3) + turned[:n, None] - turned[n:].reshape(n, j, 3)  # (n, j, 3)
    q_obs = floats(r_obs.as_quat())
    free_rows = [i for i, ln in enumerate(lines) if ln is not None]
    every = len(free_rows) == n  # all free: the free rows are the arrays themselves (no gathers)
    free = np.array(free_rows, dtype=np.int64)
    fixed = np.array([i for i, ln in enumerate(lines) if ln is None], dtype=np.int64) if not every else free[:0]
    out = np.empty(n)
    if isinstance(noise, GaussianNoise):
        if len(fixed):
            out[fixed] = _gaussian_marginal(noise, q_obs, p_obs, reps[fixed], pos[fixed])
        if len(free):
            r_all, p_all, _, _ = _spun(lines, free, reps, pos, n_spin)
            out[free] = _gaussian_marginal(noise, q_obs, p_obs, r_all.reshape(len(free), -1, 4), p_all)
        return out
    wanted: list[FloatArray] = []  # the rotations whose density is computed, in blocks
    if len(fixed):
        group = _groups(quats[fixed])
        lead = _leads(group)
        wanted.append(reps[fixed][lead].reshape(-1, 4))
    if len(free):
        f = len(free)
        reps_free, pos_free, quats_free = (reps, pos, quats) if every else (reps[free], pos[free], quats[free])
        u, th, s_free = _spun_position_density(
            noise, p_obs, lines, free_rows, pos_free, n_spin
        )  # (f, 3), (k,), (f, j, k)
        fgroup = _groups(quats_free, u)
        flead = _leads(fgroup)
        n_l = len(flead)
        lead_reps = reps_free if n_l == f else reps_free[flead]
        u_lead = u if n_l == f else u[flead]
        cls = gather = None  # the twins some lead's class is represented by; where each twin's densities are
        if j > 1:
            rep, shift = _spin_class_rows(lead_reps, u_lead, th)  # (l, j) twin of each class, steps
            own = list(range(j))
            if any(row != own for row in rep):  # else every twin is its own class, shifted by 0
                cls, gather = _class_gather(rep, shift, len(th))
        # E = R_obs (S_k R)^-1 = (R_obs R^-1) S_k^-1, and S_k^-1 is the turn by -theta_k
        e0 = quat.mul(q_obs, quat.conj(lead_reps if cls is None else lead_reps[:, cls]))  # (l, c, 4)
    m = len(lead) * j if len(fixed) else 0
    if len(free):
        err = np.empty((m + e0.shape[0] * len(th) * e0.shape[1], 4))
        _grid_errors(e0, u_lead, n_spin, err[m:].reshape(e0.shape[0], len(th), e0.shape[1], 4))
        if m:
            err[:m] = quat.mul(q_obs, quat.conj(wanted[0]))
    else:
        err = quat.mul(q_obs, quat.conj(wanted[0]))
    dens = noise.rotation_log_density(err)
    at = 0
    if len(fixed):
        rot = np.empty((len(fixed), j))
        rot[lead] = dens[:m].reshape(len(lead), j)
        out[fixed] = _log_mean_exp(
            noise.position_log_density(p_obs, pos[fixed].reshape(-1, 3)).reshape(-1, j) + rot[group]
        )
        at = m
    if len(free):
        k = len(th)
        # the leads' twins' densities on the grid (l, k, j): each twin its own column, or its class's
        rl = dens[at:].reshape(n_l, k, j) if gather is None else dens[at:][gather]
        if n_l < f:  # each hypothesis's lead
            at_lead = np.empty(f, dtype=np.int64)
            at_lead[flead] = np.arange(n_l)
            rl = rl[at_lead[fgroup]]
        ld = np.add(s_free.transpose(0, 2, 1), rl, out=np.empty((f, k, j))).reshape(f, -1)
        out[free] = _log_mean_exp(ld)
    return out


def _sym_quats(sym_rotations: Rotation) -> tuple[FloatArray, bool]:
    """The symmetry rotations as quaternions (1, j, 4), and whether they are the identity alone (computed
    once per Rotation object: a part's are built once, with its geometry)."""
    found = _SYM_QUATS.get(id(sym_rotations))
    if found is None or found[0] is not sym_rotations:
        qs = floats(sym_rotations.as_quat()).reshape(1, -1, 4)
        if len(_SYM_QUATS) > 4096:
            _SYM_QUATS.clear()
        found = _SYM_QUATS[id(sym_rotations)] = (
            sym_rotations,
            qs,
            qs.shape[1] == 1 and qs[0, 0].tolist() == [0.0, 0.0, 0.0, 1.0],
        )
    return found[1], found[2]


_SYM_QUATS: dict[int, tuple[Rotation, FloatArray, bool]] = {}


SPIN_CLASS_TOL = 1e-9  # quaternion units and grid steps: a twin is another turned by whole grid steps


def _spun(
    lines: Sequence[Line | None], free: IntArray, reps: FloatArray, pos: FloatArray, n_spin: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The free hypotheses' twins on the spin grid: rotations (f, k, j, 4) (spin-major, then twin, as the
    reference), positions (f, k j, 3), the lines' directions (f, 3) and the grid angles (k,) in rad."""
    th = _grid(n_spin)[0]
    qu = _line_arrays(lines, free)
    q, u = np.ascontiguousarray(qu[:, None, None, 0]), np.ascontiguousarray(qu[:, None, None, 1])
    s = quat.about(u, th[None, :, None])  # (f, k, 1, 4)
    r_all = quat.mul(s, reps[free][:, None])  # (f, k, j, 4)
    p_all = (q + quat.rotate(s, pos[free][:, None] - q)).reshape(len(free), -1, 3)
    return r_all, p_all, floats(u[:, 0, 0]), th


def _spun_position_density(
    noise: NoiseModel, p_obs: FloatArray, lines: Sequence[Line | None], free: list[int], pos: FloatArray, n_spin: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The free hypotheses' lines' directions (f, 3), the grid angles (k,) in rad, and the position log
    densities (f, j, k) of their twins (pos, (f, j, 3)) on the spin grid: each position turned about its
    line as (q + v_along) + cos(theta) v_across + sin(theta) u x v (v = p - q), built and scored
    component-major (3, f, j, k), every pass along the grid."""
    th, cos, sin = _grid(n_spin)[:3]
    qu = _line_arrays(lines, free)
    q, u = qu[:, None, 0], qu[:, None, 1]  # (f, 1, 3)
    v = pos - q  # (f, j, 3)
    along = (v[..., 0] * u[..., 0] + v[..., 1] * u[..., 1] + v[..., 2] * u[..., 2])[..., None] * u
    across = v - along
    p = u[..., _CROSS_A] * v[..., _CROSS_B]  # quat.cross(u, v), its array form (the same bits as its loop)
    w = np.subtract(p[..., :3], p[..., 3:], out=np.empty(v.shape))
    f, j, k = len(free), v.shape[1], len(th)
    cols = np.empty((3, 3, f, j, 1))  # across, q + along, w; component-major
    cols[0, ..., 0] = across.transpose(2, 0, 1)
    np.add(q, along, out=along)
    cols[1, ..., 0] = along.transpose(2, 0, 1)
    cols[2, ..., 0] = w.transpose(2, 0, 1)
    p_all = np.multiply(cols[0], cos.reshape(k), out=np.empty((3, f, j, k)))
    p_all += cols[1]  # (q + along) + cos across + sin w
    p_all += np.multiply(cols[2], sin.reshape(k))
    return floats(qu[:, 1]), th, noise.position_log_density_columns(p_obs, p_all)


def _grid_errors(e0: FloatArray, u: FloatArray, n_spin: int, out: FloatArray) -> None:
    """The errors e0 S_k^-1 (`quat.mul(e0[:, None], back)`, back = quat.about(u, -theta_k) from the grid's
    half-turn sines and cosines) for the leads' class errors e0 (l, c, 4) about their lines u (l, 3),
    written to out (l, k, c, 4): the same products and sums, taken component-major (16, l, c, k) so that
    each pass runs along the grid rather than across rows of 4."""
    half_sin, half_cos = _grid(n_spin)[3:]
    k = half_sin.size
    b = np.empty((4, len(u), 1, k))  # back, component-major
    np.multiply(u.T[:, :, None, None], half_sin.reshape(k), out=b[:3])
    b[3] = half_cos.reshape(k)
    bs = b[_MUL_B]
    bs *= _MUL_SIGN
    p = np.multiply(e0.transpose(2, 0, 1)[_MUL_A][..., None], bs)  # (16, l, c, k)
    e = np.add(p[0:4], p[4:8])
    e += p[8:12]
    e += p[12:16]
    out[...] = e.transpose(1, 3, 2, 0)


_MUL_A, _MUL_B, _MUL_SIGN = quat._A, quat._B, quat._SIGN.reshape(16, 1, 1, 1)  # quat.mul's terms
_CROSS_A, _CROSS_B = quat._CA, quat._CB  # quat.cross's


def _line_arrays(lines: Sequence[Line | None], free: IntArray | list[int]) -> FloatArray:
    """The free hypotheses' lines as one array (f, 2, 3): each one's point, then its direction."""
    rows = free.tolist() if isinstance(free, np.ndarray) else free
    return floats(np.concatenate([x for i in rows for x in cast(Line, lines[i])])).reshape(len(rows), 2, 3)


def _grid(n_spin: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The spin grid's angles theta (k,) in rad; cos theta and sin theta shaped (1, k, 1, 1); and
    sin(-theta / 2) and cos(-theta / 2) shaped (1, k, 1, 1), as `quat.about` computes them."""
    found = _GRIDS.get(n_spin)
    if found is None:
        th = np.linspace(0, 2 * np.pi, n_spin, endpoint=False)
        half = 0.5 * (-th[None, :, None])[..., None]
        found = _GRIDS[n_spin] = (
            th,
            np.cos(th)[None, :, None, None],
            np.sin(th)[None, :, None, None],
            np.sin(half),
            np.cos(half),
        )
    return found


_GRIDS: dict[int, tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = {}


def _spin_classes(reps: FloatArray, u: FloatArray, th: FloatArray) -> tuple[IntArray, IntArray]:
    """For each hypothesis (l) and twin j (reps (l, j, 4), world; free line directions u (l, 3); grid th):
    the first twin j0 it equals turned about u by a whole number m of grid steps, and m, so that on the
    grid spin k of twin j is spin (k + m) mod K of twin j0 (the same rotation: S(a) S(b) = S(a + b) about
    one line). A twin no earlier twin turns into is its own class (j0 = j, m = 0)."""
    rep, shift = _spin_class_rows(reps, u, th)
    return np.array(rep, dtype=np.int64).reshape(reps.shape[:2]), np.array(shift, dtype=np.int64).reshape(
        reps.shape[:2]
    )


def _spin_class_rows(reps: FloatArray, u: FloatArray, th: FloatArray) -> tuple[list[list[int]], list[list[int]]]:
    """`_spin_classes` as lists (l rows of j): the turns are tested in one vectorised pass, and each twin's
    first earlier twin found among the (few) pairs in plain Python."""
    n_l, j = reps.shape[:2]
    k = len(th)
    rep = [list(range(j)) for _ in range(n_l)]
    shift = [[0] * j for _ in range(n_l)]
    if j == 1 or k == 0:
        return rep, shift
    # g = reps[j] reps[j0]^-1 for each earlier j0 (a later one is never the first): a turn about u by m
    # steps iff its vector part lies along u
    tri = _TRIANGLES.get(j)
    if tri is None:
        tri = _TRIANGLES[j] = np.tril_indices(j, -1)
    later, earlier = tri
    g = quat.mul(reps[:, later], quat.conj(reps[:, earlier]))  # (l, pairs, 4)
    np.negative(g, out=g, where=g[..., 3:4] < 0)  # g * -1 where its w < 0
    along = np.einsum("lpi,li->lp", g[..., :3], u)
    across = g[..., :3] - along[..., None] * u[:, None, :]
    steps = 2 * np.arctan2(along, g[..., 3]) / (2 * np.pi / k)
    whole = np.round(steps)
    same = (np.abs(across).max(-1) <= SPIN_CLASS_TOL) & (np.abs(steps - whole) <= SPIN_CLASS_TOL)
    pairs = list(zip(later.tolist(), earlier.tolist(), strict=True))  # later-major, earlier ascending
    for rows, steps_row, rep_row, shift_row in zip(same.tolist(), whole.tolist(), rep, shift, strict=True):
        for ok, m, (a, b) in zip(rows, steps_row, pairs, strict=True):
            if ok and rep_row[a] == a:  # the first earlier twin a turns into
                rep_row[a] = b
                shift_row[a] = int(m) % k
    return rep, shift


_TRIANGLES: dict[int, tuple[IntArray, IntArray]] = {}


def _class_gather(rep: list[list[int]], shift: list[list[int]], k: int) -> tuple[IntArray, IntArray]:
    """The twins that represent a class (c,) (`np.unique(rep)`), and for each lead, grid spin and twin
    (l, k, j) the flat index of its density among the leads' class densities on the grid (l, k, c): spin
    (k + shift) mod K of its class's twin (computed once per (rep, shift, K))."""
    key = (tuple(map(tuple, rep)), tuple(map(tuple, shift)), k)
    found = _GATHERS.get(key)
    if found is None:
        rep_a, shift_a = np.array(rep, dtype=np.int64), np.array(shift, dtype=np.int64)
        cls = np.unique(rep_a)
        col = np.searchsorted(cls, rep_a)  # (l, j): column of each twin's class
        spins = (np.arange(k)[None, :, None] + shift_a[:, None, :]) % k  # (l, k, j)
        gather = (np.arange(len(rep))[:, None, None] * k + spins) * len(cls) + col[:, None, :]
        if len(_GATHERS) > 1024:
            _GATHERS.clear()
        found = _GATHERS[key] = (cls, gather)
    return found


_GATHERS: dict[tuple[tuple[tuple[int, ...], ...], tuple[tuple[int, ...], ...], int], tuple[IntArray, IntArray]] = {}


def _groups(keys: FloatArray, more: FloatArray | None = None) -> IntArray:
    """For each row of keys (n, 4) (quaternions, with q and -q the same rotation), joined by the row of
    `more` (n, m) if given, the first row equal to it to ROTATION_KEY: the rows rounded to whole
    ROTATION_KEYs compared as bytes (-0 made +0, so that byte equality is float equality; a NaN, which
    equals nothing, keeps the rows apart as plain tuples of floats)."""
    n = len(keys)
    if n == 1:
        return np.zeros(1, dtype=np.int64)
    r = np.empty((n, 4 + (0 if more is None else more.shape[1])))
    np.divide(keys, ROTATION_KEY, out=r[:, :4])
    if more is not None:
        np.divide(more, ROTATION_KEY, out=r[:, 4:])
    q = r[:, :4]
    np.negative(q, out=q, where=floats(keys)[:, 3:4] < 0)  # (-x) / c == -(x / c)
    np.round(r, out=r)
    r += 0.0
    first: dict[object, int] = {}
    total = r.sum()
    if total != total:  # a NaN (or infinities of both signs)
        return np.array([first.setdefault(tuple(row), i) for i, row in enumerate(r.tolist())], dtype=np.int64)
    raw, w = r.tobytes(), r.shape[1] * 8
    return np.array([first.setdefault(raw[i * w : i * w + w], i) for i in range(n)], dtype=np.int64)


def _leads(group: IntArray) -> IntArray:
    """The rows that are their group's first (`_groups`), in order."""
    return np.flatnonzero(group == np.arange(len(group)))


def _gaussian_marginal(
    noise: GaussianNoise, q_obs: FloatArray, p_obs: FloatArray, r_all: FloatArray, p_all: FloatArray
) -> FloatArray:
    """Per hypothesis h: log mean over m of p(obs | r_all[h, m], p_all[h, m]) under a Gaussian model."""
    h, m = r_all.shape[:2]
    err = quat.mul(q_obs, quat.conj(r_all)).reshape(-1, 4)
    return _log_mean_exp(noise.log_density_errors(err, p_obs, p_all.reshape(-1, 3)).reshape(h, m))


def _log_mean_exp(ld: FloatArray) -> FloatArray:
    """log mean exp along axis 1 of ld (h, m), which it overwrites."""
    m = np.maximum.reduce(ld, axis=1)
    ld -= m[:, None]
    np.exp(ld, out=ld)
    out: FloatArray = np.add.reduce(ld, axis=1)  # ld.mean(1): its sum divided by the count, without the wrapper
    out /= ld.shape[1]
    np.log(out, out=out)
    np.add(m, out, out=out)
    return out


def confidence(log_likelihoods: FloatArray) -> tuple[float, FloatArray]:
    """The first hypothesis's posterior share under a uniform prior, and every share."""
    w = np.exp(log_likelihoods - log_likelihoods.max())
    probs = floats(w / w.sum())
    return float(probs[0]), probs
