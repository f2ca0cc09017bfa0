"""The files an MJCF document reads: its includes, meshes, textures, height fields.

They are resolved as MuJoCo resolves them, and checked before MuJoCo opens them. :func:`scan`
walks the document with ElementTree (no compile), following ``<include>``\\ s in place, and
resolves every file an element names (:func:`references`); :func:`mjcf_files` lists the existing
ones for the content hash. :func:`check_files` and :func:`check_builtin` refuse, before
:func:`~viewvote.model.mjcf.read_mjcf` hands the model to MuJoCo, a file that is no regular file or
too large, and a texture too large to decode (the limits of :mod:`viewvote.model.mjcf`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..errors import ModelLoadError
from ..settings import OversizeAction
from .image_limits import DECODE_FACTOR, ImageLimits, decode_cap, open_header
from .textures import MAX_ASSET_BYTES, regular_file

MAX_INCLUDES = 1000
"""Most XML files one model's ``<include>``\\ s are followed into (each file once: MuJoCo refuses a repeated include)."""

CUBE_FILE_ATTRIBUTES = ("fileright", "fileleft", "fileup", "filedown", "filefront", "fileback")
"""A cube or skybox texture's six face files."""

FILE_ATTRIBUTES: dict[str, tuple[str, ...]] = {
    "mesh": ("file",),
    "hfield": ("file",),
    "skin": ("file",),
    "flexcomp": ("file",),
    "texture": ("file", *CUBE_FILE_ATTRIBUTES),
    "model": ("file",),
}
"""The elements that name asset files, and their attributes that do."""

ASSET_DIRECTORY = {"texture": "texturedir"}
"""The ``<compiler>`` attribute that holds an element's folder (``meshdir`` for the others; ``assetdir`` is the fallback)."""


@dataclass(frozen=True)
class Reference:
    """One file an MJCF model names.

    Attributes
    ----------
    kind : str
        The naming element's tag (``'mesh'``, ``'texture'``, ``'include'``, ...).
    name : str
        The file as the attribute writes it.
    path : Path
        Where MuJoCo finds it: the first of its candidate locations that exists, else the first.
    element : xml.etree.ElementTree.Element
        The naming element.
    """

    kind: str
    name: str
    path: Path
    element: ET.Element


class Unreadable(Exception):
    """An XML file of the model (the file itself or an included one) that does not parse: ``(file, one-line why)``."""


def root_tag(path: Path) -> str:
    """The tag of the first element of ``path`` (only the start of the file is parsed)."""
    for _, element in ET.iterparse(path, events=("start",)):
        return str(element.tag)
    return ""


def exists(path: Path) -> bool:
    """Whether ``path`` exists; never raises (a name too long for the file system does not)."""
    try:
        return path.exists()
    except (OSError, ValueError):
        return False


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise Unreadable(path, f"not well-formed XML: {exc} (ParseError)") from None
    except (OSError, UnicodeError, LookupError) as exc:  # LookupError: an unknown encoding declared
        raise Unreadable(path, f"cannot be read: {' '.join(str(exc).split())} ({type(exc).__name__})") from None


def _candidates(name: str, folder: str, model_dir: Path, including_dir: Path) -> list[Path]:
    """Where MuJoCo looks for the file ``name`` of an element in folder ``folder`` (a compiler dir, or ``''``).

    Measured on MuJoCo 4.2: relative to the main model's folder first, then to the folder of the
    XML file holding the element (an included file).
    """
    if Path(name).is_absolute():
        return [Path(name)]
    if Path(folder).is_absolute():
        return [Path(folder) / name]
    found = [model_dir / folder / name]
    if including_dir != model_dir:
        found.append(including_dir / folder / name)
    return found


def _first_existing(candidates: list[Path]) -> Path:
    return next((c for c in candidates if exists(c)), candidates[0])


def _elements(path: Path, model_dir: Path, seen: set[Path] | None = None) -> Iterator[tuple[ET.Element, Path, Reference | None]]:
    """Every element of ``path`` in document order, included files expanded in place (each file once, as MuJoCo allows).

    Yields ``(element, folder of the file holding it, reference)``, the reference for ``<include>`` only.

    Raises
    ------
    Unreadable
        A file that does not parse; a missing include is left to MuJoCo, which names it.
    """
    for element in _parse(path).iter():
        if element.tag != "include" or "file" not in element.attrib:
            yield element, path.parent, None
            continue
        name = element.attrib["file"]
        include = Reference("include", name, _first_existing(_candidates(name, "", model_dir, path.parent)), element)
        yield element, path.parent, include
        seen = {path} if seen is None else seen
        if len(seen) < MAX_INCLUDES and include.path not in seen and regular_file(include.path):
            seen.add(include.path)
            yield from _elements(include.path, model_dir, seen)


def references(path: Path) -> list[Reference]:
    """The files the MJCF model ``path`` names (:func:`scan`'s first half)."""
    return scan(path)[0]


