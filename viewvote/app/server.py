"""The local web app: a thin HTTP layer (FastAPI, served by uvicorn) over the viewvote API.

``serve()`` starts it on 127.0.0.1; ``create_app()`` builds the ASGI app (for tests and for
embedding). Every route (:mod:`~viewvote.app.routes`) converts a request into calls of viewvote's
Python API and its result into JSON; the work itself is done by :mod:`viewvote` (loading,
rendering, classifying, evaluating, the store, the report). Security rules, all enforced here, in
:mod:`~viewvote.app.security` or in :mod:`~viewvote.app.uploads`:

* loopback by default; binding elsewhere prints a warning;
* ``Host`` must be a loopback name when bound to loopback (no DNS rebinding), and a state-changing
  request from another origin is refused (no cross-site uploads or jobs);
* request bodies are bounded, file types are read from the bytes, zips are extracted safely;
* clients name samples, models, negative sets, jobs and runs only by id, never by path; request
  models (:mod:`~viewvote.app.schemas`) forbid unknown fields;
* every error is JSON ``{"error": message}`` with a fitting status; a failing job only fails itself.
"""

from __future__ import annotations

import contextlib
import os
import socket
import sys
import threading
from collections.abc import AsyncIterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from fastapi import FastAPI

from .. import __version__
from ..errors import ViewvoteError
from ..settings import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_STORE
from .routes import install_routes
from .schemas import AppLimits
from .security import LOOPBACK_NAMES, GuardMiddleware, install_error_handlers, is_loopback
from .state import AppState, network_table
from .uploads import MiB

__all__ = ["AppLimits", "AppState", "GuardMiddleware", "create_app", "is_loopback", "serve"]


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
        The FastAPI app wrapped in :class:`GuardMiddleware`; the FastAPI app is its ``.app``
        and the :class:`AppState` is ``.app.state.viewvote``.
    """
    store = Path(store_path)
    state = AppState(
        store, Path(upload_dir) if upload_dir is not None else _default_upload_dir(store), limits or AppLimits(), isolate_jobs
    )

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if start_worker:
            state.jobs.start()
        threading.Thread(target=network_table, name="viewvote-networks", daemon=True).start()
        yield
        state.jobs.stop(timeout=2.0)

    # no Swagger UI: it loads from a CDN, and the app works offline under a strict CSP
    app = FastAPI(
        title="viewvote", version=__version__, lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url="/api/openapi.json"
    )
    app.state.viewvote = state
    install_error_handlers(app)
    install_routes(app, state)
    return GuardMiddleware(app, allowed_hosts)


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
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=3))
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
