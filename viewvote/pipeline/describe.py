"""Frozen features of a model's views or of photos, through a :class:`~viewvote.pipeline.classifier.ViewClassifier`.

:func:`describe` gives the features of every view of a model (:class:`~viewvote.references.descriptors.ViewFeatures`),
read back from the classifier's result store or computed in one render and forward pass with the
class probabilities (:func:`classify_and_describe` returns both); :func:`describe_photos` the
features of a set of photos. Both layers (penultimate features and logits) are stored at once,
as ``descriptors`` runs keyed like the predictions plus the layer.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..classify.scores import Predictions, classify_images
from ..errors import ImageDecodeError, SettingsError
from ..model.photos import load_negative_images
from ..networks import Network
from ..networks.card_runners import FileRunner
from ..networks.choice import NetworkInput
from ..references.descriptors import ViewFeatures
from ..references.features import DEFAULT_LAYER, FEATURE_LAYERS, FeatureRunner
from ..render import RenderBatch, RenderSettings
from ..store import cache_key
from ..views import ViewSphere
from .classifier import (
    STAGE,
    ClassifiedViews,
    ModelInput,
    ModelSource,
    ViewClassifier,
    photos_key,
    render_and_classify,
    resolve_render,
    views_key,
)


def describe(
    classifier: ViewClassifier,
    source: ModelSource | ModelInput,
    network: NetworkInput,
    sphere: ViewSphere | None = None,
    render: RenderSettings | None = None,
    *,
    layer: str = DEFAULT_LAYER,
    stage: str = STAGE,
) -> ViewFeatures:
    """The features of every view of ``source`` from ``network``: read from the store, or computed.

    One render and forward pass gives the features of both layers and the class
    probabilities; all three are stored (the probabilities under the key :meth:`ViewClassifier.classify`
    reads, when not there yet), so a later classification of the same views is a store hit.

    Parameters
    ----------
    source, network, sphere, render, stage
        As for :meth:`ViewClassifier.classify`.
    layer : {'penultimate', 'logits'}
        The classifier head's input (D features) or its output (C logits).
    """
    return classify_and_describe(classifier, source, network, sphere, render, layer=layer, stage=stage, need_views=False)[1]


def classify_and_describe(
    classifier: ViewClassifier,
    source: ModelSource | ModelInput,
    network: NetworkInput,
    sphere: ViewSphere | None = None,
    render: RenderSettings | None = None,
    *,
    layer: str = DEFAULT_LAYER,
    stage: str = STAGE,
    out_dir: str | os.PathLike[str] | None = None,
    save_views: bool = False,
    on_render: Callable[[RenderBatch], None] | None = None,
    need_views: bool = True,
) -> tuple[ClassifiedViews | None, ViewFeatures]:
    """:meth:`ViewClassifier.classify` and :func:`describe` of the same views in one render and forward pass.

    Returns
    -------
    classified : ClassifiedViews or None
        None when ``need_views`` is False and the features were read from the store.
    features : ViewFeatures
    """
    if layer not in FEATURE_LAYERS:
        raise SettingsError(f"unknown feature layer {layer!r}; use one of {', '.join(FEATURE_LAYERS)}")
    source = source if isinstance(source, ModelSource) else ModelSource(source)
    if classifier.store is None:
        source.load()
    sphere = sphere or ViewSphere()
    render = resolve_render(render, classifier.input_size(network))
    name = classifier.choice(network).name
    weights_id = classifier.weights_id(network)
    _, settings = views_key(source, sphere, render, name, weights_id)
    keys = {
        each: cache_key("descriptors", source.sha256, {**settings, "layer": each}, name, weights_id) for each in FEATURE_LAYERS
    }
    hit = classifier.store.get_predictions(keys[layer]) if classifier.store is not None else None
    if hit is not None:
        classified = (
            classifier.classify(
                source, network, sphere, render, stage=stage, out_dir=out_dir, save_views=save_views, on_render=on_render
            )
            if need_views
            else None
        )
        return classified, _view_features(hit[1], layer)
    start = time.perf_counter()
    net = classifier.feature_network(network)
    runner = feature_runner(net, layer)
    runner.take()  # nothing left over from an interrupted pass
    views = sphere.views()
    classified = classifier.classify(
        source, net, sphere, render, stage=stage, out_dir=out_dir, save_views=save_views, on_render=on_render
    )
    taken = runner.take()
    if len(taken[layer]) != len(views):  # read from the store or resumed from a checkpoint: not every view passed
        render_and_classify(
            source.load(),
            net,
            views,
            render,
            renderer=classifier.renderer(),
            batch_size=classifier.batch_size,
            progress=classifier.stage_progress(stage),
        )
        taken = runner.take()
    found = _kept(
        classifier,
        keys,
        {
            each: Predictions.of_views(values.astype(np.float16), (each,), name, weights_id, views)
            for each, values in taken.items()
        },
        model_path=source.name,
        model_sha256=source.sha256,
        settings=settings,
        seconds=time.perf_counter() - start,
    )
    return classified, _view_features(found[layer], layer)


def describe_photos(
    classifier: ViewClassifier, photos: Sequence[str | os.PathLike[str]], network: NetworkInput, *, layer: str = DEFAULT_LAYER
) -> ViewFeatures:
    """The features of a set of photos (one row per photo, in order): from the store, or computed.

    Raises
    ------
    ImageDecodeError
        A file is not an image that decodes (named in the message).
    """
    files = [Path(p) for p in photos]
    choice = classifier.choice(network)
    name, weights_id = choice.name, choice.weights_id
    _, config, content = photos_key(files, name, weights_id)
    keys = {each: cache_key("descriptors", content, {**config, "layer": each}, name, weights_id) for each in FEATURE_LAYERS}
    hit = classifier.store.get_predictions(keys[layer]) if classifier.store is not None else None
    if hit is not None:
        return _view_features(hit[1], layer)
    start = time.perf_counter()
    decoded = load_negative_images(files)
    if decoded.failed:
        path, problem = decoded.failed[0]
        raise ImageDecodeError(f"{path}: {problem}")
    net = classifier.feature_network(network)
    runner = feature_runner(net, layer)
    runner.take()
    classify_images(net, decoded.images)
    taken = runner.take()
    found = _kept(
        classifier,
        keys,
        {each: Predictions.of_images(values.astype(np.float16), (each,), name, weights_id) for each, values in taken.items()},
        model_path=", ".join(map(str, files)),
        model_sha256=content,
        settings=config,
        seconds=time.perf_counter() - start,
    )
    return _view_features(found[layer], layer)


def _kept(
    classifier: ViewClassifier,
    keys: dict[str, str],
    features: dict[str, Predictions],
    *,
    model_path: str,
    model_sha256: str,
    settings: dict[str, object],
    seconds: float,
) -> dict[str, Predictions]:
    """``features`` (layer -> :class:`Predictions`), each put in the classifier's store (if any) under ``keys[layer]``."""
    if classifier.store is not None:
        for layer, stored in features.items():
            classifier.store.put_predictions(
                keys[layer],
                stored,
                kind="descriptors",
                model_path=model_path,
                model_sha256=model_sha256,
                settings={**settings, "layer": layer},
                network=stored.network,
                weights_id=stored.weights_id,
                duration_s=seconds,
            )
    return features


def _view_features(stored: Predictions, layer: str) -> ViewFeatures:
    """The :class:`ViewFeatures` kept in a descriptors run (float16 on disk, float32 here)."""
    return ViewFeatures(
        stored.probabilities.astype(np.float32), stored.polar, stored.azimuth, stored.network, stored.weights_id, layer
    )


def feature_runner(net: Network, layer: str) -> FeatureRunner | FileRunner:
    """The runner of a feature network that keeps ``layer``.

    Raises
    ------
    SettingsError
        ``layer`` is not one the network gives (a card's OpenVINO IR, TFLite or Keras file gives only its output).
    """
    runner = net.runner
    assert isinstance(runner, (FeatureRunner, FileRunner))
    if layer not in runner.layers:
        raise SettingsError(
            f"network {net.name!r} runs its file in {net.runtime} and gives only its output as features: "
            f'set layer = "logits" under [descriptor] (or bring an ONNX file or a timm or Hugging Face folder)'
        )
    return runner
