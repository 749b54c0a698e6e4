"""Point-in-polygon in numpy: the even-odd (crossing number) rule for simple closed polygons."""

from __future__ import annotations

import numpy as np


def contains(polygon: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Which of the (n, 2) points lie inside the (k, 2) polygon (closed implicitly; a repeated first
    vertex is harmless). Points exactly on an edge may fall either way."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    v = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(v) < 3 or len(xy) == 0:
        return np.zeros(len(xy), bool)
    a, b = v, np.roll(v, -1, axis=0)  # edges a -> b, (k, 2) each
    x, y = xy[:, 0:1], xy[:, 1:2]  # (n, 1): broadcast against the k edges
    straddles = (a[:, 1] > y) != (b[:, 1] > y)  # (n, k): the edge crosses the point's row
    dy = np.where(b[:, 1] == a[:, 1], 1.0, b[:, 1] - a[:, 1])
    x_cross = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy
    crossings = np.count_nonzero(straddles & (x < x_cross), axis=1)
    return np.asarray(crossings % 2 == 1, dtype=bool)
