"""The one classification path: the views of a model classified by a network, through a result store.

:class:`ViewClassifier` is what :func:`viewvote.classify_model`, :func:`viewvote.evaluate_model`,
the app's jobs and studies call. Given a :class:`~viewvote.store.ResultStore` it looks the views
up under their cache key (the model files' sha256 and up axis, the view sphere, the render
settings, the network and its weights id) and reads them back; on a miss it renders, classifies,
and stores the predictions (with thumbnails of the views). Without a store it renders and
classifies and writes nothing, except the checkpoint of a run given an ``out_dir``: after every
batch of views the predictions so far are written there, so an interrupted run resumes.

Networks are built and the OpenGL context is created only when something must be computed, so
a classification served by the store costs neither.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from .._clock import process_age_s
from .._files import NpzRowWriter, files_sha256
from ..aggregate.votes import VOTES
from ..classify.loop import FIRST_BATCH, render_and_score
from ..classify.scores import Predictions, classify_images
from ..errors import SettingsError, ViewvoteError
from ..model.image_limits import DEFAULT_LIMITS, ImageLimits
from ..model.model3d import Model3D, load_model, model_sha256
from ..model.photos import NegativeImages, list_negative_files, load_negative_images
from ..model.pointcloud import DEFAULT_MAX_POINTS
from ..networks import Network, get_network_spec
from ..networks.choice import NetworkChoice, NetworkInput
from ..references.features import FeatureRunner, feature_network
from ..render import RenderBatch, Renderer, RenderSettings, save_views
from ..render.renderer import borrowed_renderer
from ..settings import (
    DEFAULT_AGGREGATION,
    DEFAULT_BATCH_SIZE,
    DEFAULT_PREFETCH,
    DEFAULT_RUNTIME,
    DEFAULT_UP,
    AggregationName,
    ProgressCallback,
)
from ..store import ResultStore, RunRecord, cache_key
from ..views import View, ViewSphere
from .checkpoint import Checkpoint
from .image_set import ImageSet

STAGE = "render+classify"
"""The progress stage of rendering and classifying views (counted in views)."""

THUMBNAIL = 112
"""Side of the stored thumbnails of views, pixels."""

ModelInput = str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | Model3D
"""A model file, the files of one model's parts, or a loaded :class:`Model3D`."""

StoreInput = ResultStore | str | os.PathLike[str]
"""An open result store or the path of one (opened and closed by the user of it)."""


class ModelSource:
    """A 3D model identified by its files' hash, loaded only when its views must be rendered.

    Parameters
    ----------
    model : path, list of paths (parts of one model), or Model3D
    up : str
        The files' up axis (see :func:`viewvote.model.model3d.load_model`); a Model3D keeps its own.
    max_points : int
        Point clouds larger than this are voxel-downsampled when loaded (see
        :func:`~viewvote.model.model3d.load_model`); part of the views' cache key when not the default.
    textures : ImageLimits
        The largest texture and what a larger one gets when loaded (see
        :func:`~viewvote.model.model3d.load_model`); part of the views' cache key when not the default.
    package_paths : sequence of path
        Folders a URDF's ``package://`` URIs resolve against (see :func:`~viewvote.model.model3d.load_model`);
        the mesh files found are in the hash.
    """

    def __init__(
        self,
        model: ModelInput,
        up: str = DEFAULT_UP,
        max_points: int = DEFAULT_MAX_POINTS,
        textures: ImageLimits = DEFAULT_LIMITS,
        package_paths: Sequence[str | os.PathLike[str]] = (),
    ) -> None:
        self._sha256: str | None = None
        self.max_points = max_points
        self.textures = textures
        self.package_paths = tuple(os.fspath(p) for p in package_paths)
        self.load_s = 0.0
        """Seconds loading the model took (0 for a Model3D given)."""
        if isinstance(model, Model3D):
            self._model: Model3D | None = model
            self.paths, self.up = model.source, model.up
            self.textures = DEFAULT_LIMITS  # a loaded model is used as it is
        else:
            self._model = None
            self.paths = (os.fspath(model),) if isinstance(model, (str, os.PathLike)) else tuple(os.fspath(p) for p in model)
            self.up = up

    @property
    def sha256(self) -> str:
        """SHA-256 of the model's files (:func:`~viewvote.model.model3d.model_sha256`), read once."""
        if self._sha256 is None:
            self._sha256 = self._model.sha256 if self._model is not None else model_sha256(self.paths, self.package_paths)
        return self._sha256

    @property
    def name(self) -> str:
        """The model's files, comma-separated."""
        return ", ".join(self.paths)

    @property
    def loaded(self) -> bool:
        return self._model is not None

    def load(self) -> Model3D:
        """The model (loaded on the first call, which :attr:`load_s` times)."""
        if self._model is None:
            start = time.perf_counter()
            self._model = load_model(
                self.paths,
                up=self.up,
                max_points=self.max_points,
                sha256=self._sha256,
                max_texture_mp=self.textures.max_texture_mp,
                oversize=self.textures.oversize,
                package_paths=self.package_paths,
            )
            self.load_s = time.perf_counter() - start
        return self._model

    def summary(self) -> dict[str, object]:
        """Files, hash, up axis, vertex and face counts, texture flag (``result.json``'s ``model``)."""
        mesh = self.load()
        return {
            "source": list(mesh.source),
            "sha256": mesh.sha256,
            "up": mesh.up,
            "n_vertices": mesh.n_vertices,
            "n_faces": mesh.n_faces,
            "textured": mesh.is_textured,
        }


