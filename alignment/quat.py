"""Unit quaternions (x, y, z, w), vectorised in numpy: products, inverses and rotations of many poses
at once, where scipy's Rotation objects would cost more to build than to use. Shapes: (..., 4)
quaternions, (..., 3) vectors; the same convention as scipy (q1 * q2 applies q2 first).

Products and rotations give the same bits whether taken one pair at a time (plain floats) or over
arrays (a few numpy calls, the same products summed in the same order: a - b is a + (-b), and
-(x y) == (-x) y, both exact), and arrays come back C-ordered: a consumer such as `numpy.einsum` may
round differently on other layouts, and the correction's ties are decided at that precision.
"""

from __future__ import annotations

import math

import numpy as np

from .types import FloatArray, floats

# mul, component by component:  x = aw bx + ax bw + ay bz - az by
#                               y = aw by - ax bz + ay bw + az bx
#                               z = aw bz + ax by - ay bx + az bw
#                               w = aw bw - ax bx - ay by - az bz
# term m of every component, block by block: the factors' indices and the term's sign
_A = np.array([3, 3, 3, 3, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2])
_B = np.array([0, 1, 2, 3, 3, 2, 1, 0, 2, 3, 0, 1, 1, 0, 3, 2])
_SIGN = np.array([1.0, 1, 1, 1, 1, -1, 1, -1, 1, 1, -1, -1, -1, 1, 1, -1])
_CA = np.array([1, 2, 0, 2, 0, 1])  # cross: x = a1 b2 - a2 b1, y = a2 b0 - a0 b2, z = a0 b1 - a1 b0
_CB = np.array([2, 0, 1, 1, 2, 0])


# rows: up to this many, a loop over plain floats costs less than numpy's calls
SMALL = {"mul": 8, "cross": 12, "rotate": 20}


def _pairs(
    a: FloatArray, b: FloatArray, most: int
) -> tuple[tuple[int, ...], list[tuple[list[float], list[float]]]] | None:
    """The broadcast shape of a and b (without their last axes) and their rows as plain floats, pair by
    pair in C order, if there are at most `most` (and at least one); None otherwise. Broadcasts one to
    the other, or an (n, 1, .) against a (1, m, .) (every pair of the two lists), else gives None."""
    sa, sb = a.shape[:-1], b.shape[:-1]
    if sa == sb or b.ndim == 1:
        shape = sa
    elif a.ndim == 1:
        shape = sb
    elif a.ndim == b.ndim == 3 and sa[1] == 1 and sb[0] == 1:
        shape = (sa[0], sb[1])
        if not 0 < shape[0] * shape[1] <= most:
            return None
        ra, rb = a.reshape(sa[0], -1).tolist(), b.reshape(sb[1], -1).tolist()
        return shape, [(x, y) for x in ra for y in rb]
    else:
        return None
    n = math.prod(shape)
    if not 0 < n <= most:
        return None
    ra = [a.tolist()] * n if a.ndim == 1 else a.reshape(n, -1).tolist()
    rb = [b.tolist()] * n if b.ndim == 1 else b.reshape(n, -1).tolist()
    return shape, list(zip(ra, rb, strict=True))


def _out(rows: list[list[float]], shape: tuple[int, ...], width: int) -> FloatArray:
    out: FloatArray = np.array(rows, dtype=np.float64).reshape(*shape, width)
    return out


def mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """The Hamilton product a * b (broadcasting)."""
    if a.ndim == 1 and b.ndim == 1:  # one pair: plain floats (the same IEEE operations, in the same order)
        ax, ay, az, aw = a.tolist()
        bx, by, bz, bw = b.tolist()
        return np.array(
            [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ]
        )
    few = _pairs(a, b, SMALL["mul"])
    if few is not None:  # a few pairs: plain floats, pair by pair
        return _out(
            [
                [
                    aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx,
                    aw * bz + ax * by - ay * bx + az * bw,
                    aw * bw - ax * bx - ay * by - az * bz,
                ]
                for (ax, ay, az, aw), (bx, by, bz, bw) in few[1]
            ],
            few[0],
            4,
        )
    # arrays: every term of every component in one product, summed block by block in the same order
    p = a[..., _A] * (b[..., _B] * _SIGN)
    out: FloatArray = np.add(p[..., 0:4], p[..., 4:8], out=np.empty(p.shape[:-1] + (4,)))
    out += p[..., 8:12]
    out += p[..., 12:16]
    return out


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """The cross product of (..., 3) vectors (broadcasting), without numpy.cross's overhead."""
    if a.ndim == 1 and b.ndim == 1:
        a0, a1, a2 = a.tolist()
        b0, b1, b2 = b.tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
    few = _pairs(a, b, SMALL["cross"])
    if few is not None:
        return _out(
            [[a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0] for (a0, a1, a2), (b0, b1, b2) in few[1]],
            few[0],
            3,
        )
    p = a[..., _CA] * b[..., _CB]
    out: FloatArray = np.subtract(p[..., :3], p[..., 3:], out=np.empty(p.shape[:-1] + (3,)))
    return out


_CONJ = np.array([-1.0, -1.0, -1.0, 1.0])


def conj(q: FloatArray) -> FloatArray:
    """The inverse of a unit quaternion."""
    return floats(q * _CONJ)


def rotate(q: FloatArray, v: FloatArray) -> FloatArray:
    """v rotated by q (broadcasting)."""
    if q.ndim == 1 and v.ndim == 1:
        x, y, z, w0 = q.tolist()
        v0, v1, v2 = v.tolist()
        t0, t1, t2 = 2 * (y * v2 - z * v1), 2 * (z * v0 - x * v2), 2 * (x * v1 - y * v0)
        return np.array(
            [v0 + w0 * t0 + (y * t2 - z * t1), v1 + w0 * t1 + (z * t0 - x * t2), v2 + w0 * t2 + (x * t1 - y * t0)]
        )
    few = _pairs(q, v, SMALL["rotate"])
    if few is not None:
        rows = []
        for (x, y, z, w0), (v0, v1, v2) in few[1]:
            t0, t1, t2 = 2 * (y * v2 - z * v1), 2 * (z * v0 - x * v2), 2 * (x * v1 - y * v0)
            rows.append(
                [v0 + w0 * t0 + (y * t2 - z * t1), v1 + w0 * t1 + (z * t0 - x * t2), v2 + w0 * t2 + (x * t1 - y * t0)]
            )
        return _out(rows, few[0], 3)
    u, w = q[..., :3], q[..., 3:]
    t = 2 * cross(u, v)
    out: FloatArray = np.ascontiguousarray(v + w * t + cross(u, t))
    return out


def about(axis: FloatArray, angle: FloatArray | float) -> FloatArray:
    """Rotations by `angle` (rad) about unit `axis` (broadcasting)."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    v = np.sin(half) * axis
    out = np.empty((*v.shape[:-1], 4))
    out[..., :3] = v
    out[..., 3:] = np.cos(half)
    return out


def twist(q: FloatArray, axis: FloatArray) -> FloatArray:
    """The twist angle of q about unit `axis` (swing-twist decomposition), in (-pi, pi]."""
    ang = 2 * np.arctan2(np.einsum("...i,...i->...", q[..., :3], axis), q[..., 3])
    return floats((ang + np.pi) % (2 * np.pi) - np.pi)


def angle(q: FloatArray) -> FloatArray:
    """The rotation angle (rad) of each quaternion, in [0, pi]."""
    norm = np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + q[..., 2] ** 2)  # numpy.linalg.norm's sum, in its order
    return floats(2 * np.arctan2(norm, np.abs(q[..., 3])))
