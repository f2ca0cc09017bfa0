"""The app's HTTP endpoints: each converts a request into calls of :class:`~viewvote.app.state.AppState`
(and so of viewvote's API) and the answer into JSON, a file or a stream of server-sent events.

Clients name samples, models, negative sets, scenes, jobs, runs and studies only by id, never by path.
The scene mode: ``/api/scenes`` (list, upload), ``/api/scene-jobs`` (label one), and a scene job's
result, downloads, object views and the 3D view's binary points (``points.bin``) under ``/api/jobs/{id}``
(see :mod:`viewvote.app.scenes`).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Query, Request
from fastapi.responses import FileResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from .. import __version__
from ..errors import UnknownNameError, ViewvoteError
from ..networks import wordnet
from ..render import RenderSettings
from ..scene.settings import SUPPORTS
from ..settings import DEFAULT_UP, LAYOUTS, LIGHTS, PROJECTIONS, UP_AXES, UpAxis
from ..store import ResultStore
from ..views import ViewSphere
from .catalogue import NotFoundError, check_id, new_id
from .jobs import FINISHED, Job, public_message
from .results import NoSuchDownloadError, clean, ref_of_run
from .scenes import read_points
from .schemas import JobRequest, PreviewRequest, SceneJobRequest, SceneParams, StudyList, ViewParams, ViewsRequest
from .security import REPORT_CSP
from .state import DOWNLOADS, AppState, cameras
from .uploads import UploadError, receive_to_file

STATIC = Path(__file__).parent / "static"


def install_routes(app: FastAPI, state: AppState) -> None:
    """Add every endpoint (and the static files) to ``app``."""
    _add_page_routes(app)
    _add_model_routes(app, state)
    _add_network_routes(app, state)
    _add_job_routes(app, state)
    _add_scene_routes(app, state)
    _add_reference_routes(app, state)
    _add_run_routes(app, state)
    _add_study_routes(app, state)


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
        state: AppState = request.app.state.viewvote
        limits = state.limits
        return clean(
            {
                "version": __version__,
                "up_axes": list(UP_AXES),
                "layouts": list(LAYOUTS),
                "projections": list(PROJECTIONS),
                "lights": list(LIGHTS),
                "scene_supports": list(SUPPORTS),
                "views": ViewSphere().to_dict(),
                "render": RenderSettings().to_dict(),
                "defaults": {  # what a new job starts with: the request models' own defaults
                    "views": ViewParams().model_dump(),
                    "up": DEFAULT_UP,
                    "bootstrap": JobRequest.model_fields["bootstrap"].default,
                    "networks": JobRequest.model_fields["networks"].get_default(call_default_factory=True),
                    "preview_count": PreviewRequest.model_fields["count"].default,
                    "scene": SceneParams().model_dump(),
                },
                "limits": {
                    "max_upload_bytes": limits.upload.max_upload_bytes,
                    "max_views": limits.max_views,
                    "max_image_size": limits.max_image_size,
                    "max_networks": limits.max_networks,
                    "max_negative_images": limits.upload.max_negative_images,
                    "max_bootstrap": limits.max_bootstrap,
                    "max_scene_points": limits.max_scene_points,
                    "max_scene_points_shown": limits.max_scene_points_shown,
                },
                "wordnet": wordnet.missing_reason() is None,
            }
        )


UPLOAD_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "The file's bytes (its type is read from them, not from a name or a header).",
        "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
    }
}
"""The OpenAPI description of an upload's body (the routes read it as a stream, not through a model)."""


def _binary(*media_types: str, description: str = "The file.") -> dict[int | str, dict[str, Any]]:
    """The OpenAPI description of a 200 answer that is a file of one of ``media_types``."""
    return {
        200: {"description": description, "content": {m: {"schema": {"type": "string", "format": "binary"}} for m in media_types}}
    }


DOWNLOAD_RESPONSE = _binary(
    "application/json", "text/csv", "text/html", "image/png", "application/octet-stream", description="A result file (``what``)."
)


