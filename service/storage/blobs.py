"""STEP bytes on disk under their SHA-256. Uploads stream into a staging file (hashed and counted as
bytes arrive), then are committed under their hash atomically, or discarded."""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any


@dataclass
class Staged:
    """A file being received: written to `path` while `sha` hashes it; `size` bytes so far."""

    name: str
    path: Path
    size: int = 0
    sha: Any = field(default_factory=hashlib.sha256)
    handle: IO[bytes] | None = None

    def write(self, data: bytes) -> None:
        if self.handle is None:
            self.handle = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self.handle.write(data)
        self.sha.update(data)
        self.size += len(data)

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()
            self.handle = None
        elif not self.path.exists():
            self.path.touch()

    @property
    def sha256(self) -> str:
        return str(self.sha.hexdigest())


class BlobStore:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.staging = folder / "staging"
        self.staging.mkdir(parents=True, exist_ok=True)

    def path(self, sha: str) -> Path:
        return self.folder / f"{sha}.step"

    def put(self, data: bytes) -> str:
        """Keep the bytes under their SHA-256 (atomically); returns the hash."""
        sha = hashlib.sha256(data).hexdigest()
        blob = self.path(sha)
        if not blob.exists():
            tmp = self.staging / f"{sha}.{uuid.uuid4().hex}.tmp"
            tmp.write_bytes(data)
            tmp.replace(blob)
        return sha

    def stage(self, name: str) -> Staged:
        return Staged(name, self.staging / f"{uuid.uuid4().hex}.part")

    def commit(self, staged: Staged) -> str:
        """Move a fully received file under its hash (dropping it if those bytes are kept already)."""
        staged.close()
        sha = staged.sha256
        blob = self.path(sha)
        if blob.exists():
            staged.path.unlink(missing_ok=True)
        else:
            staged.path.replace(blob)
        return sha

    def discard(self, staged: Staged) -> None:
        staged.close()
        staged.path.unlink(missing_ok=True)

    def get(self, sha: str) -> bytes:
        return self.path(sha).read_bytes()

    def delete(self, sha: str) -> None:
        self.path(sha).unlink(missing_ok=True)

    def clean_staging(self) -> int:
        """Remove what a stop left half-received; returns how many files."""
        n = 0
        for p in self.staging.iterdir():
            p.unlink(missing_ok=True)
            n += 1
        return n
