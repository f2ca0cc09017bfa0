"""Classified images of one source as the result store keeps them: :class:`ImageSet`."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..classify.scores import Predictions
from ..store import ResultStore, RunRecord, read_thumbnails


@dataclass
class ImageSet:
    """Classified images of one source: the object's views, a negative model's views or photos.

    Attributes
    ----------
    name : str
        The model file or the negative folder.
    predictions : Predictions
    run : RunRecord
        Where the store keeps them.
    computed : bool
        True when this evaluation rendered/classified them, False when read from the store.
    thumbnail_file : Path or None
        Where small copies of rendered views are kept (see :attr:`thumbnails`).
    paths : list of str
        Image files of a photo set.
    failed : list of (path, reason)
        Files of a photo set that do not decode.
    """

    name: str
    predictions: Predictions
    run: RunRecord
    computed: bool
    thumbnail_file: Path | None = None
    paths: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)

    @classmethod
    def of_photos(cls, name: str, predictions: Predictions, record: RunRecord, computed: bool) -> ImageSet:
        """The image set of negative photos stored as ``record`` (its settings list the paths and the failed files)."""
        stored = record.settings or {}
        failed = [(str(p), str(r)) for p, r in stored.get("failed", [])]
        return cls(name, predictions, record, computed, paths=list(stored.get("paths", [])), failed=failed)

    @classmethod
    def from_record(cls, store: ResultStore, record: RunRecord) -> ImageSet:
        """A stored views or negatives run read back (thumbnails of views, image paths of photos)."""
        thumbnails = store.thumbnails_path(record.cache_key) if record.kind == "views" and record.cache_key else None
        return cls(
            record.model_path or "",
            store.load_predictions(record),
            record,
            False,
            thumbnails,
            list((record.settings or {}).get("paths", [])),
        )

    @cached_property
    def thumbnails(self) -> NDArray[np.uint8] | None:
        """(N, t, t, 3) uint8 small copies of the rendered views, read on first use."""
        return read_thumbnails(self.thumbnail_file)
