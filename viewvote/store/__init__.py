"""The result store: every prediction kept in SQLite, so no evaluation renders or classifies twice.

- :mod:`.result_store`: :class:`ResultStore` (the database and its folder of predictions).
- :mod:`.records`: :class:`RunRecord`, the run kinds and :func:`cache_key`.
- :mod:`.sqlite`: the schema, opening and migrating the database, its errors.
"""

from __future__ import annotations

from .records import (
    PREDICTION_KINDS,
    RUN_KINDS,
    SUMMARY_KINDS,
    RunRecord,
    UnknownRunError,
    cache_key,
    canonical_json,
    package_versions,
)
from .result_store import ResultStore, read_thumbnails
from .sqlite import StoreError, StoreWriteError

__all__ = [
    "PREDICTION_KINDS",
    "RUN_KINDS",
    "SUMMARY_KINDS",
    "ResultStore",
    "RunRecord",
    "StoreError",
    "StoreWriteError",
    "UnknownRunError",
    "cache_key",
    "canonical_json",
    "package_versions",
    "read_thumbnails",
]
