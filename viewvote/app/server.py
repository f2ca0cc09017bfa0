"""The local web app: a thin HTTP layer (FastAPI, served by uvicorn) over the viewvote API.

``serve()`` starts it on 127.0.0.1; ``create_app()`` builds the ASGI app (for tests and for
embedding). Every route converts a request into calls of viewvote's Python API and its result
into JSON; the work itself is done by :mod:`viewvote` (loading, rendering, classifying,
evaluating, the store, the report). Security rules, all enforced here or in
:mod:`viewvote.app.uploads`:

* loopback by default; binding elsewhere prints a warning;
* ``Host`` must be a loopback name when bound to loopback (no DNS rebinding), and a state-changing
  request from another origin is refused (no cross-site uploads or jobs);
* request bodies are bounded, file types are read from the bytes, zips are extracted safely;
* clients name samples, models, negative sets, jobs and runs only by id, never by path; request
  models forbid unknown fields;
* every error is JSON ``{"error": message}`` with a fitting status; a failing job only fails itself.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import io
import ipaddress
import json
import logging
import os
import socket
import sys
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from ..errors import UnknownNameError, ViewvoteError
from ..model.model3d import UP_AXES
from ..networks import get_network_spec, resolve_target
from ..render import LIGHTS, PROJECTIONS, RenderSettings
from ..store import ResultStore, UnknownRunError
from ..views import ViewSphere
from .jobs import DONE, FINISHED, Job, JobQueue, QueueFullError, UnknownJobError
from .library import Library, ModelEntry, NotFoundError, check_id
from .results import JobPayload, NoSuchDownloadError, Results, clean, ref_of_run, run_job
from .uploads import UploadError, UploadLimits

log = logging.getLogger("viewvote.app")
STATIC = Path(__file__).parent / "static"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
DOWNLOADS = ("result.json", "table.csv", "views.csv", "report.html")
_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self' data: blob:; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'")
_SECURITY_HEADERS = [(b"content-security-policy", _CSP.encode()), (b"x-content-type-options", b"nosniff"),
                     (b"x-frame-options", b"DENY"), (b"referrer-policy", b"no-referrer"),
                     (b"cross-origin-opener-policy", b"same-origin")]


@dataclass(frozen=True)
class AppLimits:
    """Bounds on uploads and jobs (all configurable through :func:`create_app`).

    Attributes
    ----------
    upload : UploadLimits
        Body size, zip entries and inflated size, compression ratio, negative images.
    max_views : int
        Most views of one job's view sphere.
    max_image_size : int
        Largest render size, pixels.
    max_networks : int
        Most networks in one job.
    max_pending_jobs : int
        Most jobs waiting at once.
    max_preview_views : int
        Most views a live preview renders.
    max_bootstrap : int
        Most bootstrap replicates per network.
    """

    upload: UploadLimits = field(default_factory=UploadLimits)
    max_views: int = 5000
    max_image_size: int = 1024
    max_networks: int = 8
    max_pending_jobs: int = 16
    max_preview_views: int = 12
    max_bootstrap: int = 2000


# -- request models ---------------------------------------------------------------------------------

UpAxis = Literal["x", "y", "z", "-x", "-y", "-z"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ViewParams(_Strict):
    """The view sphere (see :class:`viewvote.ViewSphere`)."""

    layout: Literal["grid", "fibonacci"] = "grid"
    azimuth_step: float = Field(6.0, gt=0, le=360)
    polar_step: float = Field(30.0, gt=0, le=180)
    min_polar: float = Field(0.0, ge=0, le=180)
    max_polar: float = Field(180.0, ge=0, le=180)
    n_views: int = Field(420, ge=1, le=100_000)

    def sphere(self, max_views: int) -> ViewSphere:
        sphere = ViewSphere(azimuth_step=self.azimuth_step, polar_step=self.polar_step, min_polar=self.min_polar,
                            max_polar=self.max_polar, layout=self.layout, n_views=self.n_views)
        if len(sphere) > max_views:
            raise UploadError(f"{len(sphere)} views are too many (limit {max_views}); use larger steps", 422)
        return sphere


class RenderParams(_Strict):
    """How views are rendered (see :class:`viewvote.RenderSettings`); ``size`` None = the network's input size."""

    size: int | None = Field(None, ge=8, le=4096)
    projection: Literal["perspective", "orthographic"] = "perspective"
    light: Literal["headlight", "above"] = "headlight"
    fov: float = Field(30.0, gt=0, lt=180)
    fill: float = Field(0.9, gt=0, le=1)
    crop: bool = False
    msaa: int = Field(4, ge=0, le=16)

    def settings(self, max_size: int) -> RenderSettings:
        if self.size is not None and self.size > max_size:
            raise UploadError(f"image size {self.size} is above the limit of {max_size} pixels", 422)
        return RenderSettings(size=self.size, projection=self.projection, light=self.light, fov=self.fov,
                              fill=self.fill, crop=self.crop, msaa=self.msaa)


