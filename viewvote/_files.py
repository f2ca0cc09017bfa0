"""Atomic file writes (a reader never sees a half-written result), and file contents' SHA-256."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hashlib import _Hash

_CHUNK = 1 << 20  # bytes read at a time while hashing


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary file lives in the same folder, so the final ``os.replace`` is atomic on
    POSIX file systems. On an exception the temporary file is removed and ``path`` keeps
    its previous content.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; results are for sharing
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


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
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        self._zip = zipfile.ZipFile(self._tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True)
        self._member = self._zip.open(f"{name}.npy", "w", force_zip64=True)
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        np.lib.format.write_array_header_2_0(self._member, header)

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
        self._member.write(block.tobytes())
        self.rows += len(block)

    def close(self, commit: bool = True) -> bool:
        """Finish: the file appears at ``path`` when ``commit`` and every row was written; returns whether it did."""
        if self._zip.fp is None:  # closed already
            return self.path.is_file() and self.rows == self.shape[0]
        complete = commit and self.rows == self.shape[0]
        try:
            self._member.close()
            self._zip.close()
            if complete:
                os.chmod(self._tmp, 0o666 & ~_umask())
                with open(self._tmp, "rb+") as f:
                    os.fsync(f.fileno())
                os.replace(self._tmp, self.path)
        finally:
            if self._tmp.exists():
                self._tmp.unlink()
        return complete