def scan(path: Path) -> tuple[list[Reference], list[ET.Element]]:
    """The files the MJCF model ``path`` names, resolved as MuJoCo resolves them.

    An element's file is looked for under the ``<compiler>``'s ``meshdir`` (meshes, height fields,
    skins, flexcomps) or ``texturedir`` (textures), either falling back to ``assetdir``; relative
    folders are relative to the main file's folder (then to the included file's); ``strippath``
    drops a file's folders. Included files are read too (their references follow theirs).

    Parameters
    ----------
    path : Path
        The main MJCF file.

    Returns
    -------
    references : list of Reference
        In document order; the files need not exist.
    textures : list of xml.etree.ElementTree.Element
        Every ``<texture>`` element, those without a file (procedural ones) included.

    Raises
    ------
    Unreadable
        The file, or an included file, does not parse.
    """
    model_dir = path.parent
    compiler: dict[str, str] = {}
    found: list[Reference] = []
    textures: list[ET.Element] = []
    for element, including_dir, include in _elements(path, model_dir):
        if include is not None:
            found.append(include)
        elif element.tag == "compiler":
            compiler.update(element.attrib)
        elif element.tag in FILE_ATTRIBUTES:
            if element.tag == "texture":
                textures.append(element)
            attribute = ASSET_DIRECTORY.get(element.tag, "meshdir")
            folder = compiler.get(attribute, compiler.get("assetdir", ""))
            for key in FILE_ATTRIBUTES[element.tag]:
                name = element.attrib.get(key)
                if not name:
                    continue
                if compiler.get("strippath", "false").lower() == "true":
                    name = Path(name).name
                found.append(
                    Reference(element.tag, name, _first_existing(_candidates(name, folder, model_dir, including_dir)), element)
                )
    return found, textures


def mjcf_files(path: Path) -> list[Path]:
    """The MJCF file and every existing file it references (meshes, textures, includes, sub-models), for the content hash.

    Parsed with ElementTree, not compiled (:func:`references`); a ``<model>`` sub-model's own
    references are listed after it. A file that does not parse ends the list there (the load
    reports it).

    Parameters
    ----------
    path : Path

    Returns
    -------
    list of Path
        ``path`` first, then the referenced regular files, each once, in document order.
    """
    files = [path]

    def add(model: Path, depth: int) -> None:
        try:
            found = references(model)
        except Unreadable:
            return
        for ref in found:
            if ref.path not in files and regular_file(ref.path):
                files.append(ref.path)
                if ref.kind == "model" and depth < MAX_INCLUDES:
                    add(ref.path, depth + 1)

    add(path, 0)
    return files


def check_files(path: Path, found: list[Reference], limits: ImageLimits) -> None:
    """Refuse, before MuJoCo opens anything, a file that is no regular file or too large, and a texture too large to decode."""
    for ref in found:
        if exists(ref.path) and not regular_file(ref.path):
            raise ModelLoadError(f"{path}: the {ref.kind} file {ref.name!r} ({ref.path}) is not a regular file")
        if regular_file(ref.path) and ref.path.stat().st_size > MAX_ASSET_BYTES:
            raise ModelLoadError(
                f"{path}: the {ref.kind} file {ref.name!r} ({ref.path}) is {ref.path.stat().st_size / 1e9:.1f} GB, "
                f"larger than {MAX_ASSET_BYTES / 1e9:.1f} GB"
            )
        if ref.kind in ("texture", "hfield") and regular_file(ref.path):
            try:
                with open_header(ref.path) as im:
                    size = im.size
            except (OSError, ValueError, SyntaxError):  # no image Pillow knows: MuJoCo says what is wrong with it
                continue
            if ref.kind == "texture":
                _check_size(path, f"texture {ref.path}", size, limits)
            else:  # a height field is no texture: only the decode cap applies
                _check_size(path, f"height field {ref.path}", size, ImageLimits(limits.max_texture_mp, OversizeAction.DOWNSCALE))


def check_builtin(path: Path, textures: list[ET.Element], limits: ImageLimits) -> None:
    """Refuse a procedural texture (``builtin=``) whose declared size is over the decode cap (MuJoCo allocates it whole)."""
    cap = decode_cap(limits.max_pixels)
    for element in textures:
        if element.attrib.get("builtin", "none") != "none":
            width, height = _int(element.attrib.get("width")), _int(element.attrib.get("height"))
            faces = 6 if element.attrib.get("type", "cube") in ("cube", "skybox") else 1
            pixels = faces * max(width, height) ** 2 if faces == 6 else width * height
            if pixels > cap:
                name = element.attrib.get("name", "(unnamed)")
                raise ModelLoadError(
                    f"{path}: procedural texture {name!r} of {width} x {height} pixels ({pixels / 1e6:.1f} MP in all) is too "
                    f"large to generate: over {cap / 1e6:.1f} MP, {DECODE_FACTOR}x the limit of {limits.max_texture_mp:g} MP"
                )


def _int(text: str | None) -> int:
    try:
        return max(0, int(float(text or 0)))
    except (ValueError, OverflowError):
        return 0


def _check_size(path: Path, what: str, size: tuple[int, int], limits: ImageLimits) -> None:
    """Refuse an image MuJoCo would decode whole: over the decode cap always, over the limit when refusing."""
    width, height = size
    pixels, megapixels = width * height, width * height / 1e6
    if pixels <= limits.max_pixels:
        return
    if pixels > decode_cap(limits.max_pixels):
        raise ModelLoadError(
            f"{path}: {what} of {width} x {height} pixels ({megapixels:.1f} MP) is too large to decode: over "
            f"{decode_cap(limits.max_pixels) / 1e6:.1f} MP, {DECODE_FACTOR}x the limit of {limits.max_texture_mp:g} MP; "
            f"make it smaller, or raise max_texture_mp to at least {megapixels:.1f}"
        )
    if limits.oversize == OversizeAction.REFUSE:
        raise ModelLoadError(
            f"{path}: {what} of {width} x {height} pixels ({megapixels:.1f} MP) is larger than the limit of "
            f"{limits.max_texture_mp:g} MP; make it smaller, or raise max_texture_mp to at least {megapixels:.1f}"
        )
