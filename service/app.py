"""The FastAPI application: routers per resource, typed contract models, errors as
{"detail": sentence, "errors"?: [...]} with 4xx statuses (503 when a pool is full), the edge
middleware (keys and size limits before any body is read), docs served offline."""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_redoc_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.routing import APIRoute
from fastapi_offline import FastAPIOffline
from sqlalchemy import text
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from cadloc.alignment.errors import AlignmentError
from cadloc.cad.errors import CadError
from cadloc.robot.errors import RobotError

from .edge import BodyTooLarge, EdgeMiddleware, too_large
from .jobs import JobRunner
from .pools import CorrectionPool, KernelPool
from .routers import assemblies, batches, parts, rf, robots, viewer
from .schemas.common import errors
from .schemas.health import Health, Readiness
from .settings import Settings
from .storage import ServiceError, Store

log = logging.getLogger("cadloc.service")
KINDS = {"wheel_ticks", "imu", "marker", "pose_fix", "position_fix", "scan", "rf", "odometry"}

DESCRIPTION = """CAD-driven assembly localization and robot localization.

SI units on the wire: metres, radians, seconds; quaternions [x, y, z, w]. Under /v1 every request
needs `Authorization: Bearer <key>` once keys exist (GET a read key, anything else a write key).
Every error is `{"detail": "<one sentence>"}`; 503 with Retry-After means a bounded pool is full.
The reference is docs/http.md in the repository."""


DOCS_STATIC = "/static-offline-docs"  # fastapi-offline's assets (Swagger UI, ReDoc)
DOCS_CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
    "script-src 'self' 'unsafe-inline' blob:; worker-src 'self' blob:; connect-src 'self'"
)


@functools.cache
def redoc_bundle() -> bytes:
    """fastapi-offline's ReDoc bundle, its one remote asset (the sidebar's logo, on its makers' CDN)
    pointed at the local favicon: the page loads nothing from another host."""
    import fastapi_offline

    js = (Path(fastapi_offline.__file__).parent / "static" / "redoc.standalone.js").read_bytes()
    return js.replace(b"https://cdn.redoc.ly/redoc/logo-mini.svg", f"{DOCS_STATIC}/favicon.png".encode())


def validation_sentence(errs: list[Any]) -> str:
    """One sentence for a validation failure: where (`line N` for a measurement) and what."""
    if not errs:
        return "The request is not valid."
    first = errs[0]
    loc = list(first.get("loc", ()))
    source = loc.pop(0) if loc and loc[0] in ("body", "query", "path", "header") else "body"
    parts: list[str] = []
    for i, p in enumerate(loc):
        if isinstance(p, str) and (p.startswith("~") or (i == 2 and loc[0] == "measurements" and p in KINDS)):
            continue  # a union's branch tag
        if isinstance(p, int):
            parts.append(f"[{p}]")
        else:
            parts.append(f".{p}" if parts else str(p))
    where = "".join(parts) or "the body"
    line = ""
    if len(loc) > 1 and loc[0] == "measurements" and isinstance(loc[1], int):
        line = f"line {loc[1] + 1}: "
    if source in ("query", "path"):
        where = f"{source} parameter '{where}'"
    more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
    return f"{line}{where}: {first.get('msg', 'invalid')}{more}"


def _start_pool(pool: CorrectionPool, warm: tuple[str, ...]) -> None:
    try:
        pids = pool.start(warm)
        log.info("correction workers started (pids %s), the plans of %s read", pids, ", ".join(warm))
    except Exception:  # the pool starts again on first use
        log.exception("the correction workers could not be started ahead of use")


def _error(status: int, detail: str, headers: dict[str, str] | None = None, **extra: Any) -> JSONResponse:
    return JSONResponse({"detail": detail, **extra}, status_code=status, headers=headers)


