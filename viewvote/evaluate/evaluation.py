"""Evaluate networks on one object as the paper does (section 5): views against negatives.

For each network the object's rendered views are the positives and the negative images (photos
and/or the views of other models) the negatives. An image's score is the probability mass of the
target classes; it counts as the object when ``score >= threshold``. Every threshold is swept
(exactly, at each distinct score, and on the paper's 0.04 grid for plots), the best threshold
maximises accuracy (ties: the lowest such threshold), and a bootstrap that resamples views in
azimuth blocks gives 95 % intervals.

All predictions go through a :class:`~viewvote.store.ResultStore`: a view set or negative set
already classified by a network (same model bytes, view and render settings, weights) is read
back, never rendered or classified again, so re-evaluating with another target, threshold grid
or set of negatives costs only the arithmetic.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..aggregate import majority_vote, vote_counts
from ..classify import Predictions, classify_images
from ..errors import SettingsError, ViewvoteError
from .._files import write_atomic, write_json_atomic, write_npz_atomic
from ..model.model3d import UP_AXES, Model3D, load_model, model_sha256
from ..networks import Network, get_network, get_network_spec, resolve_target
from ..networks.registry import explicit_weights_id
from ..render import RenderBatch, Renderer, RenderSettings
from ..store import ResultStore, RunRecord, cache_key
from ..views import ViewSphere
from .bootstrap import bootstrap_interval
from .metrics import ScoreSummary, ThresholdSweep, summarize, sweep_grid
from .negatives import NegativeImages, list_negative_files, load_negative_images, read_rgb
from .table import Row, comparison_table, row_from_best, to_csv, to_json, to_markdown

THUMBNAIL = 112
ProgressCallback = Callable[[str, int, int], None]


@dataclass(frozen=True)
class NegativeModel:
    """Another 3D model whose views serve as negatives (rendered with the same settings)."""

    path: str
    up: str = "z"

    @classmethod
    def parse(cls, text: str) -> NegativeModel:
        """``'duck.obj'`` or ``'duck.obj@y'`` (a path with its up axis)."""
        match = re.fullmatch(r"(.+)@(-?[xyz])", text)
        if match:
            return cls(match.group(1), match.group(2))
        return cls(text)

    def __post_init__(self) -> None:
        if self.up not in UP_AXES:
            raise SettingsError(f"negative model {self.path}: unknown up axis {self.up!r}")


class ModelSource:
    """A 3D model identified by its files' hash, loaded only when its views must be rendered."""

    def __init__(self, model: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | Model3D, up: str = "z") -> None:
        if isinstance(model, Model3D):
            self._model: Model3D | None = model
            self.paths, self.up, self.sha256 = model.source, model.up, model.sha256
        else:
            self._model = None
            self.paths = (os.fspath(model),) if isinstance(model, (str, os.PathLike)) else tuple(map(os.fspath, model))
            self.up, self.sha256 = up, model_sha256(self.paths)

    @property
    def name(self) -> str:
        return ", ".join(self.paths)

    def load(self) -> Model3D:
        if self._model is None:
            self._model = load_model(self.paths, up=self.up)
        return self._model


@dataclass
class ImageSet:
    """Classified images of one source: the object's views, a negative model's views or photos.

    Attributes
    ----------
    name : str
        The model file or the negative folder.
    predictions : Predictions
    run : RunRecord
        Where the store keeps them.
    computed : bool
        True when this evaluation rendered/classified them, False when read from the store.
    thumbnail_file : Path or None
        Where small copies of rendered views are kept (see :attr:`thumbnails`).
    paths : list of str
        Image files of a photo set.
    failed : list of (path, reason)
        Files of a photo set that do not decode.
    """

    name: str
    predictions: Predictions
    run: RunRecord
    computed: bool
    thumbnail_file: Path | None = None
    paths: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)

    @cached_property
    def thumbnails(self) -> NDArray[np.uint8] | None:
        """(N, t, t, 3) uint8 small copies of the rendered views, read on first use."""
        if self.thumbnail_file is None or not self.thumbnail_file.is_file():
            return None
        with np.load(self.thumbnail_file) as z:
            return z["thumbnails"]


