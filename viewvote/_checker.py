"""Checking the files a settings file names: one problem per line, every file resolved once.

:class:`FileChecker` is what the study files (:mod:`viewvote.study.spec`) and the reference
libraries (:mod:`viewvote.references.library`) read their entries with: files relative to the
settings file, ``pkg:<package>/<path>`` inside an installed package, ``sh3f:<catalog>/<member>``
and ``ARCHIVE!/MEMBER`` inside archives; unknown keys with the closest names; settings tables
into settings dataclasses.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

from ._extras import package_file
from .errors import ViewvoteError, closest_names
from .model.archive import materialize, split_archive_path
from .model.sh3f import PREFIX as SH3F_PREFIX
from .model.sh3f import CatalogNotFoundError, resolve_reference

PACKAGE_PREFIX = "pkg:"
"""Prefix of a file inside an installed Python package: ``pkg:<package>/<relative path>``."""

S = TypeVar("S")


def package_path(spec: str) -> Path | None:
    """The file of ``'pkg:<package>/<relative path>'`` in an installed package, or None when it is missing."""
    package, _, relative = spec.removeprefix(PACKAGE_PREFIX).partition("/")
    return package_file(package, *relative.split("/")) if package and relative else None


class FileChecker:
    """Collects the problems of one study file while its parts are read."""

    def __init__(self, path: Path) -> None:
        self.base = path.parent
        self.problems: list[str] = []
        self.missing_catalogs: dict[str, list[str]] = {}
        """A catalog that is not installed -> where it was named (one problem for all, at :meth:`finish`)."""

    def problem(self, text: str) -> None:
        """Record one problem; it stays one line whatever names it quotes (a file name may hold a newline)."""
        self.problems.append(" ".join(text.splitlines()) if "\n" in text or "\r" in text else text)

    def file(self, entry: object, where: str) -> str | None:
        """The absolute path of a file entry (relative to the study file, or ``pkg:``), None when missing."""
        if not isinstance(entry, str) or not entry:
            self.problem(f"{where}: a file must be a non-empty string, got {entry!r}")
            return None
        if entry.startswith(PACKAGE_PREFIX):
            try:
                found = package_path(entry)
            except (OSError, ValueError):  # too long a name
                found = None
            if found is None:
                self.problem(f"{where}: {entry} is not a file of an installed package (is the package installed?)")
                return None
            return os.fspath(found)
        if entry.startswith(SH3F_PREFIX) or split_archive_path(entry) is not None:
            return self.archive_member(entry, where)
        try:
            path = (self.base / entry).resolve()
            exists = path.is_file()
        except (OSError, ValueError) as exc:  # a NUL byte, too long a name, a loop of links
            self.problem(f"{where}: unusable file name {entry[:80]!r} ({' '.join(str(exc).split())[:80]})")
            return None
        if not exists:
            self.problem(f"{where}: missing file {entry}")
            return None
        return os.fspath(path)

    def archive_member(self, entry: str, where: str) -> str | None:
        """The extracted file of ``sh3f:<catalog>/<member>`` or ``ARCHIVE!/MEMBER`` (relative to the study file)."""
        try:
            if entry.startswith(SH3F_PREFIX):
                try:
                    reference = resolve_reference(entry)
                except CatalogNotFoundError as exc:
                    self.missing_catalogs.setdefault(str(exc), []).append(where)
                    return None
            else:  # ARCHIVE!/MEMBER, the archive relative to the study file
                reference = os.fspath(self.base / entry)
            return os.fspath(materialize(reference))
        except ViewvoteError as exc:
            self.problem(f"{where}: {exc}")
        except (OSError, ValueError) as exc:  # a NUL byte, too long a name
            self.problem(f"{where}: unusable file name {entry[:80]!r} ({' '.join(str(exc).split())[:80]})")
        return None

    def finish(self) -> None:
        """Add the problems collected per kind (a missing catalog once, with the number of objects that need it)."""
        for message, places in self.missing_catalogs.items():
            more = f" (and {len(places) - 1} more objects of this catalog)" if len(places) > 1 else ""
            self.problem(f"{places[0]}: {message}{more}")
        self.missing_catalogs.clear()

    def strings(self, value: object, where: str) -> list[str]:
        items = [value] if isinstance(value, str) else value
        if not isinstance(items, list) or not all(isinstance(v, str) for v in items):
            self.problem(f"{where}: expected a string or a list of strings, got {value!r}")
            return []
        return list(items)

    def unknown_keys(self, table: Mapping[str, Any], known: Sequence[str], where: str) -> None:
        for key in table:
            if key not in known:
                hint = closest_names(key, known, 1)
                self.problem(f"{where}: unknown key {key!r}" + (f"; did you mean {hint[0]!r}?" if hint else ""))

    def settings(self, cls: Callable[..., S], value: object, where: str) -> list[S]:
        """Instances of settings dataclass ``cls`` from a table or a list of tables (none: the defaults)."""
        tables = [{}] if value is None else [value] if isinstance(value, dict) else value
        if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
            self.problem(f"{where}: expected a table or a list of tables, got {value!r}")
            return []
        names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
        made: list[S] = []
        for i, table in enumerate(tables):
            label = where if len(tables) == 1 else f"{where}[{i}]"
            self.unknown_keys(table, names, label)
            values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items() if k in names}
            try:
                made.append(cls(**values))
            except (ViewvoteError, TypeError, ValueError) as exc:
                self.problem(f"{label}: {exc}")
        return made
