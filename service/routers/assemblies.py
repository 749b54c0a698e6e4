"""Assemblies and their corrections."""

from __future__ import annotations

import asyncio
import os
import re
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from cadloc.alignment.seed import assembly_from_parts
from cadloc.cad.model import PartFeatures

from ..deps import After, CorrectionsDep, KernelDep, Limit, StoreDep, edge
from ..schemas.assemblies import (
    FROM_STEP_BODY,
    Assembly,
    AssemblyList,
    Correction,
    CorrectionHistory,
    CorrectionRecord,
    PosesBody,
    StoredAssembly,
)
from ..schemas.common import ID_PATTERN, Name, errors
from ..storage.errors import Unprocessable
from ..uploads import FIELD, discard, receive_files

router = APIRouter(prefix="/v1/assemblies", tags=["assemblies"], dependencies=[Depends(edge)])
AssemblyId = Annotated[str, Path(pattern=ID_PATTERN)]
CorrectionId = Annotated[str, Path(pattern=ID_PATTERN)]


def _dump(model: Any) -> dict[str, Any]:
    return model.model_dump(exclude_none=True)  # type: ignore[no-any-return]


@router.post(
    "",
    status_code=201,
    response_model=StoredAssembly,
    responses=errors(401, 403, 413, 422),
    summary="Create an Assembly (parts by part id), validated",
)
def create_assembly(assembly: Assembly, store: StoreDep, response: Response) -> dict[str, Any]:
    """The sequence graph is checked (no cycle, every instance reachable from the base) and every part
    must have been uploaded."""
    doc = store.assemblies.create(_dump(assembly))
    response.headers["Location"] = f"/v1/assemblies/{doc['id']}"
    return doc


@router.post(
    "/from-step",
    status_code=201,
    response_model=StoredAssembly,
    responses=errors(401, 403, 413, 422, 503),
    summary="Seed an Assembly from an uploaded assembly STEP file (instances, designed poses, sequence)",
    openapi_extra=FROM_STEP_BODY,
)
async def assembly_from_step(
    request: Request,
    store: StoreDep,
    kernel: KernelDep,
    response: Response,
    base: Annotated[Name | None, Query(description="the base instance (default: the largest part)")] = None,
    name: Annotated[Name | None, Query(description="the assembly's name (default: the file's stem)")] = None,
) -> dict[str, Any]:
    """One assembly STEP file (multipart `files`, streamed and limited like `POST /v1/parts`) is read by
    the kernel in the bounded pool of child processes (503 with Retry-After when it is full); its
    instances become the assembly's parts (their ids `<sha256[:16]>:<instance path>`, names unique in
    file order), their placements its designed poses, and the sequence is read off the fits and
    contacts at those placements. A file that cannot be read, holds one part, or whose sequence cannot
    be inferred is refused with a sentence naming what could not be placed and why; nothing is stored
    then (parts already uploaded stay as they were)."""
    kernel.refuse_if_full()  # before the body is read
    staged = await receive_files(request, store.blobs, store.settings)
    if len(staged) != 1:
        discard(store.blobs, staged)
        raise Unprocessable(f"Send one assembly STEP file in '{FIELD}', not {len(staged)}.")
    f = staged[0]
    try:
        with kernel.admit():
            sha = store.blobs.commit(f)
            known = await run_in_threadpool(store.parts.known, sha)
            fresh = known is None
            try:
                if known is not None:
                    parts = await run_in_threadpool(_stored_features, store, known)
                else:
                    data = await run_in_threadpool(store.blobs.get, sha)
                    parts = await asyncio.wrap_future(kernel.extract(data, f.name))
                stem = os.path.splitext(os.path.basename(f.name))[0] or "assembly"
                doc = await run_in_threadpool(_seed, parts, base, name or stem, f.name)
                if fresh:
                    await run_in_threadpool(store.parts.store, parts, sha, f.name)
                stored = await run_in_threadpool(store.assemblies.create, doc)
            except Exception:  # a kernel, seeding or storage refusal: keep nothing new
                if fresh and not await run_in_threadpool(store.parts.referenced, sha):
                    store.blobs.delete(sha)  # a file that fails is not kept
                raise
    except BaseException:
        discard(store.blobs, staged)
        raise
    response.headers["Location"] = f"/v1/assemblies/{stored['id']}"
    return stored