class PreviewRequest(_Strict):
    model: str = Field(max_length=64)
    up: UpAxis = "z"
    views: ViewParams = Field(default_factory=ViewParams)
    render: RenderParams = Field(default_factory=RenderParams)
    count: int = Field(6, ge=0, le=64)


class ViewsRequest(_Strict):
    views: ViewParams = Field(default_factory=ViewParams)


class NegativeModelParam(_Strict):
    model: str = Field(max_length=64)
    up: UpAxis = "z"


class JobRequest(_Strict):
    """A classification (no negatives) or an evaluation (with negatives) of one model."""

    model: str = Field(max_length=64)
    up: UpAxis = "z"
    views: ViewParams = Field(default_factory=ViewParams)
    render: RenderParams = Field(default_factory=RenderParams)
    networks: list[str] = Field(default_factory=lambda: ["efficientnet_lite0"], min_length=1, max_length=64)
    target: str | None = Field(None, max_length=500)
    negatives: list[str] = Field(default_factory=list, max_length=64)
    negative_models: list[NegativeModelParam] = Field(default_factory=list, max_length=32)
    bootstrap: int = Field(200, ge=0)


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


def _install_error_handlers(app: FastAPI) -> None:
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
        return host[1:host.find("]")] if "]" in host else host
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

    async def __call__(self, scope: dict[str, Any], receive: Callable[[], Awaitable[Any]], send: Callable[[Any], Awaitable[None]]) -> None:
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
                message["headers"] = list(message.get("headers", [])) + _SECURITY_HEADERS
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


# -- the app ----------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def network_table() -> tuple[dict[str, Any], ...]:
    """:func:`viewvote.networks.registry.describe` of every network (computed once: it imports every zoo)."""
    from ..networks.registry import describe

    rows = describe()
    order = {"present": 0, "would download": 1}
    return tuple(sorted(rows, key=lambda r: (order.get(str(r["availability"]), 2), r["name"])))


def _data_uri_png(image: np.ndarray) -> str:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _pick(n: int, count: int) -> list[int]:
    """``count`` view indices spread over ``0..n-1``."""
    if count <= 0 or n == 0:
        return []
    return sorted({int(round(x)) for x in np.linspace(0, n - 1, min(count, n))})


