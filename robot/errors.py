"""Errors of the robot layer; each carries one human sentence (and, from a log, its line number)."""

from __future__ import annotations


class RobotError(ValueError):
    """Bad robot input; `detail` is one sentence a person can act on, `line` the log line (1-based)."""

    def __init__(self, detail: str, line: int | None = None) -> None:
        self.detail = detail if line is None else f"line {line}: {detail}"
        self.line = line
        super().__init__(self.detail)


class InvalidConfig(RobotError):
    """A robot configuration with a missing, non-finite or impossible field."""


class InvalidMeasurement(RobotError):
    """A measurement of an unknown type, with missing, NaN or infinite fields, or naming an unknown marker."""


class OutOfOrder(RobotError):
    """A measurement older than the filter's reorder buffer allows."""


class RFGeometryError(RobotError):
    """An RF request the single-receiver method cannot solve (no usable reflected path)."""


class LogNotFound(RobotError):
    """A measurement log file that does not exist."""
