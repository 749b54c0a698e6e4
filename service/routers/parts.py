"""POST /v1/parts (multipart `files`, streamed), GET /v1/parts (a page), GET /v1/parts/{id}."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from cadloc.cad.errors import CadError

from ..deps import After, KernelDep, Limit, StoreDep, edge
from ..schemas.common import ID_PATTERN, Name, errors, step_files_body
from ..schemas.parts import Part, PartList, Upload
from ..uploads import FIELD, discard, receive_files

router = APIRouter(prefix="/v1/parts", tags=["parts"], dependencies=[Depends(edge)])
PartId = Annotated[str, Path(pattern=ID_PATTERN, description="`<sha256[:16]>:<instance path>` (URL-safe)")]

MULTIPART = step_files_body("StepFiles", "one or more STEP files (AP203/AP214/AP242)", field=FIELD)


@router.post(
    "",
    status_code=201,
    response_model=Upload,
    responses=errors(401, 403, 413, 422, 503),
    summary="Upload STEP files; one entry per part they hold",
    openapi_extra=MULTIPART,
)
async def upload_parts(request: Request, store: StoreDep, kernel: KernelDep) -> dict[str, Any]:
    """Each file is streamed to disk, limited as it arrives, then read by the kernel in a bounded pool of
    child processes (503 with Retry-After when it is full). The same bytes give the same part ids."""
    kernel.refuse_if_full()  # before the body is read
    staged = await receive_files(request, store.blobs, store.settings)
    out: list[dict[str, Any]] = []
    try:
        with kernel.admit():
            for i, f in enumerate(staged):
                sha = store.blobs.commit(f)
                known = await run_in_threadpool(store.parts.known, sha)
                if known is not None:
                    out.extend(known)
                    continue
                data = await run_in_threadpool(store.blobs.get, sha)
                try:
                    features = await asyncio.wrap_future(kernel.extract(data, f.name))
                except CadError:
                    if not await run_in_threadpool(store.parts.referenced, sha):
                        store.blobs.delete(sha)  # a file that fails is not kept
                    discard(store.blobs, staged[i + 1 :])
                    raise
                out.extend(await run_in_threadpool(store.parts.store, features, sha, f.name))
    except BaseException:
        discard(store.blobs, staged)
        raise
    return {"parts": out}


@router.get("", response_model=PartList, responses=errors(401, 422), summary="Parts, newest first")
def list_parts(
    store: StoreDep,
    limit: Limit = 100,
    after: After = None,
    name: Annotated[Name | None, Query(description="exact name")] = None,
    sha256: Annotated[str | None, Query(pattern="^[0-9a-fA-F]{64}$", description="the file's SHA-256")] = None,
) -> dict[str, Any]:
    items, nxt = store.parts.page(name, sha256, limit, after)
    return {"items": items, "next": nxt}


@router.get("/{part_id}", response_model=Part, responses=errors(401, 404, 422), summary="A part with its features")
def get_part(part_id: PartId, store: StoreDep) -> Response:
    return Response(store.parts.get_json(part_id), media_type="application/json")
