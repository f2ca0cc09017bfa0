"""What the app's jobs run, and the results it shows and offers for download.

A job is one call of the viewvote API: :func:`viewvote.evaluate.evaluate_model` when it has
negatives (the paper's evaluation: table, curves, thresholds), else the store-backed
classification of the views of each network (:class:`~viewvote.pipeline.ViewClassifier`, the path
that :func:`viewvote.classify_model` and the evaluation take too). Either way every prediction lands
in the result store, so a finished job is just a reference to store runs, and a past run reads back
the same way. Results are built from those runs: the aggregations (:func:`viewvote.aggregate.aggregate_all`),
the per-view labels and target scores, the per-image scores of the negatives (for the
client-side threshold slider), and the evaluation's own dictionaries.
"""

from __future__ import annotations

import csv
import io
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..aggregate.votes import AGGREGATIONS, aggregate_all
from ..evaluate.evaluation import Evaluation, ImageSet, NegativeModel, NetworkEvaluation, evaluate_model, evaluation_from_store
from ..evaluate.table import to_csv
from ..model.photos import list_negative_files, read_rgb
from ..networks import display_name, resolve_target
from ..pipeline import ModelSource, ViewClassifier, job_stage
from ..pipeline.api import match_views
from ..pipeline.references import resolve_library
from ..render import RenderSettings, encode_png
from ..report import classification_sections, render_html, report_sections
from ..settings import DEFAULT_AGGREGATION, ProgressCallback
from ..store import ResultStore, RunRecord
from ..views import ViewSphere, spherical_direction
from .jobs import NoSuchDownloadError
from .scenes import ScenePayload, run_scene_job

THUMBNAIL = 160
Names = Callable[[str], str]
"""Maps a server path found in the store to a name for people."""
ModelIds = Callable[[str], "str | None"]
"""Maps a server path found in the store to the app's model id (for the 3D preview), if any."""


@dataclass(frozen=True)
class JobPayload:
    """Everything a job needs, resolved to server paths by the server (never from a client)."""

    model_paths: tuple[str, ...]
    up: str
    sphere: ViewSphere
    render: RenderSettings
    networks: tuple[str, ...]
    target: str | None
    negative_folders: tuple[str, ...]
    negative_models: tuple[tuple[str, str], ...]
    n_boot: int
    store_path: str
    references: str | None = None
    """A reference library file, or ``'bundled'``: every network's views are also matched to it."""

    @property
    def is_evaluation(self) -> bool:
        return bool(self.negative_folders or self.negative_models)


def run_job(payload: JobPayload | ScenePayload, progress: ProgressCallback) -> dict[str, Any]:
    """Run one job through the viewvote API; returns a reference to its runs in the store (or to a scene result)."""
    if isinstance(payload, ScenePayload):
        return run_scene_job(payload, progress)
    if payload.is_evaluation:
        evaluation = evaluate_model(
            list(payload.model_paths),
            payload.target or "",
            negatives=_negative_source(payload.negative_folders),
            negative_models=[NegativeModel(path, up) for path, up in payload.negative_models],
            networks=list(payload.networks),
            views=payload.sphere,
            render=payload.render,
            up=payload.up,
            store=payload.store_path,
            n_boot=payload.n_boot,
            progress=progress,
        )
        return {"kind": "evaluation", "id": evaluation.id, "n_boot": payload.n_boot}
    source = ModelSource(list(payload.model_paths), payload.up)
    with ViewClassifier(payload.store_path, progress=progress) as classifier:
        if payload.references is None:
            ids = [
                classifier.classify(source, name, payload.sphere, payload.render, stage=job_stage(name, source)).stored_run.id
                for name in payload.networks
            ]
            return {"kind": "classification", "ids": ids, "target": payload.target}
        library = resolve_library(payload.references, classifier, progress, payload.networks[0])
        ids, matches = [], {}
        for name in payload.networks:
            classified, match = match_views(classifier, library, source, name, payload.sphere, payload.render)
            ids.append(classified.stored_run.id)
            matches[name] = {**match.to_dict(), "library": Path(library.path).name}
    return {"kind": "classification", "ids": ids, "target": payload.target, "references": matches}


