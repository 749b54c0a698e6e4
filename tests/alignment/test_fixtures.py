"""The JSON feature fixtures still match what the builders and the extractor give (kernel needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .fixtures import build, load


def _inertia(mass: dict) -> np.ndarray:
    axes, moments = np.asarray(mass["principal_axes"]), np.asarray(mass["principal_moments"])
    return axes.T @ np.diag(moments) @ axes


def _close(a: object, b: object, where: str = "") -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        assert set(a) == set(b), where
        skip = {"id", "mesh"}  # ids carry the STEP file's hash; meshes are compared by size
        if "principal_axes" in a:
            # Equal moments (a pin about its axis) leave their axes free within their plane: compare the
            # inertia tensor the axes and moments make, which is unique.
            skip.add("principal_axes")
            scale = max(float(np.max(np.abs(a["principal_moments"]))), 1e-30)
            assert np.allclose(_inertia(a), _inertia(b), rtol=0.0, atol=1e-7 * scale), where
        for k in a:
            if k not in skip:
                _close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, int | float) and isinstance(b, int | float), where
        assert math.isclose(a, b, rel_tol=1e-7, abs_tol=1e-9), (where, a, b)
    else:
        assert a == b, (where, a, b)


@pytest.mark.parametrize("which", ["parts", "cranfield"])
def test_fixtures_are_what_the_builders_give(which):
    pytest.importorskip("OCP")
    fresh, stored = build(which), load(which)
    assert set(fresh) == set(stored)
    for name, pf in fresh.items():
        _close(pf.to_dict(), stored[name].to_dict(), name)
        assert pf.mesh is not None and stored[name].mesh is not None
        assert len(pf.mesh.triangles) == len(stored[name].mesh.triangles), name
