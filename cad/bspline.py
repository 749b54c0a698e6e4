"""B-spline basis functions in numpy, vectorised over many parameters (The NURBS Book, A2.1-A2.3).

`knots` is the flat (clamped or not) knot vector, `degree` p; a parameter t belongs to the span i with
knots[i] <= t < knots[i + 1] (the last span for the end), where the p + 1 basis functions N_{i-p..i}
are the only non-zero ones. No kernel here: the kernel's curves and surfaces arrive as poles, weights
and knots.
"""

from __future__ import annotations

import numpy as np


def basis(knots: np.ndarray, degree: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For parameters t (n,): the first non-zero basis index (n,), the p + 1 non-zero basis values
    (n, p + 1) and their first derivatives (n, p + 1).

    The triangle of A2.2 vectorised over its rows as well as over t: the differences t - u[span + 1 - j]
    and u[span + j] - t are gathered once, and the derivatives (A2.3, first order) reuse the last
    row's quotients, whose denominators are the same."""
    first, values, deriv = basis_rows(knots, degree, t)
    return first, values.T, deriv.T


def basis_rows(knots: np.ndarray, degree: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`basis` with the values and derivatives as rows, (p + 1, n) each (C-contiguous: a caller that
    lays them out otherwise copies them once)."""
    u = np.asarray(knots, dtype=float)
    t = np.asarray(t, dtype=float)
    p = degree
    n_basis = len(u) - p - 1
    n = len(t)
    if p == 0:
        span = np.searchsorted(u, t, side="right") - 1
        np.maximum(span, p, out=span)  # (np.clip costs more than both, on arrays this short)
        np.minimum(span, n_basis - 1, out=span)
        return span, np.ones((1, n)), np.zeros((1, n))
    j = np.arange(1, p + 1)[:, None]
    if n_basis == p + 1:
        # one polynomial piece (a Bezier segment): every span is p, and the knots it takes are
        # the same for every t
        span = np.full(n, p)
        values, deriv = _triangle_rows(t - u[p + 1 - j], u[p + j] - t, p)
        return span - p, values, deriv
    span = np.searchsorted(u, t, side="right") - 1
    np.maximum(span, p, out=span)
    np.minimum(span, n_basis - 1, out=span)
    values, deriv = _triangle_rows(t - u[span + 1 - j], u[span + j] - t, p)
    return span - p, values, deriv


def _triangle(left: np.ndarray, right: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """The p + 1 non-zero basis values and first derivatives (n, p + 1) from the knot differences
    left[j - 1] = t - u[span + 1 - j] and right[j - 1] = u[span + j] - t, (p, n) each."""
    values, deriv = _triangle_rows(left, right, p)
    return values.T, deriv.T


def _triangle_rows(left: np.ndarray, right: np.ndarray, p: int) -> tuple[np.ndarray, np.ndarray]:
    """`_triangle` with the values and derivatives as rows, (p + 1, n) each."""
    n = left.shape[1]
    values = np.ones((1, n))
    temp = values
    for k in range(1, p + 1):
        r, lft = right[:k], left[k - 1 :: -1]  # right[r + 1] and left[k - r] for r = 0..k-1
        denom = r + lft
        if denom.all():  # no repeated knot in the way: a plain division
            temp = values / denom
        else:
            temp = np.divide(values, denom, out=np.zeros_like(denom), where=denom != 0)
        values = np.empty((k + 1, n))
        np.multiply(r, temp, out=values[:k])
        values[k] = 0.0
        values[1:] += lft * temp
    deriv = np.empty((p + 1, n))
    deriv[1:] = temp
    deriv[0] = 0.0
    deriv[:-1] -= temp
    deriv *= p
    return values, deriv


def curve(
    knots: np.ndarray, degree: int, poles: np.ndarray, t: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, d) and first derivatives (n, d) of a B-spline curve with `poles` (m, d), rational
    with `weights` (m,) when given."""
    first, values, deriv = basis(knots, degree, t)
    idx = first[:, None] + np.arange(degree + 1)[None, :]
    ctrl = poles if weights is None else np.column_stack([poles * weights[:, None], weights])
    near = ctrl[idx]  # the poles of each parameter's span, (n, p + 1, d): gathered once
    h = np.einsum("nr,nrd->nd", values, near)
    dh = np.einsum("nr,nrd->nd", deriv, near)
    if weights is None:
        return h, dh
    pts = h[:, :-1] / h[:, -1:]
    return pts, (dh[:, :-1] - pts * dh[:, -1:]) / h[:, -1:]


class CurveTable:
    """Many B-spline curves of one degree, evaluated together: the same values, to the bit, as `curve`
    on each of them. Knot vectors are padded with +inf (no parameter reaches past them), poles with
    zeros; rational curves carry their poles in homogeneous form (w x, w y, w).

    `knots`: the curves' flat knot vectors; `poles` (m_i, d) each; `weights` (m_i,) each, or None for
    a polynomial curve (all alike in one table)."""

    def __init__(
        self, knots: list[np.ndarray], degree: int, poles: list[np.ndarray], weights: list[np.ndarray] | None
    ) -> None:
        self.degree = degree
        self.rational = weights is not None
        width = max(len(k) for k in knots)
        self.knots = np.full((len(knots), width), np.inf)
        for row, k in zip(self.knots, knots, strict=True):
            row[: len(k)] = k
        self.n_basis = np.array([len(k) - degree - 1 for k in knots])
        self._rows = [np.asarray(k, dtype=float) for k in knots]
        ctrl = (
            poles
            if weights is None
            else [np.column_stack([q * w[:, None], w]) for q, w in zip(poles, weights, strict=True)]
        )
        self.ctrl = np.zeros((len(ctrl), max(len(c) for c in ctrl), ctrl[0].shape[1]))
        for row, c in zip(self.ctrl, ctrl, strict=True):
            row[: len(c)] = c

    def __call__(self, rows: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (n, d) and first derivatives (n, d) of curve rows[i] at t[i], (n,) each."""
        p = self.degree
        span = self._spans(rows, t)
        np.maximum(span, p, out=span)
        np.minimum(span, self.n_basis[rows] - 1, out=span)
        n = len(t)
        if p == 0:
            values, deriv = np.ones((n, 1)), np.zeros((n, 1))
        else:
            j = np.arange(1, p + 1)[:, None]
            u, at = self.knots, rows[None, :]
            values, deriv = _triangle(t - u[at, span + 1 - j], u[at, span + j] - t, p)
        idx = (span - p)[:, None] + np.arange(p + 1)[None, :]
        near = self.ctrl[rows[:, None], idx]  # (n, p + 1, d)
        h = np.einsum("nr,nrd->nd", values, near)
        dh = np.einsum("nr,nrd->nd", deriv, near)
        if not self.rational:
            return h, dh
        pts = h[:, :-1] / h[:, -1:]
        return pts, (dh[:, :-1] - pts * dh[:, -1:]) / h[:, -1:]

    def _spans(self, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        """`searchsorted(knots, t, side="right") - 1` in each parameter's own curve: one search per
        run of equal rows (the callers pass them grouped), not a comparison with every padded knot."""
        if not len(t):
            return np.zeros(0, dtype=np.int64)
        order = None
        if np.any(rows[1:] < rows[:-1]):
            order = np.argsort(rows, kind="stable")
            rows, t = rows[order], t[order]
        starts = np.flatnonzero(np.concatenate([[True], rows[1:] != rows[:-1]]))
        ends = np.append(starts[1:], len(rows))
        span = np.empty(len(t), dtype=np.int64)
        for r, a, b in zip(rows[starts].tolist(), starts.tolist(), ends.tolist(), strict=True):
            span[a:b] = np.searchsorted(self._rows[r], t[a:b], side="right")
        span -= 1
        if order is None:
            return span
        out = np.empty_like(span)
        out[order] = span
        return out
