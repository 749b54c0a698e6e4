"""Occupancy grids: world <-> cell conversion, ray casting, the likelihood field for scan matching, and
the seed paper's scenario generator (objects on a grid from a homogeneous one-step Markov chain).

Cells follow the ROS map_server convention: row 0 is the top of the image; the origin (x, y) is the
world position of the lower-left corner of the lower-left cell (a map yaw is not supported here).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np
from scipy import ndimage

from .config import FloatArray, GridMap


class Grid:
    def __init__(self, m: GridMap) -> None:
        self.map = m
        self.occ = np.asarray(m.occupied, bool)
        self.res = float(m.resolution)
        self.x0, self.y0 = float(m.origin[0]), float(m.origin[1])
        self.h, self.w = self.occ.shape

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d.pop("distance", None)  # cached tables are rebuilt on demand, not pickled
        d.pop("_fields", None)
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)

    def to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) integer indices of world points (n, 2); may fall outside the grid."""
        xy = np.atleast_2d(xy)
        col = np.floor((xy[:, 0] - self.x0) / self.res).astype(int)
        row = self.h - 1 - np.floor((xy[:, 1] - self.y0) / self.res).astype(int)
        return row, col

    def occupied_at(self, xy: np.ndarray) -> np.ndarray:
        row, col = self.to_cell(xy)
        inside = (row >= 0) & (row < self.h) & (col >= 0) & (col < self.w)
        out = np.zeros(len(row), bool)
        out[inside] = self.occ[row[inside], col[inside]]
        return out

    def cast(self, origin: np.ndarray, bearing: float, max_range: float | None = None) -> float:
        """Distance to the first occupied cell along `bearing` (exact cell-boundary crossing, DDA); inf
        if none within `max_range` or the map."""
        ox = (origin[0] - self.x0) / self.res
        oy = (origin[1] - self.y0) / self.res
        dx, dy = np.cos(bearing), np.sin(bearing)
        cx, cy = int(np.floor(ox)), int(np.floor(oy))
        step_x, step_y = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
        tx = ((cx + (step_x > 0)) - ox) / dx if dx != 0 else np.inf
        ty = ((cy + (step_y > 0)) - oy) / dy if dy != 0 else np.inf
        ddx = abs(1 / dx) if dx != 0 else np.inf
        ddy = abs(1 / dy) if dy != 0 else np.inf
        limit = (max_range / self.res) if max_range else np.inf
        t = 0.0
        while t <= limit:
            if tx < ty:
                t, cx, tx = tx, cx + step_x, tx + ddx
            else:
                t, cy, ty = ty, cy + step_y, ty + ddy
            if not (0 <= cx < self.w and 0 <= cy < self.h):
                return np.inf
            if self.occ[self.h - 1 - cy, cx]:
                return t * self.res if t <= limit else np.inf
        return np.inf

    @cached_property
    def distance(self) -> FloatArray:
        """Distance (m) from each cell centre to the nearest occupied cell."""
        if not self.occ.any():
            return np.full(self.occ.shape, np.inf)
        return np.asarray(ndimage.distance_transform_edt(~self.occ), float) * self.res

    def field_table(self, sigma: float) -> FloatArray:
        """exp(-dist^2 / 2 sigma^2) per cell, flattened, with a trailing 0 for points off the map (cached)."""
        tables: dict[float, FloatArray] = self.__dict__.setdefault("_fields", {})
        t = tables.get(sigma)
        if t is None:
            t = tables[sigma] = np.append(np.exp(-0.5 * (self.distance / sigma) ** 2).ravel(), 0.0)
        return t

    def field(self, xy: FloatArray, sigma: float) -> FloatArray:
        """The likelihood field exp(-dist^2 / 2 sigma^2) at world points (0 outside the map)."""
        xy = np.atleast_2d(xy)
        col = np.floor((xy[:, 0] - self.x0) / self.res).astype(np.int64)
        row = self.h - 1 - np.floor((xy[:, 1] - self.y0) / self.res).astype(np.int64)
        inside = (row >= 0) & (row < self.h) & (col >= 0) & (col < self.w)
        idx = np.where(inside, row * self.w + col, self.h * self.w)
        return np.asarray(self.field_table(sigma)[idx], float)


def markov_map(
    shape: tuple[int, int],
    rng: np.random.Generator,
    p_continue: float = 0.8,
    p_below: float = 0.45,
    p_start: float = 0.001,
    resolution: float = 1.0,
) -> GridMap:
    """Objects on a rectangular grid from a homogeneous one-step Markov chain (the seed's scenario
    generator): along each row a cell is occupied with `p_continue` after an occupied cell and
    `p_start` after a free one; under an occupied cell the chance is at least `p_below`, so objects
    have height as well as length."""
    h, w = shape
    occ = np.zeros(shape, bool)
    for r in range(h):
        u = rng.random(w)
        above = occ[r - 1] if r else np.zeros(w, bool)
        prev = False
        for c in range(w):
            p = p_continue if prev else p_start
            if above[c]:
                p = max(p, p_below)
            prev = occ[r, c] = u[c] < p
    return GridMap(occ, resolution, (0.0, 0.0, 0.0))