def _negative_source(folders: Sequence[str]) -> str | list[Path] | None:
    """One folder as itself (its own cache entry), several as the list of their files."""
    if not folders:
        return None
    if len(folders) == 1:
        return folders[0]
    return [f for folder in folders for f in list_negative_files(folder)]


# -- JSON ----------------------------------------------------------------------------------------


def clean(value: Any) -> Any:
    """Plain JSON types, with NaN and infinities as ``None`` (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, np.generic):
        return clean(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def _views_block(image_set: ImageSet, classes: list[int]) -> dict[str, Any]:
    p = image_set.predictions
    top1 = p.top1
    directions = [spherical_direction(a, b).round(5).tolist() for a, b in zip(p.azimuth, p.polar, strict=True)]
    return {
        "azimuth": p.azimuth.tolist(),
        "polar": p.polar.tolist(),
        "azimuth_index": p.azimuth_index.tolist(),
        "polar_index": p.polar_index.tolist(),
        "direction": directions,
        "top1": p.top1_labels(),
        "top1_p": p.probabilities[np.arange(len(p)), top1].round(5).tolist(),
        "score": p.target_score(classes).tolist() if classes else None,  # exact: the slider counts from these
        "hit": np.isin(top1, classes).tolist() if classes else None,
    }


def network_block(
    image_set: ImageSet, target: str | None, names: Names, evaluation: NetworkEvaluation | None = None
) -> dict[str, Any]:
    """One network's part of a result: votes, labels, per-view data and the evaluation."""
    p = image_set.predictions
    network = image_set.run.network or p.network
    agg = aggregate_all(p, target or None)
    classes = resolve_target(target, p.labels) if target else []
    block: dict[str, Any] = {
        "network": network,
        "display_name": display_name(network),
        "weights": p.weights_id,
        "views_run": image_set.run.id,
        "n_views": len(p),
        "up": (image_set.run.settings or {}).get("up"),
        "label": agg["aggregations"][DEFAULT_AGGREGATION].label,
        "aggregation": DEFAULT_AGGREGATION,
        "labels": {name: {**asdict(vote), "title": AGGREGATIONS[name].title} for name, vote in agg["aggregations"].items()},
        "votes": list(agg["votes"].items())[:15],
        "top_k": agg["top_k"],
        "target": asdict(agg["target"]) if agg["target"] else None,
        "views": _views_block(image_set, classes),
        "thumbnails": image_set.thumbnail_file is not None and image_set.thumbnail_file.is_file(),
        "evaluation": None,
    }
    if evaluation is not None:
        block["evaluation"] = {
            **evaluation.to_dict(),
            "sweep": evaluation.summary.sweep.to_dict(),
            "negative_scores": evaluation.negative_scores.tolist(),
            "negative_items": _negative_items(evaluation, names),
            "negative_sources": [
                {"name": names(s.name), "n": len(s.predictions), "run": s.run.id, "kind": s.run.kind}
                for s in evaluation.negatives
            ],
        }
    return block


def _negative_items(e: NetworkEvaluation, names: Names) -> list[dict[str, Any]]:
    """Each negative image: the run it is stored in, its index there, and a name."""
    items = []
    for source in e.negatives:
        paths = source.paths or []
        for i in range(len(source.predictions)):
            name = names(paths[i]) if i < len(paths) else f"{names(source.name)} view {i}"
            items.append({"run": source.run.id, "index": i, "name": name})
    return items


def evaluation_result(evaluation: Evaluation, names: Names, model_ids: ModelIds = lambda _: None) -> dict[str, Any]:
    """The result of an evaluation job (or a stored evaluation)."""
    e = evaluation
    return clean(
        {
            "kind": "evaluation",
            "id": e.id,
            "model": names(e.model),
            "model_id": model_ids(e.model),
            "target": e.target,
            "best_network": e.best_network,
            "table": [r.to_dict() for r in e.table],
            "table_markdown": e.markdown(),
            "failed_negatives": [{"name": names(p), "reason": r} for p, r in e.failed_negatives],
            "duration_s": e.duration_s,
            "networks": [network_block(n.views, e.target, names, n) for n in e.networks],
        }
    )


