"""What the store keeps about a run (:class:`RunRecord`), run kinds, and the cache key of a run's predictions."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import secrets
import sqlite3
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from functools import lru_cache
from importlib import metadata
from typing import Any

import numpy as np

from ..errors import ViewvoteError
from .sqlite import SCHEMA_VERSION
from .sqlite import StoreWriteError as StoreWriteError  # raised by the store, importable from here

PREDICTION_KINDS = ("views", "negatives", "descriptors")
"""Kinds of run that carry predictions; ``'evaluation'`` runs carry a summary instead."""

SUMMARY_KINDS = ("evaluation", "study")
"""Kinds of run that carry a summary of other runs (their ``inputs``) instead of predictions."""

RUN_KINDS = (*PREDICTION_KINDS, *SUMMARY_KINDS)

_THUMBNAILS_PREFIX = "thumbnails-"

_VERSIONED_PACKAGES = ("numpy", "torch", "torchvision", "moderngl", "trimesh", "viewvote")


class UnknownRunError(ViewvoteError, KeyError):
    """A run id that is not in the store; the message names the store and suggests close ids."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class RunRecord:
    """One row of the ``runs`` table, with its JSON columns parsed.

    Attributes
    ----------
    id : str
        Short random hex id (12 characters).
    kind : str
        ``'views'``, ``'negatives'`` or ``'evaluation'``.
    created : str
        ISO 8601 UTC time of the insert.
    duration_s : float or None
        Seconds the computation took.
    cache_key : str or None
        See :func:`cache_key`; ``None`` for evaluations.
    model_path, model_sha256 : str or None
        The 3D model (views runs).
    settings : dict
        View and render settings, or what identifies a negative image set.
    network, weights_id : str or None
    versions : dict
        Package versions at the time of the run (``None`` for packages that were missing).
    predictions_path : str or None
        ``.npz`` path relative to the database's folder.
    n_images : int or None
        Rows of the predictions.
    result : object
        Evaluations: the summary; views: the aggregated labels; else whatever was stored.
    inputs : tuple of str
        Evaluations: the ids of the runs they used.
    """

    id: str
    kind: str
    created: str
    duration_s: float | None
    cache_key: str | None
    model_path: str | None
    model_sha256: str | None
    settings: dict[str, Any]
    network: str | None
    weights_id: str | None
    versions: dict[str, str | None]
    predictions_path: str | None
    n_images: int | None
    result: Any = None
    inputs: tuple[str, ...] = field(default=())
    predictions_sha256: str | None = None
    """SHA-256 of the ``.npz`` (``None`` for evaluations and for rows written before it was kept)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (``inputs`` as a list)."""
        d = asdict(self)
        d["inputs"] = list(self.inputs)
        return d

    @classmethod
    def _from_row(cls, row: sqlite3.Row, inputs: tuple[str, ...] = ()) -> RunRecord:
        return cls(
            id=row["id"],
            kind=row["kind"],
            created=row["created"],
            duration_s=row["duration_s"],
            cache_key=row["cache_key"],
            model_path=row["model_path"],
            model_sha256=row["model_sha256"],
            settings=_loads(row["settings_json"]) or {},
            network=row["network"],
            weights_id=row["weights_id"],
            versions=_loads(row["versions_json"]) or {},
            predictions_path=row["predictions_path"],
            n_images=row["n_images"],
            result=_loads(row["result_json"]),
            inputs=inputs,
            predictions_sha256=row["predictions_sha256"] if "predictions_sha256" in row.keys() else None,
        )


# ---------------------------------------------------------------------------------------------
# Keys, hashes, versions, JSON


def _json_default(value: Any) -> Any:
    """Make numpy scalars/arrays, paths and sets JSON-serialisable."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _dumps(value: Any) -> str | None:
    return None if value is None else json.dumps(value, sort_keys=True, default=_json_default)


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def canonical_json(value: Any) -> str:
    """Compact JSON with sorted keys: equal values give equal text (the hash input of keys)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_json_default)


def cache_key(kind: str, content_hash: str, settings: Mapping[str, Any], network: str, weights_id: str) -> str:
    """The key under which a run's predictions are stored.

    Parameters
    ----------
    kind : str
        ``'views'`` or ``'negatives'``.
    content_hash : str
        What the images are made from: the model's sha256, or :func:`~viewvote._files.files_sha256` of a
        negative image set.
    settings : mapping
        View and render settings (anything that changes the images). ``1`` and ``1.0`` hash
        differently, so pass the settings' own ``to_dict()``.
    network, weights_id : str
        The classifier.

    Returns
    -------
    str
        64 hex characters: sha256 of the canonical JSON of all fields.
    """
    fields = {
        "kind": kind,
        "content": content_hash,
        "settings": dict(settings),
        "network": network,
        "weights": weights_id,
        "schema": SCHEMA_VERSION,
    }
    return hashlib.sha256(canonical_json(fields).encode("utf-8")).hexdigest()


@lru_cache(maxsize=1)
def package_versions() -> dict[str, str | None]:
    """Versions of python and the packages that shape the results (``None`` if not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in _VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _new_id() -> str:
    return secrets.token_hex(6)