def job_stage(network: NetworkInput, source: ModelSource) -> str:
    """``'<network>: <first file name>'``: the progress stage of one model's views in a multi-model job."""
    name = NetworkChoice.of(network).name
    return f"{name}: {Path(source.paths[0]).name if source.paths else 'model'}"


@dataclass
class ClassifiedViews:
    """Every view of one model classified by one network, and where the store keeps them.

    Attributes
    ----------
    source : ModelSource
    predictions : Predictions
        (N, C) probabilities of the N views.
    sphere : ViewSphere
    render : RenderSettings
        As rendered (the image size resolved).
    run : RunRecord or None
        The store's views run (None without a store).
    computed : bool
        True when rendered and classified now, False when read from the store.
    thumbnail_file : Path or None
        The store's thumbnails of the views (None without a store).
    timings : dict
        Seconds: ``network_s`` (building the network), ``load_s``, ``render_classify_s``; ``first_view_s``:
        from the start of the process to its first rendered views (Linux).
    """

    source: ModelSource
    predictions: Predictions
    sphere: ViewSphere
    render: RenderSettings
    run: RunRecord | None
    computed: bool
    thumbnail_file: Path | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def stored_run(self) -> RunRecord:
        """:attr:`run`, for views classified through a store."""
        if self.run is None:
            raise ViewvoteError(f"the views of {self.source.name} were classified without a result store")
        return self.run

    def image_set(self) -> ImageSet:
        """These views as an :class:`ImageSet` (they must have been classified through a store)."""
        return ImageSet(self.source.name, self.predictions, self.stored_run, self.computed, self.thumbnail_file)

    def model_summary(self) -> dict[str, object]:
        """The model's ``result.json`` summary: from the stored run when there, else from the loaded model."""
        stored = (self.run.result or {}).get("model") if self.run is not None and not self.source.loaded else None
        if isinstance(stored, dict):
            return {**stored, "source": list(self.source.paths)}
        return self.source.summary()


def resolve_render(render: RenderSettings | None, input_size: int) -> RenderSettings:
    """``render`` (default settings) with the image size set to the network's ``input_size`` when unset."""
    return (render or RenderSettings()).sized(input_size)


def views_key(
    source: ModelSource, sphere: ViewSphere, render: RenderSettings, network: str, weights_id: str
) -> tuple[str, dict[str, Any]]:
    """The cache key of a model's views and the settings stored with them.

    Parameters
    ----------
    source : ModelSource
        Gives the files' sha256 and the up axis.
    sphere, render : ViewSphere, RenderSettings
        ``render`` with its size resolved (:func:`resolve_render`).
    network, weights_id : str
        The classifier (see :meth:`ViewClassifier.weights_id`).

    Returns
    -------
    key : str
        64 hex characters (:func:`viewvote.store.cache_key`).
    settings : dict
        ``{'views', 'render', 'up'}``: the run's ``settings`` (and ``max_points`` and ``textures``
        when not the defaults, so that the keys of default loads stay as they were).
    """
    settings: dict[str, Any] = {"views": sphere.to_dict(), "render": render.to_dict(), "up": source.up}
    if source.max_points != DEFAULT_MAX_POINTS:
        settings["max_points"] = source.max_points
    if source.textures != DEFAULT_LIMITS:
        settings["textures"] = dataclasses.asdict(source.textures)
    return cache_key("views", source.sha256, settings, network, weights_id), settings


