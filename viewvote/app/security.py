"""The app's guards: ``Host`` and ``Origin`` checks, security headers, and the JSON of every error.

* ``Host`` must be a loopback name when the app is bound to loopback (no DNS rebinding), and a
  state-changing request from another origin is refused (no cross-site uploads or jobs);
* every response carries a strict Content-Security-Policy and the usual hardening headers (a route
  may set a stricter policy of its own for one document: :data:`REPORT_CSP` for a study's report);
* every error is JSON ``{"error": message, "status": status}`` with a fitting status.
"""

from __future__ import annotations

import ipaddress
import logging
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..errors import ViewvoteError
from ..store import UnknownRunError
from .jobs import QueueFullError, UnknownJobError
from .library import NotFoundError
from .results import NoSuchDownloadError
from .uploads import UploadError

log = logging.getLogger("viewvote.app")
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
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


def error_response(status: int, message: str) -> JSONResponse:
    """The JSON every error gets: ``{"error": message, "status": status}``."""
    return JSONResponse({"error": " ".join(str(message).split()) or "error", "status": status}, status_code=status)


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
        return error_response(exc.status_code, str(exc.detail))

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

    async def __call__(
        self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]], send: Callable[[Any], Awaitable[None]]
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = headers.get("host", "")
        refusal = self._refusal(scope["method"], host, headers.get("origin"))
        if refusal is not None:
            await error_response(*refusal)(scope, receive, send)
            return

        async def send_with_headers(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {bytes(k).lower() for k, _ in headers}  # a header the route set wins (a report's own CSP)
                message["headers"] = headers + [(k, v) for k, v in _SECURITY_HEADERS if k not in present]
            await send(message)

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
