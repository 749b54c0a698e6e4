"""Mass properties of a solid (uniform density) from its face integrals, in metres."""

from __future__ import annotations

import numpy as np

from .brep import BrepRecords
from .integrals import volume_moments
from .model import MassProperties
from .step_import import MM

#: principal moments closer than this (relative to the largest) are equal: their axes are a free choice
DEGENERATE = 1e-8


def _canonical_pair(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal axes of the plane normal to `normal`: the part axis (x, y, then z on a tie)
    that lies most in the plane, projected onto it, and the normal crossed with it."""
    n = normal / np.linalg.norm(normal)
    projected = np.eye(3) - np.outer(np.eye(3) @ n, n)
    lengths = np.linalg.norm(projected, axis=1)
    k = int(np.flatnonzero(lengths >= lengths.max() - 1e-9)[0])
    p = projected[k] / lengths[k]
    return p, np.cross(n, p)


def mass_properties(rec: BrepRecords) -> MassProperties:
    """Volume (m^3), centre of mass (m), principal axes and moments (m^5) of the solid bounded by
    `rec`'s faces, from their integrals (`cad.integrals`: divergence theorem over the closed shell).

    Principal axes are rows, sorted by ascending second moment, each with its largest component
    positive, the third completing a right-handed frame. Where moments are equal (to `DEGENERATE`
    relative: a part symmetric about an axis, or a cube) the axes in that plane are not defined by the
    inertia: they are then chosen from the part's own x, y and z axes (`_canonical_pair`), so that
    rounding noise does not turn them.
    """
    volume, first, second = volume_moments(rec.integrals)  # mm^3, mm^4, mm^5 about rec.reference
    c = first / volume
    central = second - volume * np.outer(c, c)  # second moments of volume about the centre of mass
    inertia = (np.trace(central) * np.eye(3) - central) * MM**5
    moments, vectors = np.linalg.eigh(inertia)
    axes = vectors.T.copy()
    tol = DEGENERATE * float(np.abs(moments).max())
    low, high = moments[1] - moments[0] <= tol, moments[2] - moments[1] <= tol
    if low and high:
        axes = np.eye(3)
    elif low:
        axes[0], axes[1] = _canonical_pair(axes[2])
    elif high:
        axes[1], axes[2] = _canonical_pair(axes[0])
    for k in range(2):
        if axes[k][np.argmax(np.abs(axes[k]))] < 0:
            axes[k] = -axes[k]
    axes[2] = np.cross(axes[0], axes[1])
    return MassProperties(abs(volume) * MM**3, (c + rec.reference) * MM, axes, moments)
