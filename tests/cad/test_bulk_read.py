"""The cheaper forms behind feature extraction give the answers of the plain forms they replace."""

import numpy as np
import pytest

from cadloc.cad.planes import PlaneGroup, _beyond


def _group(normal: np.ndarray, point: np.ndarray) -> PlaneGroup:
    return PlaneGroup(normal, point, 1.0, (), (), ())


def _plain_beyond(points: np.ndarray, groups: list[PlaneGroup], tol: float) -> list[bool]:
    """The test `_beyond` screens: each plane on its own, over all the points."""
    return [bool((points @ g.normal).max() > float(g.normal @ g.point) + tol) for g in groups]


@pytest.mark.parametrize("tol", [0.0, 1e-6, 0.3])
def test_the_screened_supporting_plane_test_is_the_plain_test(tol):
    rng = np.random.default_rng(7)
    points = rng.normal(size=(2001, 3)) * 0.05 + 0.01
    normals = rng.normal(size=(60, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    normals = np.vstack([normals, np.eye(3), -np.eye(3)])
    groups = []
    for k, n in enumerate(normals):
        values = points @ n
        # planes through the outermost point (the plain test's own maximum: the threshold's edge),
        # through a point not in the screen's sample, further out than all points, and well inside
        top = points[int(np.argmax(values))]
        groups.append(_group(n, top - tol * n))
        groups.append(_group(n, top))
        groups.append(_group(n, points[8 * k + 3]))
        groups.append(_group(n, top + (0.01 + tol) * n))
        groups.append(_group(n, np.zeros(3)))
    assert _beyond(points, groups, tol) == _plain_beyond(points, groups, tol)
    # the edge cases are there: planes just supporting, planes clearly beyond
    assert any(_plain_beyond(points, groups, tol)) and not all(_plain_beyond(points, groups, tol))


def test_the_screened_test_on_a_few_points_and_no_planes():
    points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    up = np.array([0.0, 0.0, 1.0])
    groups = [_group(up, np.array([0.0, 0.0, 1.0])), _group(up, np.array([0.0, 0.0, 0.5]))]
    assert _beyond(points, groups, 1e-9) == _plain_beyond(points, groups, 1e-9) == [False, True]
    assert _beyond(points, [], 1e-9) == []


def test_the_planar_outline_table_of_the_segment_probe_is_the_plain_one():
    from cadloc.cad.brep import SegmentProbe, brep_records
    from cadloc.cad.geometry import perpendicular_basis

    from .builders import plate_with_holes

    shape = plate_with_holes().wrapped
    rec = brep_records(shape)
    probe = SegmentProbe(shape, rec)
    planes = [f for f in rec.faces if f.kind == "plane"]
    assert any(sum(len(lp.points) >= 3 for lp in f.loops) > 1 for f in planes)  # faces with holes among them
    for f in planes:
        u, v = perpendicular_basis(f.normal)
        loops = [np.column_stack([lp.points @ u, lp.points @ v]) for lp in f.loops if len(lp.points) >= 3]
        plain = np.vstack([np.hstack([lp, np.roll(lp, -1, axis=0)]) for lp in loops]) if loops else np.zeros((0, 4))
        ou, ov, edges = probe._loops2d(f)
        assert np.array_equal(ou, u) and np.array_equal(ov, v)
        assert edges.shape == plain.shape and np.array_equal(edges, plain)


def _plain_cluster_lines(points: np.ndarray, directions: np.ndarray, tol: float) -> np.ndarray:
    """`cluster_lines` over every row of every block (the form before rows already labelled were left out)."""
    from cadloc.cad.geometry import ANGLE_TOL, _gram

    n = len(points)
    labels = -np.ones(n, dtype=int)
    p, d = np.asarray(points, dtype=float), np.asarray(directions, dtype=float)
    d = d / np.linalg.norm(d, axis=1)[:, None]
    cos_tol = np.sqrt(1.0 - ANGLE_TOL**2)
    sq = np.einsum("ij,ij->i", p, p)
    free = np.ones(n, dtype=bool)
    next_label = 0
    for lo in range(0, n, 128):
        rows = slice(lo, min(n, lo + 128))
        pi, di = p[rows], d[rows]
        along = _gram(di, p) - np.einsum("ij,ij->i", pi, di)[:, None]
        dist2 = sq[rows, None] + sq[None, :] - 2.0 * _gram(pi, p) - along**2
        coincide = (np.abs(_gram(di, d)) > cos_tol) & (dist2 < tol * tol)
        for k in range(coincide.shape[0]):
            if not free[lo + k]:
                continue
            same = coincide[k] & free
            labels[same] = next_label
            free &= ~same
            next_label += 1
    return labels


@pytest.mark.parametrize("n", [5, 130, 400])
def test_line_clusters_leaving_out_labelled_rows_are_the_plain_ones(n):
    from cadloc.cad.geometry import cluster_lines

    rng = np.random.default_rng(n)
    base_p, base_d = rng.normal(size=(max(2, n // 6), 3)), rng.normal(size=(max(2, n // 6), 3))
    base_d[: len(base_d) // 2] = [0.0, 0.0, 1.0]  # many parallel lines, as holes in a plate
    pick = rng.integers(0, len(base_p), n)
    d = base_d[pick] * rng.choice([-1.0, 1.0], n)[:, None]  # either sense
    p = base_p[pick] + rng.normal(size=(n, 1)) * d + rng.normal(size=(n, 3)) * 1e-7  # along the line, jittered
    labels = cluster_lines(p, d, 1e-6)
    assert np.array_equal(labels, _plain_cluster_lines(p, d, 1e-6))
    assert labels.max() + 1 < n  # lines did coincide