class AppState:
    """The app's parts: library, results, job queue and limits."""

    def __init__(self, store_path: Path, upload_dir: Path, limits: AppLimits, isolate_jobs: bool = True) -> None:
        self.store_path = store_path
        self.limits = limits
        self.library = Library(upload_dir, limits.upload)
        self.results = Results(store_path, self.library.name_for_path, self.library.id_for_path)
        self.jobs = JobQueue(run_job, max_pending=limits.max_pending_jobs, isolate=isolate_jobs)
        # The previews are the only OpenGL work in the server process (jobs render in their own
        # process); viewvote's renderers share one context per process, so one preview at a time.
        self.preview_lock = threading.Lock()
        ResultStore(store_path).close()  # fail at start-up on an unusable store

    # -- models and previews --------------------------------------------------------------------

    def preview(self, request: PreviewRequest) -> dict[str, Any]:
        """The camera positions of a view sphere and a few views rendered with viewvote."""
        from ..render import Renderer, render_views

        entry = self.library.get_model(request.model)
        sphere = request.views.sphere(self.limits.max_views)
        settings = request.render.settings(self.limits.max_image_size)
        settings = settings.with_size(min(settings.size or 224, 512))
        views = sphere.views()
        chosen = [views[i] for i in _pick(len(views), min(request.count, self.limits.max_preview_views))]
        images: list[dict[str, Any]] = []
        if chosen:
            model = self.library.load(entry, request.up)
            with self.preview_lock, Renderer() as renderer:  # created, used and released in this thread
                batch = render_views(model, chosen, settings, renderer=renderer)
            images = [{"index": v.index, "azimuth": v.azimuth, "polar": v.polar, "src": _data_uri_png(im)}
                      for v, im in zip(chosen, batch.images)]
        return {**cameras(sphere), "images": images}

    # -- jobs -----------------------------------------------------------------------------------

    def payload(self, request: JobRequest) -> tuple[JobPayload, ModelEntry]:
        """Check a job request completely (ids, names, target, settings) and resolve it to server paths."""
        entry = self.library.get_model(request.model)
        networks = list(dict.fromkeys(request.networks))
        if len(networks) > self.limits.max_networks:
            raise UploadError(f"{len(networks)} networks are too many for one job (limit {self.limits.max_networks})")
        specs = [get_network_spec(name) for name in networks]
        target = (request.target or "").strip() or None
        evaluation = bool(request.negatives or request.negative_models)
        if evaluation and target is None:
            raise UploadError("an evaluation against negatives needs a target class: the class the object is")
        if target is not None:
            for spec in specs:
                resolve_target(target, spec.labels, spec.label_set)
        folders = []
        for set_id in dict.fromkeys(request.negatives):
            negative_set = self.library.get_negative_set(set_id)
            if not negative_set.files():
                raise UploadError(f"the negative set {negative_set.name!r} holds no images")
            folders.append(str(negative_set.images_dir))
        others = []
        for item in request.negative_models:
            other = self.library.get_model(item.model)
            others.append((str(other.paths[0]), item.up))
        if request.bootstrap > self.limits.max_bootstrap:
            raise UploadError(f"bootstrap {request.bootstrap} is above the limit of {self.limits.max_bootstrap}")
        payload = JobPayload(tuple(str(p) for p in entry.paths), request.up, request.views.sphere(self.limits.max_views),
                             request.render.settings(self.limits.max_image_size), tuple(s.name for s in specs), target,
                             tuple(folders), tuple(others), request.bootstrap, str(self.store_path))
        return payload, entry

    def job_json(self, job: Job) -> dict[str, Any]:
        """A job's public state, with links once it is done."""
        data = job.snapshot()
        if job.status == DONE:
            base = f"/api/jobs/{job.id}"
            data["result_url"] = f"{base}/result"
            data["downloads"] = {what: f"{base}/download/{what}" for what in self._downloads(job.result)}
            data["run_ids"] = [job.result["id"]] if job.result["kind"] == "evaluation" else job.result["ids"]
        return data

    @staticmethod
    def _downloads(ref: dict[str, Any]) -> list[str]:
        return [w for w in DOWNLOADS if w != "table.csv" or ref["kind"] == "evaluation"]

    def run_links(self, run_id: str, ref: dict[str, Any]) -> dict[str, str]:
        return {what: f"/api/runs/{run_id}/download/{what}" for what in self._downloads(ref)}

    def done_job(self, job_id: str) -> Job:
        job = self.jobs.get(job_id)
        if job.status != DONE:
            detail = f": {job.error}" if job.error else ""
            raise StarletteHTTPException(409, f"job {job_id} is {job.status}{detail}; no result")
        return job

    # -- runs -----------------------------------------------------------------------------------

    def runs(self, limit: int = 200) -> list[dict[str, Any]]:
        """Evaluations, and classified view sets that no evaluation includes, newest first."""
        with ResultStore(self.store_path) as store:
            records = store.list_runs()
        used = {run_id for r in records if r.kind == "evaluation" for run_id in r.inputs}
        records = [r for r in records if r.kind == "evaluation" or (r.kind == "views" and r.id not in used)][:limit]
        return [clean(self._run_summary(r)) for r in records]

    def _run_summary(self, record: Any) -> dict[str, Any]:
        names = self.library.name_for_path
        base = {"id": record.id, "kind": record.kind, "created": record.created, "duration_s": record.duration_s}
        result = record.result or {}
        if record.kind == "evaluation":
            table = result.get("table") or [{}]
            return {**base, "model": names(result.get("model", "")), "target": result.get("target"),
                    "networks": [n.get("network") for n in result.get("networks", [])],
                    "best_network": result.get("best_network"), "label": table[0].get("labeling"),
                    "overall_success_pct": table[0].get("overall_success_pct")}
        return {**base, "model": names(record.model_path or ""), "target": None, "networks": [record.network],
                "label": result.get("majority"), "n_views": record.n_images}


