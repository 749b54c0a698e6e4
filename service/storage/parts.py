"""Parts: extracted in the kernel pool (or by a given extractor), stored by id with their features;
the same bytes give the same ids."""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import defer

from cadloc.cad.model import PartFeatures

from ..db import JobRow, PartRow, Sessions
from ..settings import Settings
from .blobs import BlobStore
from .errors import NotFound
from .pages import newest_first

Extractor = Callable[[bytes, str], list[PartFeatures]]
MAX_CACHED_FEATURES = 256


class PartStore:
    def __init__(self, settings: Settings, session: Sessions, blobs: BlobStore, writes: Sessions) -> None:
        self.settings = settings
        self.session = session
        self.writes = writes  # BEGIN IMMEDIATE on SQLite: concurrent writers wait instead of failing
        self.blobs = blobs
        self._features: OrderedDict[str, PartFeatures] = OrderedDict()

    def known(self, sha: str) -> list[dict[str, Any]] | None:
        """The stored parts of the bytes with this SHA-256, if they were uploaded before."""
        with self.session() as s:
            rows = s.scalars(select(PartRow).where(PartRow.sha256 == sha)).all()
            return [self._doc(r) for r in sorted(rows, key=lambda r: r.id)] if rows else None

    def ingest(self, data: bytes, filename: str, extract: Extractor) -> list[dict[str, Any]]:
        """Store the parts of one STEP file, extracted by `extract(data, filename)` unless those bytes
        are known; the bytes are kept under their SHA-256 (the name is data, not a path)."""
        sha = hashlib.sha256(data).hexdigest()
        stored = self.known(sha)
        if stored is not None:
            return stored
        parts = extract(data, filename)
        self.blobs.put(data)
        return self.store(parts, sha, filename)

    def store(self, parts: list[PartFeatures], sha: str, filename: str) -> list[dict[str, Any]]:
        """Keep extracted parts (a concurrent upload of the same bytes may have stored them first)."""
        try:
            with self.writes.begin() as s:
                for p in parts:
                    if s.get(PartRow, p.id) is None:
                        s.add(
                            PartRow(
                                id=p.id,
                                sha256=sha,
                                name=p.name[:256],
                                product=p.product[:256],
                                filename=filename[:256],
                                features=json.dumps(p.to_dict(mesh=True)),
                            )
                        )
        except IntegrityError:
            pass  # the same bytes, stored by a concurrent request: the rows are the same
        return self.known(sha) or []

    def referenced(self, sha: str) -> bool:
        """Whether a stored part or an unfinished job needs the bytes with this hash."""
        with self.session() as s:
            if s.scalars(select(PartRow.id).where(PartRow.sha256 == sha).limit(1)).first() is not None:
                return True
            pending = s.scalars(select(JobRow.files).where(JobRow.status.in_(("queued", "running")))).all()
            return any(sha in files for files in pending)

    @staticmethod
    def _doc(r: PartRow) -> dict[str, Any]:
        return {"id": r.id, "name": r.name, "sha256": r.sha256, "features": json.loads(r.features)}

    def get(self, part_id: str) -> dict[str, Any]:
        with self.session() as s:
            r = s.get(PartRow, part_id)
            if r is None:
                raise NotFound(f"There is no part '{part_id}'.")
            return self._doc(r)

    def get_json(self, part_id: str) -> str:
        """The part document as JSON text, made from the stored features without parsing them."""
        with self.session() as s:
            r = s.get(PartRow, part_id)
            if r is None:
                raise NotFound(f"There is no part '{part_id}'.")
            head = f'{{"id": {json.dumps(r.id)}, "name": {json.dumps(r.name)}, "sha256": "{r.sha256}"'
            return f'{head}, "features": {r.features}}}'

    def features(self, part_id: str) -> PartFeatures:
        f = self._features.get(part_id)
        if f is None:
            f = PartFeatures.from_dict(self.get(part_id)["features"])
            self._features[part_id] = f
            while len(self._features) > MAX_CACHED_FEATURES:
                self._features.popitem(last=False)
        return f

    def exists(self, part_ids: set[str]) -> set[str]:
        """Which of these part ids are stored."""
        with self.session() as s:
            return set(s.scalars(select(PartRow.id).where(PartRow.id.in_(sorted(part_ids)))).all())

    def page(
        self, name: str | None, sha256: str | None, limit: int, after: str | None
    ) -> tuple[list[dict[str, Any]], str | None]:
        stmt = select(PartRow).options(defer(PartRow.features))
        if name is not None:
            stmt = stmt.where(PartRow.name == name)
        if sha256 is not None:
            stmt = stmt.where(PartRow.sha256 == sha256.lower())
        with self.session() as s:
            rows, nxt = newest_first(s, stmt, PartRow.created, PartRow.id, limit, after)
            return [
                {
                    "id": r.id,
                    "name": r.name,
                    "product": r.product,
                    "sha256": r.sha256,
                    "filename": r.filename,
                    "created": r.created,
                }
                for r in rows
            ], nxt
