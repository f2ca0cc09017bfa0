"""The app's state: its library, results, job queue and limits, and the work behind the routes.

:class:`AppState` turns checked requests (:mod:`viewvote.app.schemas`) into calls of viewvote's
API: previews rendered here, jobs resolved to server paths and queued, runs read from the store.
"""

from __future__ import annotations

import base64
import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..settings import AggregationName
from ..store import ResultStore
from ..views import ViewSphere
from . import offload
from .catalogue import Catalogue, ModelEntry, NotFoundError, SceneEntry, check_up, new_id
from .jobs import DONE, Job, JobQueue, NoSuchDownloadError
from .offload import Offload
from .reference_sets import ReferenceSets
from .results import JobPayload, Results, clean, run_job
from .scenes import DOWNLOADS as SCENE_DOWNLOADS
from .scenes import ScenePayload, scene_download, scene_result, scene_view_png
from .schemas import AppLimits, JobRequest, PreviewRequest, SceneJobRequest, StudyList
from .studies import list_studies, study_report
from .uploads import UploadError

DOWNLOADS = ("result.json", "table.csv", "views.csv", "report.html")
JOURNAL = "jobs.json"
"""The job journal's file name in the upload folder (see :mod:`viewvote.app.jobs`)."""
MAX_PREVIEW_SIZE = 512
"""Largest side of a preview image, pixels."""


MAX_LABEL_LISTS = 16
"""Networks whose class lists the server keeps (a list is some 30 KB)."""


