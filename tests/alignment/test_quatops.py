"""`quatops` gives `quat`'s results bit for bit, in the same memory layout (C order), on every shape the
correction uses: single quaternions, arrays, and broadcasting ones."""

from __future__ import annotations

import numpy as np
import pytest

from cadloc.alignment import quat, quatops

SHAPES = [((7, 4), (7, 4)), ((4,), (9, 4)), ((9, 4), (4,)), ((3, 1, 4), (1, 5, 4)), ((4,), (4,)), ((0, 4), (4,))]


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    """Equal bits (so -0.0 differs from 0.0), shape and strides."""
    return x.shape == y.shape and x.strides == y.strides and np.array_equal(x.view(np.int64), y.view(np.int64))


@pytest.mark.parametrize(("shape_a", "shape_b"), SHAPES)
def test_same_bits_and_layout(shape_a: tuple[int, ...], shape_b: tuple[int, ...]) -> None:
    rng = np.random.default_rng(hash((shape_a, shape_b)) % 2**32)
    for _ in range(50):
        a, b = rng.normal(size=shape_a), rng.normal(size=shape_b)
        a[..., 1] = 0.0  # signed zeros too
        va, vb = rng.normal(size=(*shape_a[:-1], 3)), rng.normal(size=(*shape_b[:-1], 3))
        assert _same(quatops.mul(a, b), quat.mul(a, b))
        assert _same(quatops.cross(va, vb), quat.cross(va, vb))
        assert _same(quatops.rotate(a, vb), quat.rotate(a, vb))


def test_layout_reaches_consumers() -> None:
    """A twist (an einsum) of the product is the same bits as of `quat.mul`'s."""
    rng = np.random.default_rng(0)
    q, b, u = rng.normal(size=4), rng.normal(size=(6, 4)), rng.normal(size=(6, 3))
    assert _same(quat.twist(quatops.mul(q, quat.conj(b)), u), quat.twist(quat.mul(q, quat.conj(b)), u))
