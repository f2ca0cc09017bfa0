"""The SQLite side of the result store: its schema, errors that name its file, a connection that raises them, the checks at open.

Every SQLite error on a store becomes one line that names the database file: a file that is not
an SQLite database or is damaged is "not a viewvote store" (:class:`StoreError`); one that cannot
be written -- a full disk, a read-only folder, an I/O error -- is a :class:`StoreWriteError`
(an ``OSError`` too, so the CLI reports it as a problem of the machine, not of the input).

A new store is made whole before it appears (:func:`create_database`): its schema is written to a
hidden temporary database beside it, which is then linked into place only if no file is there yet.
So a file at a store's path is always a complete store of ours; an empty file, another SQLite
database or any other file there is someone else's and is refused (left as it is), and two
processes that make the same new store at once both end up using the one that was linked first.
"""

from __future__ import annotations

import errno
import os
import secrets
import sqlite3
from contextlib import suppress
from pathlib import Path
from typing import Any

from .._files import TEMPORARY_SUFFIX
from ..errors import ViewvoteError

SQLITE_HEADER = b"SQLite format 3\x00"
"""The first 16 bytes of every SQLite database file."""

SCHEMA_VERSION = 1
"""``PRAGMA user_version`` of the stores this module writes."""

COUNTERS = ("renders", "classifications", "descriptors", "cache_hits")
"""``renders``: views runs computed; ``classifications``: views or negatives predictions
computed; ``descriptors``: feature runs computed (recognition by example); ``cache_hits``:
predictions or features served from the store."""


_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS runs (
        id TEXT PRIMARY KEY,
        kind TEXT NOT NULL,
        created TEXT NOT NULL,
        duration_s REAL,
        cache_key TEXT UNIQUE,
        model_path TEXT,
        model_sha256 TEXT,
        settings_json TEXT,
        network TEXT,
        weights_id TEXT,
        versions_json TEXT,
        predictions_path TEXT,
        n_images INTEGER,
        result_json TEXT,
        predictions_sha256 TEXT)""",
    "CREATE INDEX IF NOT EXISTS runs_kind_created ON runs (kind, created)",
    "CREATE TABLE IF NOT EXISTS counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL DEFAULT 0)",
    """CREATE TABLE IF NOT EXISTS evaluation_inputs (
        evaluation_id TEXT NOT NULL,
        run_id TEXT NOT NULL,
        PRIMARY KEY (evaluation_id, run_id))""",
)

COLUMNS = (
    "id",
    "kind",
    "created",
    "duration_s",
    "cache_key",
    "model_path",
    "model_sha256",
    "settings_json",
    "network",
    "weights_id",
    "versions_json",
    "predictions_path",
    "n_images",
    "result_json",
    "predictions_sha256",
)

_ADDED_COLUMNS = {"predictions_sha256": "TEXT"}
"""Columns added after schema version 1 was first released (nullable, added to older stores on open:
an older viewvote still reads and writes such a store, its rows simply lack the checksum)."""

_WRITE_FAILURES = ("readonly", "read-only", "disk is full", "unable to open", "disk i/o error", "no space")
_DAMAGE = ("not a database", "malformed", "file is encrypted", "no such table", "no such column", "unsupported file format")


class StoreError(ViewvoteError):
    """A store that cannot be used: not a store, damaged, written by a newer viewvote, or a run's file is gone."""


class StoreWriteError(StoreError, OSError):
    """A store that cannot be written: a full disk, a read-only folder, an I/O error (an ``OSError`` too)."""

    def __str__(self) -> str:  # OSError would print "[Errno N] ..." with several arguments
        return str(self.args[0]) if self.args else ""


def store_error(path: Path, exc: BaseException) -> StoreError:
    """The one-line :class:`StoreError` of an SQLite (or OS) error on the store ``path``."""
    if isinstance(exc, StoreError):
        return exc
    message = (exc.strerror if isinstance(exc, OSError) else None) or " ".join(str(exc).split()) or type(exc).__name__
    lowered = message.lower()
    if any(part in lowered for part in _DAMAGE):
        return StoreError(f"{path} is not a viewvote store, or it is damaged ({message}); move it away or use another --store")
    if any(part in lowered for part in _WRITE_FAILURES) or isinstance(exc, OSError):
        why = _unwritable_because(path)
        return StoreWriteError(f"cannot write the store {path}: {message}{f' ({why})' if why and why not in lowered else ''}")
    return StoreError(f"the store {path}: {message}")


