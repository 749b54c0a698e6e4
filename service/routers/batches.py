"""POST /v1/batches (multipart `files`) -> 202 {"job"}; GET /v1/jobs/{id}."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request, UploadFile

from ..keys import require
from ..storage import NotFound

router = APIRouter(tags=["batches"])


@router.post(
    "/v1/batches",
    status_code=202,
    dependencies=[Depends(require("write"))],
    summary="Queue STEP files for extraction; one result or error per file",
)
async def create_batch(files: list[UploadFile], request: Request) -> dict:
    store = request.app.state.store
    limit = store.settings.max_upload_bytes
    if len(files) > store.settings.max_files_per_request:
        raise HTTPException(413, f"At most {store.settings.max_files_per_request} files per batch.")
    got = []
    for f in files:
        data = await f.read(limit + 1)
        if len(data) > limit:
            raise HTTPException(413, f"'{f.filename}' is larger than the {limit} byte upload limit.")
        got.append((f.filename or "upload.step", data))
    return {"job": request.app.state.jobs.submit(got)}


@router.get("/v1/jobs/{job_id}", dependencies=[Depends(require("read"))], summary="A batch job's state")
def get_job(job_id: str, request: Request) -> dict:
    job = request.app.state.jobs.get(job_id)
    if job is None:
        raise NotFound(f"There is no job '{job_id}'.")
    return job