def _path_key(part_id: str) -> list[int]:
    """File order from a part id's instance path (`<sha>:0.2.1`, `:s` for a solid of a lone shape)."""
    return [int(x) for x in re.split(r"[.:]", part_id.split(":", 1)[1]) if x.isdigit()]


def _stored_features(store: Any, known: list[dict[str, Any]]) -> list[PartFeatures]:
    return [store.parts.features(d["id"]) for d in sorted(known, key=lambda d: _path_key(d["id"]))]


def _seed(parts: list[PartFeatures], base: str | None, name: str, filename: str) -> dict[str, Any]:
    if len(parts) < 2:
        raise Unprocessable(
            f"'{filename}' holds one part ('{parts[0].name}'), not an assembly: upload it to POST /v1/parts "
            "and describe its assembly with POST /v1/assemblies."
            if parts
            else f"'{filename}' holds no part."
        )
    return assembly_from_parts(parts, base=base, name=name).to_dict()


@router.get("", response_model=AssemblyList, responses=errors(401, 422), summary="Assemblies, newest first")
def list_assemblies(
    store: StoreDep,
    limit: Limit = 100,
    after: After = None,
    name: Annotated[Name | None, Query(description="exact name (the preloaded one is `cranfield`)")] = None,
) -> dict[str, Any]:
    items, nxt = store.assemblies.page(name, limit, after)
    return {"items": items, "next": nxt}


@router.get("/{assembly_id}", response_model=StoredAssembly, responses=errors(401, 404, 422), summary="An assembly")
def get_assembly(assembly_id: AssemblyId, store: StoreDep) -> dict[str, Any]:
    return store.assemblies.get(assembly_id)


@router.post(
    "/{assembly_id}/corrections",
    response_model=Correction | list[Correction],
    responses=errors(401, 403, 404, 413, 422, 503),
    summary="Correct observed Poses (or a list of them); returns a Correction (or a list)",
)
async def create_correction(
    assembly_id: AssemblyId, poses: PosesBody, store: StoreDep, pool: CorrectionsDep
) -> Response:
    """Runs in the correction pool's worker processes (503 with Retry-After when it is full). Each
    correction is stored before the answer; its id is in the answer, and `Location` names it (for a
    single one)."""
    docs = [_dump(p) for p in poses] if isinstance(poses, list) else [_dump(poses)]
    if store.assemblies.checks_inline(assembly_id):
        store.assemblies.check_request(assembly_id, docs)
    else:
        await run_in_threadpool(store.assemblies.check_request, assembly_id, docs)
    # the worker parses the poses (a refusal is a 422 from there, nothing stored), corrects, stores and
    # encodes each Correction: the bodies come back as the response model's JSON
    ids, bodies = await pool.correct(assembly_id, docs)
    if isinstance(poses, list):
        return Response(b"[" + b",".join(bodies) + b"]", media_type="application/json")
    headers = {"Location": f"/v1/assemblies/{assembly_id}/corrections/{ids[0]}"}
    return Response(bodies[0], media_type="application/json", headers=headers)


@router.get(
    "/{assembly_id}/corrections",
    response_model=CorrectionHistory,
    responses=errors(401, 404, 422),
    summary="The correction history (requests and results), newest first",
)
def list_corrections(
    assembly_id: AssemblyId, store: StoreDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> dict[str, Any]:
    return {"corrections": store.assemblies.corrections(assembly_id, limit)}


@router.get(
    "/{assembly_id}/corrections/{correction_id}",
    response_model=CorrectionRecord,
    responses=errors(401, 404, 422),
    summary="One stored correction: its request and result",
)
def get_correction(assembly_id: AssemblyId, correction_id: CorrectionId, store: StoreDep) -> dict[str, Any]:
    return store.assemblies.correction(assembly_id, correction_id)