def _unwritable_because(path: Path) -> str | None:
    """``'read-only file system'`` or ``'no space left on device'`` when the folder of ``path`` is so, else ``None``."""
    folder = next((p for p in (path.parent, *path.parent.parents) if p.exists()), None)
    if folder is None:
        return None
    try:
        stats = os.statvfs(folder)
    except OSError:
        return None
    if stats.f_flag & os.ST_RDONLY:
        return "read-only file system"
    if stats.f_bavail == 0:
        return "no space left on device"
    return None


class StoreConnection(sqlite3.Connection):
    """An SQLite connection whose errors are :class:`StoreError` naming the store's file."""

    store_path: Path = Path()

    def execute(self, *args: Any, **kwargs: Any) -> sqlite3.Cursor:
        try:
            return super().execute(*args, **kwargs)
        except sqlite3.Error as exc:
            raise store_error(self.store_path, exc) from None

    def executemany(self, *args: Any, **kwargs: Any) -> sqlite3.Cursor:
        try:
            return super().executemany(*args, **kwargs)
        except sqlite3.Error as exc:
            raise store_error(self.store_path, exc) from None


def connect(path: Path, timeout_s: float, named: Path | None = None) -> StoreConnection:
    """Open (or create) the database ``path`` in autocommit mode, its folder made first, rows as ``sqlite3.Row``.

    Errors name ``named`` (default ``path``): the store that a temporary database is made for.

    Raises
    ------
    StoreError
        ``path`` is a folder.
    StoreWriteError
        The folder or the file cannot be created.
    """
    named = path if named is None else named
    if path.is_dir():
        raise StoreError(f"{path} is a folder, not a viewvote store; give the store's .db file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(path, timeout=timeout_s, isolation_level=None, factory=StoreConnection)
    except (OSError, sqlite3.Error) as exc:
        raise store_error(named, exc) from None
    assert isinstance(conn, StoreConnection)
    conn.store_path = named
    conn.row_factory = sqlite3.Row
    return conn


def check_database(path: Path, conn: sqlite3.Connection) -> None:
    """Refuse a ``path`` that is empty, not an SQLite database, or damaged (``PRAGMA quick_check``).

    Raises
    ------
    StoreError
        "``path`` is an empty file ..." or "``path`` is not a viewvote store ...".
    """
    try:
        with open(path, "rb") as f:
            header = f.read(len(SQLITE_HEADER))
    except OSError as exc:
        raise StoreError(f"cannot read the store {path}: {exc.strerror or exc}") from None
    if not header:  # viewvote never leaves an empty file at a store's path (create_database)
        raise StoreError(f"{path} is an empty file, not a viewvote store; remove it or choose another --store")
    if header != SQLITE_HEADER:
        raise StoreError(f"{path} is not a viewvote store (not an SQLite database); move it away or use another --store")
    problems = [row[0] for row in conn.execute("PRAGMA quick_check(3)")]
    if problems != ["ok"]:
        raise StoreError(f"{path} is not a viewvote store, or it is damaged ({'; '.join(problems)})")
    check_schema(conn, path)


def check_schema(conn: sqlite3.Connection, path: Path) -> None:
    """Refuse a database without viewvote's ``runs`` table and columns, or of a newer schema (reads only).

    Raises
    ------
    StoreError
        "``path`` is not a viewvote store ..." or "... has schema version N ...".
    """
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > SCHEMA_VERSION:
        raise StoreError(
            f"the store {path} has schema version {version}; this viewvote reads up to {SCHEMA_VERSION}, upgrade viewvote"
        )
    have = {r[1] for r in conn.execute("PRAGMA table_info(runs)")}  # no rows: no such table
    if not have:
        raise StoreError(
            f"{path} is not a viewvote store (an SQLite database without a runs table); move it away or use another --store"
        )
    if not {c for c in COLUMNS if c not in _ADDED_COLUMNS} <= have:
        raise StoreError(
            f"{path} is not a viewvote store (its runs table lacks viewvote's columns); move it away or use another --store"
        )


def init_schema(conn: sqlite3.Connection, path: Path, *, new: bool = False) -> None:
    """Create the tables of a ``new`` store, add the columns an older one lacks, or refuse a file that is not a store.

    Call inside a write transaction. Only a database that viewvote is making (``new``, see
    :func:`create_database`) is given the tables; an existing one without them is someone else's.

    Raises
    ------
    StoreError
        A newer schema, or an SQLite database that is not a viewvote store.
    """
    if not new:
        check_schema(conn, path)
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    for statement in _SCHEMA:
        conn.execute(statement)
    have = {r[1] for r in conn.execute("PRAGMA table_info(runs)")}
    for column, sql_type in _ADDED_COLUMNS.items():
        if column not in have:
            conn.execute(f"ALTER TABLE runs ADD COLUMN {column} {sql_type}")
    conn.executemany("INSERT OR IGNORE INTO counters (name, value) VALUES (?, 0)", [(c,) for c in COUNTERS])
    if version < SCHEMA_VERSION:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def open_database(path: Path, timeout_s: float) -> StoreConnection:
    """Open the store's database ``path`` (WAL mode, the schema checked), made first when there is none.

    Raises
    ------
    StoreError
        ``path`` is an empty file, not a viewvote store, or was written by a newer viewvote.
    StoreWriteError
        It cannot be created or written.
    """
    if path.is_symlink() and not path.exists():
        raise StoreError(f"{path} is a broken symbolic link, not a viewvote store; remove it or choose another --store")
    if not path.exists():
        create_database(path, timeout_s)
    conn = connect(path, timeout_s)
    try:
        check_database(path, conn)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("BEGIN IMMEDIATE")
        try:
            with conn:  # commits, or rolls back on an exception
                init_schema(conn, path)
        except sqlite3.Error as exc:  # the commit
            raise store_error(path, exc) from None
    except BaseException:
        conn.close()
        raise
    return conn


def create_database(path: Path, timeout_s: float) -> None:
    """Make a new, empty store at ``path`` atomically, unless a file appears there first.

    The schema is written to a hidden ``.<name>.<pid>.<random>.tmp`` beside ``path`` and read once in
    WAL mode (so a disk without room for its ``-shm`` file makes no store), then closed (no ``-wal`` or
    ``-shm`` file is left) and hard-linked to ``path`` -- a link never replaces a file, so of several
    processes making one store at once the first one's is kept and the others drop theirs -- and
    removed. Where the file system has no hard links it is renamed into place if ``path`` is still free.

    Raises
    ------
    StoreError
        ``path`` is a folder.
    StoreWriteError
        The folder or the file cannot be created (a read-only or full file system).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(6)}{TEMPORARY_SUFFIX}")
    try:
        conn = connect(tmp, timeout_s, named=path)
        try:
            conn.execute("BEGIN IMMEDIATE")
            with conn:  # commits, or rolls back on an exception
                init_schema(conn, path, new=True)
            conn.execute("PRAGMA journal_mode=WAL")  # recorded in the file's header
            conn.execute("SELECT COUNT(*) FROM runs").fetchone()  # a first read makes the -shm: room for it, or no store
        finally:
            conn.close()  # the last connection: checkpoints the WAL and removes it and the -shm file
        _link_into_place(tmp, path)
    except (OSError, sqlite3.Error) as exc:  # the commit, the link
        raise store_error(path, exc) from None
    finally:
        remove_database(tmp)


def _link_into_place(tmp: Path, path: Path) -> None:
    """Give the complete database ``tmp`` the name ``path`` too, unless a file is there already (then use that one)."""
    try:
        os.link(tmp, path)
    except FileExistsError:  # another process made the store first: use its
        return
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK, errno.ENOSYS):
            raise
        if not path.exists():  # no hard links here (FAT, some network file systems): a rename, racing only at the same instant
            os.replace(tmp, path)
        return
    with suppress(OSError):  # the link on disk before the store is used (a crash keeps a whole store or none)
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def remove_database(path: Path) -> None:
    """Remove the database ``path`` and its ``-wal`` and ``-shm`` files, ignoring errors (a store's temporary file)."""
    for name in (path, path.with_name(f"{path.name}-wal"), path.with_name(f"{path.name}-shm")):
        with suppress(OSError):
            name.unlink(missing_ok=True)
