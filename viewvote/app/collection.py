"""One kind of entry the app keeps on disk by id: bundled samples, and uploads under one folder.

The library's models, scenes and negative photo sets (:mod:`viewvote.app.catalogue`) are each a
:class:`Collection`: what they share lives here, what differs (the entry's dataclass, how its
``meta.json`` reads, which samples there are, how an upload is checked) in a subclass.

An upload is a folder ``<folder>/<id>/`` holding a ``meta.json`` (its id, its name, when it was
created and whatever the kind records) and its files. It is built in a private folder under the
staging folder and renamed into place only once its ``meta.json`` is written, so no half-written
entry is ever listed or found, and a failed upload leaves nothing behind.
"""

from __future__ import annotations

import json
import re
import secrets
import shutil
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, ClassVar, Generic, Protocol, TypeVar

from .._files import write_json_atomic
from ..errors import ViewvoteError
from .uploads import UploadLimits, display_name

ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
SAMPLE_PREFIX = "sample-"
META = "meta.json"
"""The file that makes a folder an entry (written last)."""


class NotFoundError(ViewvoteError):
    """An id that names nothing here (answered with 404)."""


def check_id(value: str, kind: str) -> str:
    """``value`` when it is a well-formed id, else :class:`NotFoundError` (never a path).

    Parameters
    ----------
    value : str
        An id from a request.
    kind : str
        What it names, for the message (``'model'``: ``unknown model id 'x'``).

    Returns
    -------
    str
        ``value``.

    Raises
    ------
    NotFoundError
        ``value`` is no string of 1 to 64 characters of ``[A-Za-z0-9_-]``.
    """
    if not isinstance(value, str) or not ID_PATTERN.fullmatch(value):
        raise NotFoundError(f"unknown {kind} id {value[:80]!r}" if isinstance(value, str) else f"unknown {kind} id")
    return value


def new_id() -> str:
    """An unguessable id (96 random bits, URL-safe).

    Returns
    -------
    str
        16 characters of ``[A-Za-z0-9_-]``.
    """
    return secrets.token_urlsafe(12)


def now() -> str:
    """The current time, UTC, ISO 8601 to the second (an entry's ``created``).

    Returns
    -------
    str
        For example ``'2025-01-31T12:00:00+00:00'``.
    """
    return datetime.now(UTC).isoformat(timespec="seconds")


def read_meta(folder: Path, unknown: str) -> dict[str, Any]:
    """An upload folder's ``meta.json``.

    Parameters
    ----------
    folder : Path
        The entry's folder.
    unknown : str
        The message of the :class:`NotFoundError` where there is no ``meta.json``.

    Returns
    -------
    dict
        The parsed file.

    Raises
    ------
    NotFoundError
        The folder holds no ``meta.json``.
    ValueError
        The file is no JSON.
    """
    meta_file = folder / META
    if not meta_file.is_file():
        raise NotFoundError(unknown)
    meta: dict[str, Any] = json.loads(meta_file.read_text(encoding="utf-8"))
    return meta


def upload_label(name: str | None, default: str, empty: str | None = None) -> str:
    """A people's name for an upload: the client's name (or ``default``) without a ``.zip`` ending.

    Parameters
    ----------
    name : str or None
        The name the client sent (a label only, see :func:`~viewvote.app.uploads.display_name`).
    default : str
        The label when the client sent none.
    empty : str, optional
        The label when the name is ``.zip`` alone; by default that name is kept.

    Returns
    -------
    str
    """
    label = display_name(name, default)
    if label.lower().endswith(".zip"):
        return label[:-4] or (label if empty is None else empty)
    return label


class Entry(Protocol):
    """What a collection needs of its entries: an id, and when an upload was created (for the order)."""

    @property
    def id(self) -> str: ...

    @property
    def created(self) -> str: ...


E = TypeVar("E", bound=Entry)


