"""POST /v1/parts (multipart `files`), GET /v1/parts/{id}."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, UploadFile
from fastapi.concurrency import run_in_threadpool

from ..deps import get_store
from ..keys import require
from ..storage import Store

router = APIRouter(prefix="/v1/parts", tags=["parts"])


@router.post(
    "",
    status_code=201,
    dependencies=[Depends(require("write"))],
    summary="Upload STEP files; one entry per part they hold",
)
async def upload_parts(files: list[UploadFile], store: Store = Depends(get_store)) -> dict:
    limit = store.settings.max_upload_bytes
    if len(files) > store.settings.max_files_per_request:
        raise HTTPException(413, f"At most {store.settings.max_files_per_request} files per request.")
    out = []
    for f in files:
        data = await f.read(limit + 1)
        if len(data) > limit:
            raise HTTPException(413, f"'{f.filename}' is larger than the {limit} byte upload limit.")
        out.extend(await run_in_threadpool(store.parts.ingest, data, f.filename or "upload.step"))
    return {"parts": out}


@router.get("/{part_id}", dependencies=[Depends(require("read"))], summary="A part with its features")
def get_part(part_id: str, store: Store = Depends(get_store)) -> dict:
    return store.parts.get(part_id)
