"""Assemblies (validated, their parts uploaded), their compiled correction plans, and their corrections
(every request and result kept, each under a string id).

An assembly's plan (`alignment.plan.compile_plan` with the service's options) is compiled when the
assembly is created and stored beside it with the code version that made it; the correction workers
read it from there once per assembly. A plan missing or made by other code (an upgrade) is compiled
again before the first correction that needs it, and stored, so a restart does not rebuild it."""

from __future__ import annotations

import json
import logging
import threading
import uuid
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from cadloc.alignment.errors import UnknownPart
from cadloc.alignment.graph import placement_order
from cadloc.alignment.model import Assembly, parse_poses
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import CODE_VERSION, AssemblyPlan, compile_plan

from ..db import AssemblyRow, CorrectionRow, PlanRow, Sessions
from ..settings import Settings
from .errors import NotFound, check_count
from .pages import newest_first
from .parts import PartStore

log = logging.getLogger("cadloc.service.assemblies")

SERVICE_OPTIONS = CorrectionOptions()
"""The options the service corrects with (and compiles its plans for)."""


class AssemblyStore:
    def __init__(self, settings: Settings, session: Sessions, parts: PartStore, writes: Sessions) -> None:
        self.settings = settings
        self.session = session
        self.writes = writes  # BEGIN IMMEDIATE on SQLite: concurrent writers wait instead of failing
        self.parts = parts
        self._assemblies: dict[str, Assembly] = {}  # parsed documents (an assembly never changes)
        self._planned: set[str] = set()  # assemblies whose plan of this code is known to be stored
        self._plan_lock = threading.Lock()  # one compilation at a time in this process

    def compile(self, asm: Assembly) -> AssemblyPlan:
        """The assembly's plan, compiled from its parts' stored features."""
        refs = sorted(set(asm.parts.values()))
        return compile_plan(asm, {r: self.parts.features(r) for r in refs}, SERVICE_OPTIONS)

    def assembly(self, aid: str) -> Assembly:
        """The stored assembly, parsed (NotFound if there is none)."""
        asm = self._assemblies.get(aid)
        if asm is None:
            asm = Assembly.from_dict(self.get(aid))
            if len(self._assemblies) > 1024:
                self._assemblies.clear()
            self._assemblies[aid] = asm
        return asm

    def _store_plan(self, aid: str, plan: AssemblyPlan) -> None:
        data = plan.to_bytes()
        try:
            with self.writes.begin() as s:
                row = s.get(PlanRow, aid)
                if row is None:
                    s.add(PlanRow(assembly_id=aid, key=plan.key, code_version=CODE_VERSION, plan=data))
                else:
                    row.key, row.code_version, row.plan = plan.key, CODE_VERSION, data
        except IntegrityError:  # another replica stored it first: the same content
            log.info("the plan of assembly %s was stored by another process", aid)
        self._planned.add(aid)

    def ensure_plan(self, aid: str) -> None:
        """Make sure the assembly's plan, made by this code, is stored (compiled again if not)."""
        if aid in self._planned:
            return
        with self._plan_lock:
            if aid in self._planned:
                return
            with self.session() as s:
                version = s.scalar(select(PlanRow.code_version).where(PlanRow.assembly_id == aid))
            if version == CODE_VERSION:
                self._planned.add(aid)
                return
            asm = self.assembly(aid)
            log.info("compiling the plan of assembly %s (%s)", aid, "stale" if version else "missing")
            self._store_plan(aid, self.compile(asm))

    def plan_bytes(self, aid: str) -> bytes | None:
        """The stored plan's bytes, if one of this code is stored."""
        with self.session() as s:
            row = s.get(PlanRow, aid)
            return row.plan if row is not None and row.code_version == CODE_VERSION else None

    def create(self, doc: dict[str, Any]) -> dict[str, Any]:
        """Check (the sequence graph, the parts named) and store an Assembly document."""
        if isinstance(doc.get("parts"), dict):
            check_count(len(doc["parts"]), "instances", self.settings.max_instances)
        asm = Assembly.from_dict(doc)
        placement_order(asm)
        stored_ids = self.parts.exists(set(asm.parts.values()))
        for inst, ref in asm.parts.items():
            if ref not in stored_ids:
                raise UnknownPart(f"Instance '{inst}' names part '{ref}', which has not been uploaded.")
        plan = self.compile(asm)  # here, so that the first correction finds it
        aid = str(uuid.uuid4())
        stored = asm.to_dict()
        with self.writes.begin() as s:
            row = AssemblyRow(id=aid, name=asm.name[:256], document=json.dumps(stored))
            s.add(row)
            s.flush()
            s.add(PlanRow(assembly_id=aid, key=plan.key, code_version=CODE_VERSION, plan=plan.to_bytes()))
        self._planned.add(aid)
        self._assemblies[aid] = asm
        return {"id": aid, **stored, "created": row.created}

    def get(self, aid: str) -> dict[str, Any]:
        with self.session() as s:
            r = s.get(AssemblyRow, aid)
            if r is None:
                raise NotFound(f"There is no assembly '{aid}'.")
            return {"id": r.id, **json.loads(r.document), "created": r.created}

    def find(self, name: str) -> dict[str, Any] | None:
        with self.session() as s:
            r = s.scalars(select(AssemblyRow).where(AssemblyRow.name == name).order_by(AssemblyRow.created)).first()
            return None if r is None else {"id": r.id, **json.loads(r.document), "created": r.created}

    def page(self, name: str | None, limit: int, after: str | None) -> tuple[list[dict[str, Any]], str | None]:
        stmt = select(AssemblyRow)
        if name is not None:
            stmt = stmt.where(AssemblyRow.name == name)
        with self.session() as s:
            rows, nxt = newest_first(s, stmt, AssemblyRow.created, AssemblyRow.id, limit, after)
            return [
                {"id": r.id, "name": r.name, "instances": len(json.loads(r.document)["parts"]), "created": r.created}
                for r in rows
            ], nxt

    def check_poses(self, aid: str, poses: list[dict[str, Any]]) -> None:
        """Raise what a correction of these Poses documents would refuse (unknown assembly, instances,
        bad poses, too many), before any work is queued; and make sure its plan is stored for the workers."""
        asm = self.assembly(aid)
        check_count(len(poses), "observations", self.settings.max_observations)
        for doc in poses:
            check_count(len(doc["poses"]), "poses", self.settings.max_instances)
            parse_poses(doc, asm)
        self.ensure_plan(aid)

    def record(self, aid: str, requests: list[dict[str, Any]], results: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Store each (request, result) pair; the results come back with their correction ids."""
        out = []
        with self.writes.begin() as s:
            for req, res in zip(requests, results, strict=True):
                cid = uuid.uuid4().hex
                s.add(CorrectionRow(public_id=cid, assembly_id=aid, request=json.dumps(req), result=json.dumps(res)))
                out.append({"id": cid, **res})
        return out

    @staticmethod
    def _record(r: CorrectionRow) -> dict[str, Any]:
        return {
            "id": r.public_id,
            "created": r.created,
            "request": json.loads(r.request),
            "result": {"id": r.public_id, **json.loads(r.result)},
        }

    def corrections(self, aid: str, limit: int = 100) -> list[dict[str, Any]]:
        """The assembly's correction history, newest first: every request and its result."""
        self.get(aid)
        with self.session() as s:
            rows = s.scalars(
                select(CorrectionRow)
                .where(CorrectionRow.assembly_id == aid)
                .order_by(CorrectionRow.id.desc())
                .limit(limit)
            ).all()
            return [self._record(r) for r in rows]

    def correction(self, aid: str, cid: str) -> dict[str, Any]:
        with self.session() as s:
            r = s.scalars(
                select(CorrectionRow).where(CorrectionRow.assembly_id == aid, CorrectionRow.public_id == cid)
            ).first()
            if r is None:
                if s.get(AssemblyRow, aid) is None:
                    raise NotFound(f"There is no assembly '{aid}'.")
                raise NotFound(f"Assembly '{aid}' has no correction '{cid}'.")
            return self._record(r)

    def count_corrections(self, aid: str) -> int:
        with self.session() as s:
            return int(s.scalar(select(func.count()).where(CorrectionRow.assembly_id == aid)) or 0)
