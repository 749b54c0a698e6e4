"""The vision noise model: what the likelihood of a hypothesis is computed under.

An observation of a part whose true world pose is (R, p) is
    R_obs = E * R,   p_obs = p + n
with E a world-frame rotation error and n a position error (metres). Two families:

- `euler`: the seed paper's Table 1. E = Rotation.from_euler("xyz", angles), the three angles drawn from
  three (mean, std) pairs assigned at random to x, y and z; n per world axis Gaussian.
- `gaussian`: n and the rotation vector of E jointly Gaussian with a (6, 6) covariance (what a
  per-observation covariance in a Poses document gives).
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import InvalidNoise
from .types import FloatArray, IntArray, floats

_PERMS: IntArray = np.array(list(itertools.permutations(range(3))), dtype=np.int64)
_WRAPS: FloatArray = np.array(list(itertools.product((-1, 0, 1), repeat=3)), dtype=np.float64) * 2 * np.pi
_TWO_PI = 2 * np.pi
_LOG_2PI = float(np.log(2 * np.pi))
_LOG_POSITION_STD: dict[bytes, np.float64] = {}  # per position_std: the sum of its logs


@dataclass(frozen=True)
class NoiseModel:
    """`position_mean`, `position_std` (3,) in m per world axis; `angle_pairs` (3, 2) of (mean, std) in
    rad, assigned to the x, y, z Euler angles by a uniformly random permutation (`permute`) or in order."""

    name: str
    position_mean: FloatArray
    position_std: FloatArray
    angle_pairs: FloatArray
    permute: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_mean", floats(self.position_mean).reshape(3))
        object.__setattr__(self, "position_std", floats(self.position_std).reshape(3))
        object.__setattr__(self, "angle_pairs", floats(self.angle_pairs).reshape(3, 2))
        if (self.position_std <= 0).any() or (self.angle_pairs[:, 1] <= 0).any():
            raise InvalidNoise(f"Noise model '{self.name}': every standard deviation must be positive.")

    def zero_mean(self) -> NoiseModel:
        """The zero-mean model of the same spread: each std becomes the RMS sqrt(mean^2 + std^2)."""
        ps = np.hypot(self.position_mean, self.position_std)
        pairs = np.column_stack([np.zeros(3), np.hypot(self.angle_pairs[:, 0], self.angle_pairs[:, 1])])
        return NoiseModel(f"{self.name}-zero-mean", np.zeros(3), ps, pairs, self.permute)

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "position_mean": self.position_mean.tolist(),
            "position_std": self.position_std.tolist(),
            "angle_pairs": self.angle_pairs.tolist(),
            "permute": self.permute,
        }

    # ------------------------------------------------------------------------------------ sampling
    def sample(self, rng: np.random.Generator, n: int) -> tuple[Rotation, FloatArray]:
        """n world-frame errors: rotations E (Rotation of length n) and position offsets (n, 3)."""
        angles, dp = self.sample_angles(rng, n)
        return Rotation.from_euler("xyz", angles), dp

    def sample_angles(self, rng: np.random.Generator, n: int) -> tuple[FloatArray, FloatArray]:
        """The drawn x, y, z Euler angles (n, 3) in rad and position offsets (n, 3) in m."""
        perms = _PERMS[rng.integers(0, 6, n)] if self.permute else np.tile(np.arange(3), (n, 1))
        pairs = self.angle_pairs[perms]  # (n, 3, 2): the pair assigned to x, y, z
        angles = rng.normal(pairs[..., 0], pairs[..., 1])
        dp = rng.normal(self.position_mean, self.position_std, (n, 3))
        return angles, dp

    # ---------------------------------------------------------------------------------- likelihood
    def position_log_density(self, p_obs: FloatArray, p_hyp: FloatArray) -> FloatArray:
        """The position factor of `log_density`: (n,) for n hypothesised positions (n, 3)."""
        z = floats(p_obs) - floats(p_hyp).reshape(-1, 3)
        z -= self.position_mean
        z /= self.position_std
        np.square(z, out=z)
        out: FloatArray = z.sum(-1)
        out *= -0.5
        out -= _log_std_sum(self.position_std)
        out -= 1.5 * _LOG_2PI
        return out

    def position_log_density_columns(self, p_obs: FloatArray, p_hyp: FloatArray) -> FloatArray:
        """`position_log_density` of positions given component-major, p_hyp (3, ...), which it overwrites:
        (...). The same operations on each value (the sum over the axes, (z0^2 + z1^2) + z2^2, is the order
        numpy reduces a row of 3 in), each a pass along the long axis rather than across rows of 3."""
        lead = (3,) + (1,) * (p_hyp.ndim - 1)
        z = np.subtract(floats(p_obs).reshape(lead), p_hyp, out=p_hyp)
        z -= self.position_mean.reshape(lead)
        z /= self.position_std.reshape(lead)
        np.square(z, out=z)
        out: FloatArray = np.add(z[0], z[1])
        out += z[2]
        out *= -0.5
        out -= _log_std_sum(self.position_std)
        out -= 1.5 * _LOG_2PI
        return out

    def log_density(self, r_obs: Rotation, p_obs: FloatArray, r_hyp: Rotation, p_hyp: FloatArray) -> FloatArray:
        """Log density of the observation given each hypothesised true pose; (n,) for n hypotheses.

        The rotation density is with respect to the Haar measure on SO(3): every Euler triple that gives
        E (both xyz solutions, and 2 pi wraps) contributes p(angles) / |cos(middle angle)|. The sum over
        the 27 wraps and the 6 assignments of the (mean, std) pairs is factorised per axis (a 3 x 3
        permanent of wrapped normals): the same value as `log_density_direct`, 18 times fewer terms."""
        err = r_obs * r_hyp.inv()
        return self.position_log_density(p_obs, p_hyp) + _euler_log_density(err, self.angle_pairs, self.permute)

    def log_density_errors(self, errors: FloatArray, p_obs: FloatArray, p_hyp: FloatArray) -> FloatArray:
        """`log_density` given the rotation errors E = R_obs R^-1 as quaternions (n, 4)."""
        return self.position_log_density(p_obs, p_hyp) + self.rotation_log_density(errors)

    def rotation_log_density(self, errors: FloatArray) -> FloatArray:
        """The rotation factor of `log_density`, given the errors E as quaternions (n, 4): the factorised
        sum of `_euler_log_density`, with every axis, pair and wrap in one broadcast."""
        return _euler_log_density_quats(floats(errors).reshape(-1, 4), _constants(self.angle_pairs, self.permute))

    def log_density_direct(self, r_obs: Rotation, p_obs: FloatArray, r_hyp: Rotation, p_hyp: FloatArray) -> FloatArray:
        """`log_density` summed term by term over the 54 Euler solutions and the 6 assignments (the
        reference the factorised form is tested against)."""
        err = r_obs * r_hyp.inv()
        return self.position_log_density(p_obs, p_hyp) + _euler_log_density_direct(err, self.angle_pairs, self.permute)


def _euler_xyz(err: Rotation) -> FloatArray:
    """xyz Euler angles of each rotation, (n, 3). At gimbal lock (b = +-pi/2) scipy warns and sets the
    third angle to 0; any split of the first and third is as good there, since the density sums over
    both Euler solutions and floors the Haar Jacobian, so the warning is not passed on to users."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        return floats(np.atleast_2d(err.as_euler("xyz")))


