"""The viewer: the page at /viewer (one HTML file, one module script, three.js vendored), its static
files, the glTF scenes of parts and corrections, and (included here) the experiment jobs.

The page and its files need no key (they hold no data); the scenes and documents they show do.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, HTMLResponse, Response

from cadloc.alignment.model import parse_poses
from cadloc.cad.model import PartFeatures, Pose

from .. import scenes
from ..deps import StoreDep, edge
from ..schemas.common import ID_PATTERN, errors
from ..storage import NotFound, Store, Unprocessable
from . import experiments
from .experiments import BINARY, negotiated

THREE_VERSION = "0.187.0"
STATIC = Path(__file__).resolve().parent.parent / "static"
MEDIA_TYPES = {".js": "text/javascript", ".html": "text/html", ".md": "text/markdown", "": "text/plain"}

router = APIRouter()  # the page and its files: no key, no data
api = APIRouter(dependencies=[Depends(edge)])  # the scenes, under /v1 like every resource
PartId = Annotated[str, PathParam(pattern=ID_PATTERN)]
AssemblyId = Annotated[str, PathParam(pattern=ID_PATTERN)]
CorrectionId = Annotated[str, PathParam(pattern=ID_PATTERN)]

GLB = {
    "description": "binary glTF (Z-up world under the root node 'world'); application/octet-stream when only "
    "that is accepted",
    "content": {scenes.GLB_MEDIA_TYPE: BINARY, "application/octet-stream": BINARY},
}


@lru_cache(maxsize=1)
def _page() -> tuple[bytes, str]:
    """The page's bytes and its Content-Security-Policy: scripts only from this origin plus the one
    inline importmap (by its hash), connections only to this origin: the page cannot reach another host."""
    html = (STATIC / "viewer.html").read_bytes()
    m = re.search(rb'<script type="importmap">(.*?)</script>', html, re.S)
    if m is None:
        raise RuntimeError("viewer.html has no importmap")
    digest = base64.b64encode(hashlib.sha256(m.group(1)).digest()).decode()
    csp = (
        f"default-src 'none'; script-src 'self' 'sha256-{digest}'; connect-src 'self'; img-src 'self' blob: data:; "
        "style-src 'self' 'unsafe-inline'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    )
    return html, csp


@lru_cache(maxsize=1)
def _static_files() -> dict[str, Path]:
    """Every file the page may load, by its path under /viewer/static/ (nothing else is served)."""
    return {p.relative_to(STATIC).as_posix(): p for p in STATIC.rglob("*") if p.is_file() and p.name != "viewer.html"}


@router.get("/viewer", include_in_schema=False, response_class=HTMLResponse)
def viewer_page() -> Response:
    html, csp = _page()
    headers = {"Content-Security-Policy": csp, "Referrer-Policy": "no-referrer", "X-Content-Type-Options": "nosniff"}
    return Response(html, media_type="text/html; charset=utf-8", headers=headers)


@router.get("/viewer/static/{path:path}", include_in_schema=False)
def viewer_static(path: str) -> FileResponse:
    f = _static_files().get(path)
    if f is None:
        raise NotFound(f"There is no viewer file '{path[:200]}'.")
    media = MEDIA_TYPES.get(f.suffix, "application/octet-stream")
    return FileResponse(f, media_type=media, headers={"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"})


def stored_correction(store: Store, assembly_id: str, correction_id: str) -> dict[str, Any]:
    """The stored correction `{id, created, request, result}` of an assembly, by its id (a string)."""
    return store.assemblies.correction(assembly_id, correction_id)


def _glb(request: Request, data: bytes, filename: str) -> Response:
    return Response(
        data,
        media_type=negotiated(request, scenes.GLB_MEDIA_TYPE),
        headers={"Content-Disposition": f'inline; filename="{filename}"', "Cache-Control": "no-cache"},
    )


def _scene_error(exc: scenes.SceneError) -> Unprocessable:
    return Unprocessable(exc.detail)


@api.get(
    "/v1/parts/{part_id}/scene.glb",
    tags=["parts"],
    summary="The part's mesh and features as a glTF scene (binary glTF, Z-up world under a root node 'world')",
    response_class=Response,
    responses={200: GLB, **errors(401, 404, 422)},
)
async def part_scene(part_id: PartId, store: StoreDep, request: Request) -> Response:
    def build() -> bytes:
        pf: PartFeatures = store.parts.features(part_id)
        try:
            return scenes.to_glb(scenes.part_scene(pf))
        except scenes.SceneError as exc:
            raise _scene_error(exc) from None

    return _glb(request, await run_in_threadpool(build), "part.glb")


def correction_glb(store: Store, assembly_id: str, correction_id: str) -> bytes:
    """The scene of a stored correction: its instances' features from the store, the observed poses
    from the correction's request."""
    asm = store.assemblies.get(assembly_id)
    item = stored_correction(store, assembly_id, correction_id)
    request = item["request"]
    if isinstance(request, str):
        request = json.loads(request)
    result = item["result"]
    parts = {inst: store.parts.features(ref) for inst, ref in asm["parts"].items()}
    observed: dict[str, Pose] = {k: o.pose for k, o in parse_poses(request).items()}
    try:
        return scenes.to_glb(scenes.correction_scene(result, parts, observed))
    except scenes.SceneError as exc:
        raise _scene_error(exc) from None


@api.get(
    "/v1/assemblies/{assembly_id}/corrections/{correction_id}/scene.glb",
    tags=["assemblies"],
    summary="A stored correction as a glTF scene: corrected poses by status, observed ghosts, alternatives, spins",
    response_class=Response,
    responses={200: GLB, **errors(401, 404, 422)},
)
async def correction_scene(
    assembly_id: AssemblyId, correction_id: CorrectionId, store: StoreDep, request: Request
) -> Response:
    data = await run_in_threadpool(correction_glb, store, assembly_id, correction_id)
    return _glb(request, data, "correction.glb")


router.include_router(api)
router.include_router(experiments.router)
