"""ASGI middleware that keeps a localhost server local: a Host/Origin check against DNS
rebinding (a web page whose domain re-resolves to 127.0.0.1 reaches the server with a foreign
Host header, or with its own Origin) and a cap on request bodies."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Awaitable, Callable, Iterable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


class BodyTooLargeError(ValueError):
    """A request body passed the server's limit."""


def host_name(value: str) -> str:
    """``"localhost:8765"`` → ``"localhost"``, ``"[::1]:8765"`` → ``"::1"`` (lower case)."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1 : value.find("]")] if "]" in value else value
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


async def _reply(send: Send, status: int, detail: str, headers: Iterable[tuple[bytes, bytes]] = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({
        "type": "http.response.start",
        "status": status,
        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers],
    })
    await send({"type": "http.response.body", "body": body})


class LocalGuard:
    """Refuses (403) a request whose Host is not an allowed name, or whose Origin (sent by
    browsers) is not one of those names; refuses (413) a body whose Content-Length is over
    ``max_body`` bytes (a chunked body is counted as it is read: :func:`read_body`).
    ``allowed_hosts`` containing ``"*"`` turns the host check off (a server meant for a LAN)."""

    def __init__(self, app: ASGIApp, *, allowed_hosts: Iterable[str], max_body: int) -> None:
        self.app = app
        self.allowed = {h.lower().strip("[]") for h in allowed_hosts}
        self.max_body = max_body

    def _allowed(self, name: str) -> bool:
        return "*" in self.allowed or name in self.allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = host_name(headers.get("host", ""))
        if not self._allowed(host):
            await _reply(send, 403, f"host {host!r} is not served here (allowed: {', '.join(sorted(self.allowed))}; see --allow-host)")
            return
        origin = headers.get("origin")
        if origin is not None:
            parts = urlsplit(origin)
            if parts.scheme not in ("http", "https") or not self._allowed((parts.hostname or "").lower()):
                await _reply(send, 403, f"origin {origin!r} is not allowed: the server answers local tools, not web pages")
                return
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            await _reply(send, 413, f"request body of {length} bytes is over the limit of {self.max_body} bytes")
            return
        await self.app(scope, receive, send)


async def read_body(chunks: AsyncIterator[bytes], max_body: int) -> bytes:
    """A request body read chunk by chunk; raises :class:`BodyTooLargeError` as
    soon as it passes ``max_body`` bytes, before the rest arrives."""
    parts, size = [], 0
    async for chunk in chunks:
        size += len(chunk)
        if size > max_body:
            raise BodyTooLargeError(f"request body is over the limit of {max_body} bytes")
        parts.append(chunk)
    return b"".join(parts)