def _data_uri_png(png: bytes) -> str:
    """PNG bytes as a ``data:image/png;base64,...`` URI."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _pick(n: int, count: int) -> list[int]:
    """``count`` view indices spread over ``0..n-1``."""
    if count <= 0 or n == 0:
        return []
    return sorted({round(float(x)) for x in np.linspace(0, n - 1, min(count, n))})


class AppState:
    """The app's parts: library, results, job queue and limits."""

    def __init__(self, store_path: Path, upload_dir: Path, limits: AppLimits, isolate_jobs: bool = True) -> None:
        ResultStore(store_path).close()  # fail at start-up on an unusable store, before anything is created
        self.store_path = store_path
        self.limits = limits
        self.offload = Offload(isolate=isolate_jobs)
        self.library = Catalogue(upload_dir, limits.upload, self.offload)
        self.reference_sets = ReferenceSets(Path(upload_dir) / "references", self.library.tmp_dir, limits.upload)
        self.results = Results(store_path, self.library.name_for_path, self.library.id_for_path)
        self.jobs = JobQueue(
            run_job,
            max_pending=limits.max_pending_jobs,
            keep_finished=limits.max_journal_jobs,
            isolate=isolate_jobs,
            journal=Path(upload_dir) / JOURNAL,
        )
        self._uploads_lock = threading.Lock()
        self.uploads_active = 0
        self._networks_lock = threading.Lock()
        self._zoo_rows: list[dict[str, Any]] | None = None
        self._labels: dict[str, dict[str, Any]] = {}

    # -- networks (their zoos are imported in the helper processes only) ------------------------

    def network_table(self) -> list[dict[str, Any]]:
        """Every network: those added on the server with ``viewvote networks add`` (read now), then the zoo's (read once)."""
        added = self.offload.call(offload.added_network_rows)
        with self._networks_lock:
            zoo = self._zoo_rows
        if zoo is None:
            zoo = self.offload.call(offload.zoo_rows)
            with self._networks_lock:
                self._zoo_rows = zoo
        return [*added, *zoo]

    def network_labels(self, name: str) -> dict[str, Any]:
        """:func:`~viewvote.app.offload.network_labels` of the network a client names (the last few kept)."""
        with self._networks_lock:
            known = self._labels.get(name)
        if known is None:
            known = self.offload.call(offload.network_labels, name)
            with self._networks_lock:
                self._labels[name] = known
                while len(self._labels) > MAX_LABEL_LISTS:
                    self._labels.pop(next(iter(self._labels)))
        return known

    def describe_target(self, name: str, target: str) -> dict[str, Any]:
        """:func:`~viewvote.app.offload.describe_target`."""
        return self.offload.call(offload.describe_target, name, target)

    def check_networks(self, names: list[str], targets: list[str], first_only: bool = False) -> list[str]:
        """:func:`~viewvote.app.offload.check_networks`: the canonical names, once each target resolves."""
        return self.offload.call(offload.check_networks, names, targets, first_only)

    # -- uploads --------------------------------------------------------------------------------

    @contextlib.contextmanager
    def upload_slot(self) -> Iterator[None]:
        """Hold one of ``limits.max_concurrent_uploads`` places while an upload is received and processed.

        Raises
        ------
        UploadError
            503 at once when every place is taken.
        """
        with self._uploads_lock:
            if self.uploads_active >= self.limits.max_concurrent_uploads:
                limit = self.limits.max_concurrent_uploads
                raise UploadError(f"{self.uploads_active} uploads are in progress (limit {limit}); try again shortly", 503)
            self.uploads_active += 1
        try:
            yield
        finally:
            with self._uploads_lock:
                self.uploads_active -= 1

    # -- models and previews --------------------------------------------------------------------

    def preview(self, request: PreviewRequest) -> dict[str, Any]:
        """The camera positions of a view sphere and a few views rendered with viewvote."""
        entry = self.library.models.get(request.model)
        sphere = request.views.sphere(self.limits.max_views)
        settings = request.render.settings(self.limits.max_image_size)
        settings = settings.with_size(min(settings.image_size, MAX_PREVIEW_SIZE))
        views = sphere.views()
        chosen = [views[i] for i in _pick(len(views), min(request.count, self.limits.max_preview_views))]
        images: list[dict[str, Any]] = []
        if chosen:
            paths = [str(p) for p in entry.paths]
            pngs = self.offload.call(offload.render_preview, paths, check_up(request.up), chosen, settings)
            images = [
                {"index": v.index, "azimuth": v.azimuth, "polar": v.polar, "src": _data_uri_png(png)}
                for v, png in zip(chosen, pngs, strict=True)
            ]
        return {**cameras(sphere), "images": images}

    # -- jobs -----------------------------------------------------------------------------------

    def payload(self, request: JobRequest) -> tuple[JobPayload, ModelEntry]:
        """Check a job request completely (ids, names, target, settings) and resolve it to server paths."""
        entry = self.library.models.get(request.model)
        networks = list(dict.fromkeys(request.networks))
        if len(networks) > self.limits.max_networks:
            raise UploadError(f"{len(networks)} networks are too many for one job (limit {self.limits.max_networks})")
        target = (request.target or "").strip() or None
        evaluation = bool(request.negatives or request.negative_models)
        if evaluation and target is None:
            raise UploadError("an evaluation against negatives needs a target class: the class the object is")
        names = self.check_networks(networks, [target] if target is not None else [])
        folders = []
        for set_id in dict.fromkeys(request.negatives):
            negative_set = self.library.negatives.get(set_id)
            if not negative_set.files():
                raise UploadError(f"the negative set {negative_set.name!r} holds no images")
            folders.append(str(negative_set.images_dir))
        others = []
        for item in request.negative_models:
            other = self.library.models.get(item.model)
            others.append((str(other.paths[0]), item.up))
        if request.bootstrap > self.limits.max_bootstrap:
            raise UploadError(f"bootstrap {request.bootstrap} is above the limit of {self.limits.max_bootstrap}")
        payload = JobPayload(
            tuple(str(p) for p in entry.paths),
            request.up,
            request.views.sphere(self.limits.max_views),
            request.render.settings(self.limits.max_image_size),
            tuple(names),
            target,
            tuple(folders),
            tuple(others),
            request.bootstrap,
            str(self.store_path),
            self.reference_sets.get(request.references).path if request.references else None,
        )
        if payload.references is not None and evaluation:
            raise UploadError("a reference library goes with a classification, not with an evaluation against negatives")
        return payload, entry

    def scene_payload(self, request: SceneJobRequest) -> tuple[ScenePayload, SceneEntry]:
        """Check a scene job request completely (scene id, networks, vocabulary, limits) and resolve it to server paths."""
        entry = self.library.scenes.get(request.scene)
        if not entry.available:
            raise UploadError(f"the sample scene {entry.name!r} needs the realscan suite's scans (pip install 'viewvote[bench]')")
        settings = request.settings.settings(self.limits)
        self.check_networks(list(settings.networks), list(settings.vocabulary or ()), first_only=True)
        out = self.library.scene_results_dir / new_id()
        payload = ScenePayload(
            tuple(str(p) for p in entry.paths) if entry.sample is None else (),
            entry.sample,
            str(entry.folder),
            settings,
            str(out),
            self.limits.max_scene_objects,
            self.limits.max_scene_points_shown,
            entry.name,
        )
        return payload, entry

    def job_json(self, job: Job) -> dict[str, Any]:
        """A job's public state, with links once it is done."""
        data = job.snapshot()
        if job.status == DONE:
            base = f"/api/jobs/{job.id}"
            data["result_url"] = f"{base}/result"
            data["downloads"] = {what: f"{base}/download/{what}" for what in self._downloads(job.result)}
            kind = job.result["kind"]
            data["kind"] = kind
            data["run_ids"] = [job.result["id"]] if kind == "evaluation" else [] if kind == "scene" else job.result["ids"]
        return data

    def _downloads(self, ref: dict[str, Any]) -> list[str]:
        if ref["kind"] == "scene":
            try:
                folder = self.library.scene_result_dir(ref["id"])
            except NotFoundError:
                return []
            return [w for w in SCENE_DOWNLOADS if (folder / w).is_file()]
        return [w for w in DOWNLOADS if w != "table.csv" or ref["kind"] == "evaluation"]

    def job_result(self, job: Job) -> dict[str, Any]:
        """A finished job's result JSON (a scene's, or the runs' of a classification or evaluation), with its downloads."""
        links = self.job_json(job)["downloads"]
        if job.result["kind"] == "scene":
            return scene_result(self.library.scene_result_dir(job.result["id"]), links)
        return {**self.results.result(job.result), "downloads": links}

    def job_download(self, job: Job, what: str) -> tuple[bytes, str, str]:
        """``(bytes, media type, file name stem)`` of one download of a finished job."""
        ref = job.result
        if ref["kind"] == "scene":
            data, media_type = scene_download(self.library.scene_result_dir(ref["id"]), what)
            return data, media_type, f"scene-{ref['id']}"
        if what not in DOWNLOADS:
            raise NoSuchDownloadError(f"unknown download {what[:40]!r}; use one of {', '.join(DOWNLOADS)}")
        data, media_type = self.results.download(ref, what)
        return data, media_type, ref.get("id") or job.id[:12]

    def scene_view(self, job: Job, object_id: int, index: int) -> bytes:
        """The PNG of view ``index`` of object ``object_id`` of a finished scene job."""
        if job.result["kind"] != "scene":
            raise NoSuchDownloadError(f"job {job.id} is no scene job; it has no objects")
        return scene_view_png(self.library.scene_result_dir(job.result["id"]), object_id, index)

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
        """Evaluations, and classified view sets that no evaluation or study includes, newest first.

        A study's views runs are reached through the study (:meth:`studies`), not listed one by one.
        """
        with ResultStore(self.store_path) as store:
            records = store.list_runs()
        used = {run_id for r in records if r.kind in ("evaluation", "study") for run_id in r.inputs}
        records = [r for r in records if r.kind == "evaluation" or (r.kind == "views" and r.id not in used)][:limit]
        return [clean(self._run_summary(r)) for r in records]

    def studies(self, limit: int = 200) -> StudyList:
        """Past studies (``viewvote study``), newest first."""
        return StudyList.model_validate({"studies": list_studies(self.store_path, limit)})

    def study_report(self, study_id: str) -> Path:
        """Where study ``study_id``'s report lies, read from its record (404 for an unknown id or a missing file)."""
        return study_report(self.store_path, study_id)

    def _run_summary(self, record: Any) -> dict[str, Any]:
        names = self.library.name_for_path
        base = {"id": record.id, "kind": record.kind, "created": record.created, "duration_s": record.duration_s}
        result = record.result or {}
        if record.kind == "evaluation":
            table = result.get("table") or [{}]
            return {
                **base,
                "model": names(result.get("model", "")),
                "target": result.get("target"),
                "networks": [n.get("network") for n in result.get("networks", [])],
                "best_network": result.get("best_network"),
                "label": table[0].get("labeling"),
                "overall_success_pct": table[0].get("overall_success_pct"),
            }
        return {
            **base,
            "model": names(record.model_path or ""),
            "target": None,
            "networks": [record.network],
            "label": result.get("label", result.get(AggregationName.MAJORITY)),
            "n_views": record.n_images,
        }


def cameras(sphere: ViewSphere) -> dict[str, Any]:
    """The directions of a sphere's views (from :meth:`viewvote.ViewSphere.views`)."""
    views = sphere.views()
    return {
        "n_views": len(views),
        "sphere": sphere.to_dict(),
        "cameras": [[*np.round(v.direction, 5).tolist(), v.azimuth, v.polar] for v in views],
    }
