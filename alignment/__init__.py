"""cadloc.alignment: correct noisy observed part poses by the mates the CAD and the sequence allow.

Works on plain numpy data only (features from `cadloc.cad.model`); nothing here imports the kernel.
Entry points: `correct` (one observation of an assembly), `Assembly` / `parse_poses` (the contract's
documents), `NoiseModel` (the vision noise the likelihood is built on).
"""

from .correction import CorrectionOptions, correct
from .errors import (
    AlignmentError,
    BaseMounted,
    CyclicSequence,
    InvalidAssembly,
    InvalidNoise,
    InvalidPose,
    NoPathToBase,
    UnknownInstance,
    UnknownPart,
)
from .model import Assembly, Correction, Observation, PartCorrection, parse_poses
from .noise import NoiseModel, noise_model

__all__ = [
    "AlignmentError",
    "Assembly",
    "BaseMounted",
    "Correction",
    "CorrectionOptions",
    "CyclicSequence",
    "InvalidAssembly",
    "InvalidNoise",
    "InvalidPose",
    "NoPathToBase",
    "NoiseModel",
    "Observation",
    "PartCorrection",
    "UnknownInstance",
    "UnknownPart",
    "correct",
    "noise_model",
    "parse_poses",
]
