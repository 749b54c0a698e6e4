"""Parts: extracted in a limited child process (or by a given extractor), stored by id with their
features; the same bytes give the same ids."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable

from sqlalchemy import select

from cadloc.cad.features import ExtractOptions
from cadloc.cad.model import PartFeatures
from cadloc.cad.sandbox import extract_sandboxed

from ..db import PartRow
from ..settings import Settings
from .blobs import BlobStore
from .errors import NotFound

Extractor = Callable[[bytes, str], list[PartFeatures]]


class PartStore:
    def __init__(self, settings: Settings, session, blobs: BlobStore) -> None:
        self.settings = settings
        self.session = session
        self.blobs = blobs
        self._features: dict[str, PartFeatures] = {}

    def known(self, data: bytes) -> list[dict] | None:
        """The stored parts of these exact bytes, if they were uploaded before."""
        sha = hashlib.sha256(data).hexdigest()
        with self.session() as s:
            rows = s.scalars(select(PartRow).where(PartRow.sha256 == sha)).all()
            return [self._doc(r) for r in sorted(rows, key=lambda r: r.id)] if rows else None

    def ingest(self, data: bytes, filename: str, extract: Extractor | None = None) -> list[dict]:
        """Extract (in a limited child process, or by `extract(data, filename)` elsewhere) and store the
        parts of one STEP file. The same bytes give the same ids; the bytes are kept under their SHA-256
        (the name is data, not a path)."""
        sha = hashlib.sha256(data).hexdigest()
        stored = self.known(data)
        if stored is not None:
            return stored
        parts = (extract or self.extract)(data, filename)
        self.blobs.put(data)
        with self.session.begin() as s:
            for p in parts:
                if s.get(PartRow, p.id) is None:
                    s.add(
                        PartRow(
                            id=p.id,
                            sha256=sha,
                            name=p.name,
                            product=p.product,
                            filename=filename[:256],
                            features=json.dumps(p.to_dict(mesh=True)),
                        )
                    )
        for p in parts:
            self._features[p.id] = p
        return [{"id": p.id, "name": p.name, "sha256": sha, "features": p.to_dict(mesh=True)} for p in parts]

    def extract(self, data: bytes, filename: str) -> list[PartFeatures]:
        return extract_sandboxed(
            data,
            filename,
            ExtractOptions(mesh=True),
            timeout=self.settings.extract_timeout,
            memory_mb=self.settings.extract_memory_mb,
        )

    @staticmethod
    def _doc(r: PartRow) -> dict:
        return {"id": r.id, "name": r.name, "sha256": r.sha256, "features": json.loads(r.features)}

    def get(self, part_id: str) -> dict:
        with self.session() as s:
            r = s.get(PartRow, part_id)
            if r is None:
                raise NotFound(f"There is no part '{part_id}'.")
            return self._doc(r)

    def features(self, part_id: str) -> PartFeatures:
        f = self._features.get(part_id)
        if f is None:
            f = self._features[part_id] = PartFeatures.from_dict(self.get(part_id)["features"])
        return f
