"""Classify rendered views: a :class:`Network` over view batches -> :class:`Predictions`."""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable, Generator, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .._files import write_npz_atomic
from ..errors import ViewvoteError
from ..networks import Network
from ..render import RenderBatch
from ..settings import DEFAULT_BATCH_SIZE, DEFAULT_PREFETCH
from ..views import View


@dataclass
class Predictions:
    """Per-image class probabilities of one network.

    Attributes
    ----------
    probabilities : (N, C) float32
        Softmax outputs; rows sum to 1.
    labels : tuple of str
        The C class names.
    network : str
        Registry name of the network.
    weights_id : str
        Identifies the weights used.
    azimuth, polar : (N,) float64
        View angles in degrees (NaN for images that are not views).
    azimuth_index, polar_index : (N,) int
        Grid coordinates of the views (-1 for other images).
    """

    probabilities: NDArray[np.float32]
    labels: tuple[str, ...]
    network: str
    weights_id: str = ""
    azimuth: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    polar: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    azimuth_index: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    polar_index: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.probabilities)

    @property
    def top1(self) -> NDArray[np.int64]:
        """(N,) int64 index of each image's most probable class."""
        return self.probabilities.argmax(axis=1)

    def top1_labels(self) -> list[str]:
        """Each image's most probable class name."""
        return [self.labels[i] for i in self.top1]

    def target_score(self, classes: Iterable[int]) -> NDArray[np.float64]:
        """(N,) float64 probability mass of the target ``classes`` per image."""
        return self.probabilities[:, list(classes)].sum(axis=1, dtype=np.float64)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write an ``.npz`` (probabilities, labels, view angles) atomically."""
        write_npz_atomic(
            path,
            probabilities=self.probabilities,
            labels=np.array(self.labels),
            network=np.array(self.network),
            weights_id=np.array(self.weights_id),
            azimuth=self.azimuth,
            polar=self.polar,
            azimuth_index=self.azimuth_index,
            polar_index=self.polar_index,
        )

    @classmethod
    def from_views(cls, probabilities: NDArray[np.float32], network: Network, views: Sequence[View]) -> Predictions:
        """The predictions of ``network`` on rendered ``views``.

        Parameters
        ----------
        probabilities : (N, C) float32
            One row per view, in the order of ``views``.
        network : Network
            Gives the class names, the network's name and its weights id.
        views : sequence of View
            The N views (their angles and grid coordinates are kept).
        """
        return cls.of_views(probabilities, network.labels, network.name, network.weights_id, views)

    @classmethod
    def of_views(
        cls, probabilities: NDArray[np.float32], labels: tuple[str, ...], network: str, weights_id: str, views: Sequence[View]
    ) -> Predictions:
        """:meth:`from_views` given the network's class names, name and weights id instead of the network."""
        return cls(
            probabilities,
            labels,
            network,
            weights_id,
            np.array([v.azimuth for v in views], np.float64),
            np.array([v.polar for v in views], np.float64),
            np.array([v.azimuth_index for v in views], np.int64),
            np.array([v.polar_index for v in views], np.int64),
        )

    @classmethod
    def of_images(cls, probabilities: NDArray[np.float32], labels: tuple[str, ...], network: str, weights_id: str) -> Predictions:
        """The predictions of plain images (not views: NaN angles, grid coordinates -1)."""
        n = len(probabilities)
        return cls(
            probabilities,
            labels,
            network,
            weights_id,
            np.full(n, np.nan),
            np.full(n, np.nan),
            np.full(n, -1, np.int64),
            np.full(n, -1, np.int64),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Predictions:
        """Read an ``.npz`` written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            return cls(
                z["probabilities"],
                tuple(str(s) for s in z["labels"]),
                str(z["network"]),
                str(z["weights_id"]),
                z["azimuth"],
                z["polar"],
                z["azimuth_index"],
                z["polar_index"],
            )


def classify_batches(
    network: Network,
    batches: Iterable[RenderBatch],
    batch_size: int = DEFAULT_BATCH_SIZE,
    on_batch: Callable[[int], None] | None = None,
    *,
    on_classified: Callable[[RenderBatch, NDArray[np.float32]], None] | None = None,
    prefetch: int = DEFAULT_PREFETCH,
) -> Predictions:
    """Run ``network`` over rendered view batches.

    Parameters
    ----------
    network : Network
    batches : iterable of RenderBatch
        E.g. :meth:`Renderer.iter_batches`; consumed lazily in the calling thread (which owns
        the OpenGL context), so memory stays bounded.
    batch_size : int
        Images per forward pass.
    on_batch : callable, optional
        Called with the number of views finished in each batch (for progress bars).
    on_classified : callable, optional
        Called with every render batch and its (b, C) scores once it is classified (checkpoints).
    prefetch : int
        Rendered batches that may wait for inference (:func:`iter_scores`); 0 renders and
        classifies one after the other.

    Returns
    -------
    Predictions
    """
    probs: list[NDArray[np.float32]] = []
    views: list[View] = []
    for batch, scores in iter_scores(network, batches, batch_size, prefetch):
        probs.append(scores)
        views += batch.views
        if on_batch is not None:
            on_batch(len(scores))
        if on_classified is not None:
            on_classified(batch, scores)
    probabilities = np.concatenate(probs) if probs else np.zeros((0, len(network.labels)), np.float32)
    return Predictions.from_views(probabilities, network, views)


def iter_scores(
    network: Network, batches: Iterable[RenderBatch], batch_size: int = DEFAULT_BATCH_SIZE, prefetch: int = DEFAULT_PREFETCH
) -> Generator[tuple[RenderBatch, NDArray[np.float32]], None, None]:
    """Yield each batch of ``batches`` with its (b, C) scores, in order, inferring while the next renders.

    The batches are produced (rendered) in the calling thread, and put on a queue of at most
    ``prefetch`` batches that one inference thread works through; the scores come back to the
    calling thread, which gets them between two renders. So rendering and inference overlap,
    everything the caller sees happens in its own thread, and at most ``prefetch + 2`` batches
    are in memory. An exception in either thread stops both and is raised here.

    Parameters
    ----------
    network : Network
    batches : iterable of RenderBatch
    batch_size : int
        Images per forward pass.
    prefetch : int
        Queue length; 0: infer each batch in the calling thread as it comes (no thread).

    Yields
    ------
    (RenderBatch, (b, C) float32)
    """
    if prefetch <= 0:
        for batch in batches:
            yield batch, _scores(network, batch, batch_size)
        return
    todo: queue.Queue[RenderBatch | None] = queue.Queue(maxsize=prefetch)
    done: queue.Queue[tuple[RenderBatch, NDArray[np.float32] | BaseException]] = queue.Queue()

    def infer() -> None:
        while (batch := todo.get()) is not None:
            try:
                done.put((batch, _scores(network, batch, batch_size)))
            except BaseException as exc:  # handed to the calling thread, which raises it
                done.put((batch, exc))
                return

    worker = threading.Thread(target=infer, name="viewvote-inference", daemon=True)
    worker.start()
    pending = 0
    try:
        for batch in batches:
            if not _put(todo, batch, worker):
                break  # the worker stopped: its exception is waiting in ``done``
            pending += 1
            while not done.empty():
                pending -= 1
                yield _result(done.get())
        while pending:
            pending -= 1
            yield _result(_get(done, worker))
    finally:
        _stop(todo, worker)


def _scores(network: Network, batch: RenderBatch, batch_size: int) -> NDArray[np.float32]:
    if not len(batch):
        return np.zeros((0, len(network.labels)), np.float32)
    return network.predict_proba(batch.images, batch_size)


def _put(todo: queue.Queue[RenderBatch | None], batch: RenderBatch, worker: threading.Thread) -> bool:
    """Queue ``batch`` for the worker, waiting while the queue is full; False if the worker has stopped."""
    while worker.is_alive():
        try:
            todo.put(batch, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def _get(
    done: queue.Queue[tuple[RenderBatch, NDArray[np.float32] | BaseException]], worker: threading.Thread
) -> tuple[RenderBatch, NDArray[np.float32] | BaseException]:
    """The next result, waiting for the worker (which always leaves one before it stops early)."""
    while True:
        try:
            return done.get(timeout=0.1)
        except queue.Empty:
            if not worker.is_alive() and done.empty():
                raise ViewvoteError("the inference thread stopped without a result") from None


def _result(item: tuple[RenderBatch, NDArray[np.float32] | BaseException]) -> tuple[RenderBatch, NDArray[np.float32]]:
    batch, scores = item
    if isinstance(scores, BaseException):
        raise scores
    return batch, scores


def _stop(todo: queue.Queue[RenderBatch | None], worker: threading.Thread) -> None:
    """Tell the worker to stop after its current batch, dropping the queued ones, and wait for it."""
    while True:
        try:
            todo.get_nowait()
        except queue.Empty:
            break
    if worker.is_alive():
        todo.put(None)
        worker.join()


def classify_images(
    network: Network, images: NDArray[np.uint8] | list[NDArray[np.uint8]], batch_size: int = DEFAULT_BATCH_SIZE
) -> Predictions:
    """Classify plain images (photos, negatives): (N, H, W, 3) uint8 or a list of RGB arrays."""
    return Predictions.of_images(network.predict_proba(images, batch_size), network.labels, network.name, network.weights_id)
