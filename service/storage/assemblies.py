"""Assemblies (validated, their parts uploaded) and their corrections (every request and result kept,
each under a string id)."""

from __future__ import annotations

import json
import uuid
from typing import Any

from sqlalchemy import func, select

from cadloc.alignment.errors import UnknownPart
from cadloc.alignment.graph import placement_order
from cadloc.alignment.model import Assembly, parse_poses

from ..db import AssemblyRow, CorrectionRow, Sessions
from ..settings import Settings
from .errors import NotFound, check_count
from .pages import newest_first
from .parts import PartStore


class AssemblyStore:
    def __init__(self, settings: Settings, session: Sessions, parts: PartStore, writes: Sessions) -> None:
        self.settings = settings
        self.session = session
        self.writes = writes  # BEGIN IMMEDIATE on SQLite: concurrent writers wait instead of failing
        self.parts = parts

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
        aid = str(uuid.uuid4())
        stored = asm.to_dict()
        with self.writes.begin() as s:
            row = AssemblyRow(id=aid, name=asm.name[:256], document=json.dumps(stored))
            s.add(row)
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
        bad poses, too many), before any work is queued."""
        asm = Assembly.from_dict(self.get(aid))
        check_count(len(poses), "observations", self.settings.max_observations)
        for doc in poses:
            check_count(len(doc["poses"]), "poses", self.settings.max_instances)
            parse_poses(doc, asm)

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
