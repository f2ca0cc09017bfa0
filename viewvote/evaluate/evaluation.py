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
or set of negatives costs only the arithmetic. Views take the one classification path,
:class:`viewvote.pipeline.ViewClassifier`, as :func:`viewvote.classify_model` with a store does,
so either finds the views the other classified.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._files import write_bytes_atomic, write_json_atomic
from ..aggregate.votes import VOTES, vote_counts
from ..errors import SettingsError, ViewvoteError
from ..model.photos import list_negative_files, read_rgb
from ..networks import display_name, resolve_target
from ..networks.choice import NetworkChoice, NetworkInput
from ..pipeline import ImageSet, ModelInput, ModelSource, StoreInput, ViewClassifier, job_stage
from ..pipeline.api import match_views
from ..pipeline.describe import describe, describe_photos
from ..pipeline.references import LibraryInput, resolve_library
from ..references.descriptors import pool_views
from ..references.library import ReferenceLibrary
from ..render import Renderer, RenderSettings
from ..settings import (
    DEFAULT_AGGREGATION,
    DEFAULT_BOOTSTRAP,
    DEFAULT_GRID_STEP,
    DEFAULT_NETWORK,
    DEFAULT_RUNTIME,
    DEFAULT_STORE,
    DEFAULT_UP,
    UP_AXES,
    AggregationName,
    ProgressCallback,
)
from ..store import ResultStore
from ..views import ViewSphere
from .bootstrap import BootstrapInterval, bootstrap_interval
from .metrics import ScoreSummary, summarize
from .sweep import BestThreshold, ThresholdSweep, sweep_grid
from .table import Row, comparison_table, row_from_best, to_csv, to_json, to_markdown


