"""The result store: every prediction kept in SQLite, so no evaluation renders or classifies twice.

A :class:`ResultStore` is one SQLite file (``viewvote.db`` by default) plus a folder of ``.npz``
predictions beside it (``viewvote.predictions/``); each row of ``runs`` points to its file by a
path relative to the database's folder, so the pair can be moved or copied together. Small copies
of a views run's images (thumbnails) lie in the same folder, named after the run's cache key
(:meth:`ResultStore.thumbnails_path`)::

    with ResultStore("results/viewvote.db") as store:
        key = cache_key("views", model.sha256, settings, "efficientnet_lite0", weights_id)
        hit = store.get_predictions(key)
        if hit is None:
            record = store.put_predictions(key, predictions, kind="views", ...)
        else:
            record, predictions = hit

Crash safety: :meth:`ResultStore.put_predictions` writes the ``.npz`` atomically *first* and only
then inserts the row, in one transaction with the counters. A process killed in between leaves
at most an unreferenced ``.npz`` or a hidden temporary file (see :meth:`ResultStore.orphan_files`),
never a row that points to a missing or half-written file.

Damage: each row keeps the SHA-256 of its ``.npz`` (``predictions_sha256``). A file that is gone,
truncated, or replaced by another one (another run's predictions) is never served: a lookup by
key treats the row as stale -- deletes it and misses, so the run is computed again -- and
:meth:`ResultStore.load_predictions` raises :class:`StoreError`. A database file that is not an
SQLite database, or is damaged, is refused with a :class:`StoreError` naming it ("... is not a
viewvote store"); one that cannot be written (a full disk, a read-only folder) with a
:class:`StoreWriteError`. In every case the message is one line that names the file.
"""

from __future__ import annotations

import os
import sqlite3
import time
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from .._files import file_sha256, is_temporary, write_npz_atomic
from ..classify.scores import Predictions
from ..errors import SettingsError, closest_names
from ..settings import DEFAULT_STORE
from .records import (
    _THUMBNAILS_PREFIX,
    PREDICTION_KINDS,
    RUN_KINDS,
    RunRecord,
    UnknownRunError,
    _dumps,
    _new_id,
    _now,
    package_versions,
)
from .sqlite import COLUMNS, COUNTERS, StoreError, open_database, store_error
from .sqlite import StoreWriteError as StoreWriteError  # raised by the store, importable from here

# ---------------------------------------------------------------------------------------------
# The store