def views_record(
    source: ModelSource,
    predictions: Predictions,
    settings: Mapping[str, Any],
    weights_id: str,
    model_summary: Mapping[str, object],
    duration_s: float,
) -> dict[str, Any]:
    """The store's fields of a computed views run (:meth:`ResultStore.put_predictions`' keywords).

    Parameters
    ----------
    source : ModelSource
        Gives the run's ``model_path`` and ``model_sha256``.
    predictions : Predictions
        Gives the network, and the majority and soft labels kept in the run's ``result``.
    settings : mapping
        As :func:`views_key` returns them.
    weights_id : str
    model_summary : mapping
        :meth:`ModelSource.summary` of the loaded model.
    duration_s : float
        Seconds it took to compute.
    """
    return {
        "kind": "views",
        "model_path": source.name,
        "model_sha256": source.sha256,
        "settings": dict(settings),
        "network": predictions.network,
        "weights_id": weights_id,
        "duration_s": duration_s,
        "result": {
            "label": VOTES[DEFAULT_AGGREGATION](predictions).label,
            **{name: VOTES[name](predictions).label for name in (AggregationName.MAJORITY, AggregationName.SOFT)},
            "model": dict(model_summary),
        },
    }


def photos_key(files: Sequence[Path], network: str, weights_id: str) -> tuple[str, dict[str, Any], str]:
    """``(key, config, content hash)`` of a set of photo files classified by ``network``.

    A set is identified by its files' bytes, their names and the network's preprocessing.
    """
    config = {"files": [f.name for f in files], "preprocessing": get_network_spec(network).preprocessing.to_dict()}
    content = files_sha256(files)
    return cache_key("negatives", content, config, network, weights_id), config, content


def render_and_classify(
    model: Model3D,
    network: Network,
    views: Sequence[View],
    render: RenderSettings,
    *,
    renderer: Renderer,
    batch_size: int = DEFAULT_BATCH_SIZE,
    checkpoint: Checkpoint | None = None,
    progress: ProgressCallback | None = None,
    on_render: Callable[[RenderBatch], None] | None = None,
    prefetch: int = DEFAULT_PREFETCH,
) -> NDArray[np.float32]:
    """The full run: every one of ``views`` through :func:`~viewvote.classify.loop.render_and_score`, checkpointed.

    Parameters
    ----------
    model, network, views, render
        What to render with which settings, and the classifier.
    renderer : Renderer
        Used from the calling thread only (it owns the OpenGL context).
    batch_size : int
        Views per render batch and forward pass (the first batch of a run: :data:`~viewvote.classify.loop.FIRST_BATCH`).
    checkpoint : Checkpoint, optional
        Resume from the probabilities saved there, and append every batch's to it.
    progress : callable, optional
        ``progress('render+classify', done, total)``, before the first batch and after each.
    on_render : callable, optional
        Called with every :class:`RenderBatch` as it is rendered, before it is classified.
    prefetch : int
        Rendered batches that may wait for inference (see :func:`viewvote.classify.iter_scores`).

    Returns
    -------
    (N, C) float32
        One row per view, in the order of ``views``.
    """
    done = checkpoint.read()[: len(views)] if checkpoint is not None else np.zeros((0, len(network.labels)), np.float32)
    chunks = [done]
    finished = len(done)
    if progress:
        progress(STAGE, finished, len(views))

    def keep(_batch: RenderBatch, scores: NDArray[np.float32]) -> bool:
        nonlocal finished
        if checkpoint is not None:
            checkpoint.append(finished, scores)
        chunks.append(scores)
        finished += len(scores)
        if progress:
            progress(STAGE, finished, len(views))
        return False

    # A run from the first view starts with a short batch, so that inference starts sooner;
    # the later batches start at the same views in a resumed run (its shards line up).
    render_and_score(
        model,
        network,
        views[finished:],
        render,
        keep,
        renderer=renderer,
        batch_size=batch_size,
        first_batch=min(FIRST_BATCH, batch_size) if finished == 0 else 0,
        on_render=on_render,
        prefetch=prefetch,
    )
    return np.concatenate(chunks)