@dataclass
class NetworkEvaluation:
    """One network's result on one object (a row of the paper's Tables 3-9, and its curves)."""

    network: str
    display_name: str
    target: str
    target_classes: list[str]
    views: ImageSet
    negatives: list[ImageSet]
    view_scores: NDArray[np.float64]
    negative_scores: NDArray[np.float64]
    summary: ScoreSummary
    grid: ThresholdSweep
    interval: dict[str, Any] | None
    labeling: str
    row: Row

    @property
    def best(self):  # noqa: ANN201 (BestThreshold)
        return self.summary.best

    def to_dict(self) -> dict[str, Any]:
        p = self.views.predictions
        correct = self.view_scores >= self.best.threshold
        by_polar = {f"{polar:g}": float(correct[p.polar == polar].mean()) for polar in np.unique(p.polar)}
        return {
            "network": self.network, "display_name": self.display_name, "weights": p.weights_id,
            "target": self.target, "target_classes": self.target_classes,
            "row": self.row.to_dict(), "most_common_labeling": self.labeling,
            "votes_top5": dict(list(vote_counts(p.probabilities, p.labels).items())[:5]),
            "n_views": len(self.view_scores), "n_negatives": len(self.negative_scores),
            "negative_sources": [{"name": s.name, "n": len(s.predictions), "run": s.run.id} for s in self.negatives],
            "summary": self.summary.to_dict(include_sweep=False),
            "grid_sweep": self.grid.to_dict(),
            "bootstrap": self.interval,
            "view_success_by_polar_at_best": by_polar,
            "runs": {"views": self.views.run.id, "negatives": [s.run.id for s in self.negatives]},
        }


@dataclass
class Evaluation:
    """Every network's evaluation of one object, ranked by overall success."""

    model: str
    target: str
    networks: list[NetworkEvaluation]
    table: list[Row]
    failed_negatives: list[tuple[str, str]] = field(default_factory=list)
    duration_s: float = 0.0
    id: str | None = None

    @property
    def best_network(self) -> str:
        """The most successful network (first row of the ranked table)."""
        return self.table[0].network

    def get(self, network: str) -> NetworkEvaluation:
        for e in self.networks:
            if e.network == network:
                return e
        raise KeyError(network)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "model": self.model, "target": self.target, "best_network": self.best_network,
                "table": [r.to_dict() for r in self.table], "networks": [e.to_dict() for e in self.networks],
                "failed_negatives": [{"path": p, "reason": r} for p, r in self.failed_negatives],
                "duration_s": self.duration_s}

    def markdown(self) -> str:
        return to_markdown(self.table)

    def save(self, out_dir: str | os.PathLike[str], figures: bool = True) -> list[Path]:
        """Write the table (Markdown, CSV, JSON), ``evaluation.json`` and the figures.

        Returns the written paths.
        """
        out = Path(out_dir)
        written = []
        for name, text in (("table.md", self.markdown()), ("table.csv", to_csv(self.table)), ("table.json", to_json(self.table))):
            write_atomic(out / name, lambda f, t=text: f.write(t.encode("utf-8")))
            written.append(out / name)
        if figures:
            from ..report.sections import write_figures

            for e in self.networks:
                written += write_figures(e, out / "figures" / e.network)
        write_json_atomic(out / "evaluation.json", self.to_dict())
        written.append(out / "evaluation.json")
        return written


# -- cached predictions ------------------------------------------------------------------------


