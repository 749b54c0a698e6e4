"""Errors of the alignment layer: bad assemblies, bad poses. Each carries one human sentence."""

from __future__ import annotations


class AlignmentError(ValueError):
    """Bad input to the pose correction; `detail` is one sentence a person can act on."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class InvalidAssembly(AlignmentError):
    """The assembly document is malformed (missing fields, wrong types)."""


class UnknownInstance(AlignmentError):
    """A sequence entry or a pose names an instance the assembly does not have."""


class UnknownPart(AlignmentError):
    """An instance names a part whose features are not available."""


class CyclicSequence(AlignmentError):
    """The sequence graph has a cycle, so there is no order to place the parts in."""


class NoPathToBase(AlignmentError):
    """An instance cannot be reached from the base through the sequence graph."""


class BaseMounted(AlignmentError):
    """The base instance is itself mounted onto something."""


class InvalidPose(AlignmentError):
    """A pose has NaN or infinite values, a wrong shape, or a quaternion far from unit length."""


class InvalidNoise(AlignmentError):
    """An unknown noise level or a malformed covariance."""


class PartsUnavailable(AlignmentError):
    """The parts' STEP files cannot be found or do not hold one part each."""