def thumbnails_of(batch: RenderBatch, side: int = THUMBNAIL) -> NDArray[np.uint8]:
    """(B, side, side, 3) uint8 Lanczos-downscaled copies of a batch's images."""
    from PIL import Image

    return np.stack([np.asarray(Image.fromarray(im).resize((side, side), Image.Resampling.LANCZOS)) for im in batch.images])


class ViewClassifier:
    """Classifies the views of models, through a result store when given one.

    Parameters
    ----------
    store : ResultStore or path, optional
        Read predictions back from it and store new ones (a path is opened here and closed by
        :meth:`close`). None: compute everything, store nothing.
    renderer : Renderer, optional
        Reused for every model (else one is created on the first miss and released by :meth:`close`).
    weights : mapping, optional
        Network name -> weights file, for networks given by name rather than as a
        :class:`~viewvote.networks.choice.NetworkChoice`.
    runtime : str
        Inference runtime of the networks given by name (see :mod:`viewvote.networks.runtimes`).
    batch_size : int
        Views per render batch and forward pass.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Use it as a context manager (or call :meth:`close`)::

        with ViewClassifier("viewvote.db") as classifier:
            views = classifier.classify(ModelSource("mug.obj"), "efficientnet_lite0", ViewSphere())
    """

    def __init__(
        self,
        store: StoreInput | None = None,
        *,
        renderer: Renderer | None = None,
        weights: Mapping[str, str | os.PathLike[str]] | None = None,
        runtime: str = DEFAULT_RUNTIME,
        batch_size: int = DEFAULT_BATCH_SIZE,
        progress: ProgressCallback | None = None,
    ) -> None:
        self._stack = ExitStack()
        self.store: ResultStore | None = None
        if store is not None:
            self.store = store if isinstance(store, ResultStore) else self._stack.enter_context(ResultStore(store))
        self._given_renderer = renderer
        self._renderer: Renderer | None = None
        self._choices: dict[str | Network, NetworkChoice] = {}
        self._networks: dict[NetworkChoice, Network] = {}
        self._feature_networks: dict[tuple[str, str | os.PathLike[str] | None], Network] = {}
        self._decoded: dict[str, NegativeImages] = {}
        """Decoded negative photo sets by name: several networks decode a folder once."""
        self.weights = dict(weights or {})
        self.runtime = runtime
        self.batch_size = batch_size
        self.progress = progress

    @property
    def result_store(self) -> ResultStore:
        """The store, for work that cannot be done without one."""
        if self.store is None:
            raise SettingsError("this needs a result store: create the ViewClassifier with a store")
        return self.store

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the renderer this object created and close the store it opened (idempotent)."""
        self._stack.close()
        self._renderer = None

    # -- what a classification needs, made on first use ----------------------------------------

    def choice(self, network: NetworkInput) -> NetworkChoice:
        """``network`` as a :class:`~viewvote.networks.choice.NetworkChoice`; a name gets this one's weights and runtime."""
        if isinstance(network, NetworkChoice):
            return network
        if network not in self._choices:
            self._choices[network] = NetworkChoice.named(network, self.weights, self.runtime)
        return self._choices[network]

    def network(self, network: NetworkInput) -> Network:
        """The built network (a choice is built once)."""
        choice = self.choice(network)
        if choice not in self._networks:
            self._networks[choice] = choice.build(self.progress)
        return self._networks[choice]

    def labels(self, network: NetworkInput) -> tuple[str, ...]:
        """The network's class names (without building it)."""
        return self.choice(network).labels

    def input_size(self, network: NetworkInput) -> int:
        """The network's input image side, pixels (without building it)."""
        return self.choice(network).input_size

    def weights_id(self, network: NetworkInput) -> str:
        """The weights id under which the network's predictions are stored (without building it, once).

        The rule is :func:`~viewvote.networks.registry.weights_id_for`, as :func:`~viewvote.networks.get_network`'s.
        """
        return self.choice(network).weights_id

    def renderer(self) -> Renderer:
        """The renderer (the given one, or one created now and released by :meth:`close`)."""
        if self._renderer is None:
            self._renderer = self._stack.enter_context(borrowed_renderer(self._given_renderer))
        return self._renderer

    def stage_progress(self, stage: str) -> ProgressCallback | None:
        """The progress callback with every report renamed to ``stage``."""
        progress = self.progress
        if progress is None or stage == STAGE:
            return progress
        return lambda _stage, done, total: progress(stage, done, total)

    # -- the classification --------------------------------------------------------------------

    def classify(
        self,
        source: ModelSource | ModelInput,
        network: NetworkInput,
        sphere: ViewSphere | None = None,
        render: RenderSettings | None = None,
        *,
        stage: str = STAGE,
        out_dir: str | os.PathLike[str] | None = None,
        save_views: bool = False,
        on_render: Callable[[RenderBatch], None] | None = None,
    ) -> ClassifiedViews:
        """Every view of ``source`` classified by ``network``: read from the store, or rendered and classified.

        Parameters
        ----------
        source : ModelSource, path(s) or Model3D
        network : NetworkChoice, str or Network
        sphere : ViewSphere, optional
            Default: the paper's 60 x 7 = 420 views.
        render : RenderSettings, optional
            The image size defaults to the network's input size.
        stage : str
            The progress stage reported while rendering and classifying.
        out_dir : path, optional
            Checkpoint there after every batch, so that an interrupted run resumes.
        save_views : bool
            Also write every view as a PNG under ``out_dir/views`` (rendered again on a store hit).
        on_render : callable, optional
            Called with every :class:`RenderBatch` before it is classified (not on a store hit).
        """
        source = source if isinstance(source, ModelSource) else ModelSource(source)
        if self.store is None:
            source.load()  # needed anyway; its hash comes with it
        sphere = sphere or ViewSphere()
        choice = self.choice(network)
        render = resolve_render(render, choice.input_size)
        weights_id = choice.weights_id
        key, settings = views_key(source, sphere, render, choice.name, weights_id)
        checkpoint = Checkpoint(Path(out_dir) / f".checkpoint-{key[:16]}", len(choice.labels)) if out_dir else None
        views_dir = Path(out_dir) / "views" if out_dir is not None and save_views else None
        timings: dict[str, float] = {}

        def compute() -> tuple[Predictions, dict[str, Any]]:
            views = sphere.views()
            # streamed into the store as the views render; a resumed run lacks the first views' and keeps none
            thumbs = (
                NpzRowWriter(self.store.thumbnails_path(key), "thumbnails", (len(views), THUMBNAIL, THUMBNAIL, 3), np.uint8)
                if self.store is not None
                else None
            )
            with thumbs or nullcontext():
                predictions, steps = self._compute(
                    source,
                    choice,
                    views,
                    render,
                    stage=stage,
                    checkpoint=checkpoint,
                    views_dir=views_dir,
                    on_render=on_render,
                    thumbs=thumbs,
                )
            timings.update(steps)
            record = views_record(source, predictions, settings, weights_id, source.summary(), sum(timings.values()))
            return predictions, record

        predictions, run, computed = self._stored_or_computed(key, compute, self.store)
        if computed and checkpoint is not None:
            checkpoint.remove()
        if not computed and views_dir is not None:
            self._write_views(source, sphere, render, views_dir)
        thumbnail_file = self._thumbnail_file(key) if run is not None else None
        return ClassifiedViews(source, predictions, sphere, render, run, computed, thumbnail_file, timings)

    def feature_network(self, network: NetworkInput) -> Network:
        """The network with a :class:`~viewvote.references.features.FeatureRunner` (torch), built once."""
        choice = self.choice(network)
        key = (choice.name, choice.weights)  # torch whatever the runtime: one per network and weights file
        if key not in self._feature_networks:
            given = choice.network
            built = given if isinstance(given, Network) and isinstance(given.runner, FeatureRunner) else None
            self._feature_networks[key] = built or feature_network(choice.name, weights=choice.weights)
        return self._feature_networks[key]

    def classify_photos(
        self, source: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], network: NetworkInput
    ) -> ImageSet:
        """The predictions of a set of images (negative photos), through the store (decoded and classified on a miss).

        The set is identified by the bytes of its files; files that do not decode are kept in the
        run's settings (``failed``) and reported again on a hit. A set decoded for one network is
        kept by this classifier for the next. Without a store it raises :class:`SettingsError`.

        Parameters
        ----------
        source : folder or list of image files
        network : NetworkChoice, str or Network
        """
        store = self.result_store  # photos are classified only through a store
        files = list_negative_files(source)
        name = os.fspath(source) if isinstance(source, (str, os.PathLike)) else "images"
        choice = self.choice(network)
        weights_id = choice.weights_id
        key, config, content = photos_key(files, choice.name, weights_id)

        def compute() -> tuple[Predictions, dict[str, Any]]:
            negatives = self._decoded[name] = self._decoded.get(name) or load_negative_images(source)
            start = time.perf_counter()
            predictions = classify_images(self.network(choice), negatives.images)
            stage = self.stage_progress(f"{choice.name}: negatives")
            if stage:
                stage("", len(negatives), len(negatives))
            record = {
                "kind": "negatives",
                "model_path": name,
                "model_sha256": content,
                "settings": {**config, "paths": list(negatives.paths), "failed": [list(f) for f in negatives.failed]},
                "network": choice.name,
                "weights_id": weights_id,
                "duration_s": time.perf_counter() - start,
            }
            return predictions, record

        predictions, run, computed = self._stored_or_computed(key, compute, store)
        assert run is not None  # stored: there is a store
        return ImageSet.of_photos(name, predictions, run, computed)

    @staticmethod
    def _stored_or_computed(
        key: str, compute: Callable[[], tuple[Predictions, dict[str, Any]]], store: ResultStore | None
    ) -> tuple[Predictions, RunRecord | None, bool]:
        """``(predictions, run, computed)``: read from ``store`` under ``key``, else ``compute()``d and stored there.

        ``compute`` returns the predictions and the run's fields (:meth:`ResultStore.put_predictions`'
        keywords); without a store nothing is read or kept (``run`` is None).
        """
        hit = store.get_predictions(key) if store is not None else None
        if hit is not None:
            return hit[1], hit[0], False
        predictions, record = compute()
        run = store.put_predictions(key, predictions, **record) if store is not None else None
        return predictions, run, True

    def _compute(
        self,
        source: ModelSource,
        choice: NetworkChoice,
        views: Sequence[View],
        render: RenderSettings,
        *,
        stage: str,
        checkpoint: Checkpoint | None,
        views_dir: Path | None,
        on_render: Callable[[RenderBatch], None] | None,
        thumbs: NpzRowWriter | None,
    ) -> tuple[Predictions, dict[str, float]]:
        """Build the network, load the model, render and classify ``views`` (thumbnails to ``thumbs``): (predictions, timings)."""
        clock, timings = time.perf_counter(), {}  # seconds per step
        net = self.network(choice)
        timings["network_s"] = time.perf_counter() - clock
        model = source.load()
        timings["load_s"] = source.load_s

        def each_batch(batch: RenderBatch) -> None:
            if "first_view_s" not in timings and (age := process_age_s()) is not None:
                timings["first_view_s"] = age  # from the start of the process (the command) to its first rendered views
            if views_dir is not None:
                save_views(batch.views, batch.images, views_dir)
            if thumbs is not None:
                thumbs.append(thumbnails_of(batch))
            if on_render is not None:
                on_render(batch)

        clock = time.perf_counter()
        probabilities = render_and_classify(
            model,
            net,
            views,
            render,
            renderer=self.renderer(),
            batch_size=self.batch_size,
            checkpoint=checkpoint,
            progress=self.stage_progress(stage),
            on_render=each_batch,
        )
        timings["render_classify_s"] = time.perf_counter() - clock
        return Predictions.from_views(probabilities, net, views), timings

    def _thumbnail_file(self, key: str) -> Path | None:
        return self.store.thumbnails_path(key) if self.store is not None else None

    def _write_views(self, source: ModelSource, sphere: ViewSphere, render: RenderSettings, folder: Path) -> None:
        """Render the views again only to write them as PNG files (a store hit with ``save_views``)."""
        for batch in self.renderer().iter_batches(source.load(), sphere.views(), render, batch_size=self.batch_size):
            save_views(batch.views, batch.images, folder)
