"""viewvote's local web app: upload or pick a model, set the view sphere, run networks, read the results.

``serve(host, port, store)`` runs it (``viewvote app``); ``create_app(store_path, upload_dir, limits)``
builds the ASGI app. It needs the ``app`` extra (FastAPI, uvicorn); the page itself is plain
HTML/CSS/JS modules plus a vendored copy of three.js, so it works offline.
"""

from __future__ import annotations

import os
from typing import Any

from ..errors import ViewvoteError

_MISSING = "the web app needs FastAPI and uvicorn: pip install 'viewvote[app]' (fastapi, uvicorn)"


def _server() -> Any:
    try:
        from . import server
    except ImportError as exc:
        raise ViewvoteError(f"{_MISSING} ({exc})") from None
    return server


def create_app(store_path: str | os.PathLike[str] = "viewvote.db", upload_dir: str | os.PathLike[str] | None = None,
               limits: Any = None, **options: Any) -> Any:
    """Build the ASGI app (see :func:`viewvote.app.server.create_app`)."""
    return _server().create_app(store_path, upload_dir, limits, **options)


def serve(host: str = "127.0.0.1", port: int = 8000, store: str | os.PathLike[str] = "viewvote.db", **options: Any) -> None:
    """Run the app until interrupted (see :func:`viewvote.app.server.serve`)."""
    _server().serve(host, port, store, **options)


__all__ = ["create_app", "serve"]
