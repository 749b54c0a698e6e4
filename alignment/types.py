"""Array and geometry aliases shared by the alignment modules (shapes are in each docstring)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
Line = tuple[FloatArray, FloatArray]
"""A world or part-frame line: (point (3,), unit direction (3,))."""


def floats(x: object) -> FloatArray:
    """`x` as a float64 array (a view where it already is one)."""
    return np.asarray(x, dtype=np.float64)


MateKind = Literal["plane", "flush", "hole", "polygon"]
"""A mate: plane contact, flush planes, round fit (spin free), polygonal fit (orientation fixed)."""
Role = Literal["peg", "hole"]
Shape = Literal["round", "polygon"]
Status = Literal["corrected", "low_confidence", "infeasible", "unobserved"]
"""What a correction says of a part: placed with confidence, placed but unsure, not placed, not seen."""
Method = Literal["ours", "nearest"]
