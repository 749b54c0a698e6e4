"""POST /v1/assemblies, GET /v1/assemblies/{id}, POST /v1/assemblies/{id}/corrections."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body, Depends, Query
from fastapi.concurrency import run_in_threadpool

from ..deps import get_store
from ..keys import require
from ..storage import Store

router = APIRouter(prefix="/v1/assemblies", tags=["assemblies"])


@router.post(
    "",
    status_code=201,
    dependencies=[Depends(require("write"))],
    summary="Create an Assembly (parts by part id), validated",
)
def create_assembly(doc: dict[str, Any] = Body(...), store: Store = Depends(get_store)) -> dict:
    return store.assemblies.create(doc)


@router.get("/{assembly_id}", dependencies=[Depends(require("read"))], summary="An assembly")
def get_assembly(assembly_id: str, store: Store = Depends(get_store)) -> dict:
    return store.assemblies.get(assembly_id)


@router.post(
    "/{assembly_id}/corrections",
    dependencies=[Depends(require("write"))],
    summary="Correct observed Poses; returns a Correction",
)
async def create_correction(
    assembly_id: str, poses: dict[str, Any] = Body(...), store: Store = Depends(get_store)
) -> dict:
    return await run_in_threadpool(store.assemblies.correct, assembly_id, poses)


@router.get(
    "/{assembly_id}/corrections",
    dependencies=[Depends(require("read"))],
    summary="The correction history (requests and results), newest first",
)
def list_corrections(
    assembly_id: str, limit: int = Query(100, ge=1, le=1000), store: Store = Depends(get_store)
) -> dict:
    return {"corrections": store.assemblies.corrections(assembly_id, limit)}
