"""The cheaper bookkeeping behind `brep_records` and `extract_document` gives what the plain one gives:
pieces of an array as `np.split` cuts them, the straightness test of a pcurve's poles, the faces of each
edge; and the cyclic garbage collector is paused only while extracting."""

import gc

import numpy as np
import pytest

from cadloc.cad import features
from cadloc.cad.brep import _pieces, _straight
from cadloc.cad.step_import import StepDocument


@pytest.mark.parametrize("counts", [[3], [0, 2, 0, 5, 1], [1] * 7, [4, 0]])
def test_pieces_are_those_of_np_split(counts):
    a = np.arange(2 * sum(counts), dtype=float).reshape(-1, 2)
    ours = _pieces(a, counts)
    theirs = np.split(a, np.cumsum(counts)[:-1])
    assert len(ours) == len(theirs) == len(counts)
    for x, y in zip(ours, theirs, strict=True):
        assert x.shape == y.shape and np.array_equal(x, y)
    assert _pieces(a, np.array(counts))[-1].shape == theirs[-1].shape


def _straight_reference(poles: list[tuple[float, float]], tol: float = 1e-12) -> bool:
    (x0, y0), (x1, y1) = poles[0], poles[-1]
    dx, dy = x1 - x0, y1 - y0
    length = float(np.hypot(dx, dy))
    xs, ys = [p[0] for p in poles], [p[1] for p in poles]
    extent = max(max(xs) - min(xs), max(ys) - min(ys))
    if length <= tol * max(extent, 1.0):
        return False
    off = max(abs((x - x0) * dy - (y - y0) * dx) / length for x, y in poles)
    return off <= tol * max(extent, 1.0)


def test_straight_poles_are_told_as_before():
    rng = np.random.default_rng(5)
    cases = [[(0.0, 0.0), (1.0, 1.0)], [(0.0, 0.0), (0.0, 0.0)], [(1.0, 2.0), (1.0, 2.0), (1.0, 2.0)]]
    for n in (3, 4, 8):
        t = np.sort(rng.random(n))
        cases.append([(float(3 * x + 1), float(-2 * x + 5)) for x in t])  # on a line, to rounding
        cases.append([(float(x), float(x * x)) for x in t])  # not
        wobble = [(float(3 * x + 1), float(-2 * x + 5)) for x in t]
        wobble[n // 2] = (wobble[n // 2][0], wobble[n // 2][1] + 1e-9)  # just off the line
        cases.append(wobble)
    told = [_straight(c) for c in cases]
    assert told == [_straight_reference(c) for c in cases]
    assert True in told and False in told


def test_the_cyclic_gc_is_paused_while_extracting_and_restored(monkeypatch):
    seen = []

    def extract(shape, options):
        seen.append(gc.isenabled())
        raise RuntimeError("odd geometry")

    monkeypatch.setattr(features, "extract_shape", extract)
    doc = StepDocument("0" * 64, "mm", [features.StepInstance("0", "p", "p", None, None, 1)])  # type: ignore[arg-type]
    assert gc.isenabled()
    with pytest.raises(features.FeatureExtractionError):
        features.extract_document(doc, "x.stp")
    assert seen == [False] and gc.isenabled()
    gc.disable()
    try:
        with features.cyclic_gc_paused():
            pass
        assert not gc.isenabled()  # left as it was
    finally:
        gc.enable()


def test_each_edge_lists_the_faces_whose_loops_hold_it_once_in_face_order():
    from build123d import Box, Cylinder

    from cadloc.cad.brep import brep_records

    from .builders import plate_with_holes

    for shape in (plate_with_holes(), Cylinder(5.0, 12.0), Box(3.0, 4.0, 5.0)):
        rec = brep_records(shape.wrapped)
        expected: dict[int, list[int]] = {e.index: [] for e in rec.edges}
        for f in rec.faces:
            for e in sorted({e for lp in f.loops for e in lp.edges}):
                expected[e].append(f.index)
        assert {e.index: e.faces for e in rec.edges} == expected
        if isinstance(shape, Cylinder):  # its seam: one edge twice in the side face's loop, that face once
            seam = [e for f in rec.faces for lp in f.loops for e in set(lp.edges) if lp.edges.count(e) == 2]
            (side,) = [f.index for f in rec.faces if f.kind == "cylinder"]
            assert len(seam) == 1 and expected[seam[0]] == [side]
