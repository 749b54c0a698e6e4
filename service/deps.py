"""FastAPI dependencies: the running app's store and pools, and the API key scheme (documented here,
checked by the edge middleware). All are `async def`: none blocks, and FastAPI would otherwise run each
in its thread pool, a thread hop per dependency per request."""

from __future__ import annotations

from typing import Annotated, cast

from fastapi import Depends, Query, Request
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials

from .jobs import JobRunner
from .keys import bearer
from .pools import CorrectionPool, KernelPool
from .settings import Settings
from .storage import Store, Unprocessable


async def get_store(request: Request) -> Store:
    return cast(Store, request.app.state.store)


async def get_kernel(request: Request) -> KernelPool:
    return cast(KernelPool, request.app.state.kernel)


async def get_corrections(request: Request) -> CorrectionPool:
    return cast(CorrectionPool, request.app.state.corrections)


async def get_jobs(request: Request) -> JobRunner:
    return cast(JobRunner, request.app.state.jobs)


async def get_settings(request: Request) -> Settings:
    return cast(Settings, request.app.state.store.settings)


async def api_key(credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]) -> None:
    """The Bearer key (see the edge middleware for the check)."""


def _query_names(d: Dependant) -> set[str]:
    names = {p.alias for p in d.query_params}
    for sub in d.dependencies:
        names |= _query_names(sub)
    return names


async def known_query(request: Request) -> None:
    """A query parameter the endpoint does not take is refused (a typo would otherwise be ignored)."""
    route = request.scope.get("route")
    if not isinstance(route, APIRoute) or not request.query_params:
        return
    names = _query_names(route.dependant)
    unknown = sorted(set(request.query_params) - names)
    if unknown:
        takes = ", ".join(sorted(names)) or "none"
        raise Unprocessable(f"Unknown query parameter '{unknown[0]}'; this endpoint takes: {takes}.")
    # every parameter is a single value: a repeated one would silently keep only its last value
    repeated = sorted(k for k in set(request.query_params) if len(request.query_params.getlist(k)) > 1)
    if repeated:
        n = len(request.query_params.getlist(repeated[0]))
        raise Unprocessable(f"Query parameter '{repeated[0]}' is given {n} times; give it once.")


async def edge(credentials: Annotated[None, Depends(api_key)], query: Annotated[None, Depends(known_query)]) -> None:
    """What every /v1 route shares."""


StoreDep = Annotated[Store, Depends(get_store)]
KernelDep = Annotated[KernelPool, Depends(get_kernel)]
CorrectionsDep = Annotated[CorrectionPool, Depends(get_corrections)]
JobsDep = Annotated[JobRunner, Depends(get_jobs)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
Limit = Annotated[int, Query(ge=1, le=1000, description="items per page")]
After = Annotated[str | None, Query(max_length=512, description="the `next` cursor of the previous page")]
