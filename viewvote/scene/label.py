"""Label every object of a scanned scene: :func:`label_scene`.

The data flow: the scene's points (:func:`~viewvote.scene.cloud.load_scene`) -> the support
(:func:`~viewvote.scene.support.find_support`) -> the objects
(:func:`~viewvote.scene.segment.segment_objects`) -> each object classified by its views with the
pipeline (:func:`viewvote.classify_model` on the object's points as a point-cloud
:class:`~viewvote.model.model3d.Model3D`, viewed from the hemisphere above the support by default,
every aggregation reported) -> its upright box and a top-down approach
(:mod:`~viewvote.scene.box`) -> the outputs (:mod:`~viewvote.scene.output`).

With several networks every object's answer comes from their mean probability (the 'mean'
ensemble; each network's own labels are reported too). A *vocabulary* (the classes that may be in
the scene, names as ``target`` takes them) restricts the votes: the probabilities of every other
class are set to 0 and each view's are renormalised before aggregating.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..aggregate.votes import Vote, top_k
from ..classify.scores import Predictions
from ..errors import SettingsError
from ..model.model3d import Model3D, normalise
from ..model.pointcloud import PointCloud
from ..networks import Network, resolve_target
from ..networks.choice import NetworkChoice
from ..pipeline import ClassificationResult, classify_model
from ..pipeline.classifier import ViewClassifier
from ..pipeline.references import LibraryInput, resolve_library
from ..pipeline.result import UNKNOWN
from ..references.library import ReferenceLibrary
from ..render import RenderBatch, Renderer
from ..render.renderer import borrowed_renderer
from ..settings import ProgressCallback
from .box import approach, upright_box
from .cloud import SceneCloud, SceneInput, load_scene
from .output import write_outputs
from .result import SceneObject, SceneResult
from .segment import segment_objects
from .settings import SceneSettings
from .support import find_support

ENSEMBLE = "mean"
"""The name of the several networks' mean-probability answer."""


def vocabulary_classes(vocabulary: Sequence[str], labels: Sequence[str]) -> dict[str, list[int]]:
    """The network's class indices of every vocabulary word (``resolve_target`` rules), by word.

    Raises
    ------
    UnknownNameError
        A word that matches no class (the message suggests the closest).
    """
    return {word: resolve_target(word, labels) for word in vocabulary}


def restricted(predictions: Predictions, classes: Sequence[int]) -> Predictions:
    """``predictions`` with every class outside ``classes`` set to 0 and each row renormalised (C unchanged).

    A view that gives every allowed class probability 0 gets them uniformly.
    """
    keep = np.zeros(predictions.probabilities.shape[1], bool)
    keep[list(classes)] = True
    p = np.where(keep[None, :], predictions.probabilities.astype(np.float64), 0.0)
    total = p.sum(axis=1, keepdims=True)
    p = np.where(total > 0, p / np.where(total > 0, total, 1.0), keep[None, :] / keep.sum())
    return Predictions(
        p.astype(np.float32),
        predictions.labels,
        predictions.network,
        predictions.weights_id,
        predictions.azimuth,
        predictions.polar,
        predictions.azimuth_index,
        predictions.polar_index,
    )


def ensemble(predictions: Sequence[Predictions]) -> Predictions:
    """The mean probability of several networks' predictions of the same views and classes (network 'mean')."""
    first = predictions[0]
    for p in predictions[1:]:
        if p.labels != first.labels or len(p) != len(first):
            raise SettingsError(f"networks {first.network} and {p.network} do not share classes and views: no ensemble")
    mean = np.mean([p.probabilities for p in predictions], axis=0).astype(np.float32)
    weights = "+".join(p.weights_id for p in predictions)
    return Predictions(mean, first.labels, ENSEMBLE, weights, first.azimuth, first.polar, first.azimuth_index, first.polar_index)


def object_model(points: NDArray[np.floating], colors: NDArray[np.uint8], name: str) -> Model3D:
    """An object's points (support frame, metres) as a normalised point-cloud Model3D (+Z = the support normal)."""
    rgba = np.hstack([np.asarray(colors, np.uint8)[:, :3], np.full((len(points), 1), 255, np.uint8)])
    pts = np.asarray(points, np.float32)
    digest = SceneCloud(np.asarray(points, np.float64), np.asarray(colors, np.uint8)[:, :3], name).sha256()
    return normalise(Model3D([], [PointCloud(pts.copy(), rgba)], (name,), digest, "z"))


def _best_and_worst(probabilities: NDArray[np.floating], index: int, n: int = 3) -> tuple[list[int], list[int]]:
    """The ``n`` views most and least sure of class ``index`` (view indices)."""
    order = np.argsort(-np.asarray(probabilities)[:, index], kind="stable")
    n = min(n, len(order))
    return [int(i) for i in order[:n]], [int(i) for i in order[::-1][:n]]


