"""cadloc.alignment: correct noisy observed part poses by the mates the CAD and the sequence allow.

Works on plain numpy data only (features from `cadloc.cad.model`); nothing here imports the kernel.
Entry points: `correct` (one observation of an assembly), `compile_plan` / `correct_planned` (compile
an assembly once, correct many observations of it), `Assembly` / `parse_poses` (the contract's
documents), `NoiseModel` (the vision noise the likelihood is built on).
"""

from .correction import correct, correct_many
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
from .options import CorrectionOptions
from .plan import AssemblyPlan, compile_plan, correct_planned, correct_planned_many

__all__ = [
    "AlignmentError",
    "Assembly",
    "AssemblyPlan",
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
    "compile_plan",
    "correct",
    "correct_many",
    "correct_planned",
    "correct_planned_many",
    "noise_model",
    "parse_poses",
]
