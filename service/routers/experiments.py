"""POST /v1/experiments (a bounded Cranfield experiment as a job), GET /v1/experiments[/{id}], and the
job's figures at GET /v1/experiments/{id}/figures/{instance}.png."""

from __future__ import annotations

import threading
from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import FileResponse

from cadloc.cad.model import PartFeatures

from ..deps import edge
from ..experiments import (
    JOB_ID_PATTERN,
    ExperimentJob,
    ExperimentList,
    ExperimentRequest,
    ExperimentRunner,
    NotAvailable,
    QueueFull,
    TooLargeExperiment,
)
from ..schemas.common import errors
from ..storage import Busy, Conflict, NotFound, Store, TooLarge

router = APIRouter(prefix="/v1/experiments", tags=["experiments"], dependencies=[Depends(edge)])
_CREATE = threading.Lock()
BINARY = {"schema": {"type": "string", "format": "binary"}}


def negotiated(request: Request, media_type: str) -> str:
    """`media_type`, or application/octet-stream for a client that accepts only that (generated clients)."""
    accept = request.headers.get("accept", "").lower()
    if "application/octet-stream" in accept and media_type not in accept and "*/*" not in accept:
        return "application/octet-stream"
    return media_type


def cranfield_features(store: Store) -> dict[str, PartFeatures]:
    """The preloaded Cranfield parts' features by product name (what `run_experiment` takes)."""
    from cadloc.cad.cranfield import cranfield_layout

    asm = store.assemblies.find("cranfield")
    instances, _ = cranfield_layout()
    try:
        if asm is None:
            raise KeyError("cranfield")
        return {product: store.parts.features(asm["parts"][name]) for name, product, _ in instances}
    except (KeyError, NotFound):
        raise NotAvailable(
            "The Cranfield assembly is not loaded in this service, and the experiment runs on its parts: "
            "start the service with the preload (CADLOC_PRELOAD_CRANFIELD=true)."
        ) from None


def get_runner(request: Request) -> ExperimentRunner:
    """The app's experiment runner, made at the first request (it then resumes the jobs a stop left)."""
    state = request.app.state
    with _CREATE:
        runner = getattr(state, "experiments", None)
        if runner is None:
            store: Store = state.store
            runner = state.experiments = ExperimentRunner(
                store.settings.data_dir / "experiments", lambda: cranfield_features(store)
            )
    return runner


Runner = Annotated[ExperimentRunner, Depends(get_runner)]
JobId = Annotated[str, Path(pattern=JOB_ID_PATTERN, description="an experiment job id (32 hex digits)")]


@router.post(
    "",
    status_code=202,
    response_model=ExperimentJob,
    summary="Run a bounded Cranfield experiment as a job (runs x parts under a limit)",
    responses=errors(401, 403, 409, 413, 422, 503),
)
def create_experiment(body: ExperimentRequest, response: Response, runner: Runner) -> ExperimentJob:
    try:
        job = runner.submit(body)
    except TooLargeExperiment as exc:
        raise TooLarge(exc.detail) from None
    except QueueFull as exc:
        raise Busy(exc.detail, retry_after=30) from None
    except NotAvailable as exc:
        raise Conflict(exc.detail) from None
    response.headers["Location"] = f"/v1/experiments/{job.id}"
    return job


@router.get(
    "",
    response_model=ExperimentList,
    summary="The experiment jobs, newest first",
    responses=errors(401, 422),
)
def list_experiments(runner: Runner, limit: Annotated[int, Query(ge=1, le=200)] = 50) -> ExperimentList:
    return ExperimentList(items=runner.recent(limit))


@router.get(
    "/{experiment_id}",
    response_model=ExperimentJob,
    summary="An experiment job: its state, and once done its summary and figures",
    responses=errors(401, 404, 422),
)
def get_experiment(experiment_id: JobId, runner: Runner) -> ExperimentJob:
    job = runner.get(experiment_id)
    if job is None:
        raise NotFound(f"There is no experiment '{experiment_id}'.")
    return job


@router.get(
    "/{experiment_id}/figures/{instance}.png",
    summary="One part's figure of a finished experiment (PNG: errors before and after, mm and degrees)",
    response_class=FileResponse,
    responses={
        200: {
            "description": "the figure; application/octet-stream when only that is accepted",
            "content": {"image/png": BINARY, "application/octet-stream": BINARY},
        },
        **errors(401, 404, 422),
    },
)
def get_figure(
    experiment_id: JobId, instance: Annotated[str, Path(max_length=256)], runner: Runner, request: Request
) -> FileResponse:
    path = runner.figure(experiment_id, instance)
    if path is None:
        raise NotFound(f"Experiment '{experiment_id}' has no figure for '{instance}'.")
    return FileResponse(path, media_type=negotiated(request, "image/png"))
