"""Atomic file writes (a reader never sees a half-written result), and file contents' SHA-256."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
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
