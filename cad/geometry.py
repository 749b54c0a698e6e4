"""Small vector helpers shared by the feature recognisers (numpy only, metres and radians)."""

from __future__ import annotations

import math

import numpy as np

#: angular tolerance for "parallel" and "perpendicular" (rad)
ANGLE_TOL = 1e-4


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for two 3-vectors (numpy's cross costs microseconds of dispatch on vectors this small)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm(v: np.ndarray) -> float:
    """The length of a 3-vector."""
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


def unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def canonical(d: np.ndarray) -> np.ndarray:
    """The direction d or -d, whichever has its first clearly non-zero component positive."""
    d = unit(d)
    for c in d:
        if abs(c) > 1e-9:
            return d if c > 0 else -d
    return d


def canonical_rows(d: np.ndarray) -> np.ndarray:
    """`canonical` of each row of d (n, 3), in one pass."""
    d = np.asarray(d, dtype=float)
    n = np.sqrt(np.einsum("ij,ij->i", d, d))
    d = d / np.where(n > 0, n, 1.0)[:, None]
    clear = np.abs(d) > 1e-9
    lead = d[np.arange(len(d)), np.argmax(clear, axis=1)]  # the first clearly non-zero component
    return np.where((clear.any(axis=1) & (lead < 0))[:, None], -d, d)


def perpendicular_bases(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`perpendicular_basis` of each unit row of d (n, 3): (u, v), each (n, 3)."""
    helper = np.where((np.abs(d[:, 0]) < 0.9)[:, None], np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    u = np.cross(helper, d)
    u = u / np.sqrt(np.einsum("ij,ij->i", u, u))[:, None]
    return u, np.cross(d, u)


def parallel(a: np.ndarray, b: np.ndarray, tol: float = ANGLE_TOL) -> bool:
    """True when the lines of directions a and b are parallel (either sense)."""
    return norm(cross(a, b)) < tol


def perpendicular(a: np.ndarray, b: np.ndarray, tol: float = ANGLE_TOL) -> bool:
    return abs(float(a @ b)) < tol


def line_distance(p: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> float:
    """Distance of point p from the line (origin, unit direction)."""
    r = p - origin
    return float(np.linalg.norm(r - (r @ direction) * direction))


def foot_point(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The point of the line nearest the coordinate origin: a canonical point for a line."""
    return np.asarray(origin - (origin @ direction) * direction)


def same_line(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray, tol: float) -> bool:
    """Two lines coincide within `tol` metres (and ANGLE_TOL in direction)."""
    return parallel(d1, d2) and line_distance(p2, p1, d1) < tol


def perpendicular_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing d to a right-handed orthonormal frame (u, v, d)."""
    d = unit(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = unit(cross(helper, d))
    v = cross(d, u)
    return u, v


def angular_span(angles: np.ndarray) -> float:
    """How much of the circle a set of polar angles covers: 2 pi less the largest gap (rad)."""
    if len(angles) < 2:
        return 0.0
    a = np.sort(np.mod(angles, 2 * np.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2 * np.pi]]))
    return float(2 * np.pi - gaps.max())


def cluster_lines(points: np.ndarray, directions: np.ndarray, tol: float) -> np.ndarray:
    """Label lines (n points, n directions) so that coincident lines share a label; (n,) int.

    Labels are given in order of first appearance; each line joins the first earlier line that
    coincides with it (directions within ANGLE_TOL, distance below `tol` metres).
    """
    n = len(points)
    labels = -np.ones(n, dtype=int)
    if n == 0:
        return labels
    p = np.asarray(points, dtype=float)
    d = np.asarray(directions, dtype=float)
    d = d / np.linalg.norm(d, axis=1)[:, None]
    # Pairs from Gram products, a block of rows at a time: |d_i x d_j| < ANGLE_TOL is
    # |d_i . d_j| > cos(asin ANGLE_TOL), and the squared distance of p_j from line i is
    # |p_j - p_i|^2 - ((p_j - p_i) . d_i)^2.
    cos_tol = np.sqrt(1.0 - ANGLE_TOL**2)
    sq = np.einsum("ij,ij->i", p, p)
    free = np.ones(n, dtype=bool)
    next_label = 0
    for lo in range(0, n, _ROWS):
        rows = slice(lo, min(n, lo + _ROWS))
        # only the rows still free take their pairs (a labelled line labels nothing more); each
        # entry is the same product, in the same order, whichever rows are taken
        todo = np.flatnonzero(free[rows])
        if not len(todo):
            continue
        pi, di = p[rows][todo], d[rows][todo]
        along = _gram(di, p) - np.einsum("ij,ij->i", p[rows], d[rows])[todo, None]  # [i, j] = (p_j - p_i) . d_i
        dist2 = sq[rows][todo, None] + sq[None, :] - 2.0 * _gram(pi, p) - along**2
        coincide = (np.abs(_gram(di, d)) > cos_tol) & (dist2 < tol * tol)
        for k, row in enumerate((lo + todo).tolist()):
            if not free[row]:
                continue
            same = coincide[k] & free
            labels[same] = next_label
            free &= ~same
            next_label += 1
    return labels


#: rows of the pair tables of `cluster_lines` at a time (each row is as long as there are lines)
_ROWS = 128


def _gram(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b.T for (n, 3) arrays, written out (no BLAS call: its threads cost more than they save here)."""
    return np.asarray(a[:, None, 0] * b[None, :, 0] + a[:, None, 1] * b[None, :, 1] + a[:, None, 2] * b[None, :, 2])
