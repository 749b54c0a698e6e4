"""Scoring hypotheses: the log-likelihood of one observation under every hypothesis of a part, in one
vectorised call.

For each hypothesis the likelihood is averaged over the part's symmetric representatives (the twins
of a symmetric part are one placement) and, when its spin is free, over a grid of `n_spin` spins
about its free line starting at the hypothesis's own spin: p(obs | h) = mean over (spin, twin) of
p(obs | pose). World frame, metres, radians; log-likelihoods in nats.
"""

from __future__ import annotations

from collections.abc import Sequence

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
    """How far (m) a hypothesis may be from the observation and still be considered."""
    if isinstance(noise, GaussianNoise):
        return float(sigmas * np.sqrt(np.linalg.eigvalsh(noise.cov[:3, :3]).max()) * np.sqrt(3))
    return float(np.linalg.norm(np.abs(noise.position_mean) + sigmas * noise.position_std))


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
    in one hole or another, at one height or another) share it, and it is computed once for them."""
    n = len(lines)
    if n == 0:
        return np.zeros(0)
    qh = floats(quats).reshape(n, 1, 4)
    qs = floats(sym_rotations.as_quat()).reshape(1, -1, 4)
    c = floats(sym_center)
    reps = quat.mul(qh, qs)  # (n, j, 4)
    pos = floats(positions).reshape(n, 1, 3) + quat.rotate(qh, c) - quat.rotate(reps, c)  # (n, j, 3)
    q_obs = floats(r_obs.as_quat())
    spinning = np.array([ln is not None for ln in lines])
    out = np.empty(n)
    fixed = np.nonzero(~spinning)[0]
    if len(fixed):
        r_all = reps[fixed]  # (f, j, 4)
        p_all = pos[fixed]
        out[fixed] = _marginal(noise, q_obs, p_obs, r_all, p_all, _groups(quats[fixed]))
    free = np.nonzero(spinning)[0]
    if len(free):
        th = np.linspace(0, 2 * np.pi, n_spin, endpoint=False)
        free_lines = [ln for ln in (lines[int(i)] for i in free) if ln is not None]
        q = np.array([ln[0] for ln in free_lines])[:, None, None, :]
        u = np.array([ln[1] for ln in free_lines])[:, None, None, :]
        s = quat.about(u, th[None, :, None])  # (f, k, 1, 4): spin-major, then twin, as the reference
        r_all = quat.mul(s, reps[free][:, None]).reshape(len(free), -1, 4)  # (f, k j, 4)
        p_all = (q + quat.rotate(s, pos[free][:, None] - q)).reshape(len(free), -1, 3)
        key = np.hstack([quats[free], u[:, 0, 0]])
        out[free] = _marginal(noise, q_obs, p_obs, r_all, p_all, _groups(key))
    return out


def _groups(keys: FloatArray) -> IntArray:
    """For each row, the first row equal to it (to ROTATION_KEY), with q and -q the same rotation."""
    k = floats(keys).copy()
    k[:, :4] *= np.where(k[:, 3:4] < 0, -1.0, 1.0)
    rounded = np.round(k / ROTATION_KEY)
    _, first, inverse = np.unique(rounded, axis=0, return_index=True, return_inverse=True)
    return np.asarray(first[inverse.ravel()], dtype=np.int64)


def _marginal(
    noise: Noise, q_obs: FloatArray, p_obs: FloatArray, r_all: FloatArray, p_all: FloatArray, group: IntArray
) -> FloatArray:
    """Per hypothesis h: log mean over m of p(obs | r_all[h, m], p_all[h, m]); the rotation density of
    h taken from its group's first member (for noise models that factor into position and rotation)."""
    h, m = r_all.shape[:2]
    if isinstance(noise, GaussianNoise):
        err = quat.mul(q_obs, quat.conj(r_all)).reshape(-1, 4)
        return _log_mean_exp(noise.log_density_errors(err, p_obs, p_all.reshape(-1, 3)).reshape(h, m))
    lead = np.unique(group)
    err = quat.mul(q_obs, quat.conj(r_all[lead])).reshape(-1, 4)
    rot = np.empty((h, m))
    rot[lead] = noise.rotation_log_density(err).reshape(len(lead), m)
    rot = rot[group]
    return _log_mean_exp(noise.position_log_density(p_obs, p_all.reshape(-1, 3)).reshape(h, m) + rot)


def _log_mean_exp(ld: FloatArray) -> FloatArray:
    m = ld.max(1)
    return floats(m + np.log(np.exp(ld - m[:, None]).mean(1)))


def confidence(log_likelihoods: FloatArray) -> tuple[float, FloatArray]:
    """The first hypothesis's posterior share under a uniform prior, and every share."""
    w = np.exp(log_likelihoods - log_likelihoods.max())
    probs = floats(w / w.sum())
    return float(probs[0]), probs