async def _receive(request: Request, state: AppState) -> Path:
    """The request body in a temporary file of the library.

    Bounded by the upload limit (413) and, per chunk, by the read timeout of
    :class:`~viewvote.app.security.BodyGuardMiddleware` (408); a partial file is removed.
    """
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
        return clean({"models": [m.to_dict() for m in state.library.models.entries()]})

    @app.post("/api/models", status_code=201, openapi_extra=UPLOAD_BODY)
    async def upload_model(request: Request, name: str | None = Query(None, max_length=500)) -> dict[str, Any]:
        """The body is the file itself: a zip (OBJ + MTL + textures), PLY, GLB, STL, OFF, OBJ or point cloud."""
        with state.upload_slot():
            tmp = await _receive(request, state)
            entry = await run_in_threadpool(state.library.models.add, tmp, name)
        return clean(entry.to_dict())

    @app.get("/api/models/{model_id}")
    def get_model(model_id: str) -> dict[str, Any]:
        return clean(state.library.models.get(model_id).to_dict())

    @app.get(
        "/api/models/{model_id}/preview.glb",
        response_class=Response,
        responses=_binary("model/gltf-binary", description="A GLB for the 3D view."),
    )
    def preview_glb(model_id: str, up: UpAxis = DEFAULT_UP) -> FileResponse:
        entry = state.library.models.get(model_id)
        return FileResponse(state.library.preview_glb(entry, up), media_type="model/gltf-binary")

    @app.post("/api/views")
    def views(request: ViewsRequest) -> dict[str, Any]:
        return cameras(request.views.sphere(state.limits.max_views))

    @app.post("/api/preview")
    def preview(request: PreviewRequest) -> dict[str, Any]:
        return clean(state.preview(request))

    @app.get("/api/negatives")
    def list_negatives() -> dict[str, Any]:
        return {"sets": [s.to_dict() for s in state.library.negatives.entries()]}

    @app.post("/api/negatives", status_code=201, openapi_extra=UPLOAD_BODY)
    async def new_negatives(request: Request, name: str | None = Query(None, max_length=500)) -> dict[str, Any]:
        """The body is one image (PNG, JPEG, WebP, BMP) or a zip of images; makes a new set."""
        with state.upload_slot():
            tmp = await _receive(request, state)
            entry, skipped = await run_in_threadpool(state.library.negatives.add, tmp, name, None)
        return {**entry.to_dict(), "skipped": skipped}

    @app.post("/api/negatives/{set_id}", openapi_extra=UPLOAD_BODY)
    async def add_negatives(set_id: str, request: Request, name: str | None = Query(None, max_length=500)) -> dict[str, Any]:
        """Add one image or a zip of images to the set ``set_id``."""
        state.library.negatives.get(set_id)
        with state.upload_slot():
            tmp = await _receive(request, state)
            entry, skipped = await run_in_threadpool(state.library.negatives.add, tmp, name, set_id)
        return {**entry.to_dict(), "skipped": skipped}


def _add_reference_routes(app: FastAPI, state: AppState) -> None:
    @app.get("/api/references")
    def list_references() -> dict[str, Any]:
        """The reference libraries jobs can be matched to: the bundled one and the uploaded ones."""
        return clean({"references": [r.to_dict() for r in state.reference_sets.entries()]})

    @app.post("/api/references", status_code=201, openapi_extra=UPLOAD_BODY)
    async def upload_references(request: Request, name: str | None = Query(None, max_length=500)) -> dict[str, Any]:
        """The body is a zip: one library ``.toml`` at its top and the models and photos it names."""
        with state.upload_slot():
            tmp = await _receive(request, state)
            entry = await run_in_threadpool(state.reference_sets.add, tmp, name)
        return clean(entry.to_dict())

    @app.get("/api/references/{set_id}")
    def get_references(set_id: str) -> dict[str, Any]:
        return clean(state.reference_sets.get(set_id).to_dict())


def _add_network_routes(app: FastAPI, state: AppState) -> None:
    @app.get("/api/networks")
    def networks() -> dict[str, Any]:
        return clean({"networks": state.network_table()})

    @app.get("/api/networks/{name}/labels")
    def labels(name: str) -> dict[str, Any]:
        return _labels_or_404(state, name)

    @app.get("/api/targets")
    def targets(network: str, target: str) -> dict[str, Any]:
        """What ``target`` resolves to in ``network``'s labels (exact, WNID, synonym or hyponym matches)."""
        name = _labels_or_404(state, network)["network"]
        if len(target) > 500:
            raise UploadError("target too long (limit 500 characters)")
        try:
            return clean({"ok": True, **state.describe_target(name, target)})
        except ViewvoteError as exc:  # an answer, not a failure: the page shows it while typing
            return {"ok": False, "target": target, "error": public_message(str(exc))}


