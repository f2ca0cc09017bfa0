"""Reference libraries in the app: the bundled one, and libraries uploaded as a zip (a ``.toml`` and its files).

An upload goes through the same checks as a model's (:func:`~viewvote.app.uploads.safe_extract`: size,
member count, compression ratio, no links or paths outside the folder); the library file is then
checked as the CLI checks it (:func:`viewvote.references.load_library`, every problem one line),
and every model and photo it names must lie inside the upload (``pkg:`` and ``sh3f:`` names of the
server's installed packages and catalogs are allowed). Nothing is described at upload: the
references are described by the first job that uses the library, through the store, once.
"""

from __future__ import annotations

import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from .._checker import PACKAGE_PREFIX
from .._files import write_json_atomic
from ..model.sh3f import PREFIX as SH3F_PREFIX
from ..networks.cards import looks_like_path
from ..references.library import BUNDLED, LibraryFileError, bundled_path, load_library
from ..settings import DEFAULT_NETWORK
from .collection import NotFoundError, check_id, new_id
from .collection import now as _now
from .collection import read_meta as _read_meta
from .uploads import UploadError, UploadLimits, display_name, is_zip, safe_extract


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


class ReferenceSets:
    """The bundled library and the uploaded ones under ``root`` (one folder per upload)."""

    def __init__(self, root: Path, limits: UploadLimits) -> None:
        self.root = root
        self.limits = limits
        self.root.mkdir(parents=True, exist_ok=True)

    def bundled(self) -> ReferenceSetEntry:
        import numpy as np

        with np.load(bundled_path(DEFAULT_NETWORK), allow_pickle=False) as z:
            labels = sorted({str(s) for s in z["labels"]})
            n = len(z["labels"])
        return ReferenceSetEntry(
            BUNDLED, "bundled: household3d and realscan categories", "bundled", BUNDLED, n, labels, DEFAULT_NETWORK
        )

    def list(self) -> list[ReferenceSetEntry]:
        uploads = []
        for meta in sorted(self.root.glob("*/meta.json")):
            try:
                uploads.append(self.get(meta.parent.name))
            except (NotFoundError, OSError, ValueError, KeyError, TypeError):  # half-removed or foreign folders
                continue
        return [self.bundled(), *sorted(uploads, key=lambda e: e.created, reverse=True)]

    def get(self, set_id: str) -> ReferenceSetEntry:
        """The library ``set_id`` (``'bundled'`` or an upload's id); :class:`NotFoundError` for anything else."""
        if set_id == BUNDLED:
            return self.bundled()
        check_id(set_id, "reference library")
        folder = self.root / set_id
        meta = _read_meta(folder, f"unknown reference library id {set_id!r}")
        return ReferenceSetEntry(
            set_id,
            meta["name"],
            "upload",
            str(folder / "files" / meta["file"]),
            int(meta["n_references"]),
            list(meta["labels"]),
            meta["network"],
            meta.get("created", ""),
        )

    def add(self, upload: Path, name: str | None) -> ReferenceSetEntry:
        """Turn a received zip (one ``.toml`` library at its top and the files it names) into a library entry.

        Raises
        ------
        UploadError
            Not a zip, an unsafe or oversized one, no or several library files, a library that does
            not check (its problems, one per line), or one naming files outside the upload.
        """
        set_id = new_id()
        folder = self.root / set_id
        files_dir = folder / "files"
        try:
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
            meta = {
                "id": set_id,
                "name": display_name(name, library_file.stem),
                "file": library_file.name,
                "n_references": len(spec.references),
                "labels": sorted({r.label for r in spec.references}),
                "network": spec.network,
                "created": _now(),
            }
            write_json_atomic(folder / "meta.json", meta)
        except LibraryFileError as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise UploadError("; ".join(f"{Path(exc.path).name}: {p}" for p in exc.problems)) from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise UploadError(f"the library file is not readable TOML: {' '.join(str(exc).split())}") from None
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        finally:
            upload.unlink(missing_ok=True)
        return self.get(set_id)


__all__ = ["NotFoundError", "ReferenceSetEntry", "ReferenceSets"]
