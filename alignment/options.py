"""The options of a correction, and the named thresholds the correction works with.

Lengths in metres, angles in radians, log-likelihoods in nats.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .noise import NoiseModel, noise_model
from .types import Method, Status

__all__ = ["CorrectionOptions", "Method", "Status"]

LOG_LIKELIHOOD_CUTOFF = 40.0
"""Hypotheses whose log-likelihood is this far below the best feasible one are not tested for
feasibility: their posterior share is below exp(-40), about 4e-18."""

CONFIDENCE_TOLERANCE = 1e-7
"""Once a feasible hypothesis is found, the rest are not tested when, all feasible together, they could
not move its confidence (nor any share) by more than this: the sum of their likelihoods, relative to
the best feasible one's, is at most this. A runner-up whose share could exceed it is always found."""

SPIN_PUSH_STEP = float(np.deg2rad(10.0))
"""A free spin that collides is tried at this step (rad) either way from its observed value ..."""
SPIN_PUSH_STEPS = 18
"""... for this many steps (half a turn each way) ..."""
SPIN_PUSH_BISECTIONS = 6
"""... and the first clear step is refined towards the observation by this many bisections (to 10/64 deg)."""

SPIN_SAMPLES = 72
"""Default grid over a free spin when marginalising it (5 degrees apart)."""

DISTINCT_POSITION = 1e-4
DISTINCT_ANGLE = 1e-4
"""Raw candidates this close (m, rad) are one candidate reached from two feature pairs."""

SAME_POSITION = 1e-6
SAME_ANGLE = 1e-5
"""Two hypotheses this close (m, rad), modulo the part's symmetry, are one placement."""


@dataclass(frozen=True)
class CorrectionOptions:
    """`noise`: the vision noise model the likelihood uses (per-observation covariances override it);
    `max_clearance` (m): the largest radial clearance of a fit; `penetration` (m): the depth beyond
    which two parts interpenetrate; `min_confidence`: below it a placement is "low_confidence";
    `gate_sigmas`: candidates further than this many position standard deviations are not considered;
    `spin_samples`: grid over a free spin when marginalising it; `method`: "ours" or "nearest" (the
    seed paper's nearest-candidate snapping, without scores or feasibility)."""

    noise: NoiseModel = field(default_factory=lambda: noise_model("table1"))
    max_clearance: float = 2e-3
    penetration: float = 5e-4
    min_confidence: float = 0.9
    gate_sigmas: float = 8.0
    spin_samples: int = SPIN_SAMPLES
    method: Method = "ours"

    def to_dict(self) -> dict[str, object]:
        return {
            "noise": self.noise.to_dict(),
            "max_clearance": self.max_clearance,
            "penetration": self.penetration,
            "min_confidence": self.min_confidence,
            "gate_sigmas": self.gate_sigmas,
            "spin_samples": self.spin_samples,
            "method": self.method,
        }
