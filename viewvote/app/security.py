"""The app's guards: ``Host`` and ``Origin`` checks, security headers, and the JSON of every error.

* at most :data:`MAX_HEADERS` request headers of :data:`MAX_HEADER_BYTES` in all (431 beyond);
* ``Host`` must be a loopback name when the app is bound to loopback (no DNS rebinding), and a
  state-changing request from another origin is refused (no cross-site uploads or jobs);
* every response carries a strict Content-Security-Policy and the usual hardening headers (a route
  may set a stricter policy of its own for one document: :data:`REPORT_CSP` for a study's report);
* request bodies are bounded before they are read (:class:`BodyGuardMiddleware`): a declared
  ``Content-Length`` over the route's limit is refused with 413 at once, a JSON body is read at
  most to its limit, and a body that stalls longer than the read timeout gets 408;
* every error is JSON ``{"error": message, "status": status}`` with a fitting status and without
  server paths (:func:`~viewvote.app.jobs.public_message`).
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import re
from collections.abc import Awaitable, Callable, Mapping, MutableMapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..errors import ViewvoteError
from ..store import UnknownRunError
from .catalogue import NotFoundError
from .jobs import NoSuchDownloadError, QueueFullError, UnknownJobError, public_message
from .uploads import UploadError

log = logging.getLogger("viewvote.app")
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
MAX_HEADERS = 100
"""Most request headers (more: 431)."""
MAX_HEADER_BYTES = 32 * 1024
"""Largest total size of the request headers (more: 431; h11 refuses a request head that arrives
in pieces beyond 64 KiB with 400 before the app sees it, see :func:`viewvote.app.server.uvicorn_config`)."""
_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "connect-src 'self' data: blob:; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)
REPORT_CSP = (
    "default-src 'none'; style-src 'unsafe-inline'; img-src data:; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'; sandbox"
)
"""The policy of a self-contained HTML report (inline CSS, data-URI images): nothing else loads, no
script runs, and ``sandbox`` gives it an opaque origin, so the page cannot call the app's API."""
_SECURITY_HEADERS = [
    (b"content-security-policy", _CSP.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
]


# -- errors -----------------------------------------------------------------------------------------


def error_response(status: int, message: str, headers: Mapping[str, str] | None = None) -> JSONResponse:
    """The JSON every error gets: ``{"error": message, "status": status}`` (one line, no server paths)."""
    return JSONResponse(
        {"error": public_message(message, 1000) or "error", "status": status}, status_code=status, headers=headers
    )


def _status_of(exc: Exception) -> int:
    if isinstance(exc, UploadError):
        return exc.status
    if isinstance(exc, (NotFoundError, UnknownJobError, UnknownRunError, NoSuchDownloadError)):
        return 404
    if isinstance(exc, QueueFullError):
        return 429
    return 422


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for error in exc.errors()[:5]:
        where = ".".join(str(x) for x in error.get("loc", ()) if x not in ("body", "query", "path"))
        parts.append(f"{where or 'request'}: {error.get('msg', 'invalid')}")
    return "invalid request: " + "; ".join(parts)


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        return error_response(exc.status_code, str(exc.detail), exc.headers)

    @app.exception_handler(RequestValidationError)
    async def validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(422, _validation_message(exc))

    @app.exception_handler(ViewvoteError)
    async def viewvote_error(_: Request, exc: ViewvoteError) -> JSONResponse:
        return error_response(_status_of(exc), str(exc))

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return error_response(500, f"internal error ({type(exc).__name__}): {exc}")


# -- request bodies ----------------------------------------------------------------------------------

UPLOAD_ROUTE = re.compile(r"^/api/(?:models|references|negatives(?:/[^/]+)?)$")
"""The routes whose body is a file, streamed to disk by the route itself (bounded by the upload limit)."""


class _Refused(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class BodyGuardMiddleware:
    """Bound every request body in size and in time.

    An upload (``POST`` to :data:`UPLOAD_ROUTE`) may be up to ``max_upload_bytes`` and is streamed
    by its route; any other body is read here, at most ``max_json_bytes`` of it, and handed on
    whole. A declared ``Content-Length`` over the limit is refused with 413 before anything is
    read. Waiting for the next chunk of any body is bounded by ``read_timeout_s``: a stalled
    body gets 408 (an upload's partial file is removed by its route).

    Parameters
    ----------
    app : ASGI app
    max_json_bytes, max_upload_bytes : int
    read_timeout_s : float
    """

    def __init__(self, app: Any, max_json_bytes: int, max_upload_bytes: int, read_timeout_s: float) -> None:
        self.app = app
        self.max_json_bytes = max_json_bytes
        self.max_upload_bytes = max_upload_bytes
        self.read_timeout_s = read_timeout_s

    async def __call__(
        self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]], send: Callable[[Any], Awaitable[None]]
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        upload = scope["method"] == "POST" and UPLOAD_ROUTE.match(scope["path"]) is not None
        limit = self.max_upload_bytes if upload else self.max_json_bytes
        declared = next((v for k, v in scope.get("headers", []) if k.lower() == b"content-length"), None)
        if declared is not None and declared.strip().isdigit() and int(declared) > limit:
            what = "upload" if upload else "request body"
            await error_response(413, f"{what} too large: {int(declared)} bytes (limit {limit} bytes)")(scope, receive, send)
            return
        timed = _TimedReceive(receive, self.read_timeout_s)
        if upload:
            await self.app(scope, timed, send)
            return
        try:
            body = await timed.read_all(limit)
        except _Refused as exc:
            await error_response(exc.status, str(exc))(scope, receive, send)
            return
        replayed = False

        async def replay() -> Any:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class _TimedReceive:
    """``receive`` with a bound on the wait for each chunk of the body (none once the body is complete)."""

    def __init__(self, receive: Callable[[], Awaitable[Any]], timeout_s: float) -> None:
        self.receive = receive
        self.timeout_s = timeout_s
        self.body_done = False

    async def __call__(self) -> Any:
        if self.body_done:
            return await self.receive()
        try:
            message = await asyncio.wait_for(self.receive(), self.timeout_s)
        except TimeoutError:
            self.body_done = True
            raise UploadError(f"the request body stalled for more than {self.timeout_s:g} s; send it again", 408) from None
        if message["type"] != "http.request" or not message.get("more_body", False):
            self.body_done = True
        return message

    async def read_all(self, limit: int) -> bytes:
        """The whole body, at most ``limit`` bytes (:class:`_Refused` 413 beyond, 408 on a stall, 400 on a disconnect)."""
        chunks: list[bytes] = []
        size = 0
        while True:
            try:
                message = await self()
            except UploadError as exc:
                raise _Refused(exc.status, str(exc)) from None
            if message["type"] == "http.disconnect":
                raise _Refused(400, "the client went away before sending its request body")
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                raise _Refused(413, f"request body too large: more than {limit} bytes (limit {limit} bytes)")
            chunks.append(chunk)
            if not message.get("more_body", False):
                return b"".join(chunks)


# -- host, origin and headers ------------------------------------------------------------------------


def _host_name(host_header: str) -> str:
    """``'127.0.0.1:8000'`` -> ``'127.0.0.1'``; ``'[::1]:8000'`` -> ``'::1'``."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


class GuardMiddleware:
    """Refuse foreign ``Host`` headers and cross-origin writes; add security headers.

    Parameters
    ----------
    app : ASGI app
    allowed_hosts : sequence of str or None
        Host names accepted in ``Host``; None accepts any (a server bound beyond loopback).
    """

    def __init__(self, app: Any, allowed_hosts: tuple[str, ...] | None) -> None:
        self.app = app
        self.allowed_hosts = None if allowed_hosts is None else {h.lower() for h in allowed_hosts}
        self.fastapi: Any = None  # set by create_app: the FastAPI app inside

    async def __call__(
        self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]], send: Callable[[Any], Awaitable[None]]
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: MutableMapping[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {bytes(k).lower() for k, _ in headers}  # a header the route set wins (a report's own CSP)
                message["headers"] = headers + [(k, v) for k, v in _SECURITY_HEADERS if k not in present]
            await send(message)

        raw_headers = scope.get("headers", [])
        size = sum(len(k) + len(v) for k, v in raw_headers)
        if len(raw_headers) > MAX_HEADERS or size > MAX_HEADER_BYTES:
            what = f"request headers over the limits: {len(raw_headers)} headers, {size} bytes"
            refused = error_response(431, f"{what} (limits {MAX_HEADERS} headers, {MAX_HEADER_BYTES} bytes)")
            await refused(scope, receive, send_with_headers)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in raw_headers}
        host = headers.get("host", "")
        refusal = self._refusal(scope["method"], host, headers.get("origin"))
        if refusal is not None:
            await error_response(*refusal)(scope, receive, send_with_headers)
            return

        await self.app(scope, receive, send_with_headers)

    def _refusal(self, method: str, host: str, origin: str | None) -> tuple[int, str] | None:
        if self.allowed_hosts is not None and _host_name(host) not in self.allowed_hosts:
            return 400, f"refused: Host {host[:80]!r} is not this server (allowed: {', '.join(sorted(self.allowed_hosts))})"
        if method not in ("GET", "HEAD", "OPTIONS") and origin is not None and origin != "null":
            origin_host = origin.split("://", 1)[-1].rstrip("/").lower()
            if origin_host != host.lower():
                return 403, f"refused: cross-origin request from {origin[:80]!r}"
        if method not in ("GET", "HEAD", "OPTIONS") and origin == "null":
            return 403, "refused: request from an opaque origin"
        return None


def is_loopback(host: str) -> bool:
    """Whether ``host`` binds only this machine (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
