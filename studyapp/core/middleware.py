"""The app's outer ASGI layer (one pass per request, before routing): field-deployment guards.

- Proxies: ``X-Forwarded-For`` / ``X-Forwarded-Proto`` are believed only when the direct peer
  is in ``settings.trusted_proxies``; the client becomes the right-most forwarded address that
  is not itself a trusted proxy. Everything else (login throttling, audit) reads
  ``request.client`` and so sees the same address.
- Ids: a path segment of digits above :data:`~studyapp.models.common.MAX_ID` (``2**63 - 1``,
  the largest SQLite/PostgreSQL integer) answers 404 before any route could overflow the
  database driver (the routes' own ids are :data:`~studyapp.models.common.DbId`, the same
  bound, which answers 422 for ids in a query or a body).
- Body size: a body above ``settings.max_body_bytes`` answers 413, whether its
  ``Content-Length`` says so or it streams past the limit (chunked): then the app's own
  answer (FastAPI turns a failed body read into 400) is replaced by the 413. Only the robot's
  upload routes (:data:`ROBOT_BODY_ROUTES`: the agent's telemetry, bag imports) get the
  larger ``settings.robot_max_body_bytes``.
- Headers: ``Content-Security-Policy`` (same-origin scripts, styles, images; no framing; a
  response that sets its own, :func:`csp` with the hashes of its inline styles, keeps it),
  ``X-Frame-Options: DENY``, ``Referrer-Policy: same-origin``, ``X-Content-Type-Options``,
  and ``Strict-Transport-Security`` when the request came over HTTPS.
"""

from __future__ import annotations

import base64
import hashlib
import ipaddress
import json
import re
from collections.abc import Awaitable, Callable, MutableMapping, Sequence
from typing import Any

from crowdnav_base.errors import CrowdNavError
from studyapp.core.config import Settings
from studyapp.models.common import MAX_ID

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'{styles}; "
        "style-src-attr 'unsafe-inline'; img-src 'self' data:; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'self'; form-action 'self'; "
        "object-src 'none'")
_STYLE_RE = re.compile(r"<style\b[^>]*>(.*?)</style\s*>", re.S | re.I)


def csp(inline_styles: Sequence[str] = ()) -> str:
    """The app's ``Content-Security-Policy``; ``inline_styles``: the text of ``<style>``
    elements a page may apply as well (allowed by their ``'sha256-...'``, nothing else)."""
    hashes = "".join(
        f" 'sha256-{base64.b64encode(hashlib.sha256(s.encode()).digest()).decode()}'"
        for s in dict.fromkeys(inline_styles))
    return _CSP.format(styles=hashes)


def inline_styles(html: str) -> list[str]:
    """The text of every ``<style>`` element of ``html`` (for :func:`csp`)."""
    return _STYLE_RE.findall(html)


CSP = csp()
_HEADERS = [
    (b"content-security-policy", CSP.encode()),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"same-origin"),
    (b"x-content-type-options", b"nosniff"),
]
#: the API docs page loads its script and styles from a CDN (FastAPI's default)
_DOCS_CSP = (b"default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
             b"style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; img-src 'self' data: "
             b"https://fastapi.tiangolo.com; frame-ancestors 'none'")


#: the routes whose bodies may reach ``robot_max_body_bytes`` (POST only): the agent's
#: telemetry batches and recorded bags (JSON API and console upload)
ROBOT_BODY_ROUTES = (
    re.compile(r"/api/robot/telemetry"),
    re.compile(r"/api/trials/[0-9]+/bag"),
    re.compile(r"/console/sessions/[0-9]+/robot/bag"),
)


def robot_body_route(method: str, path: str) -> bool:
    """Whether ``method path`` is one of :data:`ROBOT_BODY_ROUTES`."""
    return method == "POST" and any(p.fullmatch(path) for p in ROBOT_BODY_ROUTES)


