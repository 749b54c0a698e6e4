"""Specific errors for bad CAD input. Each carries the file's name and one human sentence."""

from __future__ import annotations


class CadError(Exception):
    """Base of every error `cad/` raises for bad input or a failing kernel.

    `source` names the file (or upload) concerned; `str(error)` is one sentence naming it.
    """

    reason = "could not be read"

    def __init__(self, source: str, detail: str | None = None) -> None:
        self.source = source
        self.detail = detail or self.reason
        super().__init__(f"{source}: {self.detail}")


class StepFileNotFound(CadError):
    reason = "no such file"


class EmptyStepFile(CadError):
    reason = "the file is empty"


class NotStepFile(CadError):
    reason = "not a STEP file (no ISO-10303-21 header)"


class TruncatedStepFile(CadError):
    reason = "the STEP file is truncated (no END-ISO-10303-21 trailer)"


class StepReadError(CadError):
    reason = "the STEP kernel rejected the file"


class NoSolidError(CadError):
    reason = "the STEP file holds no solid"


class FeatureExtractionError(CadError):
    reason = "feature extraction failed"


class KernelCrash(CadError):
    reason = "the CAD kernel crashed while reading the file"


class KernelTimeout(CadError):
    reason = "the CAD kernel did not finish reading the file in time"


class KernelMemoryError(CadError):
    reason = "the CAD kernel ran out of its memory limit while reading the file"


ERROR_TYPES: dict[str, type[CadError]] = {
    cls.__name__: cls
    for cls in (
        CadError,
        StepFileNotFound,
        EmptyStepFile,
        NotStepFile,
        TruncatedStepFile,
        StepReadError,
        NoSolidError,
        FeatureExtractionError,
        KernelCrash,
        KernelTimeout,
        KernelMemoryError,
    )
}
