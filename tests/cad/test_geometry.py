"""Vector helpers of cad.geometry against their definitions."""

import numpy as np

from cadloc.cad.geometry import ANGLE_TOL, cluster_lines


def _brute_labels(p, d, tol):
    """The definition: each line joins the first earlier label's founding line it coincides with."""
    d = d / np.linalg.norm(d, axis=1)[:, None]
    labels = -np.ones(len(p), dtype=int)
    next_label = 0
    for i in range(len(p)):
        if labels[i] >= 0:
            continue
        for j in range(i, len(p)):
            r = p[j] - p[i]
            if (
                labels[j] < 0
                and np.linalg.norm(np.cross(d[i], d[j])) < ANGLE_TOL
                and np.linalg.norm(r - (r @ d[i]) * d[i]) < tol
            ):
                labels[j] = next_label
        next_label += 1
    return labels


def test_cluster_lines_matches_its_definition_across_blocks():
    rng = np.random.default_rng(7)
    n = 100
    base = rng.random((n, 3)) * 0.2
    dirs = rng.standard_normal((n, 3))
    # the same lines again: moved along themselves, reversed, or off by far less than tol; and some
    # off by more than tol, or turned by more than ANGLE_TOL
    p = np.vstack([base, base + 0.05 * dirs, base + 3e-8, base + 5e-6, base])
    d = np.vstack([dirs, -dirs, dirs, dirs, dirs + 1e-3 * rng.standard_normal((n, 3))])
    order = rng.permutation(len(p))  # coincident lines far apart in the list (several blocks)
    p, d = p[order], d[order]
    labels = cluster_lines(p, d, 1e-6)
    assert np.array_equal(labels, _brute_labels(p, d, 1e-6))
    assert labels.max() + 1 == 3 * n  # base (with its moved, reversed and near copies), far copies, turned ones