class BodyTooLarge(CrowdNavError):  # noqa: N818
    """Raised inside ``receive`` when a streamed body passes the limit (caught by the body
    limit middleware, which answers 413; not a StudyAppError, so no app handler takes it)."""


def oversized_id(path: str) -> bool:
    """Whether a segment of ``path`` is a decimal number above :data:`MAX_ID`."""
    return any(seg.isdigit() and (len(seg) > 19 or int(seg) > MAX_ID)
               for seg in path.split("/"))


def _in(address: str, networks: list[ipaddress.IPv4Network | ipaddress.IPv6Network]) -> bool:
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        return False
    return any(ip in net for net in networks)


class GuardMiddleware:
    """The guards above, configured once from ``settings``."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.max_body = settings.max_body_bytes
        self.robot_max_body = settings.robot_max_body_bytes
        self.proxies = [ipaddress.ip_network(p, strict=False) for p in settings.trusted_proxies]

    def _body_limit(self, method: str, path: str) -> int:
        return self.robot_max_body if robot_body_route(method, path) else self.max_body

    def _unproxy(self, scope: Scope) -> None:
        client = scope.get("client")
        if not self.proxies or not client or not _in(client[0], self.proxies):
            return
        headers = {k.lower(): v.decode("latin-1") for k, v in scope["headers"]}
        hops = [h.strip() for h in headers.get(b"x-forwarded-for", "").split(",") if h.strip()]
        for hop in reversed(hops):
            if not _in(hop, self.proxies):
                scope["client"] = (hop, 0)
                break
        proto = headers.get(b"x-forwarded-proto", "").strip().lower()
        if proto in ("http", "https"):
            scope["scheme"] = proto

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        self._unproxy(scope)
        path: str = scope["path"]
        https = scope.get("scheme") == "https"
        docs = path in ("/docs", "/redoc")

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {k.lower() for k, _ in headers}
                for name, value in _HEADERS:
                    if name not in present:
                        headers.append((name, _DOCS_CSP if docs and name ==
                                        b"content-security-policy" else value))
                if https:
                    headers.append((b"strict-transport-security", b"max-age=31536000"))
                message["headers"] = headers
            await send(message)

        if oversized_id(path):
            await _plain(send_with_headers, 404, path, "no such id (ids are at most 2**63 - 1)")
            return
        limit = self._body_limit(scope.get("method", ""), path)
        for key, value in scope["headers"]:
            if key.lower() == b"content-length" and value.isdigit() and int(value) > limit:
                await _plain(send_with_headers, 413, path,
                             f"request body over the limit of {limit} bytes")
                return
        seen = 0
        over = False  # the body passed the limit: whatever the app answers becomes a 413
        started = False
        too_large = f"request body over the limit of {limit} bytes"

        async def counted() -> Message:
            nonlocal seen, over
            if over:
                raise BodyTooLarge
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    over = True
                    raise BodyTooLarge
            return message

        replaced = False  # the 413 went out instead of the app's answer: drop the rest

        async def track(message: Message) -> None:
            nonlocal started, replaced
            if replaced:
                return
            if over and not started:
                # the app caught the failed read (FastAPI: 400) or went on without the body
                if message["type"] == "http.response.start":
                    started = replaced = True
                    await _plain(send_with_headers, 413, path, too_large)
                return
            started = started or message["type"] == "http.response.start"
            await send_with_headers(message)

        try:
            await self.app(scope, counted, track)
        except BodyTooLarge:
            if not started:
                started = replaced = True
                await _plain(send_with_headers, 413, path, too_large)


async def _plain(send: Send, status: int, path: str, message: str) -> None:
    """A small error response: JSON under ``/api``, a minimal HTML page elsewhere."""
    if path.startswith("/api"):
        body = json.dumps({"detail": message}).encode()
        ctype = b"application/json"
    else:
        body = (f"<!doctype html><title>{status}</title><h1>{status}</h1><p>{message}</p>"
                ).encode()
        ctype = b"text/html; charset=utf-8"
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", ctype),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