def _classify_object(
    model: Model3D,
    networks: list[Network],
    settings: SceneSettings,
    renderer: Renderer,
    vocabulary: dict[str, list[int]] | None,
    library: ReferenceLibrary | None = None,
) -> tuple[ClassificationResult, dict[str, dict[str, object]], NDArray[np.uint8], dict[str, object] | None]:
    """Classify one object's model with every network (and match it to ``library``): the answer's result, each
    network's labels, the rendered views, the library's match."""
    images: list[NDArray[np.uint8]] = []
    results = []

    def keep(batch: RenderBatch) -> None:
        images.append(batch.images.copy())

    for k, net in enumerate(networks):
        results.append(
            classify_model(
                model,
                net,
                settings.view_sphere(),
                settings.render_settings(),
                renderer=renderer,
                on_render=keep if k == 0 else None,
                batch_size=settings.batch_size,
                references=library if k == 0 else None,
            )
        )
    predictions = [r.predictions for r in results]
    if vocabulary is not None:
        allowed = sorted({i for classes in vocabulary.values() for i in classes})
        predictions = [restricted(p, allowed) for p in predictions]
    per_network: dict[str, dict[str, object]] = {}
    for p in predictions:
        each = ClassificationResult.from_predictions(p)
        per_network[p.network] = {"label": each.aggregations[settings.aggregation].label, "labels": _labels(each.aggregations)}
    answer_predictions = ensemble(predictions) if len(predictions) > 1 else predictions[0]
    answer = ClassificationResult.from_predictions(answer_predictions, views=results[0].views, render=results[0].render)
    return answer, per_network, np.concatenate(images) if images else np.zeros((0, 1, 1, 3), np.uint8), results[0].references


def _labels(aggregations: dict[str, Vote]) -> dict[str, str]:
    return {name: vote.label for name, vote in aggregations.items()}


def _scene_cloud(scene: SceneInput | SceneCloud, settings: SceneSettings) -> SceneCloud:
    if isinstance(scene, SceneCloud):
        return scene.limited(settings.max_points)
    return load_scene(scene, settings)


def label_scene(
    scene: SceneInput | SceneCloud,
    settings: SceneSettings | None = None,
    *,
    out_dir: str | os.PathLike[str] | None = None,
    renderer: Renderer | None = None,
    progress: ProgressCallback | None = None,
    references: LibraryInput | None = None,
) -> SceneResult:
    """Find the support, segment the objects and label each one by its views.

    Parameters
    ----------
    scene : path(s) or SceneCloud
        A point cloud or mesh file, several scans (files or a scan folder), or the points themselves.
    settings : SceneSettings, optional
    out_dir : path, optional
        Write ``scene.json``, the labelled PLY, the picture and the contact sheet here.
    renderer : Renderer, optional
        Reuse an OpenGL context.
    progress : callable, optional
        ``progress('objects', done, total)`` after each object.
    references : path, 'bundled' or ReferenceLibrary, optional
        A reference library: each object is also matched to it (its ``references``) and its
        label is the library's answer (see :func:`viewvote.classify_model`).

    Returns
    -------
    SceneResult
        With zero objects (and a note saying so) for an empty support.

    Raises
    ------
    NoSupportError
        No table plane or bin under the points.
    ModelLoadError, SceneError, UnknownNameError
        An unreadable scene, scans that do not register, a vocabulary word that names no class.
    """
    settings = settings or SceneSettings()
    start = time.perf_counter()
    cloud = _scene_cloud(scene, settings)
    timings = {"load_s": time.perf_counter() - start}
    networks = [NetworkChoice(name, runtime=settings.runtime).build() for name in settings.networks]
    library = None
    if references is not None:
        with ViewClassifier() as classifier:
            library = resolve_library(references, classifier, progress, settings.networks[0])
    vocabulary = vocabulary_classes(settings.vocabulary, networks[0].labels) if settings.vocabulary else None
    t = time.perf_counter()
    viewpoint = None if cloud.viewpoint is None else cloud.viewpoint[:3, 3]
    support = find_support(cloud.points, settings, viewpoint=viewpoint, name=cloud.name)
    timings["support_s"] = time.perf_counter() - t
    t = time.perf_counter()
    segmentation = segment_objects(cloud.points, support, settings)
    timings["segment_s"] = time.perf_counter() - t
    t = time.perf_counter()
    objects: list[SceneObject] = []
    with borrowed_renderer(renderer) as gl:
        for i, segment in enumerate(segmentation.segments):
            t_object = time.perf_counter()
            pts = cloud.points[segment.index]
            local = support.to_support_frame(pts)
            model = object_model(local, cloud.colors[segment.index], f"{cloud.name}#object{i}")
            answer, per_network, images, match = _classify_object(model, networks, settings, gl, vocabulary, library)
            vote = answer.aggregations[settings.aggregation]
            word = None
            if vocabulary is not None:
                word = next((w for w, classes in vocabulary.items() if vote.index in classes), None)
            best, worst = _best_and_worst(answer.predictions.probabilities, vote.index) if vote.index >= 0 else ([], [])
            box = upright_box(local).moved(support.frame)
            views = [
                {"azimuth": float(a), "polar": float(p)}
                for a, p in zip(answer.predictions.azimuth, answer.predictions.polar, strict=True)
            ]
            objects.append(
                SceneObject(
                    i,
                    vote.label if match is None else (UNKNOWN if match["unknown"] else str(match["label"])),
                    vote.score,
                    vote.margin,
                    segment.confidence,
                    word,
                    _labels(answer.aggregations),
                    top_k(answer.predictions.probabilities, answer.predictions.labels, settings.top_k),
                    per_network,
                    len(segment),
                    pts.mean(axis=0),
                    box,
                    approach(box),
                    best,
                    worst,
                    views,
                    images,
                    time.perf_counter() - t_object,
                    answer.predictions,
                    match,
                )
            )
            if progress is not None:
                progress("objects", i + 1, len(segmentation.segments))
    timings["classify_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - start
    notes = [*cloud.notes, *support.notes, *segmentation.notes]
    result = SceneResult(cloud, support, segmentation, objects, settings, timings, notes)
    if out_dir is not None:
        write_outputs(result, out_dir)
    return result
