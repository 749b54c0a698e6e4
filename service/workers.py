"""What runs in the correction pool's worker processes: plain functions of picklable arguments.

A worker reads the assembly and its parts' features from the database the first time it corrects
that assembly, and keeps them (assemblies and parts never change once stored). The job is
`correct_job(database_url, assembly_id, poses)`; the compiled plan of the fast-correction work slots
in at `_correct`, one call.
"""

from __future__ import annotations

import json
import os
from collections import OrderedDict
from typing import Any

from sqlalchemy import select

from cadloc.alignment.correction import correct
from cadloc.alignment.model import Assembly, parse_poses
from cadloc.cad.model import PartFeatures

from .db import AssemblyRow, PartRow, Sessions, make_sessionmaker

_SESSIONS: dict[str, Sessions] = {}
_PROBLEMS: OrderedDict[str, tuple[Assembly, dict[str, PartFeatures]]] = OrderedDict()
MAX_CACHED_ASSEMBLIES = 32


def init_worker(nice: int) -> None:
    """Run below the server's priority: the event loop answers first when both want a core."""
    if nice:
        os.nice(nice)


def _session(url: str) -> Sessions:
    s = _SESSIONS.get(url)
    if s is None:
        _, s, _ = make_sessionmaker(url, migrate_schema=False)
        _SESSIONS[url] = s
    return s


def load_problem(url: str, assembly_id: str) -> tuple[Assembly, dict[str, PartFeatures]]:
    """The assembly and the features of its parts, read once per worker."""
    key = f"{url}#{assembly_id}"
    got = _PROBLEMS.get(key)
    if got is not None:
        _PROBLEMS.move_to_end(key)
        return got
    with _session(url)() as s:
        row = s.get(AssemblyRow, assembly_id)
        if row is None:
            raise LookupError(assembly_id)
        asm = Assembly.from_dict(json.loads(row.document))
        refs = sorted(set(asm.parts.values()))
        rows = s.scalars(select(PartRow).where(PartRow.id.in_(refs))).all()
        features = {r.id: PartFeatures.from_dict(json.loads(r.features)) for r in rows}
    _PROBLEMS[key] = (asm, features)
    while len(_PROBLEMS) > MAX_CACHED_ASSEMBLIES:
        _PROBLEMS.popitem(last=False)
    return asm, features


def _correct(asm: Assembly, features: dict[str, PartFeatures], poses: dict[str, Any]) -> dict[str, Any]:
    return correct(asm, features, parse_poses(poses, asm)).to_dict()


def correct_job(database_url: str, assembly_id: str, poses: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Correction documents for each Poses document, in order."""
    asm, features = load_problem(database_url, assembly_id)
    return [_correct(asm, features, p) for p in poses]