class PredictionCache:
    """Classify image sets through a result store; networks and GL are created only on a miss.

    Parameters
    ----------
    store : ResultStore
    renderer : Renderer, optional
        Reused for every rendered set (created on the first miss otherwise).
    progress : callable, optional
        ``progress(stage, done, total)``.
    """

    def __init__(self, store: ResultStore, renderer: Renderer | None = None, progress: ProgressCallback | None = None,
                 weights: dict[str, str] | None = None, runtime: str = "torch") -> None:
        self.runtime = runtime
        self.store = store
        self._renderer = renderer
        self._own_renderer = False
        self._networks: dict[str, Network] = {}
        self.progress = progress
        self.weights = weights or {}
        self._decoded: dict[str, NegativeImages] = {}

    def close(self) -> None:
        if self._own_renderer and self._renderer is not None:
            self._renderer.release()
        self._renderer = None

    def network(self, name: str) -> Network:
        if name not in self._networks:
            self._networks[name] = get_network(name, weights=self.weights.get(name), runtime=self.runtime)
        return self._networks[name]

    def renderer(self) -> Renderer:
        if self._renderer is None:
            self._renderer, self._own_renderer = Renderer(), True
        return self._renderer

    def _weights_id(self, name: str) -> str:
        weights = self.weights.get(name)
        weights_id = explicit_weights_id(weights) if weights else get_network_spec(name).weights_id
        return weights_id + "@bf16" if "bf16" in self.runtime else weights_id

    def thumbnails_path(self, key: str) -> Path:
        return self.store.predictions_dir / f"thumbnails-{key[:32]}.npz"

    def views(self, model: ModelSource, sphere: ViewSphere, render: RenderSettings, network: str) -> ImageSet:
        """The predictions of every view of ``model`` (rendered and classified on a miss)."""
        from ..pipeline import classify_model

        spec = get_network_spec(network)
        settings = render if render.size is not None else render.with_size(spec.input_size)
        config = {"views": sphere.to_dict(), "render": settings.to_dict(), "up": model.up}
        key = cache_key("views", model.sha256, config, network, self._weights_id(network))
        hit = self.store.get_predictions(key)
        if hit is not None:
            record, predictions = hit
            return ImageSet(model.name, predictions, record, False, self.thumbnails_path(key))
        thumbs: list[NDArray[np.uint8]] = []
        start = time.perf_counter()
        result = classify_model(model.load(), self.network(network), sphere, settings, renderer=self.renderer(),
                                progress=self._stage(f"{network}: {Path(model.paths[0]).name}"),
                                on_render=lambda batch: thumbs.append(_thumbnails(batch)))
        if thumbs:
            write_npz_atomic(self.thumbnails_path(key), thumbnails=np.concatenate(thumbs))
        record = self.store.put_predictions(
            key, result.predictions, kind="views", model_path=model.name, model_sha256=model.sha256, settings=config,
            network=network, weights_id=self._weights_id(network), duration_s=time.perf_counter() - start,
            result={"majority": result.majority.label, "soft": result.soft.label})
        return ImageSet(model.name, result.predictions, record, True, self.thumbnails_path(key))

    def photos(self, source: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], network: str) -> ImageSet:
        """The predictions of a set of negative images (decoded and classified on a miss).

        The set is identified by the bytes of its files; files that do not decode are kept in
        the run's settings (``failed``) and reported again on a hit.
        """
        from ..store import files_sha256

        files = list_negative_files(source)
        name = os.fspath(source) if isinstance(source, (str, os.PathLike)) else "images"
        spec = get_network_spec(network)
        config = {"files": [f.name for f in files], "preprocessing": spec.preprocessing.to_dict()}
        key = cache_key("negatives", files_sha256(files), config, network, self._weights_id(network))
        hit = self.store.get_predictions(key)
        if hit is not None:
            record, predictions = hit
            stored = record.settings or {}
            return ImageSet(name, predictions, record, False, paths=list(stored.get("paths", [])),
                            failed=[tuple(f) for f in stored.get("failed", [])])
        negatives = self._decoded.get(name) or load_negative_images(source)
        self._decoded[name] = negatives
        start = time.perf_counter()
        stage = self._stage(f"{network}: negatives")
        predictions = classify_images(self.network(network), negatives.images)
        if stage:
            stage("", len(negatives), len(negatives))
        record = self.store.put_predictions(
            key, predictions, kind="negatives", model_path=name, model_sha256=files_sha256(files),
            settings={**config, "paths": list(negatives.paths), "failed": [list(f) for f in negatives.failed]},
            network=network, weights_id=self._weights_id(network), duration_s=time.perf_counter() - start)
        return ImageSet(name, predictions, record, True, paths=list(negatives.paths), failed=list(negatives.failed))

    def _stage(self, label: str) -> ProgressCallback | None:
        if self.progress is None:
            return None
        progress = self.progress
        return lambda _stage, done, total: progress(label, done, total)


