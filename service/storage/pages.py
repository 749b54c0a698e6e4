"""Newest-first keyset pagination: `?limit=` rows after the opaque cursor `?after=`."""

from __future__ import annotations

import base64
import json
from datetime import datetime
from typing import Any

from sqlalchemy import Select, and_, or_
from sqlalchemy.orm import InstrumentedAttribute, Session

from .errors import Unprocessable


def encode(*values: Any) -> str:
    return base64.urlsafe_b64encode(json.dumps(values, default=str).encode()).decode().rstrip("=")


def decode(cursor: str, n: int) -> list[Any]:
    try:
        values = json.loads(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)))
        if not isinstance(values, list) or len(values) != n:
            raise ValueError
        return values
    except ValueError:
        raise Unprocessable("'after' is not a cursor this service gave: pass the 'next' of a previous page.") from None


def newest_first(
    s: Session,
    stmt: Select[Any],
    created: InstrumentedAttribute[datetime],
    key: InstrumentedAttribute[str],
    limit: int,
    after: str | None,
) -> tuple[list[Any], str | None]:
    """Rows of `stmt` by (created, key) descending, `limit` of them after the cursor; and the next cursor."""
    if after:
        c, k = decode(after, 2)
        try:
            at = datetime.fromisoformat(c)
        except (TypeError, ValueError):
            raise Unprocessable("'after' is not a cursor this service gave.") from None
        stmt = stmt.where(or_(created < at, and_(created == at, key < k)))
    rows = list(s.scalars(stmt.order_by(created.desc(), key.desc()).limit(limit + 1)))
    more = len(rows) > limit
    rows = rows[:limit]
    nxt = encode(getattr(rows[-1], created.key).isoformat(), getattr(rows[-1], key.key)) if more and rows else None
    return rows, nxt
