"""POST /v1/batches (multipart `files`, streamed) -> 202 {"job"}; GET /v1/jobs (a page); GET /v1/jobs/{id}."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Path, Query, Request
from fastapi.concurrency import run_in_threadpool

from ..deps import After, JobsDep, Limit, StoreDep, edge
from ..schemas.common import ID_PATTERN, errors
from ..schemas.jobs import BatchAccepted, Job, JobList
from ..storage import NotFound
from ..uploads import discard, receive_files
from .parts import MULTIPART

router = APIRouter(tags=["batches"], dependencies=[Depends(edge)])


@router.post(
    "/v1/batches",
    status_code=202,
    response_model=BatchAccepted,
    responses=errors(401, 403, 413, 422, 503),
    summary="Queue STEP files for extraction; one result or error per file",
    openapi_extra=MULTIPART,
)
async def create_batch(request: Request, store: StoreDep, jobs: JobsDep) -> dict[str, Any]:
    """The files are streamed to disk (not held in memory) and a job is queued; 503 with Retry-After
    when `max_pending_jobs` are queued or running. A failed file's stored copy is deleted once its
    error is recorded, unless other parts or jobs need the same bytes."""
    await run_in_threadpool(jobs.check_capacity)
    staged = await receive_files(request, store.blobs, store.settings)
    try:
        files = [(f.name, store.blobs.commit(f)) for f in staged]
    except BaseException:
        discard(store.blobs, staged)
        raise
    return {"job": await run_in_threadpool(jobs.submit, files)}


@router.get("/v1/jobs", response_model=JobList, responses=errors(401, 422), summary="Batch jobs, newest first")
def list_jobs(
    jobs: JobsDep,
    limit: Limit = 100,
    after: After = None,
    status: Annotated[Literal["queued", "running", "done", "failed"] | None, Query()] = None,
) -> dict[str, Any]:
    items, nxt = jobs.page(status, limit, after)
    return {"items": items, "next": nxt}


@router.get("/v1/jobs/{job_id}", response_model=Job, responses=errors(401, 404, 422), summary="A batch job's state")
def get_job(job_id: Annotated[str, Path(pattern=ID_PATTERN)], jobs: JobsDep) -> dict[str, Any]:
    job = jobs.get(job_id)
    if job is None:
        raise NotFound(f"There is no job '{job_id}'.")
    return job