def classification_result(
    sets: Sequence[ImageSet], target: str | None, names: Names, model_ids: ModelIds = lambda _: None
) -> dict[str, Any]:
    """The result of a classification job (views only, no negatives)."""
    first = sets[0].run
    return clean(
        {
            "kind": "classification",
            "id": first.id if len(sets) == 1 else None,
            "model": names(first.model_path or ""),
            "model_id": model_ids(first.model_path or ""),
            "target": target,
            "best_network": None,
            "table": None,
            "failed_negatives": [],
            "duration_s": sum(s.run.duration_s or 0.0 for s in sets),
            "networks": [network_block(s, target, names) for s in sets],
        }
    )


# -- reading results back from the store -----------------------------------------------------------


def load_evaluation(store: ResultStore, evaluation_id: str, n_boot: int | None = None) -> Evaluation:
    """A stored evaluation rebuilt from its predictions (bootstrap as when it ran)."""
    if n_boot is None:
        saved = store.get_run(evaluation_id).result or {}
        boots = [n.get("bootstrap") or {} for n in saved.get("networks", [])]
        n_boot = int(boots[0].get("n_boot", 0)) if boots else 0
    return evaluation_from_store(store, evaluation_id, n_boot=n_boot)


def load_view_sets(store: ResultStore, run_ids: Sequence[str]) -> list[ImageSet]:
    """The stored views runs ``run_ids`` with their thumbnails."""
    sets = []
    for run_id in run_ids:
        record = store.get_run(run_id)
        if record.kind != "views":
            raise NoSuchDownloadError(f"run {run_id} is a {record.kind} run, not a views run")
        sets.append(ImageSet.from_record(store, record))
    return sets


def ref_of_run(store: ResultStore, run_id: str) -> dict[str, Any]:
    """The result reference of a stored run: an evaluation, or one network's views."""
    record = store.get_run(run_id)
    if record.kind == "evaluation":
        return {"kind": "evaluation", "id": record.id}
    if record.kind == "views":
        return {"kind": "classification", "ids": [record.id], "target": None}
    if record.kind == "study":
        raise NoSuchDownloadError(f"run {run_id} is a study; open its report (/api/studies/{run_id}/report)")
    raise NoSuchDownloadError(f"run {run_id} holds negative images; open an evaluation or a views run")


