"""API keys: random tokens shown once, stored as SHA-256 hashes, with a read or write scope.

Requests to /v1 carry `Authorization: Bearer <key>`. With no key stored or provisioned the service is
open (allowed on a loopback address only, with a warning); otherwise a missing or unknown key is 401
and a read key on a write endpoint 403. Hashes are compared in constant time. The check runs in the
edge middleware, before any byte of the body is read.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import time
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import Depends
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select

from .db import ApiKeyRow, Sessions

SCOPES = ("read", "write")
CACHE_SECONDS = 1.0  # a key created by another process (or replica) counts within this

# documents the scheme in OpenAPI (the check itself is in the middleware)
bearer = HTTPBearer(auto_error=False, description="An API key: `cadloc keys create --scope read|write`.")


def new_key() -> str:
    return "cl_" + secrets.token_urlsafe(32)


def key_hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def provisioned(spec: str) -> list[tuple[str, str]]:
    """(scope, hash) pairs from CADLOC_API_KEYS ("read:<hex>,write:<hex>")."""
    out = []
    for item in filter(None, (x.strip() for x in spec.split(","))):
        scope, _, h = item.partition(":")
        if scope not in SCOPES or len(h) != 64:
            raise ValueError(f"CADLOC_API_KEYS: '{item}' is not scope:sha256-hex")
        out.append((scope, h.lower()))
    return out


class KeyRing:
    """The stored and provisioned keys, read from the database at most once a CACHE_SECONDS."""

    def __init__(self, session: Sessions, spec: str, writes: Sessions | None = None) -> None:
        self.session = session
        self.writes = writes or session
        self.provisioned = provisioned(spec)
        self._keys: list[tuple[str, str]] = []
        self._read_at = -1e18
        self._lock = threading.Lock()

    def create(self, scope: str) -> str:
        """A new key of `scope`; only its hash is stored. Returns the key (shown once)."""
        if scope not in SCOPES:
            raise ValueError(f"scope must be one of {', '.join(SCOPES)}")
        key = new_key()
        with self.writes.begin() as s:
            s.add(ApiKeyRow(hash=key_hash(key), scope=scope))
        self._read_at = -1e18
        return key

    def keys(self) -> list[tuple[str, str]]:
        with self._lock:
            if time.monotonic() - self._read_at > CACHE_SECONDS:
                with self.session() as s:
                    rows = s.scalars(select(ApiKeyRow)).all()
                self._keys = [(r.scope, r.hash) for r in rows] + self.provisioned
                self._read_at = time.monotonic()
            return self._keys

    def fresh(self) -> bool:
        """Whether `keys()` (and so `check`) would answer from memory, without the database."""
        return time.monotonic() - self._read_at <= CACHE_SECONDS

    def check(self, authorization: str | None, scope: str) -> tuple[int, str] | None:
        """None when the request may go on, else (status, sentence)."""
        keys = self.keys()
        if not keys:
            return None  # open service (loopback only; see cli serve)
        auth = authorization or ""
        if not auth.lower().startswith("bearer "):
            return 401, "An API key is required: send 'Authorization: Bearer <key>'."
        h = key_hash(auth[7:].strip())
        found = None
        for sc, kh in keys:  # every hash compared, in constant time each
            if hmac.compare_digest(kh, h):
                found = sc
        if found is None:
            return 401, "The API key is not valid."
        if scope == "write" and found != "write":
            return 403, "This API key may only read; this endpoint writes."
        return None


def require(scope: str) -> Callable[..., None]:
    """A route dependency naming the scope a route needs: it documents the Bearer scheme in OpenAPI;
    the check itself (GET/HEAD read, anything else write) is the edge middleware's, before the body."""
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {', '.join(SCOPES)}")

    def documented(credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]) -> None:
        return None

    return documented


def create_key(store: Any, scope: str) -> str:
    """A new key of `scope` in `store` (a Store); the key is returned once."""
    return store.keys.create(scope)  # type: ignore[no-any-return]


def all_keys(store: Any) -> list[tuple[str, str]]:
    return store.keys.keys()  # type: ignore[no-any-return]