def install_handlers(app: FastAPI) -> None:
    async def service_error(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ServiceError)
        return _error(exc.status, exc.detail, exc.headers)

    async def domain_error(_: Request, exc: Exception) -> JSONResponse:
        return _error(422, str(getattr(exc, "detail", exc)))

    async def cad_error(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, CadError)
        return _error(422, str(exc), file=exc.source)

    async def invalid(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        errs = list(exc.errors())
        if errs and errs[0].get("type") == "json_invalid":
            return _error(422, f"The body is not valid JSON: {errs[0].get('ctx', {}).get('error', 'parse error')}.")
        items = [
            {"loc": [p for p in e.get("loc", ()) if isinstance(p, (str, int))], "msg": str(e.get("msg"))} for e in errs
        ]
        return _error(422, validation_sentence(errs), errors=items[:50])

    async def http_error(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        if exc.status_code == 405:  # Allow: every method of the path (Starlette names one route's only)
            allowed: set[str] = set()
            for route in request.app.routes:
                if isinstance(route, APIRoute) and route.matches(request.scope)[0] != Match.NONE:
                    allowed |= route.methods or set()
            return _error(405, "This method is not allowed here.", {"Allow": ", ".join(sorted(allowed))})
        if exc.status_code == 404 and exc.detail == "Not Found":
            return _error(404, f"There is no endpoint {request.method} {request.url.path}.")
        if exc.status_code == 400:  # FastAPI could not parse the body (e.g. an integer of over 4300 digits)
            return _error(422, "The body is not valid JSON, or holds a number beyond what can be read.")
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return _error(exc.status_code, detail, dict(exc.headers or {}))

    async def too_big(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, BodyTooLarge)
        return _error(413, too_large(exc.limit, "an upload"), {"Connection": "close"})

    async def bug(_: Request, exc: Exception) -> JSONResponse:
        log.exception("internal error", exc_info=exc)
        return _error(500, f"Internal error (a bug in cadloc): {type(exc).__name__}.")

    app.add_exception_handler(ServiceError, service_error)
    app.add_exception_handler(AlignmentError, domain_error)
    app.add_exception_handler(RobotError, domain_error)
    app.add_exception_handler(CadError, cad_error)
    app.add_exception_handler(RequestValidationError, invalid)
    app.add_exception_handler(StarletteHTTPException, http_error)
    app.add_exception_handler(BodyTooLarge, too_big)
    app.add_exception_handler(Exception, bug)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    store = Store(settings)
    kernel = KernelPool(
        settings.kernel_workers, settings.kernel_queue, settings.extract_timeout, settings.extract_memory_mb
    )
    corrections = CorrectionPool(
        settings.url(), settings.correction_workers, settings.correction_queue, settings.correction_nice
    )
    jobs = JobRunner(store, kernel, settings.batch_workers, settings.dask_scheduler)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        cranfield = getattr(app.state, "cranfield", None)
        if cranfield is not None:  # the demo's workers start with the server, its plan read (in the background)
            threading.Thread(
                target=_start_pool, args=(corrections, (cranfield["id"],)), name="cadloc-pool-start", daemon=True
            ).start()
        yield
        jobs.shutdown()
        corrections.shutdown()
        kernel.shutdown()

    app = FastAPIOffline(
        redoc_url=None,
        generate_unique_id_function=lambda route: route.name,  # operationId = the function's name
        title="cadloc",
        version="1",
        summary="CAD-driven assembly localization and robot localization",
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.store = store
    app.state.kernel = kernel
    app.state.corrections = corrections
    app.state.jobs = jobs
    store.blobs.clean_staging()
    if settings.preload_cranfield:
        app.state.cranfield = store.preload_cranfield(jobs.extract)
        log.info("preloaded assembly 'cranfield': id %s", app.state.cranfield["id"])
    resumed = jobs.resume()
    if resumed:
        log.info("resumed %d batch job(s) left by a stop", resumed)
    for r in (parts.router, assemblies.router, robots.router, rf.router, batches.router):
        app.include_router(r)
    app.include_router(viewer.router)

    @app.get("/health", tags=["health"], response_model=Health, summary="Liveness: the process answers")
    async def health() -> dict[str, str]:
        return {"status": "ok"}

    @app.get(
        "/ready",
        tags=["health"],
        response_model=Readiness,
        responses=errors(503),
        summary="Readiness: the database answers; the pools' load",
    )
    async def ready() -> JSONResponse:
        def db() -> dict[str, Any]:
            try:
                with store.engine.connect() as c:
                    c.execute(text("SELECT 1"))
                return {"ok": True}
            except Exception as exc:
                return {"ok": False, "detail": f"{type(exc).__name__}: {exc}"[:300]}

        database = await run_in_threadpool(db)
        doc = {
            "status": "ready" if database["ok"] else "not_ready",
            "database": database,
            "kernel_pool": kernel.state(),
            "correction_pool": corrections.state(),
        }
        if not database["ok"]:
            doc["detail"] = "The database does not answer."
        return JSONResponse(doc, status_code=200 if database["ok"] else 503)

    @app.get("/docs-assets/redoc.standalone.js", include_in_schema=False)
    async def redoc_js() -> Response:
        return Response(redoc_bundle(), media_type="text/javascript", headers={"Cache-Control": "max-age=86400"})

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        page = get_redoc_html(
            openapi_url="/openapi.json",
            title="cadloc - ReDoc",
            redoc_js_url="/docs-assets/redoc.standalone.js",
            redoc_favicon_url=f"{DOCS_STATIC}/favicon.png",
            with_google_fonts=False,
        )
        page.headers["Content-Security-Policy"] = DOCS_CSP
        return page

    install_handlers(app)
    app.add_middleware(EdgeMiddleware, settings=settings, keys=store.keys)
    return app