class Collection(ABC, Generic[E]):
    """Entries of one kind: the samples (fixed, in code) and the uploads under ``folder``.

    A subclass gives what differs: :attr:`kind`, :meth:`from_meta` (an upload's entry from its
    ``meta.json``), and where there are samples :meth:`samples` and :meth:`sample`.

    Parameters
    ----------
    folder : Path
        One folder per upload, named by its id (created if missing).
    staging : Path
        Where uploads are built before they are renamed into ``folder``: on the same file system.
    limits : UploadLimits
        The bounds on what a client may send (zip sizes, image counts).

    Attributes
    ----------
    kind : str
        What an id names, in messages: ``unknown model id 'x'``.
    lock : threading.RLock
        Held by subclasses while they change an entry in place.
    """

    kind: ClassVar[str]

    def __init__(self, folder: Path, staging: Path, limits: UploadLimits) -> None:
        self.folder = folder
        self.staging = staging
        self.limits = limits
        self.folder.mkdir(parents=True, exist_ok=True)
        self.lock = threading.RLock()

    @abstractmethod
    def from_meta(self, entry_id: str, folder: Path, meta: dict[str, Any]) -> E:
        """The entry of the upload ``entry_id`` stored in ``folder`` with ``meta`` (its ``meta.json``).

        Raises
        ------
        KeyError, TypeError, ValueError
            A record that lacks a field or has one of the wrong type.
        """

    def samples(self) -> list[E]:
        """The bundled entries, listed before the uploads (none here).

        Returns
        -------
        list
        """
        return []

    def sample(self, entry_id: str) -> E | None:
        """The bundled entry ``entry_id`` (a well-formed id), or None when it names no sample.

        Returns
        -------
        entry or None
        """
        return None

    def upload(self, entry_id: str) -> E:
        """The upload in the folder named ``entry_id`` (not checked: the caller's id is).

        Returns
        -------
        entry

        Raises
        ------
        NotFoundError
            No such folder, or one without ``meta.json``.
        """
        folder = self.folder / entry_id
        return self.from_meta(entry_id, folder, read_meta(folder, f"unknown {self.kind} id {entry_id!r}"))

    def uploads(self) -> list[E]:
        """The uploads, newest first (half-removed, broken or foreign folders left out).

        Returns
        -------
        list
        """
        entries = []
        for meta in sorted(self.folder.glob(f"*/{META}")):
            try:
                entries.append(self.upload(meta.parent.name))
            except (NotFoundError, OSError, ValueError, KeyError, TypeError):
                continue
        return sorted(entries, key=lambda e: e.created, reverse=True)

    def entries(self) -> list[E]:
        """The samples, then the uploads (newest first).

        Returns
        -------
        list
        """
        return [*self.samples(), *self.uploads()]

    def get(self, entry_id: str) -> E:
        """The sample or upload ``entry_id``.

        Returns
        -------
        entry

        Raises
        ------
        NotFoundError
            A malformed id, or one that names nothing here.
        """
        check_id(entry_id, self.kind)
        sample = self.sample(entry_id)
        return self.upload(entry_id) if sample is None else sample

    def create(self, upload: Path, build: Callable[[Path], dict[str, Any]]) -> E:
        """Make a new upload out of a received body, atomically; the body is removed in any case.

        ``build`` fills an empty folder from ``upload`` (checking and parsing it) and returns the
        fields of its ``meta.json``; ``id`` and ``created`` are added here. The folder is built
        under ``staging`` and renamed into ``folder`` when complete: on any failure
        nothing is kept, and no reader ever sees a half-built entry.

        Parameters
        ----------
        upload : Path
            The received body (a temporary file).
        build : callable
            ``build(folder) -> dict``: raises to refuse the upload.

        Returns
        -------
        entry
            The new upload, read back from its place.
        """
        entry_id = new_id()
        building = self.staging / f"new-{self.folder.name}-{entry_id}"
        try:
            fields = build(building)
            building.mkdir(parents=True, exist_ok=True)
            write_json_atomic(building / META, {"id": entry_id, **fields, "created": now()})
            building.rename(self.folder / entry_id)
        except BaseException:
            shutil.rmtree(building, ignore_errors=True)
            raise
        finally:
            upload.unlink(missing_ok=True)
        return self.upload(entry_id)
