"""Assemblies and their corrections."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.concurrency import run_in_threadpool

from ..deps import After, CorrectionsDep, Limit, StoreDep, edge
from ..schemas.assemblies import (
    Assembly,
    AssemblyList,
    Correction,
    CorrectionHistory,
    CorrectionRecord,
    PosesBody,
    StoredAssembly,
)
from ..schemas.common import ID_PATTERN, Name, errors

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
    assembly_id: AssemblyId, poses: PosesBody, store: StoreDep, pool: CorrectionsDep, response: Response
) -> Any:
    """Runs in the correction pool's worker processes (503 with Retry-After when it is full). Each
    correction is stored; its id is in the answer, and `Location` names it (for a single one)."""
    docs = [_dump(p) for p in poses] if isinstance(poses, list) else [_dump(poses)]
    await run_in_threadpool(store.assemblies.check_poses, assembly_id, docs)
    results = await pool.correct(assembly_id, docs)
    stored = await run_in_threadpool(store.assemblies.record, assembly_id, docs, results)
    if isinstance(poses, list):
        return stored
    response.headers["Location"] = f"/v1/assemblies/{assembly_id}/corrections/{stored[0]['id']}"
    return stored[0]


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
