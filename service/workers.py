"""What runs in the correction pool's worker processes: plain functions of picklable arguments.

A worker reads an assembly's compiled plan (`alignment.plan.AssemblyPlan`, stored by
`storage.assemblies` when the assembly was created) from the database the first time it corrects that
assembly, and keeps it: the plan carries the assembly, its parts' geometry and collision shapes and the
hypothesis tables, and fills in the tables of the configurations it meets. Without a stored plan of
this code (a race with an upgrade) the worker compiles one from the assembly and its parts' features.
The job is `correct_job(database_url, assembly_id, poses)`: all the Poses documents of a request in one
call, corrected with one plan. The service's own job is `correct_and_store(...)`: the same corrections,
stored in the database by the worker (one transaction, committed before it returns) and answered as the
response body's JSON bytes, so that the server process neither validates, encodes nor writes them.

Tables a worker compiles for configurations its plan had not met are stored back with the plan
(`store_tables`), so a restart or a worker started later reads them instead of compiling them. A worker started with
`init_worker(nice, database_url, warm)` reads the plans of the `warm` assemblies
before its first job (the preloaded demo), so that no request waits for a plan to be read.
"""

from __future__ import annotations

import json
import logging
import os
import uuid
from collections import OrderedDict
from typing import Any

from pydantic import TypeAdapter
from sqlalchemy import insert, select

from cadloc.alignment.errors import InvalidAssembly
from cadloc.alignment.model import Assembly, parse_poses
from cadloc.alignment.plan import CODE_VERSION, AssemblyPlan, compile_plan, correct_planned_many
from cadloc.cad.model import PartFeatures

from .db import AssemblyRow, CorrectionRow, PartRow, PlanRow, Sessions, make_sessionmaker
from .schemas.assemblies import Correction as CorrectionModel
from .storage.assemblies import SERVICE_OPTIONS

log = logging.getLogger("cadloc.service.workers")

_SESSIONS: dict[str, tuple[Sessions, Sessions]] = {}
_PLANS: OrderedDict[str, AssemblyPlan] = OrderedDict()
MAX_CACHED_PLANS = 32
_CORRECTION = TypeAdapter(CorrectionModel)


def init_worker(nice: int, database_url: str | None = None, warm: tuple[str, ...] = ()) -> None:
    """Run below the server's priority (the event loop answers first when both want a core), load the
    collision kernel, and read the plans of the `warm` assemblies, all before the first job."""
    if nice:
        os.nice(nice)
    import open3d  # noqa: F401  - the collision tests' kernel: loaded before the first job, not in it

    for aid in warm if database_url else ():
        try:
            load_plan(database_url, aid)  # type: ignore[arg-type]
        except Exception as e:  # noqa: BLE001 - a warm-up failure only costs the first job its plan read
            log.warning("could not read the plan of assembly %s at start (%s): read at its first job", aid, e)


def ping() -> int:
    """A no-op job (its worker's pid): submitted once per worker at start, so that all are started."""
    return os.getpid()


def _sessions(url: str) -> tuple[Sessions, Sessions]:
    s = _SESSIONS.get(url)
    if s is None:
        _, read, write = make_sessionmaker(url, migrate_schema=False)
        s = _SESSIONS[url] = (read, write)
    return s


def _session(url: str) -> Sessions:
    return _sessions(url)[0]


def load_problem(url: str, assembly_id: str) -> tuple[Assembly, dict[str, PartFeatures]]:
    """The assembly and the features of its parts, from the database."""
    with _session(url)() as s:
        row = s.get(AssemblyRow, assembly_id)
        if row is None:
            raise LookupError(assembly_id)
        asm = Assembly.from_dict(json.loads(row.document))
        refs = sorted(set(asm.parts.values()))
        rows = s.scalars(select(PartRow).where(PartRow.id.in_(refs))).all()
        features = {r.id: PartFeatures.from_dict(json.loads(r.features)) for r in rows}
    return asm, features


def load_plan(url: str, assembly_id: str) -> AssemblyPlan:
    """The assembly's compiled plan: kept by this worker, else the stored one, else compiled here."""
    key = f"{url}#{assembly_id}"
    plan = _PLANS.get(key)
    if plan is not None:
        _PLANS.move_to_end(key)
        return plan
    with _session(url)() as s:
        row = s.get(PlanRow, assembly_id)
        data = row.plan if row is not None and row.code_version == CODE_VERSION else None
    if data is not None:
        try:
            plan = AssemblyPlan.from_bytes(data)
        except InvalidAssembly as e:
            log.warning("the stored plan of assembly %s is unusable (%s): compiling it", assembly_id, e)
    if plan is None:
        asm, features = load_problem(url, assembly_id)
        plan = compile_plan(asm, features, SERVICE_OPTIONS)
    _PLANS[key] = plan
    while len(_PLANS) > MAX_CACHED_PLANS:
        _PLANS.popitem(last=False)
    return plan


def store_tables(url: str, assembly_id: str, plan: AssemblyPlan) -> None:
    """Store the plan back after it compiled tables for configurations it had not met, merged with those
    another worker stored meanwhile (and they are kept here too): a restart or a new worker reads them
    instead of compiling them again. Only over a stored plan of this code and content; a failure is
    logged, never the request's."""
    try:
        with _sessions(url)[1].begin() as s:  # BEGIN IMMEDIATE on SQLite, a row lock elsewhere
            row = s.get(PlanRow, assembly_id, with_for_update=True)
            if row is None or row.code_version != CODE_VERSION or row.key != plan.key:
                return
            stored = AssemblyPlan.from_bytes(row.plan)
            for k, table in stored.tables.items():
                plan.tables.setdefault(k, table)
            if len(plan.tables) > len(stored.tables):
                row.plan = plan.to_bytes()
    except Exception as e:  # noqa: BLE001 - the correction stands; the tables are compiled again elsewhere
        log.warning("could not store the new tables of assembly %s (%s)", assembly_id, e)


def correct_job(database_url: str, assembly_id: str, poses: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Correction documents for each Poses document, in order, with the assembly's plan."""
    plan = load_plan(database_url, assembly_id)
    observations = [parse_poses(p, plan.assembly) for p in poses]
    return [c.to_dict() for c in correct_planned_many(plan, observations)]


def correct_and_store(
    database_url: str, assembly_id: str, poses: list[dict[str, Any]]
) -> tuple[list[str], list[bytes]]:
    """Correct each Poses document (all parsed before any is corrected: a refusal stores nothing), store
    every (request, result) pair in one committed transaction, and return the new correction ids with
    each Correction's JSON body (the response model's, validated here; `id` included)."""
    plan = load_plan(database_url, assembly_id)
    held = len(plan.tables)
    results = correct_job(database_url, assembly_id, poses)
    if len(plan.tables) > held:
        store_tables(database_url, assembly_id, plan)
    ids = [uuid.uuid4().hex for _ in results]
    # the response model's JSON without its id (`id` is its first field): stored as the result, and with the
    # id spliced in front, the answer; one validation and one encoding per correction
    stored = [_CORRECTION.dump_json(_CORRECTION.validate_python(r), exclude={"id"}) for r in results]
    bodies = [b'{"id":"' + i.encode() + b'",' + r[1:] for i, r in zip(ids, stored, strict=True)]
    rows = [
        {"public_id": i, "assembly_id": assembly_id, "request": json.dumps(q), "result": r.decode()}
        for i, q, r in zip(ids, poses, stored, strict=True)
    ]
    with _sessions(database_url)[1].begin() as s:
        s.execute(insert(CorrectionRow), rows)
    return ids, bodies