@dataclass(frozen=True)
class NegativeModel:
    """Another 3D model whose views serve as negatives (rendered with the same settings)."""

    path: str
    up: str = DEFAULT_UP

    @classmethod
    def parse(cls, text: str) -> NegativeModel:
        """``'duck.obj'`` or ``'duck.obj@y'`` (a path with its up axis)."""
        path, _, up = text.rpartition("@")
        if path and up in UP_AXES:
            return cls(path, up)
        return cls(text)

    def __post_init__(self) -> None:
        if self.up not in UP_AXES:
            raise SettingsError(f"negative model {self.path}: unknown up axis {self.up!r}")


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
    interval: BootstrapInterval | None
    labeling: str
    row: Row
    labels: dict[str, str] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """The answer of the default aggregation (:data:`~viewvote.settings.DEFAULT_AGGREGATION`)."""
        return self.labels.get(DEFAULT_AGGREGATION, self.labeling)

    @property
    def best(self) -> BestThreshold:
        """The threshold of highest accuracy (see :class:`~viewvote.evaluate.metrics.ScoreSummary`)."""
        return self.summary.best

    def to_dict(self) -> dict[str, Any]:
        p = self.views.predictions
        correct = self.view_scores >= self.best.threshold
        by_polar = {f"{polar:g}": float(correct[p.polar == polar].mean()) for polar in np.unique(p.polar)}
        return {
            "network": self.network,
            "display_name": self.display_name,
            "weights": p.weights_id,
            "target": self.target,
            "target_classes": self.target_classes,
            "row": self.row.to_dict(),
            "most_common_labeling": self.labeling,
            "label": self.label,
            "labels": self.labels,
            "votes_top5": dict(list(vote_counts(p.probabilities, p.labels).items())[:5]),
            "n_views": len(self.view_scores),
            "n_negatives": len(self.negative_scores),
            "negative_sources": [{"name": s.name, "n": len(s.predictions), "run": s.run.id} for s in self.negatives],
            "summary": self.summary.to_dict(include_sweep=False),
            "grid_sweep": self.grid.to_dict(),
            "bootstrap": None if self.interval is None else self.interval.to_dict(),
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
    references: dict[str, dict[str, Any]] | None = None
    """Per network, the reference library's match of the object and how many negatives it marks unknown."""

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
        return {
            "id": self.id,
            "model": self.model,
            "target": self.target,
            "best_network": self.best_network,
            "table": [r.to_dict() for r in self.table],
            "networks": [e.to_dict() for e in self.networks],
            "failed_negatives": [{"path": p, "reason": r} for p, r in self.failed_negatives],
            "duration_s": self.duration_s,
            **({"references": self.references} if self.references is not None else {}),
        }

    def markdown(self) -> str:
        return to_markdown(self.table)

    def save(self, out_dir: str | os.PathLike[str]) -> list[Path]:
        """Write the table (Markdown, CSV, JSON) and ``evaluation.json``; returns the written paths.

        The figures are written by :func:`viewvote.report.write_evaluation`.
        """
        out = Path(out_dir)
        written = []
        for name, text in (("table.md", self.markdown()), ("table.csv", to_csv(self.table)), ("table.json", to_json(self.table))):
            write_bytes_atomic(out / name, text.encode("utf-8"))
            written.append(out / name)
        write_json_atomic(out / "evaluation.json", self.to_dict())
        written.append(out / "evaluation.json")
        return written


# -- the evaluation ----------------------------------------------------------------------------


def evaluate_network(
    views: ImageSet,
    negatives: Sequence[ImageSet],
    network: str,
    target: str | Sequence[str],
    *,
    grid_step: float = DEFAULT_GRID_STEP,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> NetworkEvaluation:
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
        raise ViewvoteError("an evaluation needs negatives: a folder of negative images and/or negative models")
    pos = p.target_score(classes)
    neg = np.concatenate([s.predictions.target_score(classes) for s in negatives])
    summary = summarize(pos, neg)
    interval = bootstrap_interval(pos, neg, p.azimuth_index, n_boot=n_boot, seed=seed, best=summary.best) if n_boot > 0 else None
    labels = {name: vote(p).label for name, vote in VOTES.items()}
    labeling = labels[AggregationName.MAJORITY]  # the paper's most common labeling
    return NetworkEvaluation(
        network=network,
        display_name=display_name(network),
        target=target if isinstance(target, str) else ", ".join(target),
        target_classes=[p.labels[i] for i in classes],
        views=views,
        negatives=list(negatives),
        view_scores=pos,
        negative_scores=neg,
        summary=summary,
        grid=sweep_grid(pos, neg, grid_step),
        interval=interval,
        labeling=labeling,
        row=row_from_best(network, summary.best, labeling, interval),
        labels=labels,
    )


def evaluate_model(
    model: ModelInput,
    target: str | Sequence[str],
    *,
    negatives: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
    negative_models: Sequence[NegativeModel | str] = (),
    networks: Sequence[NetworkInput] = (DEFAULT_NETWORK,),
    views: ViewSphere | None = None,
    render: RenderSettings | None = None,
    up: str = DEFAULT_UP,
    store: StoreInput = DEFAULT_STORE,
    grid_step: float = DEFAULT_GRID_STEP,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    weights: dict[str, str] | None = None,
    runtime: str = DEFAULT_RUNTIME,
    renderer: Renderer | None = None,
    progress: ProgressCallback | None = None,
    references: LibraryInput | None = None,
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
    networks : sequence of str, Network or NetworkChoice
        Names (or model cards), built networks, or choices that carry their weights and runtime.
    views, render, up
        As for :func:`viewvote.classify_model`.
    store : ResultStore or path
        Where predictions are cached (default ``./viewvote.db``); the views go through the same
        path as :func:`viewvote.classify_model` with a store, so either reuses the other's.
    grid_step : float
        The plotting grid (the paper's 0.04).
    n_boot : int
        Bootstrap replicates (0 = none).
    weights : dict, optional
        Network name -> weights file, for networks given by name.
    runtime : str
        Inference runtime of networks given by name, on a cache miss (see :mod:`viewvote.networks.runtimes`); fp32 runtimes
        agree within 1e-4 and share cached predictions, bf16 ones are kept apart.
    references : path, 'bundled' or ReferenceLibrary, optional
        A reference library: per network, the object's match (:func:`viewvote.classify_model`'s
        ``references`` block) and the negatives it marks unknown (each negative model and each
        photo a query of its own), the library's open-set check on this evaluation's negatives.

    Returns
    -------
    Evaluation
        Recorded in the store as an ``evaluation`` run (``Evaluation.id``).
    """
    start = time.perf_counter()
    choices = [NetworkChoice.named(n, weights, runtime) for n in networks]
    others = _check_inputs(target, choices, negatives, negative_models)
    source = ModelSource(model, up)
    sphere, settings = views or ViewSphere(), render or RenderSettings()
    with ViewClassifier(store, renderer=renderer, runtime=runtime, progress=progress) as classifier:

        def views_of(model_source: ModelSource, choice: NetworkChoice) -> ImageSet:
            stage = job_stage(choice, model_source)
            return classifier.classify(model_source, choice, sphere, settings, stage=stage).image_set()

        library = resolve_library(references, classifier, progress) if references is not None else None
        results = []
        matched: dict[str, dict[str, Any]] = {}
        for choice in choices:
            name = choice.name
            if library is not None:
                classified, match = match_views(classifier, library, source, choice, sphere, settings)
                object_views = classified.image_set()
                matched[name] = {
                    **match.to_dict(),
                    **library.summary(),
                    **_negatives_unknown(classifier, library, others, negatives, sphere, settings),
                }
            else:
                object_views = views_of(source, choice)
            negative_sets = [views_of(other, choice) for other in others]
            if negatives is not None:
                negative_sets.append(classifier.classify_photos(negatives, choice))
            results.append(
                evaluate_network(object_views, negative_sets, name, target, grid_step=grid_step, n_boot=n_boot, seed=seed)
            )
        return _recorded(classifier.result_store, source.name, results, time.perf_counter() - start, matched if library else None)


def _negatives_unknown(
    classifier: ViewClassifier,
    library: ReferenceLibrary,
    others: Sequence[ModelSource],
    negatives: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None,
    sphere: ViewSphere,
    render: RenderSettings,
) -> dict[str, Any]:
    """How many of the negatives (each model, each photo a query) the library marks unknown."""
    layer = library.settings.layer
    marked = total = 0
    for other in others:
        features = describe(classifier, other, library.network, sphere, render, layer=layer)
        marked += library.match(library.query_descriptor(features), exclude_sha256=[other.sha256]).unknown
        total += 1
    if negatives is not None:
        photos = list_negative_files(negatives)
        rows = describe_photos(classifier, photos, library.network, layer=layer)
        for row in rows.features:
            marked += library.match(pool_views(row[None, :])).unknown
            total += 1
    return {"negatives_unknown": marked, "n_negatives": total}


def _check_inputs(
    target: str | Sequence[str],
    networks: Sequence[NetworkChoice],
    negatives: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None,
    negative_models: Sequence[NegativeModel | str],
) -> list[ModelSource]:
    """Fail on names, targets and negatives before any work; returns the negative models' sources."""
    if not networks:
        raise SettingsError("no network to evaluate")
    for choice in networks:
        resolve_target(target, choice.labels)
    parsed = [m if isinstance(m, NegativeModel) else NegativeModel.parse(m) for m in negative_models]
    if negatives is None and not parsed:
        raise ViewvoteError("an evaluation needs negatives: a folder of negative images and/or negative models")
    if negatives is not None:
        list_negative_files(negatives)  # a missing or empty folder fails here
    sources = [ModelSource(m.path, m.up) for m in parsed]
    for other in sources:
        _ = other.sha256  # a missing model file fails here, before any work (the hash is kept for its key)
    return sources


def _recorded(
    store: ResultStore,
    model: str,
    results: list[NetworkEvaluation],
    duration_s: float,
    references: dict[str, dict[str, Any]] | None = None,
) -> Evaluation:
    """The evaluation of ``results``, recorded in ``store`` as an ``evaluation`` run with its inputs."""
    failed = [f for s in results[0].negatives for f in s.failed]
    table = comparison_table(r.row for r in results)
    evaluation = Evaluation(model, results[0].target, results, table, failed, duration_s, references=references)
    inputs = [s.run.id for r in results for s in [r.views, *r.negatives]]
    evaluation.id = store.add_evaluation(evaluation.to_dict(), inputs, duration_s).id
    return evaluation


def evaluation_from_store(
    store: ResultStore,
    evaluation_id: str,
    *,
    grid_step: float = DEFAULT_GRID_STEP,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> Evaluation:
    """Rebuild a stored evaluation from its stored predictions (no rendering, no inference)."""
    record = store.get_run(evaluation_id)
    if record.kind != "evaluation":
        raise ViewvoteError(f"run {evaluation_id} is a {record.kind} run, not an evaluation")
    saved = record.result or {}
    results = []
    for entry in saved.get("networks", []):
        view_set = ImageSet.from_record(store, store.get_run(entry["runs"]["views"]))
        negative_sets = [ImageSet.from_record(store, store.get_run(run_id)) for run_id in entry["runs"]["negatives"]]
        results.append(
            evaluate_network(
                view_set, negative_sets, entry["network"], entry["target"], grid_step=grid_step, n_boot=n_boot, seed=seed
            )
        )
    if not results:
        raise ViewvoteError(f"evaluation {evaluation_id} lists no networks")
    failed = [(f["path"], f["reason"]) for f in saved.get("failed_negatives", [])]
    return Evaluation(
        saved.get("model", ""),
        saved.get("target", ""),
        results,
        comparison_table(r.row for r in results),
        failed,
        float(saved.get("duration_s", 0.0)),
        evaluation_id,
    )


def negative_images_of(image_set: ImageSet) -> list[NDArray[np.uint8]] | None:
    """The pictures of a negative set: thumbnails of rendered views, or the decoded photo files."""
    if image_set.thumbnails is not None:
        return list(image_set.thumbnails)
    if image_set.paths and all(Path(p).is_file() for p in image_set.paths):
        return [read_rgb(p) for p in image_set.paths]
    return None
