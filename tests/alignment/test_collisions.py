"""The fast collision test against the reference's: the same verdict at poses from apart to deep in,
and the plain-float box test against the separating axis test in numpy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cadloc.alignment import feasibility
from cadloc.alignment.feasibility import Collider, Collisions, CollisionShape, _obb_separated
from cadloc.alignment.mates import Placed
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.parts import PartGeometry


def _sat_numpy(a: Placed, sa: CollisionShape, b: Placed, sb: CollisionShape) -> bool:
    """The 15-axis separating axis test, vectorised (the form the plain-float one replaced)."""
    r = a.matrix.T @ b.matrix
    t = a.matrix.T @ (b.position + b.matrix @ sb.center - a.position) - sa.center
    ar = np.abs(r) + 1e-12
    ha, hb = sa.half, sb.half
    if (np.abs(t) > ha + ar @ hb).any() or (np.abs(t @ r) > ha @ ar + hb).any():
        return True
    i1, i2 = np.array([1, 2, 0]), np.array([2, 0, 1])
    lhs = np.abs(t[i2][:, None] * r[i1] - t[i1][:, None] * r[i2])
    rhs = (
        ha[i1][:, None] * ar[i2] + ha[i2][:, None] * ar[i1] + hb[i1][None, :] * ar[:, i2] + hb[i2][None, :] * ar[:, i1]
    )
    return bool((lhs > rhs).any())


@pytest.mark.parametrize("fine", [True, False], ids=["fine-grids", "coarse-grid-only"])
@pytest.mark.parametrize(
    "pair", [("face_plate", "shaft"), ("face_plate", "round_peg"), ("pendulum", "separator"), ("square_peg", "shaft")]
)
def test_fast_verdicts_are_the_reference_depths(cranfield_features, pair, fine, monkeypatch):
    if not fine:  # one fine cell per coarse cell: the coarse grid, then the mesh
        monkeypatch.setattr(feasibility, "FINE_CELL", 1.0)
    else:  # every coarse cell refined the first time it leaves a point unsure
        monkeypatch.setattr(feasibility, "FINE_RENT", 0.0)
    pen = CorrectionOptions().penetration
    ga, gb = PartGeometry(cranfield_features[pair[0]]), PartGeometry(cranfield_features[pair[1]])
    sa, sb = CollisionShape(ga), CollisionShape(gb)
    fast, ref = Collisions(), Collider()
    rng = np.random.default_rng(11)
    b = Placed("b", gb, Rotation.identity(), np.zeros(3))
    verdicts = []
    for k in range(60):
        # upright or tumbled, from the other's centre out past its bounding sphere
        rot = (
            Rotation.from_rotvec([0.0, 0.0, rng.uniform(0, 2 * np.pi)]) if k % 2 else Rotation.random(random_state=rng)
        )
        pos = sb.com + rng.normal(0, 1, 3) * (sa.radius + sb.radius) * rng.uniform(0.05, 0.7)
        a = Placed("a", ga, rot, pos)
        want = ref.depth(a, b) > pen
        assert fast.penetrates(a, sa, b, sb, pen) == want, k
        assert fast.penetrates(a, sa, b, sb, pen) == want, k  # the cached verdict
        verdicts.append(want)
    assert any(verdicts) and not all(verdicts)  # the poses reach both verdicts
    assert fast.hits == len(verdicts)  # the repeats were cached
    if fine:
        assert any(s._fine is not None and len(s._fine[1]) for s in (sa, sb))  # some cells were refined
    else:
        assert fast.tests > 0  # some needed the mesh


def test_plain_float_boxes_are_the_numpy_separating_axis_test(cranfield_features):
    geoms = {n: PartGeometry(cranfield_features[n]) for n in ("face_plate", "shaft", "pendulum", "square_peg")}
    shapes = {n: CollisionShape(g) for n, g in geoms.items()}
    rng = np.random.default_rng(4)
    names = sorted(geoms)
    separated = 0
    for _ in range(400):
        na, nb = rng.choice(names, 2)
        a = Placed("a", geoms[na], Rotation.random(random_state=rng), rng.normal(0, 0.15, 3))
        b = Placed("b", geoms[nb], Rotation.random(random_state=rng), rng.normal(0, 0.15, 3))
        got = _obb_separated(a, shapes[na], b, shapes[nb])
        assert got == _sat_numpy(a, shapes[na], b, shapes[nb])
        separated += got
    assert 0 < separated < 400


def test_the_samples_near_a_part_are_exactly_those_inside_its_box_and_sphere(cranfield_features):
    """`Collisions._near_t`, its clusters and its tests on whole rows, against every sample moved one by one:
    the same samples (inside the other's box, with 1e-9 m of slack, and inside its bounding sphere), in the
    same order."""
    names = ("face_plate", "shaft", "pendulum", "square_peg", "round_peg", "separator")
    geoms = {n: PartGeometry(cranfield_features[n]) for n in names}
    shapes = {n: CollisionShape(g) for n, g in geoms.items()}
    rng = np.random.default_rng(12)
    seen = {"empty": 0, "some": 0, "all": 0}
    for k in range(120):
        nx, ny = rng.choice(names, 2)
        sx, sy = shapes[nx], shapes[ny]
        y = Placed(ny, geoms[ny], Rotation.random(random_state=rng), rng.normal(0, 0.05, 3))
        spread = (sx.radius + sy.radius) * rng.uniform(0.0, 1.2)
        x = Placed(nx, geoms[nx], Rotation.random(random_state=rng), y.position + rng.normal(0, 1, 3) * spread)
        got = Collisions._near_t(x, sx, y, sy)
        m = y.matrix.T @ x.matrix
        t = y.matrix.T @ (x.position - y.position)
        pts = m @ sx.samples.T + t[:, None]  # every sample, in y's frame
        inside = np.ones(pts.shape[1], dtype=bool)
        for i in range(3):
            inside &= np.abs(pts[i] - sy.center[i]) <= sy.half[i] + 1e-9
        d = [pts[i] - sy.com[i] for i in range(3)]
        inside &= d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= sy.radius**2
        want = pts[:, inside]
        assert got.shape == want.shape, k
        # the same samples in the same order (a product of another size may round an ulp apart)
        assert np.allclose(got, want, rtol=0, atol=1e-15), k
        seen["empty" if not inside.any() else "all" if inside.all() else "some"] += 1
    assert seen["empty"] and seen["some"]  # poses apart and overlapping


@pytest.mark.parametrize("name", ["face_plate", "shaft", "pendulum"])
def test_fine_grids_bound_the_exact_signed_distance(cranfield_features, name, monkeypatch):
    """Points about the part's surface (its samples moved up to 3 mm): `classify_t` through the fine
    grids never leaves out a point deeper than the allowed depth and says "deeper" only when one is; and
    of the points 1 to 3 mm off the surface (a neighbour's samples near it, as placed parts lie), which
    the coarse grid's cells of a few mm leave unsure, it leaves far fewer unsure."""
    import pickle

    monkeypatch.setattr(feasibility, "FINE_RENT", 0.0)  # each coarse cell refined when first needed
    pen = CorrectionOptions().penetration
    shape = CollisionShape(PartGeometry(cranfield_features[name]))
    rng = np.random.default_rng(5)
    coarse_unsure = fine_unsure = 0
    for k in range(30):
        pts = shape.samples[rng.integers(0, len(shape.samples), 200)] + rng.uniform(-3e-3, 3e-3, (200, 3))
        exact = shape._exact_signed(pts)
        if k % 2:  # 1 mm or more outside: none deeper than allowed
            pts, exact = pts[exact >= 1e-3], exact[exact >= 1e-3]
        for _ in range(2):
            deep, maybe = shape.classify_t(np.ascontiguousarray(pts.T), pen)
            assert not deep or bool((exact < -pen).any()), k  # "deeper" only when a point is
            if not deep:
                kept = {tuple(p) for p in maybe.T.tolist()}
                assert all(tuple(p) in kept for p in pts[exact < -pen].tolist()), k  # no deep point left out
        if k % 2:
            assert not deep
            fine_unsure += maybe.shape[1]
            with pytest.MonkeyPatch.context() as m:
                m.setattr(feasibility, "FINE_CELL", 1.0)
                coarse_unsure += shape.classify_t(np.ascontiguousarray(pts.T), pen)[1].shape[1]
    assert coarse_unsure > 100 and fine_unsure < coarse_unsure / 5
    assert shape._fine is not None and 0 < len(shape._fine[1]) <= feasibility.FINE_CELLS
    again = pickle.loads(pickle.dumps(shape))
    assert again._fine is None and again._grid is not None  # the fine grids are each process's own


def test_a_coarse_cell_is_refined_once_it_has_left_as_many_points_unsure_as_refining_it_takes(cranfield_features):
    """The rent-or-buy rule: points 1 to 3 mm off the plate that its coarse grid leaves unsure, all in one
    coarse cell, asked about in sets of 10: the cell stays coarse (its points go to the mesh) until they
    have cost the mesh f^3 points (each query counted as its points and _CALL_POINTS more), then it is
    refined and proves most of them clear."""
    pen = CorrectionOptions().penetration
    shape = CollisionShape(PartGeometry(cranfield_features["face_plate"]))
    origin, cell, sd = shape.bound()
    f = shape._divisions()
    assert f > 1
    rng = np.random.default_rng(2)
    pts = shape.samples[rng.integers(0, len(shape.samples), 4000)] + rng.uniform(-3e-3, 3e-3, (4000, 3))
    exact = shape._exact_signed(pts)
    pts = pts[(exact > 1e-3) & (exact < 3e-3)]
    with pytest.MonkeyPatch.context() as m:  # those the coarse grid leaves unsure (off its supporting planes)
        m.setattr(feasibility, "FINE_CELL", 1.0)
        pts = shape.classify_t(np.ascontiguousarray(pts.T), pen)[1].T
    cells = np.floor((pts - origin) / cell).astype(np.int64)
    ids, counts = np.unique(cells, axis=0, return_counts=True)
    one = pts[(cells == ids[np.argmax(counts)]).all(1)]  # the cell with the most of them
    flat = int(ids[np.argmax(counts)] @ [sd.shape[1] * sd.shape[2], sd.shape[2], 1])
    one = np.resize(one, (f**3 + 10, 3))  # the same points again, as further corrections ask
    left = 0
    for k in range(0, len(one), 10):
        _, maybe = shape.classify_t(np.ascontiguousarray(one[k : k + 10].T), pen)
        if left + 10 + feasibility._CALL_POINTS < f**3:  # not yet refined
            assert (
                maybe.shape[1] > 0
                and shape._fine is not None
                and shape._fine[0][flat] == -1 - left - 10 - feasibility._CALL_POINTS
            ), k
        left += 10 + feasibility._CALL_POINTS
    assert shape._fine[0][flat] >= 0  # refined
    _, maybe = shape.classify_t(np.ascontiguousarray(one.T), pen)
    assert maybe.shape[1] < len(one) / 5


def test_past_the_cap_the_cells_stay_coarse_and_their_points_unsure(cranfield_features, monkeypatch):
    """FINE_CELLS bounds a part's fine grids: the cells past it are not refined, and their points stay
    unsure (the mesh decides them), so the verdict does not change."""
    monkeypatch.setattr(feasibility, "FINE_RENT", 0.0)
    monkeypatch.setattr(feasibility, "FINE_CELLS", 2)
    pen = CorrectionOptions().penetration
    shape = CollisionShape(PartGeometry(cranfield_features["pendulum"]))
    rng = np.random.default_rng(8)
    pts = shape.samples[rng.integers(0, len(shape.samples), 400)] + rng.uniform(-3e-3, 3e-3, (400, 3))
    exact = shape._exact_signed(pts)
    pts = pts[exact > 1e-3]
    with pytest.MonkeyPatch.context() as m:
        m.setattr(feasibility, "FINE_CELL", 1.0)
        coarse = shape.classify_t(np.ascontiguousarray(pts.T), pen)[1]
    deep, maybe = shape.classify_t(np.ascontiguousarray(pts.T), pen)
    assert not deep and shape._fine is not None and len(shape._fine[1]) == 2
    origin, cell, sd = shape.bound()
    n1, n2 = sd.shape[1:]
    i = np.floor((coarse.T - origin) / cell).astype(np.int64)
    flat = (i[:, 0] * n1 + i[:, 1]) * n2 + i[:, 2]
    unrefined = shape._fine[0][flat] < 0
    assert unrefined.any()
    kept = {tuple(p) for p in maybe.T.tolist()}
    assert all(tuple(p) in kept for p in coarse.T[unrefined].tolist())  # past the cap: still unsure
