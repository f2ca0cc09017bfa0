"""The units of work of a study and how a worker runs them.

A :class:`ViewsTask` is one (model, network, view sphere, render settings): render every view and
classify it, returning the (N, C) probabilities. A :class:`PhotosTask` classifies a set of
negative photos with one network. Both carry their result store key, computed by the client
exactly as :class:`~viewvote.pipeline.ViewClassifier` computes it, so a study finds what
``classify --store`` or ``evaluate`` stored and the other way round.

Workers need no shared file system: a task travels with the bytes of its files
(:class:`FileBundle`, scattered once per model by the client), which the worker writes into a
temporary folder, loads, and removes. Each worker process keeps one OpenGL context per thread
and each network it has built (:class:`WorkerState`), so a network is loaded once per worker,
not once per task; under Dask the state lives in ``StudyWorkerPlugin``.

Errors that come from the input (a model file that does not load, weights that are missing)
are returned in :attr:`TaskOutput.error` and recorded; anything else is raised, and Dask runs
the task again elsewhere.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import socket
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._files import file_sha256
from ..classify.scores import classify_images
from ..errors import ViewvoteError
from ..model.archive import materialize
from ..model.image_limits import DEFAULT_LIMITS, ImageLimits
from ..model.model3d import load_model, source_files
from ..model.photos import load_negative_images
from ..networks import Network
from ..networks.runtimes import num_threads
from ..pipeline.classifier import render_and_classify
from ..render import Renderer, RenderSettings
from ..settings import DEFAULT_BATCH_SIZE, DEFAULT_PREFETCH
from ..views import ViewSphere
from .spec import StudyNetwork

PLUGIN_NAME = "viewvote-study"
"""The name of ``StudyWorkerPlugin`` on the workers."""


@dataclass(frozen=True)
class FileBundle:
    """The bytes of a set of files with their paths relative to one root (what a worker writes back out).

    Attributes
    ----------
    files : tuple of (str, bytes)
        ``(relative path, content)``; relative to the deepest folder holding all files, so an
        OBJ finds its MTL and textures where it names them.
    entries : tuple of str
        The relative paths of the files the task opens (a model's parts, the photos), in order.
    """

    files: tuple[tuple[str, bytes], ...]
    entries: tuple[str, ...]

    @classmethod
    def of_files(cls, entries: Sequence[str | os.PathLike[str]], extra: Sequence[Path] = ()) -> FileBundle:
        """A bundle of ``entries`` and the files they need (``extra``: an OBJ's MTL and textures)."""
        paths = [Path(p).resolve() for p in entries]
        everything = list(dict.fromkeys([*paths, *(Path(p).resolve() for p in extra)]))
        root = Path(os.path.commonpath([p.parent for p in everything]))
        return cls(
            tuple((p.relative_to(root).as_posix(), p.read_bytes()) for p in everything),
            tuple(p.relative_to(root).as_posix() for p in paths),
        )

    @classmethod
    def of_model(cls, paths: Sequence[str | os.PathLike[str]]) -> FileBundle:
        """The bundle of a model's files (:func:`~viewvote.model.model3d.source_files`; archive members extracted)."""
        files = [materialize(p) for p in paths]
        return cls.of_files(files, source_files(files))

    @property
    def n_bytes(self) -> int:
        return sum(len(data) for _, data in self.files)

    def write(self, folder: Path) -> list[Path]:
        """Write the files under ``folder``; returns the paths of :attr:`entries` there."""
        for relative, data in self.files:
            path = folder / relative
            if not path.resolve().is_relative_to(folder.resolve()):
                raise ViewvoteError(f"{relative}: a bundled file outside its folder")
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        return [folder / relative for relative in self.entries]


@dataclass(frozen=True)
class ViewsTask:
    """Render and classify every view of one model with one network.

    Attributes
    ----------
    key : str
        The result store's cache key (:func:`~viewvote.pipeline.classifier.views_key`).
    model : str
        The study's name of the model (an object or a negative model).
    sha256, up : str
        The model files' hash and up axis.
    network : StudyNetwork
    views : ViewSphere
    render : RenderSettings
        With the image size resolved.
    batch_size : int
        Views per render batch and forward pass.
    textures : ImageLimits
        The largest texture of the model and what a larger one gets (the study's ``[textures]``).
    """

    key: str
    model: str
    sha256: str
    up: str
    network: StudyNetwork
    views: ViewSphere
    render: RenderSettings
    batch_size: int = DEFAULT_BATCH_SIZE
    textures: ImageLimits = DEFAULT_LIMITS


@dataclass(frozen=True)
class PhotosTask:
    """Classify a set of negative photos with one network.

    Attributes
    ----------
    key : str
        The result store's cache key (:func:`~viewvote.pipeline.classifier.photos_key`).
    network : StudyNetwork
    paths : tuple of str
        The photos' paths on the client (recorded with the run).
    """

    key: str
    network: StudyNetwork
    paths: tuple[str, ...]


@dataclass
class TaskOutput:
    """What a task returns to the client.

    Attributes
    ----------
    key : str
        The task's store key.
    probabilities : (N, C) float32 or None
        None when the task failed.
    error : str or None
        The one-line reason of a failure caused by the input.
    model_summary : dict
        Views: the loaded model's files, hash, vertex and face counts.
    failed : list of (str, str)
        Photos: ``(client path, reason)`` of the files that do not decode.
    paths : list of str
        Photos: the client paths of the decoded photos, in the order of the rows.
    duration_s : float
        Seconds the task ran on the worker.
    worker : str
        Where it ran (``host:pid``).
    """

    key: str
    probabilities: NDArray[np.float32] | None = None
    error: str | None = None
    model_summary: dict[str, Any] = field(default_factory=dict)
    failed: list[tuple[str, str]] = field(default_factory=list)
    paths: list[str] = field(default_factory=list)
    duration_s: float = 0.0
    worker: str = ""
    built_network: bool = False
    """Whether this task built its network (a worker builds each network once)."""
    peak_rss_mb: float = field(default_factory=lambda: peak_rss_mb())
    """The worker process's peak resident memory when the task ended, MiB."""


def worker_prefetch() -> int:
    """Rendered batches that may wait for inference on this worker: none on a worker of one thread.

    Rendering overlapped with inference keeps two cores busy; a worker given one thread
    (``VIEWVOTE_THREADS=1``, as a local cluster of one worker per core gives each) renders and
    infers in turn, and the other workers fill the other cores.
    """
    return DEFAULT_PREFETCH if num_threads() > 1 else 0


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def worker_name() -> str:
    """``'host:pid'`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


class WorkerState:
    """What one worker process keeps between tasks: built networks and an OpenGL context per thread."""

    def __init__(self) -> None:
        self._networks: dict[StudyNetwork, Network] = {}
        self._renderers: dict[int, Renderer] = {}
        self._lock = threading.Lock()
        self._weights_dir: Path | None = None
        self.builds = 0
        """Networks built by this worker (a network is built once per worker)."""

    def network(self, network: StudyNetwork, weights: bytes | None = None) -> Network:
        """The built network (built on first use, with the weights file's bytes when it has one)."""
        with self._lock:
            if network not in self._networks:
                path = self._weights_file(network, weights) if network.weights is not None else None
                self._networks[network] = network.choice(path).build()
                self.builds += 1
            return self._networks[network]

    def _weights_file(self, network: StudyNetwork, weights: bytes | None) -> Path:
        """The weights file on this worker: the client's path when readable, else its bytes written here."""
        assert network.weights is not None
        client = Path(network.weights)
        if weights is None:
            return client
        if self._weights_dir is None:
            self._weights_dir = Path(tempfile.mkdtemp(prefix="viewvote-weights-"))
        path = self._weights_dir / hashlib.sha256(weights).hexdigest()[:16] / client.name  # the name is part of its weights id
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(weights)
        return path

    def renderer(self) -> Renderer:
        """This thread's renderer (its OpenGL context is current in the thread that made it)."""
        ident = threading.get_ident()
        with self._lock:
            if ident not in self._renderers:
                self._renderers[ident] = Renderer()
            return self._renderers[ident]

    def close(self) -> None:
        """Release the renderers and remove the written weights files."""
        with self._lock:
            for renderer in self._renderers.values():
                renderer.release()
            self._renderers.clear()
            self._networks.clear()
            if self._weights_dir is not None:
                shutil.rmtree(self._weights_dir, ignore_errors=True)
                self._weights_dir = None


def current_state() -> WorkerState:
    """The state that this Dask worker's ``StudyWorkerPlugin`` keeps."""
    from distributed import get_worker  # imported here: distributed takes 0.4 s to import, and only workers need it

    try:
        state = getattr(get_worker().plugins.get(PLUGIN_NAME), "state", None)
    except ValueError:  # not inside a worker
        state = None
    if not isinstance(state, WorkerState):
        raise ViewvoteError("a study task outside a Dask worker with the study plugin needs the WorkerState to use")
    return state


def _failure(key: str, exc: BaseException, start: float) -> TaskOutput:
    return TaskOutput(
        key,
        error=f"{type(exc).__name__}: {exc}" if not isinstance(exc, ViewvoteError) else str(exc),
        duration_s=time.perf_counter() - start,
        worker=worker_name(),
    )


def run_views_task(
    task: ViewsTask, bundle: FileBundle, weights: bytes | None = None, state: WorkerState | None = None
) -> TaskOutput:
    """Render and classify the views of ``task`` (on a worker, or in process).

    Parameters
    ----------
    task : ViewsTask
    bundle : FileBundle
        The model's files.
    weights : bytes, optional
        The network's weights file, when it has one and the worker cannot read the client's path.
    state : WorkerState, optional
        Default: this worker's (:func:`current_state`).

    Returns
    -------
    TaskOutput
        With (N, C) float32 probabilities, one row per view of ``task.views.views()``.
    """
    start = time.perf_counter()
    state = state or current_state()
    builds = state.builds
    try:
        network = state.network(task.network, weights)
        with tempfile.TemporaryDirectory(prefix="viewvote-model-") as folder:
            paths = bundle.write(Path(folder))
            limits = task.textures
            model = load_model(
                paths, up=task.up, sha256=task.sha256, max_texture_mp=limits.max_texture_mp, oversize=limits.oversize
            )
        probabilities = render_and_classify(
            model,
            network,
            task.views.views(),
            task.render,
            renderer=state.renderer(),
            batch_size=task.batch_size,
            prefetch=worker_prefetch(),
        )
    except (ViewvoteError, OSError) as exc:
        return _failure(task.key, exc, start)
    summary = {
        "source": list(bundle.entries),
        "sha256": model.sha256,
        "up": model.up,
        "n_vertices": model.n_vertices,
        "n_faces": model.n_faces,
        "textured": model.is_textured,
    }
    duration, built = time.perf_counter() - start, state.builds > builds
    return TaskOutput(
        task.key, probabilities, model_summary=summary, duration_s=duration, worker=worker_name(), built_network=built
    )


def run_photos_task(
    task: PhotosTask, bundle: FileBundle, weights: bytes | None = None, state: WorkerState | None = None
) -> TaskOutput:
    """Decode and classify the photos of ``task``; rows in the order of the decoded files."""
    start = time.perf_counter()
    state = state or current_state()
    try:
        network = state.network(task.network, weights)
        with tempfile.TemporaryDirectory(prefix="viewvote-photos-") as folder:
            written = bundle.write(Path(folder))
            client_of = {os.fspath(w): c for w, c in zip(written, task.paths, strict=True)}
            images = load_negative_images(written)
        probabilities = classify_images(network, images.images).probabilities
    except (ViewvoteError, OSError) as exc:
        return _failure(task.key, exc, start)
    return TaskOutput(
        task.key,
        probabilities,
        failed=[(client_of.get(p, p), reason) for p, reason in images.failed],
        paths=[client_of.get(p, p) for p in images.paths],
        duration_s=time.perf_counter() - start,
        worker=worker_name(),
    )


def photo_bundle(paths: Sequence[str]) -> FileBundle:
    """The photos' bytes, each under a numbered name (two folders may hold files of one name)."""
    files = tuple((f"{i:05d}_{Path(p).name}", Path(p).read_bytes()) for i, p in enumerate(paths))
    return FileBundle(files, tuple(name for name, _ in files))


def weights_bytes(network: StudyNetwork) -> bytes:
    """The bytes of a network's weights file (empty for a network without one)."""
    return Path(network.weights).read_bytes() if network.weights is not None else b""


def weights_digest(network: StudyNetwork) -> str | None:
    """The weights file's sha256, which keys its scattered bytes."""
    return file_sha256(network.weights) if network.weights is not None else None


@cache
def _plugin_class() -> type:
    from distributed.diagnostics.plugin import WorkerPlugin  # see current_state

    class StudyWorkerPlugin(WorkerPlugin):
        """Keeps a :class:`WorkerState` on each Dask worker, released when the worker closes."""

        name = PLUGIN_NAME

        def __init__(self) -> None:
            self.state: WorkerState | None = None  # made on the worker: the plugin travels pickled

        def setup(self, worker: Any) -> None:
            self.state = WorkerState()

        def teardown(self, worker: Any) -> None:
            if self.state is not None:
                self.state.close()

    return StudyWorkerPlugin


def study_worker_plugin() -> Any:
    """A Dask ``WorkerPlugin`` that keeps a :class:`WorkerState` on each worker (``client.register_plugin``)."""
    return _plugin_class()()