def _labels_or_404(state: AppState, name: str) -> dict[str, Any]:
    try:
        return state.network_labels(name)
    except UnknownNameError as exc:
        raise NotFoundError(str(exc)) from None
    except UploadError as exc:
        if exc.status == 500:  # the helper process died: not the name's fault
            raise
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
        """Every remembered job, newest first: what its client sent, its progress and its links.

        The app has no accounts: every client of a loopback server is its one user, so the list
        is not per client. It never holds a job's payload (server paths), a traceback or a path
        in an error; a job id is a random 128-bit token and unknown ids all get the same 404.
        """
        return {"jobs": [state.job_json(j) for j in state.jobs.list()]}

    @app.get("/api/jobs/{job_id}")
    def get_job(job_id: str) -> dict[str, Any]:
        return state.job_json(state.jobs.get(job_id))

    @app.delete("/api/jobs/{job_id}")
    def cancel_job(job_id: str) -> dict[str, Any]:
        return state.job_json(state.jobs.cancel(job_id))

    @app.get(
        "/api/jobs/{job_id}/events",
        response_class=StreamingResponse,
        responses=_binary("text/event-stream", description="One `job` event per change."),
    )
    async def job_events(job_id: str) -> StreamingResponse:
        """Server-sent events: one ``job`` event per change, until the job has finished."""
        job = state.jobs.get(job_id)
        return StreamingResponse(
            _job_stream(state, job),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    @app.get("/api/jobs/{job_id}/result")
    def job_result(job_id: str) -> dict[str, Any]:
        """A finished job's result: a classification's or evaluation's, or a scene's (``kind`` 'scene')."""
        return state.job_result(state.done_job(job_id))

    @app.get("/api/jobs/{job_id}/download/{what}", response_class=Response, responses=DOWNLOAD_RESPONSE)
    def job_download(job_id: str, what: str) -> Response:
        data, media_type, stem = state.job_download(state.done_job(job_id), what)
        name = f"viewvote-{stem}-{what}"
        return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{name}"'})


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


def _add_scene_routes(app: FastAPI, state: AppState) -> None:
    @app.get("/api/scenes")
    def list_scenes() -> dict[str, Any]:
        """The sample scenes (``available`` false where their scans are not installed) and the uploaded ones."""
        return clean({"scenes": [s.to_dict() for s in state.library.scenes.entries()]})

    @app.post("/api/scenes", status_code=201, openapi_extra=UPLOAD_BODY)
    async def upload_scene(request: Request, name: str | None = Query(None, max_length=500)) -> dict[str, Any]:
        """The body is the scene: a point cloud (PLY, PCD, XYZ, NPY), a mesh, or a zip of one of them or of several scans."""
        with state.upload_slot():
            tmp = await _receive(request, state)
            entry = await run_in_threadpool(state.library.scenes.add, tmp, name)
        return clean(entry.to_dict())

    @app.get("/api/scenes/{scene_id}")
    def get_scene(scene_id: str) -> dict[str, Any]:
        return clean(state.library.scenes.get(scene_id).to_dict())

    @app.post("/api/scene-jobs", status_code=202)
    def submit_scene(request: SceneJobRequest) -> dict[str, Any]:
        """Queue a scene job: the support, the objects and each object's label (``GET /api/jobs/{id}/result`` when done)."""
        payload, entry = state.scene_payload(request)
        title = f"label the scene {entry.name} with {', '.join(payload.settings.networks)}"
        return state.job_json(state.jobs.submit(title, request.model_dump(), payload))

    @app.get(
        "/api/jobs/{job_id}/objects/{object_id}/views/{index}",
        response_class=Response,
        responses=_binary("image/png", description="A rendered view of one object of a scene."),
    )
    def scene_view(job_id: str, object_id: int, index: int) -> Response:
        png = state.scene_view(state.done_job(job_id), object_id, index)
        return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=86400, immutable"})

    @app.get(
        "/api/jobs/{job_id}/points.bin",
        response_class=Response,
        responses=_binary("application/octet-stream", description="The first `n` points of the scene's 3D view, binary."),
    )
    def scene_points(job_id: str, n: int | None = Query(None, ge=1)) -> Response:
        """The points of a scene result's 3D view as little-endian arrays (layout: :mod:`viewvote.app.scenes`).

        ``n``: how many the view can show (about one per pixel of its canvas); the answer holds the
        first ``min(n, n_shown)`` of the stored order (every prefix a decimation that keeps every
        object), its count in ``X-Points``. Without ``n``, all ``n_shown`` points.
        """
        job = state.done_job(job_id)
        if job.result["kind"] != "scene":
            raise NoSuchDownloadError(f"job {job.id} is no scene job; it has no points")
        data, count = read_points(state.library.scene_result_dir(job.result["id"]), n)
        headers = {"X-Points": str(count), "Cache-Control": "max-age=86400, immutable"}
        return Response(data, media_type="application/octet-stream", headers=headers)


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

    @app.get("/api/runs/{run_id}/download/{what}", response_class=Response, responses=DOWNLOAD_RESPONSE)
    def run_download(run_id: str, what: str) -> Response:
        return _download(state, ref(run_id), what, run_id)

    @app.get(
        "/api/runs/{run_id}/images/{index}",
        response_class=Response,
        responses=_binary("image/png", description="A view thumbnail."),
    )
    def run_image(run_id: str, index: int) -> Response:
        check_id(run_id, "run")
        return Response(
            state.results.image_png(run_id, index), media_type="image/png", headers={"Cache-Control": "max-age=86400, immutable"}
        )


def _add_study_routes(app: FastAPI, state: AppState) -> None:
    @app.get("/api/studies", response_model=StudyList)
    def studies() -> StudyList:
        """Past studies (``viewvote study``) in the store, newest first."""
        return state.studies()

    @app.get(
        "/api/studies/{study_id}/report",
        response_class=FileResponse,
        responses=_binary("text/html", description="The study report."),
    )
    def study_report(study_id: str) -> FileResponse:
        """The study's self-contained ``report.html``, from the path its record holds (never one from the client)."""
        path = state.study_report(study_id)
        headers = {"Content-Security-Policy": REPORT_CSP, "Cache-Control": "no-cache"}
        return FileResponse(path, media_type="text/html; charset=utf-8", headers=headers)
