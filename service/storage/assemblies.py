"""Assemblies (validated, their parts uploaded) and their corrections (every request and result kept)."""

from __future__ import annotations

import json
import uuid

from sqlalchemy import select

from cadloc.alignment.correction import GeometryCache, correct
from cadloc.alignment.errors import UnknownPart
from cadloc.alignment.graph import placement_order
from cadloc.alignment.model import Assembly, parse_poses

from ..db import AssemblyRow, CorrectionRow
from ..settings import Settings
from .errors import NotFound, check_count
from .parts import PartStore


class AssemblyStore:
    def __init__(self, settings: Settings, session, parts: PartStore) -> None:
        self.settings = settings
        self.session = session
        self.parts = parts
        self.geometry = GeometryCache()

    def create(self, doc: dict) -> dict:
        if isinstance(doc, dict) and isinstance(doc.get("parts"), dict):
            check_count(len(doc["parts"]), "instances", self.settings.max_instances)
        asm = Assembly.from_dict(doc)
        placement_order(asm)
        for inst, ref in asm.parts.items():
            try:
                self.parts.features(ref)
            except NotFound:
                raise UnknownPart(f"Instance '{inst}' names part '{ref}', which has not been uploaded.") from None
        aid = str(uuid.uuid4())
        stored = asm.to_dict()
        with self.session.begin() as s:
            s.add(AssemblyRow(id=aid, name=asm.name, document=json.dumps(stored)))
        return {"id": aid, **stored}

    def get(self, aid: str) -> dict:
        with self.session() as s:
            r = s.get(AssemblyRow, aid)
            if r is None:
                raise NotFound(f"There is no assembly '{aid}'.")
            return {"id": r.id, **json.loads(r.document)}

    def find(self, name: str) -> dict | None:
        with self.session() as s:
            r = s.scalars(select(AssemblyRow).where(AssemblyRow.name == name).order_by(AssemblyRow.created)).first()
            return None if r is None else {"id": r.id, **json.loads(r.document)}

    def correct(self, aid: str, poses_doc: dict) -> dict:
        doc = self.get(aid)
        asm = Assembly.from_dict(doc)
        if isinstance(poses_doc, dict) and isinstance(poses_doc.get("poses"), dict):
            check_count(len(poses_doc["poses"]), "poses", self.settings.max_instances)
        obs = parse_poses(poses_doc, asm)
        parts = {ref: self.parts.features(ref) for ref in set(asm.parts.values())}
        result = correct(asm, parts, obs, cache=self.geometry).to_dict()
        with self.session.begin() as s:
            s.add(CorrectionRow(assembly_id=aid, request=json.dumps(poses_doc), result=json.dumps(result)))
        return result

    def corrections(self, aid: str, limit: int = 100) -> list[dict]:
        """The assembly's correction history, newest first: every request and its result."""
        self.get(aid)
        with self.session() as s:
            rows = s.scalars(
                select(CorrectionRow)
                .where(CorrectionRow.assembly_id == aid)
                .order_by(CorrectionRow.id.desc())
                .limit(limit)
            ).all()
            return [
                {
                    "id": r.id,
                    "created": r.created.isoformat() if r.created else None,
                    "request": json.loads(r.request),
                    "result": json.loads(r.result),
                }
                for r in rows
            ]
