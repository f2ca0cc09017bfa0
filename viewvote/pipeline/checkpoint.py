"""The checkpoint of an interrupted run: append-only shards of view probabilities.

A run with an ``out_dir`` writes the (b, C) float32 probabilities of every classified batch as
its own file, ``<out_dir>/.checkpoint-<key>/<first view index>.npy``, each atomically (written
to a temporary file, fsynced, renamed). Writing a batch costs O(batch) however long the run,
and a killed run leaves only whole shards. A resumed run reads the shards back in order, up to
the first gap or unreadable file, and goes on from the next view; the run's batches start at
the same views as before, so its probabilities are the same bits as those of a run that was
never interrupted.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._files import write_atomic

SHARD_DIGITS = 9
"""Digits of a shard's file name (its first view's index, zero-padded so names sort by index)."""


class Checkpoint:
    """The shards of one run's probabilities in ``folder``.

    Parameters
    ----------
    folder : Path
        ``<out_dir>/.checkpoint-<first 16 hex digits of the views' cache key>``.
    n_classes : int
        C, the network's number of classes: shards of another width are ignored.
    """

    def __init__(self, folder: Path, n_classes: int) -> None:
        self.folder = folder
        self.n_classes = n_classes

    def shard_path(self, start: int) -> Path:
        """The file of the shard whose first view is view ``start``."""
        return self.folder / f"{start:0{SHARD_DIGITS}d}.npy"

    def read(self) -> NDArray[np.float32]:
        """(n, C) float32 probabilities of the first n views saved so far (n = 0 when none).

        Shards are read in order of their first view while each starts where the previous one
        ended and loads as a (b, C) float32 array; the rest (left by a run with other batch
        sizes, or damaged) is ignored and will be computed again.
        """
        chunks: list[NDArray[np.float32]] = []
        done = 0
        while (path := self.shard_path(done)).is_file():
            try:
                scores = np.load(path, allow_pickle=False)
            except (OSError, ValueError):
                break
            if scores.ndim != 2 or scores.shape[1] != self.n_classes or scores.dtype != np.float32 or not len(scores):
                break
            chunks.append(scores)
            done += len(scores)
        return np.concatenate(chunks) if chunks else np.zeros((0, self.n_classes), np.float32)

    def append(self, start: int, scores: NDArray[np.float32]) -> None:
        """Save the (b, C) probabilities of views ``start`` .. ``start + b - 1`` as one shard, atomically."""
        data = np.ascontiguousarray(scores, np.float32)
        write_atomic(self.shard_path(start), lambda f: np.save(f, data, allow_pickle=False))

    def remove(self) -> None:
        """Delete the shards (the run finished and its results are written)."""
        shutil.rmtree(self.folder, ignore_errors=True)
