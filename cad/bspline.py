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
    (n, p + 1) and their first derivatives (n, p + 1)."""
    u = np.asarray(knots, dtype=float)
    t = np.asarray(t, dtype=float)
    p = degree
    n_basis = len(u) - p - 1
    span = np.clip(np.searchsorted(u, t, side="right") - 1, p, n_basis - 1)
    n = len(t)
    table = [np.ones((1, n))]  # table[j]: the j + 1 non-zero functions of degree j, (j + 1, n)
    for j in range(1, p + 1):
        rows = np.arange(j)
        left = t[None, :] - u[span[None, :] + 1 - (j - rows)[:, None]]  # left[j - r] for r = 0..j-1
        right = u[span[None, :] + rows[:, None] + 1] - t[None, :]  # right[r + 1]
        denom = right + left
        temp = np.divide(table[-1], denom, out=np.zeros((j, n)), where=denom != 0)
        cur = np.zeros((j + 1, n))
        cur[:j] += right * temp
        cur[1:] += left * temp
        table.append(cur)
    values = table[p].T
    if p == 0:
        return span - p, values, np.zeros_like(values)
    lower = table[p - 1]  # degree p - 1: the functions N_{span-p+1 .. span}
    deriv = np.zeros((p + 1, len(t)))
    for r in range(p + 1):
        k = span - p + r  # N_{k,p}' = p (N_{k,p-1} / (u[k+p] - u[k]) - N_{k+1,p-1} / (u[k+p+1] - u[k+1]))
        if r > 0:
            d = u[k + p] - u[k]
            deriv[r] += p * np.divide(lower[r - 1], d, out=np.zeros(len(t)), where=d != 0)
        if r < p:
            d = u[k + p + 1] - u[k + 1]
            deriv[r] -= p * np.divide(lower[r], d, out=np.zeros(len(t)), where=d != 0)
    return span - p, values, deriv.T


def curve(
    knots: np.ndarray, degree: int, poles: np.ndarray, t: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, d) and first derivatives (n, d) of a B-spline curve with `poles` (m, d), rational
    with `weights` (m,) when given."""
    first, values, deriv = basis(knots, degree, t)
    idx = first[:, None] + np.arange(degree + 1)[None, :]
    ctrl = poles if weights is None else np.column_stack([poles * weights[:, None], weights])
    h = np.einsum("nr,nrd->nd", values, ctrl[idx])
    dh = np.einsum("nr,nrd->nd", deriv, ctrl[idx])
    if weights is None:
        return h, dh
    pts = h[:, :-1] / h[:, -1:]
    return pts, (dh[:, :-1] - pts * dh[:, -1:]) / h[:, -1:]
