"""The local web app: a thin HTTP layer (FastAPI, served by uvicorn) over the viewvote API.

``serve()`` starts it on 127.0.0.1; ``create_app()`` builds the ASGI app (for tests and for
embedding). Every route (:mod:`~viewvote.app.routes`) converts a request into calls of viewvote's
Python API and its result into JSON; the work itself is done by :mod:`viewvote` (loading,
rendering, classifying, evaluating, the store, the report). Security rules, all enforced here, in
:mod:`~viewvote.app.security` or in :mod:`~viewvote.app.uploads`:

* loopback by default; binding elsewhere prints a warning;
* ``Host`` must be a loopback name when bound to loopback (no DNS rebinding), and a state-changing
  request from another origin is refused (no cross-site uploads or jobs);
* request bodies are bounded in size and in time (413, 408), uploads in number at once (503),
  request headers in size (h11's limit, 400) and in time (:class:`HeaderTimeoutH11Protocol`);
  file types are read from the bytes, zips are extracted safely;
* clients name samples, models, negative sets, scenes, jobs and runs only by id, never by path; request
  models (:mod:`~viewvote.app.schemas`) forbid unknown fields;
* every error is JSON ``{"error": message, "status": status}`` with a fitting status and no
  server paths; a failing job only fails itself, and the job journal (``<upload dir>/jobs.json``)
  keeps the jobs' states over a restart.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import sys
import threading
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from uvicorn.protocols.http.h11_impl import H11Protocol

from .. import __version__
from .._files import MiB
from ..errors import ViewvoteError
from ..settings import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_STORE
from .offload import limit_malloc_arenas, trim_memory_every
from .routes import install_routes
from .schemas import ERROR_RESPONSES, AppLimits
from .security import LOOPBACK_NAMES, BodyGuardMiddleware, GuardMiddleware, install_error_handlers, is_loopback
from .state import AppState

__all__ = [
    "AppLimits",
    "AppState",
    "BodyGuardMiddleware",
    "GuardMiddleware",
    "HeaderTimeoutH11Protocol",
    "create_app",
    "is_loopback",
    "serve",
    "serve_in_thread",
    "uvicorn_config",
]


TRIM_EVERY_S = 10.0
"""How often the server gives freed memory back to the system (:func:`~viewvote.app.offload.trim_memory`)."""


def _default_upload_dir(store_path: Path) -> Path:
    return store_path.parent / f"{store_path.stem}.uploads"


def create_app(
    store_path: str | os.PathLike[str] = DEFAULT_STORE,
    upload_dir: str | os.PathLike[str] | None = None,
    limits: AppLimits | None = None,
    *,
    allowed_hosts: tuple[str, ...] | None = LOOPBACK_NAMES,
    start_worker: bool = True,
    isolate_jobs: bool = True,
) -> Any:
    """Build the ASGI app.

    Parameters
    ----------
    store_path : path
        The result store (SQLite file; created if missing).
    upload_dir : path, optional
        Where uploads and previews are kept; default ``<store stem>.uploads`` beside the store.
    limits : AppLimits, optional
        Upload and job bounds.
    allowed_hosts : tuple of str or None
        Accepted ``Host`` names (default: loopback names); None accepts any.
    start_worker : bool
        Start the job worker with the app (its lifespan); without it jobs stay queued.
    isolate_jobs : bool
        Run jobs in a worker process (default) rather than a thread of the server.

    Returns
    -------
    ASGI app
        The FastAPI app wrapped in :class:`BodyGuardMiddleware` and :class:`GuardMiddleware`; the
        FastAPI app is its ``.fastapi`` and the :class:`AppState` is ``.fastapi.state.viewvote``
        (``.app.app`` is the FastAPI app too).
    """
    store = Path(store_path)
    limits = limits or AppLimits()
    state = AppState(store, Path(upload_dir) if upload_dir is not None else _default_upload_dir(store), limits, isolate_jobs)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if start_worker:
            state.jobs.start()
        threading.Thread(target=_warm_network_table, args=(state,), name="viewvote-networks", daemon=True).start()
        limit_malloc_arenas()
        stop = threading.Event()
        threading.Thread(target=trim_memory_every, args=(TRIM_EVERY_S, stop), name="viewvote-trim", daemon=True).start()
        yield
        stop.set()
        state.jobs.stop(timeout=2.0)
        state.offload.close()

    # no Swagger UI: it loads from a CDN, and the app works offline under a strict CSP
    app = FastAPI(
        title="viewvote",
        version=__version__,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url="/api/openapi.json",
        responses=ERROR_RESPONSES,
    )
    app.state.viewvote = state
    install_error_handlers(app)
    install_routes(app, state)
    bodies = BodyGuardMiddleware(app, limits.max_json_bytes, limits.upload.max_upload_bytes, limits.body_read_timeout_s)
    guarded = GuardMiddleware(bodies, allowed_hosts)
    guarded.fastapi = app
    return guarded


def _warm_network_table(state: AppState) -> None:
    """Read the network table once at start (it imports every zoo, in a helper process), so the page need not wait."""
    with contextlib.suppress(ViewvoteError):
        state.network_table()


class HeaderTimeoutH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with a bound on the time a client may take to send a request's headers.

    uvicorn closes idle kept-alive connections (``timeout_keep_alive``) but waits for ever for
    headers that trickle in (a slow-loris client holds a connection without sending a request).
    Here a connection that has not sent a complete request head ``header_timeout_s`` seconds
    after it opened, or after the first byte of its next request, is closed. An idle kept-alive
    connection is uvicorn's to close (``timeout_keep_alive``): arming this timer at the end of a
    response instead would close every idle connection after ``header_timeout_s``, under the
    client's feet. Set by :func:`uvicorn_config`.
    """

    header_timeout_s = 10.0
    _header_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_timer()

    def data_received(self, data: bytes) -> None:
        if self._waiting() and self._header_timer is None:  # a new request begins
            self._arm_header_timer()
        super().data_received(data)

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._cancel_header_timer()

    def _waiting(self) -> bool:
        return self.cycle is None or self.cycle.response_complete

    def _arm_header_timer(self) -> None:
        self._cancel_header_timer()
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timeout)

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
        self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        # A request in progress (its body arriving, its response streaming) keeps its connection.
        if self._waiting() and not self.transport.is_closing():
            self.transport.close()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)


