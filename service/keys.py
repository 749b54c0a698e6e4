"""API keys: random tokens shown once, stored as SHA-256 hashes, with a read or write scope.

Requests carry `Authorization: Bearer <key>`. With no key stored or provisioned the service is open
(allowed on a loopback address only, with a warning); otherwise a missing or unknown key is 401 and a
read key on a write endpoint 403. Hashes are compared in constant time.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from fastapi import HTTPException, Request
from sqlalchemy import select

from .db import ApiKeyRow

SCOPES = ("read", "write")


def new_key() -> str:
    return "cl_" + secrets.token_urlsafe(32)


def key_hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(store, scope: str) -> str:
    """A new key of `scope`; only its hash is stored. Returns the key (shown once)."""
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {', '.join(SCOPES)}")
    key = new_key()
    with store.session.begin() as s:
        s.add(ApiKeyRow(hash=key_hash(key), scope=scope))
    return key


def provisioned(spec: str) -> list[tuple[str, str]]:
    """(scope, hash) pairs from CADLOC_API_KEYS ("read:<hex>,write:<hex>")."""
    out = []
    for item in filter(None, (x.strip() for x in spec.split(","))):
        scope, _, h = item.partition(":")
        if scope not in SCOPES or len(h) != 64:
            raise ValueError(f"CADLOC_API_KEYS: '{item}' is not scope:sha256-hex")
        out.append((scope, h.lower()))
    return out


def all_keys(store) -> list[tuple[str, str]]:
    with store.session() as s:
        rows = s.scalars(select(ApiKeyRow)).all()
    return [(r.scope, r.hash) for r in rows] + provisioned(store.settings.api_keys)


def require(scope: str):
    """A dependency: the request's key must exist and allow `scope` (write allows read)."""

    def check(request: Request) -> None:
        store = request.app.state.store
        keys = all_keys(store)
        if not keys:
            return  # open service (loopback only; see cli serve)
        auth = request.headers.get("authorization", "")
        if not auth.lower().startswith("bearer "):
            raise HTTPException(
                401,
                "An API key is required: send 'Authorization: Bearer <key>'.",
                headers={"WWW-Authenticate": "Bearer"},
            )
        h = key_hash(auth[7:].strip())
        found = None
        for sc, kh in keys:  # every hash compared, in constant time each
            if hmac.compare_digest(kh, h):
                found = sc
        if found is None:
            raise HTTPException(401, "The API key is not valid.", headers={"WWW-Authenticate": "Bearer"})
        if scope == "write" and found != "write":
            raise HTTPException(403, "This API key may only read; this endpoint writes.")

    return check