class ResultStore:
    """Predictions and evaluations in one SQLite file plus a folder of ``.npz`` files.

    Parameters
    ----------
    path : path
        The database file; its parent folder is created. Predictions go to
        ``<parent>/<stem>.predictions/<run id>.npz``.
    timeout_s : float
        How long to wait for another process's write lock.

    Several processes (or several ``ResultStore`` objects) may use one file at once: writes are
    serialised by SQLite (WAL mode), and the same cache key written twice keeps one row.

    Raises
    ------
    StoreError
        If ``path`` is not a viewvote store (another file, a damaged database) or was written by
        a newer viewvote.
    StoreWriteError
        If the store cannot be created or written (a read-only or full file system).
    """

    def __init__(self, path: str | os.PathLike[str] = DEFAULT_STORE, *, timeout_s: float = 30.0) -> None:
        self.path = Path(path)
        self.root = self.path.parent
        self.predictions_dir = self.root / f"{self.path.stem}.predictions"
        self._conn: sqlite3.Connection | None = open_database(self.path, timeout_s)

    # -- lifecycle -----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ResultStore({os.fspath(self.path)!r})"

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])

    @property
    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StoreError(f"the store {self.path} is closed")
        return self._conn

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` ... commit, or roll back on any exception (SQLite's as :class:`StoreError`)."""
        conn = self._db
        conn.execute("BEGIN IMMEDIATE")
        try:
            with conn:  # commits on success, rolls back on an exception
                yield conn
        except sqlite3.Error as exc:  # the commit (a full disk), or an error outside execute
            if conn.in_transaction:
                conn.rollback()
            raise store_error(self.path, exc) from None

    # -- predictions ---------------------------------------------------------------------------

    def has_key(self, key: str) -> bool:
        """Whether predictions are stored under ``key``: a row whose ``.npz`` is there and intact, without decoding it.

        A row whose file is gone, or whose file's checksum differs from the recorded one, is stale:
        it is deleted (as :meth:`get_predictions` does), so the run is computed again.
        """
        row = self._db.execute("SELECT * FROM runs WHERE cache_key = ?", (key,)).fetchone()
        if row is None:
            return False
        record = RunRecord._from_row(row)
        if self._intact(record):
            return True
        self._delete_stale(record)
        return False

    def get_predictions(self, key: str) -> tuple[RunRecord, Predictions] | None:
        """The stored run and predictions under ``key``, or ``None`` (a miss).

        A row whose ``.npz`` is missing or unreadable is stale: it is deleted and counts as a
        miss. A hit increments the ``cache_hits`` counter.
        """
        row = self._db.execute("SELECT * FROM runs WHERE cache_key = ?", (key,)).fetchone()
        if row is None:
            return None
        record = RunRecord._from_row(row)
        predictions = self._read_npz(record)
        if predictions is None:
            self._delete_stale(record)
            return None
        with self._transaction() as conn:
            _increment(conn, "cache_hits")
        return record, predictions

    def put_predictions(
        self,
        key: str,
        predictions: Predictions,
        *,
        kind: str,
        model_path: str | os.PathLike[str] | None = None,
        model_sha256: str | None = None,
        settings: Mapping[str, Any] | None = None,
        network: str | None = None,
        weights_id: str | None = None,
        duration_s: float | None = None,
        result: Any = None,
    ) -> RunRecord:
        """Store freshly computed ``predictions`` under ``key``.

        The ``.npz`` is written atomically first; then the row is inserted and the counters
        (``classifications``, plus ``renders`` for views) incremented in one transaction. If
        that fails the file is removed again. If another writer stored ``key`` first, its record
        is returned and this file is dropped.

        Parameters
        ----------
        key : str
            From :func:`cache_key`.
        predictions : Predictions
        kind : str
            ``'views'`` or ``'negatives'``.
        model_path, model_sha256 : optional
            The 3D model of a views run.
        settings : mapping, optional
            View and render settings, or what identifies the negative set.
        network, weights_id : str, optional
            Default: ``predictions.network`` and ``predictions.weights_id``.
        duration_s : float, optional
            Seconds the rendering and classification took.
        result : JSON-serialisable, optional
            E.g. the aggregated labels of a views run.

        Returns
        -------
        RunRecord
        """
        if kind not in PREDICTION_KINDS:
            raise SettingsError(f"unknown prediction run kind {kind!r}; expected one of {', '.join(PREDICTION_KINDS)}")
        run_id = _new_id()
        relative = f"{self.predictions_dir.name}/{run_id}.npz"
        values = {
            "id": run_id,
            "kind": kind,
            "created": _now(),
            "duration_s": duration_s,
            "cache_key": key,
            "model_path": None if model_path is None else os.fspath(model_path),
            "model_sha256": model_sha256,
            "settings_json": _dumps(dict(settings or {})),
            "network": network or predictions.network,
            "weights_id": predictions.weights_id if weights_id is None else weights_id,
            "versions_json": _dumps(package_versions()),
            "predictions_path": relative,
            "n_images": len(predictions),
            "result_json": _dumps(result),
        }
        final = self.root / relative
        predictions.save(final)
        try:
            values["predictions_sha256"] = file_sha256(final)
            existing = self._commit_prediction_row(values)
        except BaseException:
            final.unlink(missing_ok=True)
            raise
        if existing is not None:
            final.unlink(missing_ok=True)
            return existing
        return self.get_run(run_id)

    def _commit_prediction_row(self, values: dict[str, Any]) -> RunRecord | None:
        """Insert ``values`` and count the work, in one transaction.

        Returns the record that already holds the cache key (its file present), else ``None``.
        """
        with self._transaction() as conn:
            _increment(conn, "descriptors" if values["kind"] == "descriptors" else "classifications")
            if values["kind"] == "views":
                _increment(conn, "renders")
            row = conn.execute("SELECT * FROM runs WHERE cache_key = ?", (values["cache_key"],)).fetchone()
            if row is not None:
                record = RunRecord._from_row(row)
                if self._intact(record):
                    return record
                conn.execute("DELETE FROM runs WHERE id = ?", (record.id,))  # stale: replace it
            if not self._insert_run(conn, values):
                row = conn.execute("SELECT * FROM runs WHERE cache_key = ?", (values["cache_key"],)).fetchone()
                return RunRecord._from_row(row)
        return None

    def _insert_run(self, conn: sqlite3.Connection, values: dict[str, Any]) -> bool:
        """``INSERT`` one ``runs`` row; ``False`` if its cache key was already there."""
        names = ", ".join(COLUMNS)
        marks = ", ".join("?" for _ in COLUMNS)
        cursor = conn.execute(
            f"INSERT INTO runs ({names}) VALUES ({marks}) ON CONFLICT (cache_key) DO NOTHING", [values[c] for c in COLUMNS]
        )
        return cursor.rowcount == 1

    def load_predictions(self, record: RunRecord | str) -> Predictions:
        """The predictions of a run (a record or its id).

        Raises
        ------
        StoreError
            If the run has no predictions (an evaluation) or its file is gone.
        UnknownRunError
            If an id is not in the store.
        """
        record = self.get_run(record) if isinstance(record, str) else record
        if record.predictions_path is None:
            raise StoreError(f"run {record.id!r} ({record.kind}) has no predictions")
        predictions = self._read_npz(record)
        if predictions is None:
            raise StoreError(f"the predictions of run {record.id!r} are missing or unreadable: {self._npz_path(record)}")
        return predictions

    def _npz_path(self, record: RunRecord) -> Path:
        return self.root / (record.predictions_path or "")

    def _intact(self, record: RunRecord) -> bool:
        """Whether the run's ``.npz`` is there and has the recorded checksum (rows without one: is there)."""
        path = self._npz_path(record)
        if record.predictions_path is None or not path.is_file():
            return False
        if record.predictions_sha256 is None:  # written by a viewvote that did not keep checksums
            return True
        try:
            return file_sha256(path) == record.predictions_sha256
        except OSError:
            return False

    def _read_npz(self, record: RunRecord) -> Predictions | None:
        """The run's predictions, or ``None`` when its file is gone, damaged or not the one it wrote."""
        path = self._npz_path(record)
        if record.predictions_path is None or not path.is_file():
            return None
        try:
            if record.predictions_sha256 is not None and file_sha256(path) != record.predictions_sha256:
                return None  # truncated, or replaced by another file (another run's predictions)
            predictions = Predictions.load(path)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # damaged by something else
            return None
        if record.n_images is not None and len(predictions) != record.n_images:
            return None
        return predictions

    def _delete_stale(self, record: RunRecord) -> None:
        with self._transaction() as conn:
            conn.execute("DELETE FROM runs WHERE id = ? AND predictions_path IS ?", (record.id, record.predictions_path))
        self._npz_path(record).unlink(missing_ok=True)

    # -- thumbnails ----------------------------------------------------------------------------

    def thumbnails_path(self, key: str) -> Path:
        """Where the thumbnails of the views run stored under cache ``key`` are kept (``.npz``)."""
        return self.predictions_dir / f"{_THUMBNAILS_PREFIX}{key[:32]}.npz"

    def put_thumbnails(self, key: str, thumbnails: NDArray[np.uint8]) -> Path:
        """Keep (N, t, t, 3) uint8 small copies of the N views of the run under ``key``; atomic."""
        path = self.thumbnails_path(key)
        write_npz_atomic(path, thumbnails=thumbnails)
        return path

    def get_thumbnails(self, key: str) -> NDArray[np.uint8] | None:
        """The thumbnails kept for cache ``key``, or ``None`` when there are none."""
        return read_thumbnails(self.thumbnails_path(key))

    # -- evaluations ---------------------------------------------------------------------------

    def add_evaluation(
        self,
        summary: Mapping[str, Any],
        inputs: Iterable[str | RunRecord],
        duration_s: float | None = None,
        *,
        settings: Mapping[str, Any] | None = None,
        network: str | None = None,
        weights_id: str | None = None,
    ) -> RunRecord:
        """Record an evaluation: its summary and the runs it used.

        Parameters
        ----------
        summary : mapping
            JSON-serialisable (numpy scalars and arrays are converted).
        inputs : iterable of str or RunRecord
            The runs whose predictions it used; each must be in the store.
        duration_s : float, optional
        settings, network, weights_id : optional
            What the evaluation was run with.

        Returns
        -------
        RunRecord
            ``kind='evaluation'``, ``result`` = the summary, ``inputs`` = the run ids.
        """
        return self._add_summary_run("evaluation", summary, inputs, duration_s, settings, network, weights_id)

    def add_study(
        self, summary: Mapping[str, Any], inputs: Iterable[str | RunRecord], duration_s: float | None = None
    ) -> RunRecord:
        """Record a study (:func:`viewvote.run_study`) as :meth:`add_evaluation` records an evaluation, as ``kind='study'``.

        Its ``summary`` holds ``name``, ``out_dir`` and ``report`` (absolute paths of its folder and
        HTML report), ``n_tasks``, ``n_failed`` and ``summary`` (accuracy per network).
        """
        return self._add_summary_run("study", summary, inputs, duration_s)

    def _add_summary_run(
        self, kind: str, summary: Mapping[str, Any], inputs: Iterable[str | RunRecord], *extra: Any
    ) -> RunRecord:
        duration_s, settings, network, weights_id = (*extra, None, None, None)[:4]
        input_ids = tuple(dict.fromkeys(r.id if isinstance(r, RunRecord) else str(r) for r in inputs))
        known = {row[0] for row in self._db.execute("SELECT id FROM runs")}
        for run_id in set(input_ids) - known:
            self.get_run(run_id)  # raises UnknownRunError
        run_id = _new_id()
        values = {
            "id": run_id,
            "kind": kind,
            "created": _now(),
            "duration_s": duration_s,
            "cache_key": None,
            "model_path": None,
            "model_sha256": None,
            "settings_json": _dumps(dict(settings or {})),
            "network": network,
            "weights_id": weights_id,
            "versions_json": _dumps(package_versions()),
            "predictions_path": None,
            "n_images": None,
            "result_json": _dumps(dict(summary)),
            "predictions_sha256": None,
        }
        with self._transaction() as conn:
            self._insert_run(conn, values)
            conn.executemany(
                "INSERT INTO evaluation_inputs (evaluation_id, run_id) VALUES (?, ?)", [(run_id, i) for i in input_ids]
            )
        return self.get_run(run_id)

    # -- queries -------------------------------------------------------------------------------

    def list_runs(self, kind: str | None = None) -> list[RunRecord]:
        """All runs, newest first; only those of ``kind`` if given."""
        if kind is not None and kind not in RUN_KINDS:
            raise SettingsError(f"unknown run kind {kind!r}; expected one of {', '.join(RUN_KINDS)}")
        where, args = ("WHERE kind = ?", (kind,)) if kind else ("", ())
        rows = self._db.execute(f"SELECT * FROM runs {where} ORDER BY created DESC, rowid DESC", args).fetchall()
        inputs = self._inputs_by_evaluation()
        return [RunRecord._from_row(r, inputs.get(r["id"], ())) for r in rows]

    def get_run(self, run_id: str) -> RunRecord:
        """The run ``run_id``.

        Raises
        ------
        UnknownRunError
            With the store's size, its newest ids and the closest ids.
        """
        row = self._db.execute("SELECT * FROM runs WHERE id = ?", (run_id,)).fetchone()
        if row is None:
            raise self._unknown_run(run_id)
        inputs = self._db.execute(
            "SELECT run_id FROM evaluation_inputs WHERE evaluation_id = ? ORDER BY rowid", (run_id,)
        ).fetchall()
        return RunRecord._from_row(row, tuple(r[0] for r in inputs))

    def _inputs_by_evaluation(self) -> dict[str, tuple[str, ...]]:
        out: dict[str, list[str]] = {}
        for evaluation_id, run_id in self._db.execute("SELECT evaluation_id, run_id FROM evaluation_inputs ORDER BY rowid"):
            out.setdefault(evaluation_id, []).append(run_id)
        return {k: tuple(v) for k, v in out.items()}

    def _unknown_run(self, run_id: str) -> UnknownRunError:
        ids = [r[0] for r in self._db.execute("SELECT id FROM runs ORDER BY created DESC, rowid DESC")]
        newest = f" (newest: {', '.join(ids[:3])})" if ids else ""
        suggestions = closest_names(str(run_id), ids)
        hint = f"; did you mean {', '.join(repr(s) for s in suggestions)}?" if suggestions else ""
        one_line = " ".join(str(run_id).split())
        return UnknownRunError(
            f"unknown run id {one_line!r}; the store {self.path} has {len(ids)} run{'' if len(ids) == 1 else 's'}{newest}{hint}"
        )

    def counters(self) -> dict[str, int]:
        """``renders``, ``classifications``, ``cache_hits`` (and any other counter) -> value."""
        counts = {name: 0 for name in COUNTERS}
        counts.update({name: int(value) for name, value in self._db.execute("SELECT name, value FROM counters")})
        return counts

    # -- housekeeping --------------------------------------------------------------------------

    def orphan_files(self, min_age_s: float = 3600.0) -> list[Path]:
        """``.npz`` files in the predictions folder that no run points to, and temporary files of killed writes.

        Thumbnails belong to the run of their cache key; they are orphans once that run is gone.
        Only files older than ``min_age_s`` are listed, so a file that another process has
        written but not yet committed (or is still writing) is not mistaken for an orphan.
        """
        if not self.predictions_dir.is_dir():
            return []
        referenced = {r[0] for r in self._db.execute("SELECT predictions_path FROM runs WHERE predictions_path IS NOT NULL")}
        referenced |= {
            f"{self.predictions_dir.name}/{self.thumbnails_path(r[0]).name}"
            for r in self._db.execute("SELECT cache_key FROM runs WHERE cache_key IS NOT NULL")
        }
        cutoff = time.time() - min_age_s
        candidates = [p for p in self.predictions_dir.iterdir() if p.suffix == ".npz" or is_temporary(p)]
        return sorted(p for p in candidates if f"{self.predictions_dir.name}/{p.name}" not in referenced and _mtime(p) <= cutoff)

    def remove_orphans(self, min_age_s: float = 3600.0) -> list[Path]:
        """Delete :meth:`orphan_files` (left by killed processes); returns what was deleted."""
        orphans = self.orphan_files(min_age_s)
        for path in orphans:
            path.unlink(missing_ok=True)
        return orphans


def read_thumbnails(path: str | os.PathLike[str] | None) -> NDArray[np.uint8] | None:
    """The (N, t, t, 3) uint8 thumbnails in ``path`` (see :meth:`ResultStore.put_thumbnails`), or ``None``."""
    if path is None or not Path(path).is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return z["thumbnails"]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # damaged: as if there were none
        return None


def _increment(conn: sqlite3.Connection, name: str, by: int = 1) -> None:
    conn.execute(
        "INSERT INTO counters (name, value) VALUES (?, ?) ON CONFLICT (name) DO UPDATE SET value = value + ?", (name, by, by)
    )


def _mtime(path: Path) -> float:
    """``path``'s modification time; infinitely young when it is gone (removed by another process meanwhile)."""
    try:
        return path.stat().st_mtime
    except OSError:
        return float("inf")
