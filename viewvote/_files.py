"""Atomic file writes (a reader never sees a half-written result), and file contents' SHA-256.

Every write goes to a temporary file beside its target, is flushed to disk and renamed onto the
target (``os.replace``), so a reader sees the old file or the new one, never half of one. A write
that fails -- a full disk, a read-only folder, a file size limit -- removes its temporary file and
raises :class:`FileWriteError`: one line that names the target and the reason. A process killed
mid-write leaves at most a hidden ``.<name>.<random>.tmp`` beside the target, which no reader takes
for a result (see :func:`is_temporary`).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from .errors import ViewvoteError

if TYPE_CHECKING:
    from hashlib import _Hash

MiB = 1 << 20
"""Bytes in a mebibyte (sizes and limits are given in MiB)."""

_CHUNK = MiB  # bytes read at a time while hashing

TEMPORARY_SUFFIX = ".tmp"
"""The suffix of the temporary files of atomic writes (``.<target name>.<random>.tmp``)."""


class FileWriteError(ViewvoteError, OSError):
    """A result that could not be written (full disk, read-only folder, file size limit); nothing was left behind.

    An ``OSError`` too, with the ``errno`` and ``filename`` of the failure, so code that handled
    the ``OSError`` of a write still does.
    """

    def __str__(self) -> str:  # OSError would print "[Errno N] ..." with several arguments
        return str(self.args[0]) if self.args else ""


def write_error(path: str | os.PathLike[str], exc: OSError) -> FileWriteError:
    """A :class:`FileWriteError` for a failed write of ``path``: ``cannot write PATH: REASON``."""
    if isinstance(exc, FileWriteError):
        return exc
    reason = exc.strerror or str(exc) or type(exc).__name__
    if isinstance(exc, FileExistsError) and exc.filename and not os.path.isdir(exc.filename):  # mkdir of a file's name
        reason = f"{os.fsdecode(exc.filename)} is a file, not a folder"
    error = FileWriteError(f"cannot write {os.fspath(path)}: {reason}")
    error.errno, error.strerror, error.filename = exc.errno, exc.strerror, os.fspath(path)
    return error


def is_temporary(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is the temporary file of an atomic write (never a result)."""
    name = Path(path).name
    return name.startswith(".") and name.endswith(TEMPORARY_SUFFIX)


def _remove(path: Path) -> None:
    """Remove ``path`` if it is there, ignoring errors (a cleanup must not hide the failure it cleans up after)."""
    with suppress(OSError):
        path.unlink(missing_ok=True)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary file lives in the same folder, so the final ``os.replace`` is atomic on
    POSIX file systems. On an exception the temporary file is removed and ``path`` keeps
    its previous content; an ``OSError`` (a full disk, a read-only folder) becomes a
    :class:`FileWriteError` that names ``path``.
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TEMPORARY_SUFFIX, dir=target.parent)
    except OSError as exc:
        raise write_error(target, exc) from None
    tmp_path = Path(tmp)
    try:
        os.close(fd)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; results are for sharing
        yield tmp_path
        os.replace(tmp_path, target)
    except OSError as exc:
        raise write_error(target, exc) from None
    finally:
        _remove(tmp_path)


def ensure_writable_folder(folder: str | os.PathLike[str]) -> Path:
    """Create ``folder`` and check that a file can be made in it, before long work whose results go there.

    Raises
    ------
    FileWriteError
        ``cannot write FOLDER: Read-only file system`` (or the reason it cannot be written).
    """
    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".viewvote-write-check.", suffix=TEMPORARY_SUFFIX, dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise write_error(path, exc) from None
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def cache_dir(*parts: str) -> Path:
    """A folder of viewvote's cache: ``$VIEWVOTE_CACHE/<parts>``, ``~/.cache/viewvote/<parts>`` when the variable is unset."""
    base = os.environ.get("VIEWVOTE_CACHE") or os.path.join("~", ".cache", "viewvote")
    return Path(base, *parts).expanduser()


