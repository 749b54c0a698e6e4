"""STEP bytes on disk under their SHA-256, written atomically."""

from __future__ import annotations

import hashlib
import uuid
from pathlib import Path


class BlobStore:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.folder.mkdir(parents=True, exist_ok=True)

    def put(self, data: bytes) -> str:
        """Keep the bytes under their SHA-256 (atomically); returns the hash."""
        sha = hashlib.sha256(data).hexdigest()
        blob = self.folder / f"{sha}.step"
        if not blob.exists():
            tmp = self.folder / f"{sha}.{uuid.uuid4().hex}.tmp"
            tmp.write_bytes(data)
            tmp.replace(blob)
        return sha

    def get(self, sha: str) -> bytes:
        return (self.folder / f"{sha}.step").read_bytes()
