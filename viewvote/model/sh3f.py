"""Sweet Home 3D furniture catalogs (``.sh3f``): the models they hold and what their catalog says of each.

A catalog is a zip archive of OBJ + MTL + texture folders with a ``PluginFurnitureCatalog.properties``
file (Java properties) that lists every piece of furniture as numbered keys: ``id#7``, ``name#7``,
``category#7``, ``model#7`` (the OBJ inside the archive), ``creator#7``, ``width#7`` / ``depth#7`` /
``height#7`` (centimetres), ``modelRotation#7`` (a 3x3 matrix, rows first, that turns the OBJ into
Sweet Home 3D's Y-up frame) and more. Debian's ``sweethome3d-furniture`` package installs five of
them under ``/usr/share/sweethome3d/furniture``.

* :func:`read_catalog` reads the catalog of an archive (:class:`Catalog`, :class:`CatalogItem`);
  :func:`parse_properties` is the ``java.util.Properties`` reader it uses.
* A model of a catalog is a file like any other: ``CATALOG.sh3f!/MEMBER`` (see
  :mod:`viewvote.model.archive`), or in a study file ``sh3f:<catalog stem>/<member>``, found on
  :func:`catalog_dirs` (:func:`resolve_reference`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import ModelLoadError, closest_names
from .archive import SH3F_SUFFIX, ZIP_ERRORS, ArchiveError, archive_member_path, file_identity, one_line, open_archive

SUFFIX = SH3F_SUFFIX
PREFIX = "sh3f:"
"""Prefix of a model of a catalog on :func:`catalog_dirs` in a study file: ``sh3f:<catalog stem>/<member>``."""

CATALOG_FILE = "PluginFurnitureCatalog.properties"
"""The catalog inside the archive (the default locale's; ``_fr``, ``_de``... hold translations)."""

PATH_VARIABLE = "VIEWVOTE_SH3F_PATH"
"""Folders searched for catalogs before :data:`DEFAULT_DIRS`, separated by ``os.pathsep``."""

DEFAULT_DIRS = ("/usr/share/sweethome3d/furniture", "~/.eteks/sweethome3d/furniture")
"""Debian's ``sweethome3d-furniture`` package, and Sweet Home 3D's own folder of imported catalogs."""

MAX_CATALOG_BYTES = 16 << 20
"""Largest properties file read (the biggest shipped one is 148 KB)."""

_ITEM_KEY = re.compile(r"^([A-Za-z]+)#(\d+)$")


class CatalogError(ModelLoadError):
    """A furniture catalog that cannot be read, or a reference to a model it does not hold."""


class CatalogNotFoundError(CatalogError):
    """A catalog that is on none of :func:`catalog_dirs` (not installed)."""


@dataclass(frozen=True)
class CatalogItem:
    """One piece of furniture of a catalog.

    Attributes
    ----------
    index : int
        Its number in the properties file (``name#index``).
    id, name, category, creator : str
        As the catalog writes them (``creator`` may be empty).
    tags : tuple of str
    model : str
        The OBJ's path inside the archive (no leading ``/``).
    size_cm : (3,) tuple of float
        Width, depth and height in centimetres (NaN where the catalog has none).
    up : str
        The OBJ's up axis (``'y'``, ``'z'``, ``'-x'``...): Y, unless ``modelRotation`` turns another
        axis up; a rotation that is not a quarter turn about the axes keeps the nearest axis.
    door_or_window : bool
    properties : dict of str to str
        Every key of the item without its ``#index`` (those above included).
    """

    index: int
    id: str
    name: str
    category: str
    creator: str
    tags: tuple[str, ...]
    model: str
    size_cm: tuple[float, float, float]
    up: str
    door_or_window: bool
    properties: Mapping[str, str] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Catalog:
    """A furniture catalog: the archive, its own fields and its items in file order.

    Attributes
    ----------
    path : Path
        The ``.sh3f`` archive.
    info : dict of str to str
        The catalog's keys without ``#index`` (``id``, ``name``, ``description``, ``version``,
        ``license``, ``provider``...).
    items : tuple of CatalogItem
    """

    path: Path
    info: Mapping[str, str]
    items: tuple[CatalogItem, ...]

    @property
    def name(self) -> str:
        return self.info.get("name", self.path.stem)

    def item(self, key: str) -> CatalogItem:
        """The item whose ``id`` or ``model`` path (with or without a leading ``/``) is ``key``.

        Raises
        ------
        CatalogError
            No such item; the message suggests the closest ids.
        """
        wanted = key.lstrip("/")
        for item in self.items:
            if wanted in (item.id, item.model):
                return item
        short = {item.id.rpartition("#")[2]: item.id for item in self.items}  # 'Blend Swap CC-0#armchair' -> 'armchair'
        hint = [short[name] for name in closest_names(wanted.rpartition("#")[2], list(short), 3)]
        suggestion = f"; did you mean {', '.join(repr(h) for h in hint)}?" if hint else ""
        raise CatalogError(f"{self.path}: no item {key!r} among its {len(self.items)}{suggestion}")

    def member_path(self, item: CatalogItem) -> str:
        """``ARCHIVE!/MEMBER`` of the item's model: a path every model loader takes."""
        return archive_member_path(self.path, item.model)


def parse_properties(text: str) -> dict[str, str]:
    """Keys and values of a Java properties file, as ``java.util.Properties.load`` reads them.

    Natural lines end at ``\\n``, ``\\r`` or ``\\r\\n``; a line whose first non-blank character is
    ``#`` or ``!`` is a comment. A logical line goes on over the next natural line when it ends in
    an odd number of backslashes (the next line's leading blanks are dropped). The key runs to the
    first unescaped ``=``, ``:`` or blank; blanks, then one ``=`` or ``:``, then blanks follow
    before the value. In keys and values ``\\t``, ``\\n``, ``\\r``, ``\\f`` and ``\\uXXXX`` are
    escapes and a backslash before any other character stands for that character (``\\uXXXX``
    are UTF-16 code units: a surrogate pair is one character, a lone half becomes U+FFFD). A later
    key replaces an earlier one. Blanks are space, tab and form feed.

    Raises
    ------
    ValueError
        A malformed ``\\uXXXX`` escape (Java raises ``IllegalArgumentException``).
    """
    blanks = " \t\f"
    out: dict[str, str] = {}
    lines = re.split(r"\r\n|\r|\n", text)
    i = 0
    while i < len(lines):
        line = lines[i].lstrip(blanks)
        i += 1
        if not line or line[0] in "#!":
            continue
        while _continues(line) and i < len(lines):
            line = line[:-1] + lines[i].lstrip(blanks)
            i += 1
        if _continues(line):  # a continuation at the end of the file continues with nothing
            line = line[:-1]
        key_end = _key_end(line)
        rest = line[key_end:].lstrip(blanks)
        if rest[:1] in ("=", ":"):
            rest = rest[1:].lstrip(blanks)
        out[_unescape(line[:key_end])] = _unescape(rest)
    return out


def _continues(line: str) -> bool:
    trailing = len(line) - len(line.rstrip("\\"))
    return trailing % 2 == 1


def _key_end(line: str) -> int:
    i = 0
    while i < len(line):
        ch = line[i]
        if ch == "\\":
            i += 2
            continue
        if ch in "=: \t\f":
            return i
        i += 1
    return len(line)


_ESCAPES = {"t": "\t", "n": "\n", "r": "\r", "f": "\f"}


def _unescape(text: str) -> str:
    if "\\" not in text:
        return text
    out: list[str] = []
    i = 0
    while i < len(text):
        ch = text[i]
        if ch != "\\" or i + 1 >= len(text):
            out.append(ch if ch != "\\" else "")
            i += 1
            continue
        nxt = text[i + 1]
        if nxt == "u":
            digits = text[i + 2 : i + 6]
            if len(digits) < 4 or not all(c in "0123456789abcdefABCDEF" for c in digits):
                raise ValueError(f"malformed \\uxxxx escape {text[i : i + 6]!r}")
            out.append(chr(int(digits, 16)))
            i += 6
            continue
        out.append(_ESCAPES.get(nxt, nxt))
        i += 2
    text = "".join(out)
    if any("\ud800" <= ch <= "\udfff" for ch in text):  # UTF-16 escapes: join pairs as Java's strings do, replace lone halves
        text = text.encode("utf-16-le", "surrogatepass").decode("utf-16-le", "replace")
    return text


def decode_properties(data: bytes) -> str:
    """The text of a properties file: UTF-8, else ISO 8859-1 (what Java's resource bundles read since Java 9)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def up_axis(rotation: str | None) -> str:
    """The OBJ axis that Sweet Home 3D's ``modelRotation`` (9 numbers, rows first) turns onto +Y.

    Without a rotation the OBJ is Y-up. The axis is the nearest one to the rotation's second row
    (``R^T e_y``), so a near-identity rotation (a small tilt correction) keeps ``'y'``.

    Raises
    ------
    ValueError
        Not 9 finite numbers.
    """
    if rotation is None or not rotation.strip():
        return "y"
    values = [float(v) for v in rotation.split()]
    if len(values) != 9 or not np.isfinite(values).all():
        raise ValueError(f"modelRotation must be 9 finite numbers, got {rotation!r}")
    row = np.asarray(values[3:6])
    k = int(np.argmax(np.abs(row)))
    if row[k] == 0:
        raise ValueError(f"modelRotation {rotation!r} turns no axis up")
    return ("-" if row[k] < 0 else "") + "xyz"[k]


def read_catalog(path: str | os.PathLike[str]) -> Catalog:
    """Read the catalog of a ``.sh3f`` archive.

    Parameters
    ----------
    path : path
        The archive.

    Returns
    -------
    Catalog

    Raises
    ------
    CatalogError
        Not a zip, no ``PluginFurnitureCatalog.properties``, a properties file that does not
        parse, or an item without a ``model``; one line naming the archive.
    """
    archive_path = Path(path)
    try:
        identity = file_identity(archive_path)
    except ArchiveError as exc:
        raise CatalogError(f"{archive_path}: no such catalog") from exc
    return _read_catalog(archive_path.resolve(), identity)


@lru_cache(maxsize=16)
def _read_catalog(path: Path, _stat: tuple[int, int]) -> Catalog:
    with open_archive(path) as archive:
        try:
            info = archive.getinfo(CATALOG_FILE)
        except KeyError:
            raise CatalogError(f"{path}: not a Sweet Home 3D furniture catalog (no {CATALOG_FILE})") from None
        except ZIP_ERRORS as exc:
            raise CatalogError(f"{path}: not a readable zip archive ({one_line(exc)})") from exc
        if info.file_size > MAX_CATALOG_BYTES:
            raise CatalogError(f"{path}: {CATALOG_FILE} is {info.file_size} bytes (limit {MAX_CATALOG_BYTES})")
        try:
            data = archive.read(info)
        except ZIP_ERRORS as exc:
            raise CatalogError(f"{path}: {CATALOG_FILE} cannot be read ({one_line(exc)})") from exc
    try:
        properties = parse_properties(decode_properties(data))
    except ValueError as exc:
        raise CatalogError(f"{path}: {CATALOG_FILE} does not parse ({one_line(exc)})") from exc
    return Catalog(path, *_items(path, properties))


def _items(path: Path, properties: Mapping[str, str]) -> tuple[dict[str, str], tuple[CatalogItem, ...]]:
    own: dict[str, str] = {}
    grouped: dict[int, dict[str, str]] = {}
    for key, value in properties.items():
        match = _ITEM_KEY.match(key)
        if match is None:
            own[key] = value
        else:
            grouped.setdefault(int(match.group(2)), {})[match.group(1)] = value
    items = []
    for index in sorted(grouped):
        fields_ = grouped[index]
        model = fields_.get("model", "").strip().lstrip("/")
        if not model:
            raise CatalogError(f"{path}: item #{index} ({fields_.get('name', 'no name')!r}) has no model")
        try:
            up = up_axis(fields_.get("modelRotation"))
        except ValueError as exc:
            raise CatalogError(f"{path}: item #{index}: {exc}") from exc
        items.append(
            CatalogItem(
                index=index,
                id=fields_.get("id", f"#{index}"),
                name=fields_.get("name", ""),
                category=fields_.get("category", ""),
                creator=fields_.get("creator", ""),
                tags=tuple(t.strip() for t in fields_.get("tags", "").split(",") if t.strip()),
                model=model,
                size_cm=(_number(fields_.get("width")), _number(fields_.get("depth")), _number(fields_.get("height"))),
                up=up,
                door_or_window=fields_.get("doorOrWindow", "false").strip().lower() == "true",
                properties=fields_,
            )
        )
    return own, tuple(items)


def _number(text: str | None) -> float:
    try:
        return float(text) if text is not None else float("nan")
    except ValueError:
        return float("nan")


def catalog_dirs() -> list[Path]:
    """Where catalogs are looked for: ``$VIEWVOTE_SH3F_PATH`` (``os.pathsep``-separated), then :data:`DEFAULT_DIRS`."""
    extra = [p for p in os.environ.get(PATH_VARIABLE, "").split(os.pathsep) if p]
    return [Path(p).expanduser() for p in [*extra, *DEFAULT_DIRS]]


def find_catalog(stem: str) -> Path:
    """The catalog ``<stem>.sh3f`` on :func:`catalog_dirs`.

    Raises
    ------
    CatalogNotFoundError
        Not found; the message names the folders searched and how to install the catalogs.
    """
    for folder in catalog_dirs():
        candidate = folder / f"{stem}{SUFFIX}"
        if candidate.is_file():
            return candidate
    searched = ", ".join(os.fspath(p) for p in catalog_dirs())
    raise CatalogNotFoundError(
        f"no furniture catalog {stem}{SUFFIX} in {searched} "
        f"(install Debian's sweethome3d-furniture, or add its folder to {PATH_VARIABLE})"
    )


def resolve_reference(reference: str) -> str:
    """``'sh3f:<catalog stem>/<member>'`` -> ``'<folder>/<stem>.sh3f!/<member>'`` (the catalog found, the member unchecked).

    Raises
    ------
    CatalogError
        Not such a reference, or the catalog is not on :func:`catalog_dirs`.
    """
    stem, _, member = reference.removeprefix(PREFIX).partition("/")
    if not reference.startswith(PREFIX) or not stem or not member:
        raise CatalogError(f"{reference!r}: expected {PREFIX}<catalog>/<path of the model inside it>")
    return archive_member_path(find_catalog(stem), member)