def write_atomic(path: str | os.PathLike[str], write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write(file)`` on a temporary binary file, fsync it, then rename onto ``path``."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` as indented UTF-8 JSON, atomically."""
    write_bytes_atomic(path, (json.dumps(data, indent=2, ensure_ascii=False) + "\n").encode("utf-8"))


def write_npz_atomic(path: str | os.PathLike[str], **arrays: Any) -> None:
    """Write a compressed ``.npz`` archive atomically (``numpy.savez_compressed``)."""
    import numpy as np

    write_atomic(path, lambda f: np.savez_compressed(f, **arrays))


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path``, atomically (:func:`write_atomic`)."""
    write_atomic(path, lambda f: f.write(data))


def hash_file(digest: _Hash, path: str | os.PathLike[str]) -> _Hash:
    """Feed the contents of ``path`` into ``digest``, a chunk at a time; return ``digest``."""
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_CHUNK), b""):
            digest.update(chunk)
    return digest


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The SHA-256 of the contents of ``path``, as 64 hex digits."""
    return hash_file(hashlib.sha256(), path).hexdigest()


def files_sha256(paths: Iterable[str | os.PathLike[str]]) -> str:
    """sha256 over the contents of ``paths`` *in the given order* (row order of the predictions).

    File names do not enter the hash: renaming a negative image keeps its predictions valid.
    """
    outer = hashlib.sha256()
    for path in paths:
        outer.update(bytes.fromhex(file_sha256(path)))
    return outer.hexdigest()


class NpzRowWriter:
    """Write one (N, ...) array into a compressed ``.npz`` a block of rows at a time, atomically.

    Only the block being written is in memory, never the whole array (10,000 thumbnails of 112
    px are 376 MB). The rows go into a temporary file beside ``path``, compressed as they come;
    :meth:`close` renames it onto ``path`` when all N rows were written and removes it otherwise
    (a run that stopped early leaves nothing). ``numpy.load(path)[name]`` reads the array.

    Parameters
    ----------
    path : path
        The ``.npz`` file.
    name : str
        The array's name in it.
    shape : tuple of int
        ``(N, ...)``: the whole array's shape.
    dtype : numpy dtype
    """

    def __init__(self, path: str | os.PathLike[str], name: str, shape: tuple[int, ...], dtype: Any) -> None:
        import zipfile

        import numpy as np

        self.path, self.shape, self.dtype = Path(path), tuple(shape), np.dtype(dtype)
        self.rows = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=TEMPORARY_SUFFIX, dir=self.path.parent)
            os.close(fd)
        except OSError as exc:
            raise write_error(self.path, exc) from None
        self._tmp = Path(tmp)
        try:
            self._zip = zipfile.ZipFile(self._tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True)
            self._member = self._zip.open(f"{name}.npy", "w", force_zip64=True)
            header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
            np.lib.format.write_array_header_2_0(self._member, header)
        except OSError as exc:
            _remove(self._tmp)
            raise write_error(self.path, exc) from None

    def __enter__(self) -> NpzRowWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(commit=exc_type is None)

    def append(self, rows: Any) -> None:
        """Write the next ``(b, ...)`` rows (each row of the array's row shape and dtype)."""
        import numpy as np

        block = np.ascontiguousarray(rows, dtype=self.dtype)
        if block.shape[1:] != self.shape[1:] or self.rows + len(block) > self.shape[0]:
            raise ValueError(f"{self.path.name}: rows of shape {block.shape} after {self.rows} do not fit {self.shape}")
        try:
            self._member.write(block.tobytes())
        except OSError as exc:
            self.close(commit=False)
            raise write_error(self.path, exc) from None
        self.rows += len(block)

    def close(self, commit: bool = True) -> bool:
        """Finish: the file appears at ``path`` when ``commit`` and every row was written; returns whether it did.

        Raises
        ------
        FileWriteError
            If the complete file cannot be written (nothing is left at ``path`` or beside it).
        """
        if self._zip.fp is None:  # closed already
            return self.path.is_file() and self.rows == self.shape[0]
        complete = commit and self.rows == self.shape[0]
        try:
            try:
                self._member.close()
                self._zip.close()
            except OSError:
                self._abandon()
                if complete:
                    raise
            if complete:
                os.chmod(self._tmp, 0o666 & ~_umask())
                with open(self._tmp, "rb+") as f:
                    os.fsync(f.fileno())
                os.replace(self._tmp, self.path)
        except OSError as exc:
            raise write_error(self.path, exc) from None
        finally:
            _remove(self._tmp)
        return complete

    def _abandon(self) -> None:
        """Close the temporary file whatever state the archive is in (after a failed write)."""
        fp, self._zip.fp = self._zip.fp, None
        if fp is not None:
            with suppress(OSError, ValueError):
                fp.close()