def cameras(sphere: ViewSphere) -> dict[str, Any]:
    """The directions of a sphere's views (from :meth:`viewvote.ViewSphere.views`)."""
    views = sphere.views()
    return {"n_views": len(views), "sphere": sphere.to_dict(),
            "cameras": [[*np.round(v.direction, 5).tolist(), v.azimuth, v.polar] for v in views]}


def _default_upload_dir(store_path: Path) -> Path:
    return store_path.parent / f"{store_path.stem}.uploads"


def create_app(store_path: str | os.PathLike[str] = "viewvote.db", upload_dir: str | os.PathLike[str] | None = None,
               limits: AppLimits | None = None, *, allowed_hosts: tuple[str, ...] | None = LOOPBACK_NAMES,
               start_worker: bool = True, isolate_jobs: bool = True) -> Any:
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
    state = AppState(store, Path(upload_dir) if upload_dir is not None else _default_upload_dir(store), limits or AppLimits(),
                     isolate_jobs)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if start_worker:
            state.jobs.start()
        threading.Thread(target=network_table, name="viewvote-networks", daemon=True).start()
        yield
        state.jobs.stop(timeout=2.0)

    # no Swagger UI: it loads from a CDN, and the app works offline under a strict CSP
    app = FastAPI(title="viewvote", version=__version__, lifespan=lifespan, docs_url=None, redoc_url=None,
                  openapi_url="/api/openapi.json")
    app.state.viewvote = state
    _install_error_handlers(app)
    _add_page_routes(app)
    _add_model_routes(app, state)
    _add_network_routes(app)
    _add_job_routes(app, state)
    _add_run_routes(app, state)
    return GuardMiddleware(app, allowed_hosts)


def _add_page_routes(app: FastAPI) -> None:
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> FileResponse:
        return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")

    @app.get("/api/health")
    def health() -> dict[str, Any]:
        return {"ok": True, "version": __version__}

    @app.get("/api/config")
    def config(request: Request) -> dict[str, Any]:
        from ..networks import wordnet

        state: AppState = request.app.state.viewvote
        limits = state.limits
        return clean({"version": __version__, "up_axes": list(UP_AXES), "projections": list(PROJECTIONS), "lights": list(LIGHTS),
                      "views": ViewSphere().to_dict(), "render": RenderSettings().to_dict(),
                      "limits": {"max_upload_bytes": limits.upload.max_upload_bytes, "max_views": limits.max_views,
                                 "max_image_size": limits.max_image_size, "max_networks": limits.max_networks,
                                 "max_negative_images": limits.upload.max_negative_images,
                                 "max_bootstrap": limits.max_bootstrap},
                      "wordnet": wordnet.missing_reason() is None})


async def _receive(request: Request, state: AppState) -> Path:
    """The request body in a temporary file of the library (bounded by the upload limit)."""
    from .library import new_id
    from .uploads import receive_to_file

    limit = state.limits.upload.max_upload_bytes
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise UploadError(f"upload too large: {int(declared)} bytes (limit {limit} bytes)", 413)
    tmp = state.library.tmp_dir / f"upload-{new_id()}"
    await receive_to_file(request.stream(), tmp, limit)
    return tmp


