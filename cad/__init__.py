"""cadloc.cad: STEP import and the assembly-feature model (planes, holes, pegs, axes, symmetry).

The kernel (OCP) is used inside this package only; what leaves it is plain numpy data
(`PartFeatures` and friends in `cadloc.cad.model`).
"""

from .errors import (
    CadError,
    EmptyStepFile,
    FeatureExtractionError,
    KernelCrash,
    KernelMemoryError,
    KernelTimeout,
    NoSolidError,
    NotStepFile,
    StepFileNotFound,
    StepReadError,
    TruncatedStepFile,
)
from .model import (
    Axis,
    AxisLine,
    Counterbore,
    Countersink,
    MassProperties,
    Mesh,
    Opening,
    PartFeatures,
    Peg,
    Plane,
    PolygonalHole,
    Pose,
    RoundHole,
    Symmetry,
)

__all__ = [
    "Axis",
    "AxisLine",
    "CadError",
    "Counterbore",
    "Countersink",
    "EmptyStepFile",
    "FeatureExtractionError",
    "KernelCrash",
    "KernelMemoryError",
    "KernelTimeout",
    "MassProperties",
    "Mesh",
    "NoSolidError",
    "NotStepFile",
    "Opening",
    "PartFeatures",
    "Peg",
    "Plane",
    "PolygonalHole",
    "Pose",
    "RoundHole",
    "StepFileNotFound",
    "StepReadError",
    "Symmetry",
    "TruncatedStepFile",
]