def _thumbnails(batch: RenderBatch) -> NDArray[np.uint8]:
    from PIL import Image

    return np.stack([np.asarray(Image.fromarray(im).resize((THUMBNAIL, THUMBNAIL), Image.LANCZOS)) for im in batch.images])


# -- the evaluation ----------------------------------------------------------------------------


def evaluate_network(views: ImageSet, negatives: Sequence[ImageSet], network: str, target: str | Sequence[str], *,
                     grid_step: float = 0.04, n_boot: int = 1000, seed: int = 0) -> NetworkEvaluation:
    """Score one network's views against its negatives (pure arithmetic on stored predictions).

    Raises
    ------
    UnknownNameError
        The target is not in the network's label set (with suggestions).
    ViewvoteError
        There are no negatives.
    """
    p = views.predictions
    classes = resolve_target(target, p.labels)
    if not negatives or sum(len(s.predictions) for s in negatives) == 0:
        raise ViewvoteError("an evaluation needs negatives: give --negatives DIR and/or --negative-model MODEL")
    pos = p.target_score(classes)
    neg = np.concatenate([s.predictions.target_score(classes) for s in negatives])
    summary = summarize(pos, neg)
    interval = bootstrap_interval(pos, neg, p.azimuth_index, n_boot=n_boot, seed=seed) if n_boot > 0 else None
    labeling = majority_vote(p.probabilities, p.labels).label
    display = get_network_spec(network).display_name
    return NetworkEvaluation(
        network=network, display_name=display, target=target if isinstance(target, str) else ", ".join(target),
        target_classes=[p.labels[i] for i in classes], views=views, negatives=list(negatives), view_scores=pos,
        negative_scores=neg, summary=summary, grid=sweep_grid(pos, neg, grid_step), interval=interval,
        labeling=labeling, row=row_from_best(network, summary.best, labeling, interval))


