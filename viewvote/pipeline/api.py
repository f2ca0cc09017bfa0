"""The end-to-end method in one call: load -> views -> render -> classify -> aggregate.

:func:`classify_model` is what ``viewvote classify`` calls; it goes through the one
classification path (:class:`~viewvote.pipeline.classifier.ViewClassifier`), so with a ``store``
its predictions are read back or kept exactly as :func:`viewvote.evaluate_model` keeps them. With
``out_dir`` it checkpoints the predictions after every batch of views, so an interrupted run
resumes where it stopped instead of rendering and classifying again.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from ..model.image_limits import DEFAULT_LIMITS, ImageLimits
from ..model.pointcloud import DEFAULT_MAX_POINTS
from ..networks import resolve_target
from ..networks.choice import NetworkChoice, NetworkInput
from ..references.library import ReferenceLibrary
from ..references.match import Match
from ..render import RenderBatch, Renderer, RenderSettings
from ..render.renderer import borrowed_renderer
from ..settings import (
    DEFAULT_BATCH_SIZE,
    DEFAULT_NETWORK,
    DEFAULT_RENDER_BATCH,
    DEFAULT_RUNTIME,
    DEFAULT_UP,
    ProgressCallback,
)
from ..views import ViewSphere
from .classifier import ClassifiedViews, ModelInput, ModelSource, StoreInput, ViewClassifier
from .describe import classify_and_describe, describe
from .references import LibraryInput, resolve_library
from .result import ClassificationResult


def classify_model(
    model: ModelInput,
    network: NetworkInput = DEFAULT_NETWORK,
    views: ViewSphere | None = None,
    render: RenderSettings | None = None,
    *,
    target: str | Sequence[str] | None = None,
    up: str = DEFAULT_UP,
    max_points: int = DEFAULT_MAX_POINTS,
    textures: ImageLimits = DEFAULT_LIMITS,
    package_paths: Sequence[str | os.PathLike[str]] = (),
    weights: str | os.PathLike[str] | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    out_dir: str | os.PathLike[str] | None = None,
    save_views: bool = False,
    progress: ProgressCallback | None = None,
    renderer: Renderer | None = None,
    on_render: Callable[[RenderBatch], None] | None = None,
    store: StoreInput | None = None,
    runtime: str = DEFAULT_RUNTIME,
    references: LibraryInput | None = None,
) -> ClassificationResult:
    """Render ``model`` from every view, classify each view and aggregate.

    Parameters
    ----------
    model : path, list of paths (parts of one model), or Model3D
    network : str, Network or NetworkChoice
        Registry name (see :func:`viewvote.networks.list_networks`) or model card, a built network,
        or a :class:`~viewvote.networks.choice.NetworkChoice` (which carries its weights and runtime).
    views : ViewSphere, optional
        Default: the paper's 60 x 7 = 420 views.
    render : RenderSettings, optional
        Default settings; the image size defaults to the network's input size.
    target : str or list of str, optional
        Expected class name(s); adds :class:`~viewvote.aggregate.TargetSummary` to the result.
        Checked before any rendering, so a typo fails fast.
    up : str
        The file's up axis (see :func:`viewvote.model.model3d.load_model`).
    max_points : int
        Point clouds larger than this are voxel-downsampled when loaded (files only; a Model3D
        is used as it is).
    textures : ImageLimits
        The largest texture and what a larger one gets when a file is loaded (see
        :func:`viewvote.model.model3d.load_model`; a Model3D is used as it is).
    package_paths : sequence of path
        Folders a URDF's ``package://NAME/...`` URIs resolve against, after ``$ROS_PACKAGE_PATH`` (see
        :func:`viewvote.model.model3d.load_model`).
    weights : path, optional
        Weights file for a network given by name.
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
        Called with every :class:`RenderBatch` before it is classified (thumbnails, previews);
        not called when the store already holds the views.
    store : ResultStore or path, optional
        A result store: views already classified with the same model bytes, view and render
        settings, network and weights are read back; others are rendered, classified and kept
        there (as :func:`viewvote.evaluate_model` does). None: nothing is stored.
    runtime : str
        Inference runtime of a network given by name (see :mod:`viewvote.networks.runtimes`).
    references : path, 'bundled', LibrarySpec or ReferenceLibrary, optional
        A reference library (:mod:`viewvote.references`): the views' features are matched to its
        references, the result's ``references`` block holds the match and its ``label`` becomes
        the library's answer (``'unknown'`` below the library's threshold); the network's votes
        stay beside it. When the library's network is ``network``, one pass gives both.

    Returns
    -------
    ClassificationResult
        With ``run``, the store's views run, when a store is given.
    """
    start = time.perf_counter()
    source = ModelSource(model, up, max_points, textures, package_paths)
    choice = NetworkChoice.of(network, weights, runtime)
    with ViewClassifier(store, renderer=renderer, runtime=runtime, batch_size=batch_size, progress=progress) as classifier:
        if target:
            resolve_target(target, choice.labels)
        library = resolve_library(references, classifier, progress) if references is not None else None
        match = None
        if library is None:
            classified = classifier.classify(
                source, choice, views, render, out_dir=out_dir, save_views=save_views, on_render=on_render
            )
        else:
            classified, match = match_views(
                classifier, library, source, choice, views, render, out_dir=out_dir, save_views=save_views, on_render=on_render
            )
    result = _result(classified, target, start)
    if library is not None and match is not None:
        result.references = {**match.to_dict(), **library.summary()}
    if out_dir is not None:
        result.save(out_dir)
    return result


def match_views(
    classifier: ViewClassifier,
    library: ReferenceLibrary,
    source: ModelSource,
    network: NetworkInput,
    views: ViewSphere | None,
    render: RenderSettings | None,
    *,
    out_dir: str | os.PathLike[str] | None = None,
    save_views: bool = False,
    on_render: Callable[[RenderBatch], None] | None = None,
) -> tuple[ClassifiedViews, Match]:
    """Classify ``source``'s views with ``network`` and match their features to ``library``.

    The features come from the library's network: the same pass as the classification when it is
    ``network``, else a second one (both through the classifier's store). A query whose files are
    one of the library's references is not matched to that reference.
    """
    layer = library.settings.layer
    if classifier.choice(network).name == library.network:
        both = classify_and_describe(
            classifier, source, network, views, render, layer=layer, out_dir=out_dir, save_views=save_views, on_render=on_render
        )
        classified, features = both
        assert classified is not None
    else:
        classified = classifier.classify(
            source, network, views, render, out_dir=out_dir, save_views=save_views, on_render=on_render
        )
        features = describe(classifier, source, library.network, views, layer=layer)
    return classified, library.match(library.query_descriptor(features), exclude_sha256=[source.sha256])


def _result(classified: ClassifiedViews, target: str | Sequence[str] | None, start: float) -> ClassificationResult:
    """The aggregated result of classified views, with the model's summary and the timings."""
    timings = {"network_s": 0.0, "load_s": 0.0, "render_classify_s": 0.0, **classified.timings}
    model = classified.model_summary()
    timings["total_s"] = time.perf_counter() - start
    return ClassificationResult.from_predictions(
        classified.predictions,
        target,
        model=model,
        views=classified.sphere.to_dict(),
        render=classified.render.to_dict(),
        timings=timings,
        run=classified.run,
    )


def render_model(
    model: ModelInput,
    views: ViewSphere | None = None,
    render: RenderSettings | None = None,
    *,
    up: str = DEFAULT_UP,
    batch_size: int = DEFAULT_RENDER_BATCH,
    progress: ProgressCallback | None = None,
    renderer: Renderer | None = None,
) -> RenderBatch:
    """Render every view of ``model`` into one :class:`RenderBatch` (images, masks).

    Parameters
    ----------
    model : path, list of paths (parts of one model), or Model3D
    views : ViewSphere, optional
        Default: the paper's 60 x 7 = 420 views.
    render : RenderSettings, optional
        An unset image size renders at :data:`viewvote.settings.DEFAULT_IMAGE_SIZE`.
    up, batch_size, progress, renderer
        As for :func:`classify_model` (stage ``'render'``).

    Returns
    -------
    RenderBatch
        (N, S, S, 3) uint8 images and (N, S, S) bool masks.
    """
    mesh = ModelSource(model, up).load()
    view_list = (views or ViewSphere()).views()
    settings = (render or RenderSettings()).sized()
    images: list[NDArray[np.uint8]] = []
    masks: list[NDArray[np.bool_]] = []
    with borrowed_renderer(renderer) as gl:
        for batch in gl.iter_batches(mesh, view_list, settings, batch_size=batch_size, mask=True):
            images.append(batch.images)
            if batch.masks is not None:
                masks.append(batch.masks)
            done = sum(map(len, images))
            if progress:
                progress("render", done, len(view_list))
    if not images:
        size = settings.image_size
        return RenderBatch([], np.zeros((0, size, size, 3), np.uint8))
    return RenderBatch(view_list, np.concatenate(images), np.concatenate(masks))