def _euler_log_density(err: Rotation, pairs: FloatArray, permute: bool) -> FloatArray:
    """log p(E) w.r.t. the Haar measure, factorised: for each Euler solution, axis i and pair j, the
    wrapped normal W[i, j] = log sum over 3 wraps of N(angle_i + 2 pi w; mean_j, std_j); the assignments
    of the pairs to the axes then sum to the permanent of exp(W) (6 terms)."""
    e = _euler_xyz(err)  # (n, 3)
    n = len(e)
    alt = [(e[:, 0] + _TWO_PI) % _TWO_PI - np.pi, (_TWO_PI - e[:, 1]) % _TWO_PI - np.pi]
    alt.append((e[:, 2] + _TWO_PI) % _TWO_PI - np.pi)
    sols = [np.stack([e[:, i], alt[i]], 1) for i in range(3)]  # per axis: (n, 2), both solutions
    w = np.empty((3, 3, n, 2))
    for j in range(3):
        mean, std = pairs[j]
        inv = 1.0 / std
        for i in range(3):
            d = sols[i] - mean
            q0, qm, qp = -0.5 * (d * inv) ** 2, -0.5 * ((d - _TWO_PI) * inv) ** 2, -0.5 * ((d + _TWO_PI) * inv) ** 2
            top = np.maximum(np.maximum(q0, qm), qp)
            w[i, j] = top + np.log(np.exp(q0 - top) + np.exp(qm - top) + np.exp(qp - top)) - np.log(std)
    perms = _PERMS if permute else _PERMS[:1]
    terms = np.stack([w[0, a] + w[1, b] + w[2, c] for a, b, c in perms], -1).reshape(n, -1)  # (n, 2 k)
    top = terms.max(1)
    total = top + np.log(np.exp(terms - top[:, None]).sum(1)) - np.log(len(perms)) - 1.5 * _LOG_2PI
    jac = np.maximum(np.abs(np.cos(e[:, 1])), 1e-9)
    return floats(total - np.log(jac))


