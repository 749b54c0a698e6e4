"""`quat` over arrays gives the bits it gives one pair at a time (plain floats), in C order, on every
shape the correction uses: single quaternions, arrays and broadcasting ones; and agrees with scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import quat

# up to quat.SMALL[f] rows the products loop over plain floats, beyond it they are numpy calls: both sides
SHAPES = [
    ((7, 4), (7, 4)),
    ((4,), (9, 4)),
    ((9, 4), (4,)),
    ((3, 1, 4), (1, 5, 4)),
    ((0, 4), (4,)),
    ((40, 4), (40, 4)),
    ((4,), (17, 4)),
    ((30, 4), (4,)),
    ((5, 1, 4), (1, 7, 4)),
    ((2, 3, 1, 4), (3, 1, 4)),
]


def test_shapes_reach_both_paths() -> None:
    rows = [int(np.prod(np.broadcast_shapes(a[:-1], b[:-1]))) for a, b in SHAPES]
    assert all(min(rows) <= most < max(rows) for most in quat.SMALL.values())


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Equal bits (so -0.0 differs from 0.0), shape and C order."""
    return x.shape == y.shape and x.flags.c_contiguous and np.array_equal(x.view(np.int64), y.view(np.int64))


def _pairwise(f, a: np.ndarray, b: np.ndarray, width: int) -> np.ndarray:
    """f one pair at a time (its plain-float path) over the broadcast of a and b."""
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    a, b = np.broadcast_to(a, (*shape, a.shape[-1])), np.broadcast_to(b, (*shape, b.shape[-1]))
    out = np.empty((*shape, width))
    for i in np.ndindex(shape):
        out[i] = f(np.array(a[i]), np.array(b[i]))
    return out


@pytest.mark.parametrize(("shape_a", "shape_b"), SHAPES)
def test_arrays_give_the_bits_of_single_pairs(shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
    rng = np.random.default_rng(sum(shape_a) * 31 + sum(shape_b))
    for _ in range(20):
        a, b = rng.normal(size=shape_a), rng.normal(size=shape_b)
        a[..., 1] = 0.0  # signed zeros too
        va, vb = rng.normal(size=(*shape_a[:-1], 3)), rng.normal(size=(*shape_b[:-1], 3))
        assert _same(quat.mul(a, b), _pairwise(quat.mul, a, b, 4))
        assert _same(quat.cross(va, vb), _pairwise(quat.cross, va, vb, 3))
        assert _same(quat.rotate(a, vb), _pairwise(quat.rotate, a, vb, 3))


def test_products_and_rotations_are_scipys() -> None:
    rng = np.random.default_rng(0)
    ra, rb, v = Rotation.random(50, rng), Rotation.random(50, rng), rng.normal(size=(50, 3))
    qa, qb = ra.as_quat(), rb.as_quat()
    got = Rotation.from_quat(quat.mul(qa, qb))
    assert np.allclose((got * (ra * rb).inv()).magnitude(), 0.0, atol=1e-12)
    assert np.allclose(quat.rotate(qa, v), ra.apply(v), atol=1e-12)
    assert np.allclose(quat.cross(v, v[::-1]), np.cross(v, v[::-1]), atol=0)
