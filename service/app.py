"""The FastAPI application: routers per resource, errors as {"detail": sentence} with 4xx statuses."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from cadloc.alignment.errors import AlignmentError
from cadloc.cad.errors import CadError
from cadloc.robot.errors import RobotError

from .jobs import JobRunner
from .routers import assemblies, batches, parts, robots, viewer
from .settings import Settings
from .storage import Conflict, NotFound, Store, TooLarge

log = logging.getLogger("cadloc.service")


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    app = FastAPI(
        title="cadloc",
        version="1",
        summary="CAD-driven assembly localization and robot localization",
        description="SI units on the wire: metres, radians, seconds; quaternions x, y, z, w.",
    )
    app.state.store = Store(settings)
    app.state.jobs = JobRunner(app.state.store, settings.batch_workers, settings.dask_scheduler)
    if settings.preload_cranfield:
        app.state.cranfield = app.state.store.preload_cranfield()
    resumed = app.state.jobs.resume()
    if resumed:
        log.info("resumed %d batch job(s) left by a stop", resumed)
    for r in (parts.router, assemblies.router, robots.router, batches.router):
        app.include_router(r)
    app.include_router(viewer.router)

    @app.middleware("http")
    async def limit_json(request: Request, call_next):
        length = request.headers.get("content-length")
        if (
            length
            and length.isdigit()
            and request.headers.get("content-type", "").startswith("application/json")
            and int(length) > settings.max_json_bytes
        ):
            return JSONResponse(
                {"detail": f"The request body is larger than the {settings.max_json_bytes} byte limit for JSON."},
                status_code=413,
            )
        return await call_next(request)

    @app.get("/health", tags=["health"])
    def health() -> dict:
        return {"status": "ok"}

    def handler(status: int):
        async def h(_: Request, exc: Exception) -> JSONResponse:
            return JSONResponse({"detail": getattr(exc, "detail", str(exc))}, status_code=status)

        return h

    app.add_exception_handler(NotFound, handler(404))
    app.add_exception_handler(Conflict, handler(409))
    app.add_exception_handler(TooLarge, handler(413))
    app.add_exception_handler(AlignmentError, handler(422))
    app.add_exception_handler(RobotError, handler(422))

    async def cad_error(_: Request, exc: CadError) -> JSONResponse:
        return JSONResponse({"detail": str(exc), "file": exc.source}, status_code=422)

    app.add_exception_handler(CadError, cad_error)

    async def invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        errs = exc.errors()
        first = errs[0] if errs else {}
        path = ".".join(str(p) for p in first.get("loc", ()))
        return JSONResponse(
            {
                "detail": f"{path}: {first.get('msg', 'invalid')}",
                "errors": [{"loc": list(e.get("loc", ())), "msg": e.get("msg")} for e in errs],
            },
            status_code=422,
        )

    app.add_exception_handler(RequestValidationError, invalid)
    return app
