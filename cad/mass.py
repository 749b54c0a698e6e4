"""Mass properties of a solid (uniform density) from the kernel, in metres."""

from __future__ import annotations

import numpy as np

from .model import MassProperties
from .step_import import MM


def mass_properties(shape) -> MassProperties:
    """Volume (m^3), centre of mass (m) and principal axes of a kernel shape (kernel units mm).

    Principal axes are rows, sorted by ascending second moment, each with its largest component
    positive, the third completing a right-handed frame.
    """
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    volume = props.Mass() * MM**3
    c = props.CentreOfMass()
    com = np.array([c.X(), c.Y(), c.Z()]) * MM
    m = props.MatrixOfInertia()  # about the centre of mass
    inertia = np.array([[m.Value(i, j) for j in (1, 2, 3)] for i in (1, 2, 3)]) * MM**5
    moments, vectors = np.linalg.eigh(inertia)
    axes = vectors.T.copy()
    for k in range(2):
        if axes[k][np.argmax(np.abs(axes[k]))] < 0:
            axes[k] = -axes[k]
    axes[2] = np.cross(axes[0], axes[1])
    return MassProperties(abs(volume), com, axes, moments)