def uvicorn_config(app: Any, limits: AppLimits, **options: Any) -> Any:
    """The :class:`uvicorn.Config` the app is served with: its timeouts and connection bounds chosen here.

    * ``timeout_keep_alive`` = ``limits.keep_alive_s``: idle kept-alive connections close;
    * a request head must arrive within ``limits.header_timeout_s`` (:class:`HeaderTimeoutH11Protocol`);
    * ``h11_max_incomplete_event_size`` 64 KiB: a larger request head (too many or too large
      headers) is answered 400 and the connection closed;
    * ``limit_concurrency`` = ``limits.max_connections``: beyond it 503;
    * a graceful shutdown waits at most 3 s for open requests;
    * ``log_config=None``: uvicorn's own ``logging.config.dictConfig`` would close every handler
      already installed, and absl's handler (absl comes with the network libraries) closes
      ``sys.stderr`` with it; uvicorn's warnings go to a handler of its logger instead.
    """
    import uvicorn

    uvicorn_log = logging.getLogger("uvicorn")
    if not uvicorn_log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("viewvote app: %(levelname)s: %(message)s"))
        uvicorn_log.addHandler(handler)

    protocol = type("AppH11Protocol", (HeaderTimeoutH11Protocol,), {"header_timeout_s": limits.header_timeout_s})
    settings: dict[str, Any] = {
        "log_level": "warning",
        "log_config": None,
        "timeout_graceful_shutdown": 3,
        "timeout_keep_alive": limits.keep_alive_s,
        "h11_max_incomplete_event_size": 64 * 1024,
        "limit_concurrency": limits.max_connections,
        "http": protocol,
        "lifespan": "on",
    }
    return uvicorn.Config(app, **{**settings, **options})


@contextlib.contextmanager
def serve_in_thread(app: Any, limits: AppLimits | None = None, host: str = "127.0.0.1") -> Iterator[str]:
    """Serve ``app`` with uvicorn (:func:`uvicorn_config`) on a free port of ``host`` in a thread (tests, benchmarks).

    Yields
    ------
    str
        The base URL, ``http://127.0.0.1:<port>``; the server stops (and the app's lifespan ends) on exit.
    """
    import uvicorn

    sock = _bind(host, 0)
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn_config(app, limits or AppLimits()))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="viewvote-uvicorn", daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started:
            if not thread.is_alive() or time.monotonic() > deadline:
                raise ViewvoteError("the app's server did not start")
            time.sleep(0.02)
        yield f"http://{host}:{port}"
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host.strip("[]"), port))
    except OSError as exc:
        sock.close()
        raise ViewvoteError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(128)
    return sock


def serve(
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    store: str | os.PathLike[str] = DEFAULT_STORE,
    *,
    upload_dir: str | os.PathLike[str] | None = None,
    limits: AppLimits | None = None,
    max_upload_mb: float | None = None,
    open_browser: bool = False,
) -> None:
    """Run the app until interrupted (what ``viewvote app`` calls).

    Parameters
    ----------
    host : str
        Interface to listen on; the default 127.0.0.1 keeps the app on this machine. Anything
        else prints a warning: everyone who can reach the port can upload files and start jobs.
    port : int
        0 picks a free port.
    store : path
        The result store.
    upload_dir : path, optional
        Default ``<store stem>.uploads`` beside the store.
    limits : AppLimits, optional
    max_upload_mb : float, optional
        Shortcut for the largest upload (``limits.upload.max_upload_bytes``), MiB.
    open_browser : bool
        Open the page in the default browser.

    Raises
    ------
    ViewvoteError
        The port cannot be bound, or FastAPI/uvicorn are missing.
    """
    import uvicorn

    limits = limits or AppLimits()
    if max_upload_mb is not None:
        if not max_upload_mb > 0:
            raise ViewvoteError(f"the upload limit must be positive, got {max_upload_mb} MiB")
        limits = replace(limits, upload=replace(limits.upload, max_upload_bytes=int(max_upload_mb * MiB)))

    loopback = is_loopback(host)
    if not loopback:
        print(
            f"viewvote: warning: listening on {host}, not on loopback: anyone who can reach this port can upload "
            "files and run jobs on this machine",
            file=sys.stderr,
        )
    sock = _bind(host, port)
    port = sock.getsockname()[1]
    allowed = tuple(dict.fromkeys((*LOOPBACK_NAMES, host.strip("[]")))) if loopback else None
    app = create_app(store, upload_dir, limits, allowed_hosts=allowed)
    url_host = f"[{host.strip('[]')}]" if ":" in host else host
    url = f"http://{url_host}:{port}/"
    print(f"viewvote app: {url}  (store: {os.fspath(store)}; press Ctrl+C to stop)", flush=True)
    if open_browser:
        import webbrowser

        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    server = uvicorn.Server(uvicorn_config(app, limits))
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
