"""The end-to-end method: load -> views -> render -> classify -> aggregate.

:func:`classify_model` is what ``viewvote classify`` and the app call. With ``out_dir`` it
checkpoints the predictions after every batch of views, so an interrupted run resumes where it
stopped instead of rendering and classifying again.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .aggregate import Vote, log_vote, majority_vote, soft_vote, top_k, vote_counts
from .classify import Predictions, classify_batches
from ._files import write_json_atomic, write_npz_atomic
from .model.model3d import Model3D, load_model
from .networks import Network, get_network, resolve_target
from .render import RenderBatch, Renderer, RenderSettings
from .render import save_views as write_views
from .views import ViewSphere

ProgressCallback = Callable[[str, int, int], None]
"""``progress(stage, done, total)`` with stage ``'render+classify'`` (views) or ``'load'``."""

ModelInput = str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | Model3D


@dataclass(frozen=True)
class TargetSummary:
    """How the views score on the expected class(es).

    Attributes
    ----------
    name : str
        The target as given.
    classes : list of str
        The network's classes it resolved to.
    top1_share : float
        Share of views whose top-1 label is one of ``classes``.
    mean_score : float
        Mean over views of the target classes' probability mass.
    top1_share_by_polar : dict
        Polar angle (degrees, as a string) -> top-1 share on that ring.
    """

    name: str
    classes: list[str]
    top1_share: float
    mean_score: float
    top1_share_by_polar: dict[str, float]


@dataclass
class ClassificationResult:
    """Everything ``viewvote classify`` reports (``result.json``) plus the predictions."""

    predictions: Predictions
    network: str
    weights_id: str
    model: dict[str, object]
    views: dict[str, object]
    render: dict[str, object]
    majority: Vote
    soft: Vote
    log: Vote
    votes: dict[str, int]
    top_k: list[dict[str, object]]
    target: TargetSummary | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def n_views(self) -> int:
        return len(self.predictions)

    @property
    def label(self) -> str:
        """The paper's answer: the most common per-view label."""
        return self.majority.label

    def summary(self) -> str:
        """The few lines ``viewvote classify`` prints: the labels, the vote histogram's top 5, the target."""
        n, votes = self.n_views, self.votes
        lines = [f"label: {self.majority.label}  (most common labeling: {votes.get(self.majority.label, 0)}/{n} views)",
                 f"soft vote: {self.soft.label} (mean p={self.soft.score:.3f})   log vote: {self.log.label}",
                 "top-5 of the vote histogram:"]
        lines += [f"  {count:5d}  {100 * count / n:5.1f}%  {label}" for label, count in list(votes.items())[:5]]
        if self.target is not None:
            t = self.target
            lines.append(f"target {t.name!r} ({', '.join(t.classes)}): top-1 in {100 * t.top1_share:.1f}% of views, "
                         f"mean score {t.mean_score:.3f}")
            rings = "  ".join(f"{polar}:{100 * share:.0f}%" for polar, share in t.top1_share_by_polar.items())
            lines.append(f"  top-1 share by polar angle: {rings}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, object]:
        """The content of ``result.json`` (plain JSON types)."""
        return {
            "network": self.network,
            "weights": self.weights_id,
            "n_views": self.n_views,
            "labels": {"majority": self.majority.label, "soft": self.soft.label, "log": self.log.label},
            "aggregations": {"majority": asdict(self.majority), "soft": asdict(self.soft), "log": asdict(self.log)},
            "votes": self.votes,
            "top_k": self.top_k,
            "target": asdict(self.target) if self.target else None,
            "model": self.model,
            "views": self.views,
            "render": self.render,
            "timings": self.timings,
        }

    def save(self, out_dir: str | os.PathLike[str]) -> None:
        """Write ``result.json`` and ``predictions.npz`` into ``out_dir``, atomically."""
        out = Path(out_dir)
        self.predictions.save(out / "predictions.npz")
        write_json_atomic(out / "result.json", self.to_dict())


def summarise_target(predictions: Predictions, target: str | Sequence[str]) -> TargetSummary:
    """Top-1 share and mean score of ``target`` over the views, overall and per polar ring."""
    classes = resolve_target(target, predictions.labels)
    hit = np.isin(predictions.top1, classes)
    by_polar = {}
    for polar in np.unique(predictions.polar[np.isfinite(predictions.polar)]):
        ring = predictions.polar == polar
        by_polar[f"{polar:g}"] = float(hit[ring].mean())
    name = target if isinstance(target, str) else ", ".join(target)
    return TargetSummary(name, [predictions.labels[i] for i in classes], float(hit.mean()),
                         float(predictions.target_score(classes).mean()), by_polar)


def aggregate(predictions: Predictions, target: str | Sequence[str] | None = None, k: int = 5) -> dict[str, object]:
    """All aggregations of ``predictions`` (majority, soft, log, votes, top-k, target)."""
    p, labels = predictions.probabilities, predictions.labels
    return {"majority": majority_vote(p, labels), "soft": soft_vote(p, labels), "log": log_vote(p, labels),
            "votes": vote_counts(p, labels), "top_k": top_k(p, labels, k),
            "target": summarise_target(predictions, target) if target else None}


def _fingerprint(model: Model3D, sphere: ViewSphere, render: RenderSettings, network: Network) -> str:
    key = {"model": model.sha256, "up": model.up, "views": sphere.to_dict(), "render": render.to_dict(),
           "network": network.name, "weights": network.weights_id}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _as_model(model: ModelInput, up: str) -> Model3D:
    return model if isinstance(model, Model3D) else load_model(model, up=up)


def classify_model(
    model: ModelInput,
    network: str | Network = "efficientnet_lite0",
    views: ViewSphere | None = None,
    render: RenderSettings | None = None,
    *,
    target: str | Sequence[str] | None = None,
    up: str = "z",
    weights: str | os.PathLike[str] | None = None,
    batch_size: int = 32,
    out_dir: str | os.PathLike[str] | None = None,
    save_views: bool = False,
    progress: ProgressCallback | None = None,
    renderer: Renderer | None = None,
    on_render: Callable[[RenderBatch], None] | None = None,
) -> ClassificationResult:
    """Render ``model`` from every view, classify each view and aggregate.

    Parameters
    ----------
    model : path, list of paths (parts of one model), or Model3D
    network : str or Network
        Registry name (see :func:`viewvote.networks.list_networks`) or a built network.
    views : ViewSphere, optional
        Default: the paper's 60 x 7 = 420 views.
    render : RenderSettings, optional
        Default settings; the image size defaults to the network's input size.
    target : str or list of str, optional
        Expected class name(s); adds :class:`TargetSummary` to the result. Checked before any
        rendering, so a typo fails fast.
    up : str
        The file's up axis (see :func:`viewvote.model.model3d.load_model`).
    weights : path, optional
        Weights file for the network.
    batch_size : int
        Views per render batch and forward pass.
    out_dir : path, optional
        Write ``result.json``, ``predictions.npz`` (and views with ``save_views``) here, and
        checkpoint there so that an interrupted run resumes.
    save_views : bool
        Also write every view as ``views/NNNN_az..._po....png``.
    progress : callable, optional
        ``progress(stage, done, total)``.
    renderer : Renderer, optional
        Reuse an OpenGL context across calls.
    on_render : callable, optional
        Called with every :class:`RenderBatch` before it is classified (thumbnails, previews).

    Returns
    -------
    ClassificationResult
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    net = network if isinstance(network, Network) else get_network(network, weights=weights)
    if target:
        resolve_target(target, net.labels)
    timings["network_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    mesh = _as_model(model, up)
    timings["load_s"] = time.perf_counter() - t1
    sphere = views or ViewSphere()
    settings = render or RenderSettings()
    if settings.size is None:
        settings = settings.with_size(net.input_size)
    view_list = sphere.views()

    out = Path(out_dir) if out_dir is not None else None
    checkpoint = out / f".checkpoint-{_fingerprint(mesh, sphere, settings, net)}.npz" if out else None
    done_probs = np.zeros((0, len(net.labels)), np.float32)
    if checkpoint is not None and checkpoint.exists():
        with np.load(checkpoint) as z:
            done_probs = z["probabilities"]
    if progress:
        progress("render+classify", len(done_probs), len(view_list))

    t2 = time.perf_counter()
    own = renderer is None
    gl = renderer or Renderer()
    chunks = [done_probs] if len(done_probs) else []
    finished = len(done_probs)
    try:
        for batch in gl.iter_batches(mesh, view_list[finished:], settings, batch_size=batch_size):
            if save_views and out is not None:
                write_views(batch.views, batch.images, out / "views")
            if on_render is not None:
                on_render(batch)
            part = classify_batches(net, [batch], batch_size)
            chunks.append(part.probabilities)
            finished += len(batch)
            if checkpoint is not None:
                write_npz_atomic(checkpoint, probabilities=np.concatenate(chunks))
            if progress:
                progress("render+classify", finished, len(view_list))
    finally:
        if own:
            gl.release()
    timings["render_classify_s"] = time.perf_counter() - t2

    probabilities = np.concatenate(chunks) if chunks else np.zeros((0, len(net.labels)), np.float32)
    predictions = Predictions(probabilities, net.labels, net.name, net.weights_id,
                              np.array([v.azimuth for v in view_list]), np.array([v.polar for v in view_list]),
                              np.array([v.azimuth_index for v in view_list]), np.array([v.polar_index for v in view_list]))
    agg = aggregate(predictions, target)
    timings["total_s"] = time.perf_counter() - t0
    result = ClassificationResult(
        predictions=predictions, network=net.name, weights_id=net.weights_id,
        model={"source": list(mesh.source), "sha256": mesh.sha256, "up": mesh.up, "n_vertices": mesh.n_vertices,
               "n_faces": mesh.n_faces, "textured": mesh.is_textured},
        views=sphere.to_dict(), render=settings.to_dict(), timings=timings, **agg)
    if out is not None:
        result.save(out)
        if checkpoint is not None and checkpoint.exists():
            checkpoint.unlink()
    return result


def render_model(model: ModelInput, views: ViewSphere | None = None, render: RenderSettings | None = None, *,
                 up: str = "z", batch_size: int = 64, progress: ProgressCallback | None = None,
                 renderer: Renderer | None = None) -> RenderBatch:
    """Render every view of ``model`` into one :class:`RenderBatch` (images, masks)."""
    mesh = _as_model(model, up)
    view_list = (views or ViewSphere()).views()
    settings = render or RenderSettings()
    own = renderer is None
    gl = renderer or Renderer()
    images, masks, done = [], [], 0
    try:
        for batch in gl.iter_batches(mesh, view_list, settings, batch_size=batch_size, mask=True):
            images.append(batch.images)
            masks.append(batch.masks)
            done += len(batch)
            if progress:
                progress("render", done, len(view_list))
    finally:
        if own:
            gl.release()
    size = settings.size or 224
    if not images:
        return RenderBatch([], np.zeros((0, size, size, 3), np.uint8))
    return RenderBatch(view_list, np.concatenate(images), np.concatenate(masks))
