"""Liveness and readiness."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .common import Response


class Health(Response):
    status: Literal["ok"]


class Check(Response):
    ok: bool
    detail: str | None = None


class PoolState(Response):
    """A bounded pool: `workers` run at once, up to `capacity` are admitted (running + queued)."""

    workers: int
    capacity: int
    admitted: int
    processes: int | None = Field(
        default=None, description="the correction pool's worker processes alive now (started with the demo)"
    )


class Readiness(Response):
    status: Literal["ready", "not_ready"]
    database: Check
    kernel_pool: PoolState
    correction_pool: PoolState
