"""`quat.mul`, `quat.cross` and `quat.rotate` for arrays of quaternions and vectors in a handful of numpy
calls instead of dozens, giving the same bits: every component is the same products summed in the same
order (a difference a - b is the sum a + (-b), and -(x y) == (-x) y, both exact in IEEE arithmetic).
For the hot loops of a correction, where the arrays are small and the cost is the number of calls. The
results are C-ordered, as `quat`'s: a consumer such as `numpy.einsum` may round differently on other
layouts.
Shapes as in `quat`: (..., 4) quaternions (x, y, z, w), (..., 3) vectors, broadcasting.
"""

from __future__ import annotations

import numpy as np

from .types import FloatArray

# quat.mul, component by component:  x = aw bx + ax bw + ay bz - az by
#                                    y = aw by - ax bz + ay bw + az bx
#                                    z = aw bz + ax by - ay bx + az bw
#                                    w = aw bw - ax bx - ay by - az bz
# term m of every component, block by block: the factors' indices and the term's sign
_A = np.array([3, 3, 3, 3, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2])
_B = np.array([0, 1, 2, 3, 3, 2, 1, 0, 2, 3, 0, 1, 1, 0, 3, 2])
_SIGN = np.array([1.0, 1, 1, 1, 1, -1, 1, -1, 1, 1, -1, -1, -1, 1, 1, -1])
_CA = np.array([1, 2, 0, 2, 0, 1])  # cross: x = a1 b2 - a2 b1, y = a2 b0 - a0 b2, z = a0 b1 - a1 b0
_CB = np.array([2, 0, 1, 1, 2, 0])


def mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """The Hamilton product a * b of quaternion arrays (broadcasting): `quat.mul`, bit for bit."""
    p = a[..., _A] * (b[..., _B] * _SIGN)
    out: FloatArray = np.add(p[..., 0:4], p[..., 4:8], out=np.empty(p.shape[:-1] + (4,)))  # C order, as `quat`
    out += p[..., 8:12]
    out += p[..., 12:16]
    return out


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """The cross product of vector arrays (broadcasting): `quat.cross`, bit for bit."""
    p = a[..., _CA] * b[..., _CB]
    out: FloatArray = np.subtract(p[..., :3], p[..., 3:], out=np.empty(p.shape[:-1] + (3,)))
    return out


def rotate(q: FloatArray, v: FloatArray) -> FloatArray:
    """v rotated by q (broadcasting): `quat.rotate`, bit for bit."""
    u, w = q[..., :3], q[..., 3:]
    t = 2 * cross(u, v)
    out: FloatArray = np.ascontiguousarray(v + w * t + cross(u, t))
    return out
