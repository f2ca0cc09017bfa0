"""viewvote's local web app: upload or pick a model, set the view sphere, run networks, read the results;
or, in its scene mode, upload or pick a scene and see every object labelled.

``serve(host, port, store)`` runs it (``viewvote app``); ``create_app(store_path, upload_dir, limits)``
builds the ASGI app. It needs the ``app`` extra (FastAPI, uvicorn; ``pip install 'viewvote[app]'``);
without it both raise :class:`~viewvote._extras.MissingExtraError`. The page itself is plain
HTML/CSS/JS modules plus a vendored copy of three.js, so it works offline.
"""

from __future__ import annotations

import os
from typing import Any

from .._extras import require
from ..settings import DEFAULT_HOST, DEFAULT_PORT, DEFAULT_STORE


def _server() -> Any:
    for module in ("fastapi", "uvicorn"):
        require(module, "app", "the web app (FastAPI and uvicorn)")
    from . import server

    return server


def create_app(
    store_path: str | os.PathLike[str] = DEFAULT_STORE,
    upload_dir: str | os.PathLike[str] | None = None,
    limits: Any = None,
    **options: Any,
) -> Any:
    """Build the ASGI app (see :func:`viewvote.app.server.create_app`)."""
    return _server().create_app(store_path, upload_dir, limits, **options)


def serve(
    host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, store: str | os.PathLike[str] = DEFAULT_STORE, **options: Any
) -> None:
    """Run the app until interrupted (see :func:`viewvote.app.server.serve`)."""
    _server().serve(host, port, store, **options)


__all__ = ["create_app", "serve"]
