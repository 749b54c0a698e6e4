"""The edge middleware (pure ASGI): the API key and the body size limits, before any byte of a body
is read.

- Under /v1 a request needs a key (GET and HEAD a read key, anything else a write key) when keys
  exist; it is refused before the body is touched.
- A multipart body may have `max_request_bytes` (its files are limited one by one while they stream,
  by the upload parser); any other body `max_json_bytes`, whatever its content type or casing and
  whether it is chunked or not. A declared Content-Length over the limit is refused at once; a body
  that grows past it is refused when the limit is crossed. Non-multipart bodies are read here (up to
  the limit) and handed on whole.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from starlette.concurrency import run_in_threadpool

from .keys import KeyRing
from .settings import Settings

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

READ_METHODS = {"GET", "HEAD", "OPTIONS"}
UPLOAD_PATHS = {"/v1/parts", "/v1/batches"}  # multipart, parsed as it streams


class BodyTooLarge(Exception):
    """Raised by the counting `receive` when a streaming body crosses its limit."""

    def __init__(self, limit: int) -> None:
        super().__init__(limit)
        self.limit = limit


async def send_error(send: Send, status: int, detail: str, headers: dict[str, str] | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


def too_large(limit: int, what: str) -> str:
    return f"The request body is larger than the {limit} byte limit for {what}."


class EdgeMiddleware:
    def __init__(self, app: ASGIApp, settings: Settings, keys: KeyRing) -> None:
        self.app = app
        self.settings = settings
        self.keys = keys

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        method = scope["method"]
        if scope["path"].startswith("/v1/") or scope["path"] == "/v1":
            need = "read" if method in READ_METHODS else "write"
            auth = headers.get("authorization")
            if self.keys.fresh():  # the keys are in memory: a hash and a compare, no thread hop
                refusal = self.keys.check(auth, need)
            else:
                refusal = await run_in_threadpool(self.keys.check, auth, need)
            if refusal is not None:
                status, detail = refusal
                extra = {"WWW-Authenticate": "Bearer"} if status == 401 else {}
                if _big_body(headers):  # do not drain what was refused: close once answered
                    extra["Connection"] = "close"
                await send_error(send, status, detail, extra)
                return
        multipart = scope["path"] in UPLOAD_PATHS and headers.get("content-type", "").strip().lower().startswith(
            "multipart/"
        )
        limit = self.settings.max_request_bytes if multipart else self.settings.max_json_bytes
        what = "an upload" if multipart else "a JSON body"
        length = headers.get("content-length")
        if length is not None:
            if not length.strip().isdigit():
                await send_error(send, 400, "The Content-Length header is not a number.", {"Connection": "close"})
                return
            if int(length) > limit:
                await send_error(send, 413, too_large(limit, what), {"Connection": "close"})
                return
        elif "transfer-encoding" not in headers:
            await self.app(scope, receive, send)  # no body
            return
        if multipart:
            await self.app(scope, counting(receive, limit), send)
            return
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            if len(body) > limit:
                await send_error(send, 413, too_large(limit, what), {"Connection": "close"})
                return
            if not message.get("more_body", False):
                break
        await self.app(scope, replay(bytes(body), receive), send)


def _big_body(headers: dict[str, str]) -> bool:
    length = headers.get("content-length", "0").strip()
    return "transfer-encoding" in headers or not length.isdigit() or int(length) > 65536


def counting(receive: Receive, limit: int) -> Receive:
    """`receive` that raises BodyTooLarge once more than `limit` body bytes came."""
    seen = 0

    async def wrapped() -> Message:
        nonlocal seen
        message = await receive()
        if message["type"] == "http.request":
            seen += len(message.get("body", b""))
            if seen > limit:
                raise BodyTooLarge(limit)
        return message

    return wrapped


def replay(body: bytes, receive: Receive) -> Receive:
    """`receive` that gives the whole body once, then waits on the real one (for a disconnect)."""
    sent = False

    async def wrapped() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return wrapped