def _add_model_routes(app: FastAPI, state: AppState) -> None:
    @app.get("/api/models")
    def list_models() -> dict[str, Any]:
        return clean({"models": [m.to_dict() for m in state.library.list_models()]})

    @app.post("/api/models", status_code=201)
    async def upload_model(request: Request, name: str | None = None) -> dict[str, Any]:
        """The body is the file itself: a zip (OBJ + MTL + textures), PLY, GLB, STL, OFF, OBJ or point cloud."""
        tmp = await _receive(request, state)
        entry = await run_in_threadpool(state.library.add_model, tmp, name)
        return clean(entry.to_dict())

    @app.get("/api/models/{model_id}")
    def get_model(model_id: str) -> dict[str, Any]:
        return clean(state.library.get_model(model_id).to_dict())

    @app.get("/api/models/{model_id}/preview.glb")
    def preview_glb(model_id: str, up: UpAxis = "z") -> FileResponse:
        entry = state.library.get_model(model_id)
        return FileResponse(state.library.preview_glb(entry, up), media_type="model/gltf-binary")

    @app.post("/api/views")
    def views(request: ViewsRequest) -> dict[str, Any]:
        return cameras(request.views.sphere(state.limits.max_views))

    @app.post("/api/preview")
    def preview(request: PreviewRequest) -> dict[str, Any]:
        return clean(state.preview(request))

    @app.get("/api/negatives")
    def list_negatives() -> dict[str, Any]:
        return {"sets": [s.to_dict() for s in state.library.list_negative_sets()]}

    @app.post("/api/negatives", status_code=201)
    async def new_negatives(request: Request, name: str | None = None) -> dict[str, Any]:
        """The body is one image (PNG, JPEG, WebP, BMP) or a zip of images; makes a new set."""
        tmp = await _receive(request, state)
        entry, skipped = await run_in_threadpool(state.library.add_negatives, tmp, name, None)
        return {**entry.to_dict(), "skipped": skipped}

    @app.post("/api/negatives/{set_id}")
    async def add_negatives(set_id: str, request: Request, name: str | None = None) -> dict[str, Any]:
        """Add one image or a zip of images to the set ``set_id``."""
        state.library.get_negative_set(set_id)
        tmp = await _receive(request, state)
        entry, skipped = await run_in_threadpool(state.library.add_negatives, tmp, name, set_id)
        return {**entry.to_dict(), "skipped": skipped}


def _add_network_routes(app: FastAPI) -> None:
    @app.get("/api/networks")
    def networks() -> dict[str, Any]:
        return clean({"networks": list(network_table())})

    @app.get("/api/networks/{name}/labels")
    def labels(name: str) -> dict[str, Any]:
        from ..networks import labels as label_module
        from ..networks import wordnet

        spec = _spec_or_404(name)
        hierarchy = spec.label_set in getattr(label_module, "LABEL_WNIDS", {}) and wordnet.missing_reason() is None
        return {"network": spec.name, "label_set": spec.label_set, "labels": list(spec.labels), "hierarchy": hierarchy}

    @app.get("/api/targets")
    def targets(network: str, target: str) -> dict[str, Any]:
        """What ``target`` resolves to in ``network``'s labels (exact, WNID, synonym or hyponym matches)."""
        from ..networks import labels as label_module

        spec = _spec_or_404(network)
        if len(target) > 500:
            raise UploadError("target too long (limit 500 characters)")
        describe = getattr(label_module, "describe_target", None)
        try:
            if describe is not None:
                return clean({"ok": True, **describe(target, spec.labels, spec.label_set)})
            indices = resolve_target(target, spec.labels)
        except ViewvoteError as exc:  # an answer, not a failure: the page shows it while typing
            return {"ok": False, "target": target, "error": str(exc)}
        return {"ok": True, "target": target, "indices": indices, "classes": [spec.labels[i] for i in indices], "matches": []}


def _spec_or_404(name: str) -> Any:
    try:
        return get_network_spec(name)
    except UnknownNameError as exc:
        raise NotFoundError(str(exc)) from None


