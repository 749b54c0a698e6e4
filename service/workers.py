"""What runs in the correction pool's worker processes: plain functions of picklable arguments.

A worker reads an assembly's compiled plan (`alignment.plan.AssemblyPlan`, stored by
`storage.assemblies` when the assembly was created) from the database the first time it corrects that
assembly, and keeps it: the plan carries the assembly, its parts' geometry and collision shapes and the
hypothesis tables, and fills in the tables of the configurations it meets. Without a stored plan of
this code (a race with an upgrade) the worker compiles one from the assembly and its parts' features.
The job is `correct_job(database_url, assembly_id, poses)`: all the Poses documents of a request in one
call, corrected with one plan.
"""

from __future__ import annotations

import json
import logging
import os
from collections import OrderedDict
from typing import Any

from sqlalchemy import select

from cadloc.alignment.errors import InvalidAssembly
from cadloc.alignment.model import Assembly, parse_poses
from cadloc.alignment.plan import CODE_VERSION, AssemblyPlan, compile_plan, correct_planned_many
from cadloc.cad.model import PartFeatures

from .db import AssemblyRow, PartRow, PlanRow, Sessions, make_sessionmaker
from .storage.assemblies import SERVICE_OPTIONS

log = logging.getLogger("cadloc.service.workers")

_SESSIONS: dict[str, Sessions] = {}
_PLANS: OrderedDict[str, AssemblyPlan] = OrderedDict()
MAX_CACHED_PLANS = 32


def init_worker(nice: int) -> None:
    """Run below the server's priority: the event loop answers first when both want a core."""
    if nice:
        os.nice(nice)
    import open3d  # noqa: F401  - the collision tests' kernel: loaded before the first job, not in it


def _session(url: str) -> Sessions:
    s = _SESSIONS.get(url)
    if s is None:
        _, s, _ = make_sessionmaker(url, migrate_schema=False)
        _SESSIONS[url] = s
    return s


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


def correct_job(database_url: str, assembly_id: str, poses: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Correction documents for each Poses document, in order, with the assembly's plan."""
    plan = load_plan(database_url, assembly_id)
    observations = [parse_poses(p, plan.assembly) for p in poses]
    return [c.to_dict() for c in correct_planned_many(plan, observations)]