def _log_std_sum(std: FloatArray) -> float:
    """sum(log std) of a model's position std (3,), computed once per value."""
    key = std.tobytes()
    log_std = _LOG_POSITION_STD.get(key)
    if log_std is None:
        log_std = _LOG_POSITION_STD[key] = np.log(std).sum()
    return log_std


_GIMBAL_EPS = 1e-7  # rad: scipy's tolerance for a middle angle of 0 or pi in its quaternion algorithm


def _euler_xyz_quats(q: FloatArray) -> FloatArray:
    """xyz (extrinsic) Euler angles (n, 3) in rad of quaternions (n, 4), as `Rotation.as_euler("xyz")`
    computes them (Bernardes and Viollet's direct quaternion method, the quaternions normalised first; at
    gimbal lock the third angle is 0), without building a Rotation. Equal to scipy's to a few ulps."""
    return floats(_euler_xyz_rows(q).T)


def _euler_xyz_rows(q: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """`_euler_xyz_quats` as rows (3, n): the x, y and z angles (written to `out` if given)."""
    n = len(q)
    # q / |q| row by row, written component-major (4, n): the same quotients, each row contiguous
    q = np.divide(q.T, np.sqrt(np.einsum("ij,ij->i", q, q)), out=np.empty((4, n)))
    x, y, z, w = q
    # arctan2(ab[1], ab[0]): the half sum, the half difference and half the middle angle
    ab = np.empty((2, 3, n))
    den, num = ab
    np.subtract(w, y, out=den[0])
    np.add(x, z, out=num[0])
    np.add(y, w, out=den[1])
    np.subtract(z, x, out=num[1])
    np.hypot(den[:2], num[:2], out=ab[:, 2])  # |(a, b)| under, |(c, d)| over
    half_sum, half_diff, mid = np.arctan2(num, den)
    mid *= 2  # in [0, pi]
    e = np.empty((3, n)) if out is None else out
    np.subtract(mid, np.pi / 2, out=e[1])
    if np.minimum.reduce(mid) <= 2 * _GIMBAL_EPS or np.maximum.reduce(mid) >= np.pi - 2 * _GIMBAL_EPS:  # locked?
        lock0, lock_pi = np.abs(mid) <= _GIMBAL_EPS, np.abs(mid - np.pi) <= _GIMBAL_EPS
        e[0] = np.where(lock0, 2 * half_sum, np.where(lock_pi, -2 * half_diff, half_sum - half_diff))
        e[2] = np.where(lock0 | lock_pi, 0.0, half_sum + half_diff)
    else:
        np.subtract(half_sum, half_diff, out=e[0])
        np.add(half_sum, half_diff, out=e[2])
    outer = e[::2]  # the middle angle is in [-pi/2, pi/2] already
    np.add(outer, _TWO_PI, out=outer, where=outer < -np.pi)
    np.subtract(outer, _TWO_PI, out=outer, where=outer > np.pi)
    return e


@dataclass(frozen=True)
class _Constants:
    """What `_euler_log_density_quats` needs of a model, computed once: the pairs' means, 1 / std and
    log std shaped to broadcast over (wrap, axis, pair, solution, n), the assignments, and the constant."""

    mean: FloatArray
    inv: FloatArray
    log_std: FloatArray
    perms: IntArray
    offset: float


_CONSTANTS: dict[tuple[bytes, bool], _Constants] = {}
_WRAP3: FloatArray = np.array([0.0, -_TWO_PI, _TWO_PI]).reshape(3, 1, 1, 1, 1)
_ALT_SIGN: FloatArray = np.array([1.0, -1.0, 1.0]).reshape(3, 1)  # the other solution: a + pi, pi - b, c + pi
# Below this the wraps' exponents (relative to their largest) are raised to it before exp, whose subnormal
# results are slow. The same sum: one of the three terms is 1, and a raised term is under 2^-288 either way,
# so it vanishes against 1, or against the other term if that is 2^-200 or more, or the sum before the 1 is
# added is under 2^-199 and vanishes against it.
_FLOOR = -200.0


def _floors(size: int) -> FloatArray:
    """`size` copies of `_FLOOR` (a view of one cached array, grown as needed)."""
    global _FLOORS
    if len(_FLOORS) < size:
        _FLOORS = np.full(max(size, 2 * len(_FLOORS)), _FLOOR)
    return _FLOORS[:size]


_FLOORS: FloatArray = np.full(1 << 14, _FLOOR)


def _constants(pairs: FloatArray, permute: bool) -> _Constants:
    key = (pairs.tobytes(), permute)
    c = _CONSTANTS.get(key)
    if c is None:
        perms = _PERMS if permute else _PERMS[:1]
        c = _CONSTANTS[key] = _Constants(
            pairs[:, 0].reshape(3, 1, 1).copy(),
            (1.0 / pairs[:, 1]).reshape(3, 1, 1),
            np.log(pairs[:, 1]).reshape(3, 1, 1),
            perms,
            float(np.log(len(perms)) + 1.5 * _LOG_2PI),
        )
    return c


def _euler_log_density_quats(q: FloatArray, c: _Constants) -> FloatArray:
    """`_euler_log_density` of the rotations q (n, 4), vectorised over axes, pairs and wraps: W[i, j] is
    the wrapped normal of pair j at axis i's angle (both Euler solutions), and the assignments of the
    pairs to the axes sum to the permanent of exp(W)."""
    n = len(q)
    if n == 0:
        return np.zeros(0)
    alt = np.empty((3, 2, n))  # per axis: both solutions
    e = _euler_xyz_rows(q, alt[:, 0])
    other = alt[:, 1]
    np.multiply(e, _ALT_SIGN, out=other)
    other += _TWO_PI  # in [pi, 3 pi]: its remainder by 2 pi is itself or (exactly, Sterbenz) itself - 2 pi,
    np.fmod(other, _TWO_PI, out=other)  # which fmod gives (it is exact)
    other -= np.pi
    # (3 wraps, 3 axes, 3 pairs, 2 solutions, n): -0.5 ((angle - mean + wrap) / std)^2
    qd = np.add(alt[:, None] - c.mean, _WRAP3, out=np.empty((3, 3, 3, 2, n)))
    qd *= c.inv
    np.square(qd, out=qd)
    qd *= -0.5
    top = np.maximum(qd[0], qd[1])
    np.maximum(top, qd[2], out=top)
    qd -= top
    np.maximum(qd, _floors(qd.size).reshape(qd.shape), out=qd)  # an array operand: a scalar's loop is slower
    np.exp(qd, out=qd)
    w = np.add(qd[0], qd[1])
    w += qd[2]
    np.log(w, out=w)
    np.add(top, w, out=w)
    w -= c.log_std  # (3 axes, 3 pairs, 2, n)
    p = c.perms
    terms = w[0, p[:, 0]]
    terms += w[1, p[:, 1]]
    terms += w[2, p[:, 2]]
    terms = terms.reshape(-1, n)  # (2 k, n), C-ordered: summed row after row, assignment-major then solution
    tt = np.maximum.reduce(terms, axis=0)
    terms -= tt
    np.exp(terms, out=terms)
    total: FloatArray = np.add.reduce(terms, axis=0)  # terms.sum(0), without the wrapper
    np.log(total, out=total)
    np.add(tt, total, out=total)
    total -= c.offset
    jac = np.cos(e[1])
    np.abs(jac, out=jac)
    np.maximum(jac, 1e-9, out=jac)
    total -= np.log(jac)
    return total


def _euler_log_density_direct(err: Rotation, pairs: FloatArray, permute: bool) -> FloatArray:
    e = _euler_xyz(err)  # (n, 3)
    alt = np.column_stack([e[:, 0] + np.pi, np.pi - e[:, 1], e[:, 2] + np.pi])
    alt = (alt + np.pi) % (2 * np.pi) - np.pi
    sols = np.stack([e, alt], 1)[:, :, None, :] + _WRAPS[None, None]  # (n, 2, 27, 3)
    sols = sols.reshape(len(e), -1, 3)  # (n, 54, 3)
    perms = _PERMS if permute else _PERMS[:1]
    mean = pairs[perms, 0]  # (k, 3)
    std = pairs[perms, 1]
    z = (sols[:, :, None, :] - mean[None, None]) / std[None, None]  # (n, 54, k, 3)
    lp = (-0.5 * z**2).sum(-1) - np.log(std).sum(-1)[None, None] - 1.5 * _LOG_2PI
    lp = lp.reshape(len(e), -1)
    m = lp.max(1, keepdims=True)
    total = m[:, 0] + np.log(np.exp(lp - m).sum(1)) - np.log(len(perms))
    jac = np.maximum(np.abs(np.cos(e[:, 1])), 1e-9)
    return floats(total - np.log(jac))


@dataclass(frozen=True)
class GaussianNoise:
    """Zero-mean Gaussian noise on (position, rotation vector of E) with covariance `cov` (6, 6)."""

    cov: FloatArray
    name: str = "gaussian"

    def log_density(self, r_obs: Rotation, p_obs: FloatArray, r_hyp: Rotation, p_hyp: FloatArray) -> FloatArray:
        p_hyp = floats(p_hyp).reshape(-1, 3)
        x = np.column_stack([floats(p_obs) - p_hyp, np.atleast_2d((r_obs * r_hyp.inv()).as_rotvec())])
        inv = np.linalg.inv(self.cov)
        _, logdet = np.linalg.slogdet(self.cov)
        return floats(-0.5 * np.einsum("ni,ij,nj->n", x, inv, x) - 0.5 * logdet - 3 * _LOG_2PI)

    log_density_direct = log_density

    def log_density_errors(self, errors: FloatArray, p_obs: FloatArray, p_hyp: FloatArray) -> FloatArray:
        """`log_density` given the rotation errors E = R_obs R^-1 as quaternions (n, 4)."""
        p_hyp = floats(p_hyp).reshape(-1, 3)
        x = np.column_stack([floats(p_obs) - p_hyp, np.atleast_2d(Rotation.from_quat(errors).as_rotvec())])
        inv = np.linalg.inv(self.cov)
        _, logdet = np.linalg.slogdet(self.cov)
        return floats(-0.5 * np.einsum("ni,ij,nj->n", x, inv, x) - 0.5 * logdet - 3 * _LOG_2PI)

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "covariance": self.cov.tolist()}


def _table1(scale: float = 1.0, name: str = "table1") -> NoiseModel:
    deg = np.deg2rad
    pairs = np.array([[deg(30), deg(30)], [deg(20), deg(20)], [deg(10), deg(10)]]) * scale
    return NoiseModel(name, np.full(3, -0.01), np.full(3, 0.01), pairs)


LEVELS: dict[str, Callable[[], NoiseModel]] = {
    "table1": lambda: _table1(),
    "stress": lambda: _table1(2.0, "stress"),
    "mild": lambda: _table1(0.5, "mild"),
}


def noise_model(name: str) -> NoiseModel:
    """A named level: `table1` (the paper's Table 1), `stress` (orientation mean and std doubled),
    `mild` (halved); a `-zero-mean` suffix gives the zero-mean model of the same spread."""
    base, zero = (name[: -len("-zero-mean")], True) if name.endswith("-zero-mean") else (name, False)
    if base not in LEVELS:
        raise InvalidNoise(
            f"Unknown noise level '{name}'; known: {', '.join(sorted(LEVELS))} (each also with -zero-mean)."
        )
    m = LEVELS[base]()
    return m.zero_mean() if zero else m
