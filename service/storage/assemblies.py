"""Assemblies (validated, their parts uploaded), their compiled correction plans, and their corrections
(every request and result kept, each under a string id).

An assembly's plan (`alignment.plan.compile_plan` with the service's options) is compiled when the
assembly is created and stored beside it with the code version that made it; the correction workers
read it from there once per assembly. A plan missing or made by other code (an upgrade) is compiled
again before the first correction that needs it, and stored, so a restart does not rebuild it.

A plan holds the hypothesis tables of the configurations it has met. An assembly with designed poses
gets those of its design at compilation; one without (the preloaded Cranfield demo) may be given warm-up
observations (`warm`): they are corrected once at compilation, so that the stored plan carries the
tables of the configurations they reach and no worker compiles them at its first request."""

from __future__ import annotations

import json
import logging
import threading
import uuid
from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from cadloc.alignment.errors import UnknownPart
from cadloc.alignment.graph import placement_order
from cadloc.alignment.model import Assembly, Observation
from cadloc.alignment.options import CorrectionOptions
from cadloc.alignment.plan import CODE_VERSION, AssemblyPlan, compile_plan, correct_planned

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
        self.warm: dict[str, list[Mapping[str, Observation]]] = {}  # warm-up observations by assembly id

    def compile(self, asm: Assembly, warm: Sequence[Mapping[str, Observation]] = ()) -> AssemblyPlan:
        """The assembly's plan, compiled from its parts' stored features, its tables filled for the
        configurations the `warm` observations (world poses by instance) reach."""
        refs = sorted(set(asm.parts.values()))
        plan = compile_plan(asm, {r: self.parts.features(r) for r in refs}, SERVICE_OPTIONS)
        for obs in warm:
            correct_planned(plan, obs)
        return plan

    def warm_up(self, aid: str, warm: Sequence[Mapping[str, Observation]]) -> None:
        """Keep `warm` as the assembly's warm-up observations, and make sure its stored plan is of this
        code and holds the tables they reach: compiled again if stale or missing; a current plan made
        without them (by an older service) is corrected with the first one, then with all of them if that
        one met a configuration the plan did not hold, and stored again."""
        self.warm[aid] = list(warm)
        self._planned.discard(aid)
        self.ensure_plan(aid)
        data = self.plan_bytes(aid)
        if data is None or not warm:
            return
        plan = AssemblyPlan.from_bytes(data)
        before = len(plan.tables)
        correct_planned(plan, warm[0])
        if len(plan.tables) == before:
            return
        for obs in warm[1:]:
            correct_planned(plan, obs)
        log.info("assembly %s: %d hypothesis tables added to its stored plan", aid, len(plan.tables) - before)
        self._store_plan(aid, plan)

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
            self._store_plan(aid, self.compile(asm, self.warm.get(aid, ())))

    def plan_bytes(self, aid: str) -> bytes | None:
        """The stored plan's bytes, if one of this code is stored."""
        with self.session() as s:
            row = s.get(PlanRow, aid)
            return row.plan if row is not None and row.code_version == CODE_VERSION else None

    def create(self, doc: dict[str, Any], warm: Sequence[Mapping[str, Observation]] = ()) -> dict[str, Any]:
        """Check (the sequence graph, the parts named) and store an Assembly document, with its plan
        (its tables warmed by `warm`, see the module docstring)."""
        if isinstance(doc.get("parts"), dict):
            check_count(len(doc["parts"]), "instances", self.settings.max_instances)
        asm = Assembly.from_dict(doc)
        placement_order(asm)
        stored_ids = self.parts.exists(set(asm.parts.values()))
        for inst, ref in asm.parts.items():
            if ref not in stored_ids:
                raise UnknownPart(f"Instance '{inst}' names part '{ref}', which has not been uploaded.")
        plan = self.compile(asm, warm)  # here, so that the first correction finds it
        aid = str(uuid.uuid4())
        if warm:
            self.warm[aid] = list(warm)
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

    def checks_inline(self, aid: str) -> bool:
        """Whether `check_request` for this assembly needs no database (its document and its stored
        plan are known to this process): then it may run in the event loop."""
        return aid in self._assemblies and aid in self._planned

    def check_request(self, aid: str, poses: list[dict[str, Any]]) -> None:
        """Raise what a correction request would be refused for before any work is queued (an unknown
        assembly, too many observations or poses), and make sure its plan is stored for the workers.
        The poses themselves are parsed by the worker (`alignment.model.parse_poses`: unknown instances,
        bad quaternions or covariances are 422 from there, and nothing is stored)."""
        self.assembly(aid)
        check_count(len(poses), "observations", self.settings.max_observations)
        for doc in poses:
            check_count(len(doc["poses"]), "poses", self.settings.max_instances)
        self.ensure_plan(aid)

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