@dataclass
class Results:
    """Builds results, downloads and thumbnails from result references, with small caches.

    Parameters
    ----------
    store_path : path
        The result store (opened per call: SQLite connections stay in their thread).
    names : callable
        Server path -> name for people (:meth:`viewvote.app.catalogue.Catalogue.name_for_path`).
    """

    store_path: Path
    names: Names
    model_ids: ModelIds = lambda _: None
    _json: OrderedDict[str, dict[str, Any]] = field(default_factory=OrderedDict)
    _thumbs: OrderedDict[str, np.ndarray] = field(default_factory=OrderedDict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def _store(self) -> ResultStore:
        return ResultStore(self.store_path)

    def result(self, ref: dict[str, Any]) -> dict[str, Any]:
        """The result JSON of a reference (cached: results never change)."""
        key = repr(sorted(ref.items()))
        with self._lock:
            if key in self._json:
                return self._json[key]
        with self._store() as store:
            if ref["kind"] == "evaluation":
                value = evaluation_result(load_evaluation(store, ref["id"], ref.get("n_boot")), self.names, self.model_ids)
            else:
                value = classification_result(load_view_sets(store, ref["ids"]), ref.get("target"), self.names, self.model_ids)
                if ref.get("references"):
                    value["references"] = clean(ref["references"])
        with self._lock:
            self._json[key] = value
            while len(self._json) > 16:
                self._json.popitem(last=False)
        return value

    def download(self, ref: dict[str, Any], what: str) -> tuple[bytes, str]:
        """``(bytes, media type)`` of ``result.json``, ``table.csv``, ``views.csv`` or ``report.html``."""
        import json

        if what == "result.json":
            return json.dumps(self.result(ref), indent=2).encode("utf-8"), "application/json"
        if what == "views.csv":
            return views_csv(self.result(ref)).encode("utf-8"), "text/csv; charset=utf-8"
        if what == "table.csv":
            if ref["kind"] != "evaluation":
                raise NoSuchDownloadError("a classification without negatives has no evaluation table; download views.csv")
            with self._store() as store:
                table = load_evaluation(store, ref["id"], ref.get("n_boot")).table
            return to_csv(table).encode("utf-8"), "text/csv; charset=utf-8"
        if what == "report.html":
            return self.report_html(ref).encode("utf-8"), "text/html; charset=utf-8"
        raise NoSuchDownloadError(f"unknown download {what[:40]!r}; use result.json, table.csv, views.csv or report.html")

    def report_html(self, ref: dict[str, Any]) -> str:
        """The self-contained HTML report (:mod:`viewvote.report.html`)."""
        with self._store() as store:
            if ref["kind"] == "evaluation":
                evaluation = load_evaluation(store, ref["id"], ref.get("n_boot"))
                evaluation = replace(evaluation, model=self.names(evaluation.model))
                return render_html(report_sections(evaluation), title=f"viewvote evaluation {evaluation.id}")
            sets = load_view_sets(store, ref["ids"])
        return render_html(classification_sections(sets, ref.get("target"), self.names), title="viewvote classification")

    def image_png(self, run_id: str, index: int) -> bytes:
        """A small PNG of image ``index`` of a run: a rendered view's thumbnail or a negative photo."""
        with self._store() as store:
            record = store.get_run(run_id)
            if record.kind == "views":
                image = self._thumbnails(store, record)[self._index(index, record.n_images)]
            elif record.kind == "negatives":
                paths = (record.settings or {}).get("paths", [])
                image = _fit(read_rgb(paths[self._index(index, len(paths))]), THUMBNAIL)
            else:
                raise NoSuchDownloadError(
                    f"run {run_id} is {'an' if record.kind == 'evaluation' else 'a'} {record.kind}; it has no images of its own"
                )
        return encode_png(image)

    @staticmethod
    def _index(index: int, n: int | None) -> int:
        if not 0 <= index < (n or 0):
            raise NoSuchDownloadError(f"image index {index} is out of range (the run has {n or 0} images)")
        return index

    def _thumbnails(self, store: ResultStore, record: RunRecord) -> np.ndarray:
        with self._lock:
            if record.id in self._thumbs:
                return self._thumbs[record.id]
        thumbs = store.get_thumbnails(record.cache_key) if record.cache_key else None
        if thumbs is None:
            raise NoSuchDownloadError(f"run {record.id} kept no thumbnails of its views")
        with self._lock:
            self._thumbs[record.id] = thumbs
            while len(self._thumbs) > 6:
                self._thumbs.popitem(last=False)
        return thumbs


def _fit(image: np.ndarray, side: int) -> np.ndarray:
    from PIL import Image

    im = Image.fromarray(image)
    im.thumbnail((side, side), Image.Resampling.LANCZOS)
    return np.asarray(im.convert("RGB"))


def views_csv(result: dict[str, Any]) -> str:
    """One row per network and view: angles, top-1 label and probability, target score."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["network", "view", "azimuth", "polar", "top1", "top1_p", "target_score", "top1_is_target"])
    for block in result["networks"]:
        v = block["views"]
        for i in range(block["n_views"]):
            writer.writerow(
                [
                    block["network"],
                    i,
                    v["azimuth"][i],
                    v["polar"][i],
                    v["top1"][i],
                    v["top1_p"][i],
                    "" if v["score"] is None else v["score"][i],
                    "" if v["hit"] is None else int(v["hit"][i]),
                ]
            )
    return out.getvalue()
