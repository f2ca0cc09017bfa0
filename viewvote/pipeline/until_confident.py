"""Classification that stops when the leading class is clear: the views rendered in a moving camera's order.

:func:`classify_until_confident` is what ``viewvote classify --stop-when-confident`` calls. It
renders and classifies the sphere's views in :func:`viewvote.aggregate.view_order.view_order`'s order, in small
batches, feeds them one at a time to an :class:`~viewvote.aggregate.stopping.AnytimeClassifier` and stops as
soon as its :class:`~viewvote.aggregate.stopping.StoppingRule` decides. The result holds the views used only.

A stopped run is never written to the result store: its predictions are not those of the whole
sphere, which is what the store keeps under the sphere's key.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..aggregate.stopping import AnytimeClassifier, StoppingRule
from ..aggregate.view_order import view_order
from ..classify.loop import render_and_score
from ..classify.scores import Predictions
from ..model.image_limits import DEFAULT_LIMITS, ImageLimits
from ..model.pointcloud import DEFAULT_MAX_POINTS
from ..networks import resolve_target
from ..networks.choice import NetworkChoice, NetworkInput
from ..render import RenderBatch, Renderer, RenderSettings
from ..render import save_views as write_views
from ..settings import DEFAULT_NETWORK, DEFAULT_RUNTIME, DEFAULT_UP, ProgressCallback
from ..views import ViewSphere
from .classifier import STAGE, ModelInput, ModelSource, ViewClassifier, resolve_render
from .result import ClassificationResult

STOP_BATCH = 8
"""Views per render batch and forward pass of a run that may stop (the rule looks after every view)."""


def classify_until_confident(
    model: ModelInput,
    network: NetworkInput = DEFAULT_NETWORK,
    views: ViewSphere | None = None,
    render: RenderSettings | None = None,
    *,
    rule: StoppingRule | None = None,
    target: str | Sequence[str] | None = None,
    up: str = DEFAULT_UP,
    max_points: int = DEFAULT_MAX_POINTS,
    textures: ImageLimits = DEFAULT_LIMITS,
    package_paths: Sequence[str | os.PathLike[str]] = (),
    weights: str | os.PathLike[str] | None = None,
    batch_size: int = STOP_BATCH,
    out_dir: str | os.PathLike[str] | None = None,
    save_views: bool = False,
    progress: ProgressCallback | None = None,
    renderer: Renderer | None = None,
    on_render: Callable[[RenderBatch], None] | None = None,
    runtime: str = DEFAULT_RUNTIME,
) -> ClassificationResult:
    """Render and classify the views of ``model`` in a moving camera's order until ``rule`` stops.

    Parameters
    ----------
    model : path, list of paths (parts of one model), or Model3D
    network : str, Network or NetworkChoice
    views : ViewSphere, optional
        The views the camera may visit (default: the paper's 420).
    render : RenderSettings, optional
        The image size defaults to the network's input size.
    rule : StoppingRule, optional
        When to stop and the order of the views (default: the vote test at alpha 0.05, ``'spread'`` order).
    target : str or list of str, optional
        Expected class name(s), checked before any rendering.
    up, max_points, textures, package_paths, weights, runtime, progress, renderer
        As for :func:`viewvote.classify_model`.
    batch_size : int
        Views per render batch and forward pass (the first batch holds ``rule.min_views``); the
        views of the last batch after the stop are rendered and classified but not used.
    out_dir : path, optional
        Write ``result.json`` and ``predictions.npz`` (the views used) here; no checkpoint.
    save_views : bool
        Also write the views used as PNG files under ``out_dir/views``.
    on_render : callable, optional
        Called with every rendered batch, before it is classified.

    Returns
    -------
    ClassificationResult
        The aggregations of the views used. Its ``views`` holds the sphere's settings
        (``n_views``: the sphere's), ``stopped_after`` (the views used) and ``stopping``: the
        rule, the reason it stopped, its evidence and the leader then
        (:meth:`viewvote.aggregate.stopping.Stopping.to_dict`).
    """
    start = time.perf_counter()
    rule = rule or StoppingRule()
    sphere = views or ViewSphere()
    source = ModelSource(model, up, max_points, textures, package_paths)
    choice = NetworkChoice.of(network, weights, runtime)
    timings: dict[str, float] = {}
    with ViewClassifier(None, renderer=renderer, batch_size=batch_size, progress=progress) as classifier:
        if target:
            resolve_target(target, choice.labels)
        settings = resolve_render(render, choice.input_size)
        clock = time.perf_counter()
        net = classifier.network(choice)
        timings["network_s"] = time.perf_counter() - clock
        mesh = source.load()
        timings["load_s"] = source.load_s
        every = sphere.views()
        path = [every[i] for i in view_order(every, rule.order)][: rule.max_views]
        anytime = AnytimeClassifier(net.labels, rule, total=len(every))
        views_dir = Path(out_dir) / "views" if out_dir is not None and save_views else None

        def look(batch: RenderBatch, scores: NDArray[np.float32]) -> bool:
            used = anytime.add(scores, batch.views)
            if views_dir is not None:
                write_views(batch.views[:used], batch.images[:used], views_dir)
            if progress:
                progress(STAGE, anytime.n_views, len(path))
            return anytime.decided

        clock = time.perf_counter()
        if progress:
            progress(STAGE, 0, len(path))
        render_and_score(
            mesh,
            net,
            path,
            settings,
            look,
            renderer=classifier.renderer(),
            batch_size=batch_size,
            first_batch=rule.min_views,  # no look before min_views: one batch
            on_render=on_render,
        )
        timings["render_classify_s"] = time.perf_counter() - clock
    stopping = anytime.stopping()
    predictions = Predictions.from_views(anytime.probabilities.astype(np.float32), net, anytime.views)
    timings["total_s"] = time.perf_counter() - start
    result = ClassificationResult.from_predictions(
        predictions,
        target,
        model=source.summary(),
        views={**sphere.to_dict(), "stopped_after": stopping.n_used, "stopping": {"rule": rule.to_dict(), **stopping.to_dict()}},
        render=settings.to_dict(),
        timings=timings,
    )
    if out_dir is not None:
        result.save(out_dir)
    return result
