"""Batches of STEP files and their jobs: one result or one error per file."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import Field

from .common import Id, Response

JobStatus = Literal["queued", "running", "done", "failed"]


class BatchAccepted(Response):
    job: Id


class PartRef(Response):
    id: Id
    name: str
    sha256: str


class FileResult(Response):
    index: int = Field(description="the file's position in the upload, from 0")
    file: str
    parts: list[PartRef]


class FileError(Response):
    index: int
    file: str
    detail: str
    sha256: str | None = None


class Job(Response):
    id: Id
    status: JobStatus
    results: list[FileResult]
    errors: list[FileError]
    files: int | None = None
    created: datetime | None = None


class JobSummary(Response):
    id: Id
    status: JobStatus
    files: int
    created: datetime | None = None


class JobList(Response):
    items: list[JobSummary]
    next: str | None
