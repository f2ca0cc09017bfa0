"""Reference libraries in the app: the bundled one, and libraries uploaded as a zip (a ``.toml`` and its files).

An upload goes through the same checks as a model's (:func:`~viewvote.app.uploads.safe_extract`: size,
member count, compression ratio, no links or paths outside the folder); the library file is then
checked as the CLI checks it (:func:`viewvote.references.library.load_library`, every problem one line),
and every model and photo it names must lie inside the upload (``pkg:`` and ``sh3f:`` names of the
server's installed packages and catalogs are allowed). Nothing is described at upload: the
references are described by the first job that uses the library, through the store, once.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from .._checker import PACKAGE_PREFIX
from ..model.sh3f import PREFIX as SH3F_PREFIX
from ..networks.cards import looks_like_path
from ..references.library import BUNDLED, LibraryFileError, bundled_path, load_library
from ..settings import DEFAULT_NETWORK
from .collection import Collection
from .uploads import UploadError, display_name, is_zip, safe_extract


@dataclass
class ReferenceSetEntry:
    """A reference library the app can match jobs to."""

    id: str
    name: str
    kind: str  # 'bundled' or 'upload'
    path: str  # the library file, or 'bundled'
    n_references: int
    labels: list[str]
    network: str
    created: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "name": self.name,
            "kind": self.kind,
            "n_references": self.n_references,
            "n_labels": len(self.labels),
            "labels": self.labels[:200],
            "network": self.network,
            "created": self.created,
        }


def _outside(entry: object) -> bool:
    """A file entry of a library that could name something outside its upload folder."""
    if not isinstance(entry, str) or entry.startswith((PACKAGE_PREFIX, SH3F_PREFIX)):
        return False
    path = PurePosixPath(entry.replace("\\", "/"))
    return path.is_absolute() or ".." in path.parts or ":" in entry.split("/")[0]


class ReferenceSets(Collection[ReferenceSetEntry]):
    """The bundled library and the uploaded ones (one folder per upload, built under ``staging``)."""

    kind = "reference library"

    def from_meta(self, entry_id: str, folder: Path, meta: dict[str, Any]) -> ReferenceSetEntry:
        return ReferenceSetEntry(
            entry_id,
            meta["name"],
            "upload",
            str(folder / "files" / meta["file"]),
            int(meta["n_references"]),
            list(meta["labels"]),
            meta["network"],
            meta.get("created", ""),
        )

    def bundled(self) -> ReferenceSetEntry:
        """The library viewvote ships (its labels read from the default network's descriptors)."""
        import numpy as np

        with np.load(bundled_path(DEFAULT_NETWORK), allow_pickle=False) as z:
            labels = sorted({str(s) for s in z["labels"]})
            n = len(z["labels"])
        return ReferenceSetEntry(
            BUNDLED, "bundled: household3d and realscan categories", "bundled", BUNDLED, n, labels, DEFAULT_NETWORK
        )

    def samples(self) -> list[ReferenceSetEntry]:
        return [self.bundled()]

    def sample(self, entry_id: str) -> ReferenceSetEntry | None:
        return self.bundled() if entry_id == BUNDLED else None

    def add(self, upload: Path, name: str | None) -> ReferenceSetEntry:
        """Turn a received zip (one ``.toml`` library at its top and the files it names) into a library entry.

        Raises
        ------
        UploadError
            Not a zip, an unsafe or oversized one, no or several library files, a library that does
            not check (its problems, one per line), or one naming files outside the upload.
        """
        try:
            return self.create(upload, lambda folder: self._unpack(upload, folder, name))
        except LibraryFileError as exc:
            raise UploadError("; ".join(f"{Path(exc.path).name}: {p}" for p in exc.problems)) from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise UploadError(f"the library file is not readable TOML: {' '.join(str(exc).split())}") from None

    def _unpack(self, upload: Path, folder: Path, name: str | None) -> dict[str, Any]:
        """Extract and check the zip into ``folder / 'files'``; the fields of the entry's ``meta.json``."""
        files_dir = folder / "files"
        if not is_zip(upload):
            raise UploadError(
                "a reference library is uploaded as a zip: the library's .toml file and the models and photos it names", 415
            )
        extracted = safe_extract(upload, files_dir, self.limits)
        tomls = [p for p in extracted if p.suffix.lower() == ".toml" and p.parent == files_dir]
        if len(tomls) != 1:
            found = ", ".join(p.name for p in tomls) or "none"
            raise UploadError(f"the zip must hold one library .toml file at its top, found {found}")
        library_file = tomls[0]
        data = tomllib.loads(library_file.read_text("utf-8"))
        outside = [
            f
            for ref in data.get("references", [])
            if isinstance(ref, dict)
            for f in [*ref.get("files", []), *ref.get("photos", [])]
            if _outside(f)
        ]
        if outside:
            raise UploadError(f"{library_file.name}: names files outside the upload: {', '.join(map(str, outside[:3]))}")
        if isinstance(data.get("network"), str) and looks_like_path(data["network"]):
            raise UploadError(
                f"{library_file.name}: network {data['network']!r} is a model file; the app runs only registered "
                "networks (add your own on the server with 'viewvote networks add CARD')"
            )
        spec = load_library(library_file)
        return {
            "name": display_name(name, library_file.stem),
            "file": library_file.name,
            "n_references": len(spec.references),
            "labels": sorted({r.label for r in spec.references}),
            "network": spec.network,
        }