def _add_job_routes(app: FastAPI, state: AppState) -> None:
    @app.post("/api/jobs", status_code=202)
    def submit(request: JobRequest) -> dict[str, Any]:
        payload, entry = state.payload(request)
        kind = "evaluate" if payload.is_evaluation else "classify"
        title = f"{kind} {entry.name} with {', '.join(payload.networks)}"
        return state.job_json(state.jobs.submit(title, request.model_dump(), payload))

    @app.get("/api/jobs")
    def list_jobs() -> dict[str, Any]:
        return {"jobs": [state.job_json(j) for j in state.jobs.list()]}

    @app.get("/api/jobs/{job_id}")
    def get_job(job_id: str) -> dict[str, Any]:
        return state.job_json(state.jobs.get(job_id))

    @app.delete("/api/jobs/{job_id}")
    def cancel_job(job_id: str) -> dict[str, Any]:
        return state.job_json(state.jobs.cancel(job_id))

    @app.get("/api/jobs/{job_id}/events")
    async def job_events(job_id: str) -> StreamingResponse:
        """Server-sent events: one ``job`` event per change, until the job has finished."""
        job = state.jobs.get(job_id)
        return StreamingResponse(_job_stream(state, job), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    @app.get("/api/jobs/{job_id}/result")
    def job_result(job_id: str) -> dict[str, Any]:
        job = state.done_job(job_id)
        result = state.results.result(job.result)
        return {**result, "downloads": state.job_json(job)["downloads"]}

    @app.get("/api/jobs/{job_id}/download/{what}")
    def job_download(job_id: str, what: str) -> Response:
        job = state.done_job(job_id)
        return _download(state, job.result, what, job.result.get("id") or job_id[:12])


async def _job_stream(state: AppState, job: Job) -> AsyncIterator[str]:
    last, ticks = -1, 0
    while True:
        data = state.job_json(job)
        if data["version"] != last:
            last = data["version"]
            yield f"event: job\ndata: {json.dumps(data)}\n\n"
        if data["status"] in FINISHED:
            return
        ticks += 1
        if ticks % 60 == 0:
            yield ": keep-alive\n\n"
        await asyncio.sleep(0.25)


def _download(state: AppState, ref: dict[str, Any], what: str, stem: str) -> Response:
    if what not in DOWNLOADS:
        raise NoSuchDownloadError(f"unknown download {what[:40]!r}; use one of {', '.join(DOWNLOADS)}")
    data, media_type = state.results.download(ref, what)
    name = f"viewvote-{stem}-{what}"
    return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{name}"'})


def _add_run_routes(app: FastAPI, state: AppState) -> None:
    def ref(run_id: str) -> dict[str, Any]:
        check_id(run_id, "run")
        with ResultStore(state.store_path) as store:
            return ref_of_run(store, run_id)

    @app.get("/api/runs")
    def runs() -> dict[str, Any]:
        return {"runs": state.runs()}

    @app.get("/api/runs/{run_id}")
    def run(run_id: str) -> dict[str, Any]:
        reference = ref(run_id)
        return {**state.results.result(reference), "downloads": state.run_links(run_id, reference)}

    @app.get("/api/runs/{run_id}/download/{what}")
    def run_download(run_id: str, what: str) -> Response:
        return _download(state, ref(run_id), what, run_id)

    @app.get("/api/runs/{run_id}/images/{index}")
    def run_image(run_id: str, index: int) -> Response:
        check_id(run_id, "run")
        return Response(state.results.image_png(run_id, index), media_type="image/png",
                        headers={"Cache-Control": "max-age=86400, immutable"})


# -- serving ----------------------------------------------------------------------------------------


def is_loopback(host: str) -> bool:
    """Whether ``host`` binds only this machine (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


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


def serve(host: str = "127.0.0.1", port: int = 8000, store: str | os.PathLike[str] = "viewvote.db", *,
          upload_dir: str | os.PathLike[str] | None = None, limits: AppLimits | None = None,
          max_upload_mb: float | None = None, open_browser: bool = False) -> None:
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
        limits = replace(limits, upload=replace(limits.upload, max_upload_bytes=int(max_upload_mb * (1 << 20))))

    loopback = is_loopback(host)
    if not loopback:
        print(f"viewvote: warning: listening on {host}, not on loopback: anyone who can reach this port can upload "
              "files and run jobs on this machine", file=sys.stderr)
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