def evaluate_model(
    model: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | Model3D,
    target: str | Sequence[str],
    *,
    negatives: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
    negative_models: Sequence[NegativeModel | str] = (),
    networks: Sequence[str] = ("efficientnet_lite0",),
    views: ViewSphere | None = None,
    render: RenderSettings | None = None,
    up: str = "z",
    store: ResultStore | str | os.PathLike[str] = "viewvote.db",
    grid_step: float = 0.04,
    n_boot: int = 1000,
    seed: int = 0,
    weights: dict[str, str] | None = None,
    runtime: str = "torch",
    renderer: Renderer | None = None,
    progress: ProgressCallback | None = None,
) -> Evaluation:
    """Evaluate each network on ``model``: views against negatives, every threshold.

    Parameters
    ----------
    model : path, paths (parts) or Model3D
    target : str or list of str
        The object's class name(s) in each network's label set ('coffee mug, cup').
    negatives : folder or list of image files, optional
        Negative photos (jpg/png/webp/bmp); files that do not decode are reported in
        ``Evaluation.failed_negatives``.
    negative_models : NegativeModel or 'path[@up]' strings
        Other models whose views, rendered with the same settings, are negatives.
    networks : names
    views, render, up
        As for :func:`viewvote.classify_model`.
    store : ResultStore or path
        Where predictions are cached (default ``./viewvote.db``).
    grid_step : float
        The plotting grid (the paper's 0.04).
    n_boot : int
        Bootstrap replicates (0 = none).
    weights : dict, optional
        Network name -> weights file.
    runtime : str
        Inference runtime on a cache miss (see :mod:`viewvote.networks.runtimes`); fp32 runtimes
        agree within 1e-4 and share cached predictions, bf16 ones are kept apart.

    Returns
    -------
    Evaluation
        Recorded in the store as an ``evaluation`` run (``Evaluation.id``).
    """
    start = time.perf_counter()
    if not networks:
        raise SettingsError("no network to evaluate")
    for name in networks:  # fail fast on names and targets before any rendering
        resolve_target(target, get_network_spec(name).labels)
    sphere = views or ViewSphere()
    settings = render or RenderSettings()
    negative_models = [m if isinstance(m, NegativeModel) else NegativeModel.parse(m) for m in negative_models]
    if negatives is None and not negative_models:
        raise ViewvoteError("an evaluation needs negatives: give --negatives DIR and/or --negative-model MODEL")
    if negatives is not None:
        list_negative_files(negatives)  # a missing or empty folder fails before any work
    source = ModelSource(model, up)
    others = [ModelSource(m.path, m.up) for m in negative_models]

    own_store = not isinstance(store, ResultStore)
    db = ResultStore(store) if own_store else store
    cache = PredictionCache(db, renderer, progress, weights, runtime)
    try:
        results = []
        for name in networks:
            object_views = cache.views(source, sphere, settings, name)
            negative_sets = [cache.views(other, sphere, settings, name) for other in others]
            if negatives is not None:
                negative_sets.append(cache.photos(negatives, name))
            results.append(evaluate_network(object_views, negative_sets, name, target, grid_step=grid_step,
                                            n_boot=n_boot, seed=seed))
        failed = [f for s in results[0].negatives for f in s.failed]
        evaluation = Evaluation(source.name, results[0].target, results, comparison_table(r.row for r in results),
                                failed, time.perf_counter() - start)
        inputs = [s.run.id for r in results for s in [r.views, *r.negatives]]
        record = db.add_evaluation(evaluation.to_dict(), inputs, evaluation.duration_s)
        evaluation.id = record.id
        return evaluation
    finally:
        cache.close()
        if own_store:
            db.close()


def evaluation_from_store(store: ResultStore, evaluation_id: str, *, grid_step: float = 0.04, n_boot: int = 1000,
                          seed: int = 0) -> Evaluation:
    """Rebuild a stored evaluation from its stored predictions (no rendering, no inference)."""
    record = store.get_run(evaluation_id)
    if record.kind != "evaluation":
        raise ViewvoteError(f"run {evaluation_id} is a {record.kind} run, not an evaluation")
    saved = record.result or {}
    cache = PredictionCache(store)
    results = []
    for entry in saved.get("networks", []):
        view_record = store.get_run(entry["runs"]["views"])
        view_set = ImageSet(view_record.model_path or "", store.load_predictions(view_record), view_record, False,
                            cache.thumbnails_path(view_record.cache_key or ""))
        negative_sets = []
        for run_id in entry["runs"]["negatives"]:
            r = store.get_run(run_id)
            thumbs = cache.thumbnails_path(r.cache_key or "") if r.kind == "views" else None
            negative_sets.append(ImageSet(r.model_path or "", store.load_predictions(r), r, False, thumbs,
                                          list((r.settings or {}).get("paths", []))))
        results.append(evaluate_network(view_set, negative_sets, entry["network"], entry["target"], grid_step=grid_step,
                                        n_boot=n_boot, seed=seed))
    if not results:
        raise ViewvoteError(f"evaluation {evaluation_id} lists no networks")
    failed = [(f["path"], f["reason"]) for f in saved.get("failed_negatives", [])]
    return Evaluation(saved.get("model", ""), saved.get("target", ""), results, comparison_table(r.row for r in results),
                      failed, float(saved.get("duration_s", 0.0)), evaluation_id)


def negative_images_of(image_set: ImageSet) -> list[NDArray[np.uint8]] | None:
    """The pictures of a negative set: thumbnails of rendered views, or the decoded photo files."""
    if image_set.thumbnails is not None:
        return list(image_set.thumbnails)
    if image_set.paths and all(Path(p).is_file() for p in image_set.paths):
        return [read_rgb(p) for p in image_set.paths]
    return None
