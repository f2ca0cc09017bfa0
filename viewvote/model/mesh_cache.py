"""The parsed-mesh cache: a mesh file read once by trimesh, then loaded as arrays without it.

Importing trimesh costs about 0.6 s and parsing an OBJ scan another 0.1-0.5 s: most of a
command's start-up. Once a file has been parsed, its :class:`~viewvote.model.model3d.MeshPart`
arrays (textures decoded) are kept under ``$VIEWVOTE_CACHE/meshes`` (default
``~/.cache/viewvote/meshes``) in an uncompressed ``.npz``, keyed by the SHA-256 of the file and of
every file it pulls in (an OBJ's MTL and textures), the up rotation, the texture limit
(``max_texture_mp``: the same file gives other textures under another limit), :data:`FORMAT_VERSION`
and the installed trimesh version. A later load of the same bytes reads the arrays back (a few
milliseconds) and never imports trimesh. Entries are written atomically; one that does not
read back is rebuilt; the oldest are removed beyond :data:`MAX_CACHE_BYTES`. A file whose parse
warns (a texture that does not decode, or one downscaled to the texture limit) is not cached, so
that every load says so.

Every format whose input files the hash covers is cached (:data:`CACHED_SUFFIXES`): a ``.gltf``'s
buffers and images, a COLLADA file's images, the meshes (with their MTLs and textures) a URDF
places and the meshes, textures and includes of an MJCF are in it
(:func:`~viewvote.model.model3d.source_files`); the version of the package that parses a format
beside trimesh (:data:`READERS`) is in the key too. A warm load of a URDF, an MJCF or a 3MF then
imports neither yourdfpy, MuJoCo nor lib3mf.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import logging
import os
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._files import cache_dir, write_atomic
from ..settings import DEFAULT_MAX_TEXTURE_MP
from .parts import MeshPart

logger = logging.getLogger(__name__)

FORMAT_VERSION = 4
"""Bumped when the loader's output for the same file changes: older entries are then ignored (3: textures
over the texture limit are downscaled to it; 4: points beside a file's meshes are kept, so never cached)."""

CACHED_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off", ".dae", ".3mf", ".urdf", ".xml")
"""Formats whose every input file is covered by the key (see the module docstring)."""
READERS = {".dae": "pycollada", ".3mf": "lib3mf", ".urdf": "yourdfpy", ".xml": "mujoco"}
"""Suffix -> the package that parses it (with trimesh, or instead of it): its version is part of the key."""

MAX_CACHE_BYTES = 2 << 30
"""Most bytes the cache keeps; the least recently written entries go first."""

_OPTIONAL = ("uv", "texture", "vertex_colors")


def mesh_cache_root() -> Path:
    """``$VIEWVOTE_CACHE/meshes`` (``~/.cache/viewvote/meshes`` when the variable is unset)."""
    return cache_dir("meshes")


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "none"


def cache_key(
    files_sha256: str, rotation: NDArray[np.float64], max_texture_mp: float = DEFAULT_MAX_TEXTURE_MP, suffix: str = ""
) -> str:
    """The entry name for a file of ``suffix`` whose source files hash to ``files_sha256``, read with ``rotation``
    and the texture limit ``max_texture_mp`` (megapixels)."""
    ident: dict[str, object] = {
        "files": files_sha256,
        "rotation": np.round(rotation, 12).tolist(),
        "max_texture_mp": float(max_texture_mp),
        "format": FORMAT_VERSION,
        "trimesh": _version("trimesh"),
    }
    if suffix.lower() in READERS:
        ident["reader"] = f"{READERS[suffix.lower()]} {_version(READERS[suffix.lower()])}"
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:32]


def cached_parts(
    path: Path,
    files_sha256: str,
    rotation: NDArray[np.float64],
    parse: Callable[[], list[MeshPart]],
    root: Path | None = None,
    *,
    max_texture_mp: float = DEFAULT_MAX_TEXTURE_MP,
    cacheable: Callable[[], bool] = lambda: True,
) -> list[MeshPart]:
    """The parts of mesh file ``path``: from the cache, or from ``parse()``, then cached.

    Parameters
    ----------
    path : Path
        The mesh file; files of other suffixes than :data:`CACHED_SUFFIXES` are always parsed.
    files_sha256 : str
        SHA-256 over the bytes of the file and every file it pulls in.
    rotation : (3, 3) float64
        The up rotation ``parse`` applies.
    parse : callable
        Reads the file: ``parse() -> list of MeshPart`` (errors propagate; nothing is cached then).
    root : Path, optional
        Cache folder; default :func:`mesh_cache_root`.
    max_texture_mp : float
        The texture limit ``parse`` applies, megapixels (part of the key).
    cacheable : callable
        Asked after ``parse()``: whether its parts may be cached (not when the file held more than
        parts, such as points beside its meshes, which the cache does not keep).
    """
    if path.suffix.lower() not in CACHED_SUFFIXES:
        return parse()
    entry = (root or mesh_cache_root()) / f"{cache_key(files_sha256, rotation, max_texture_mp, path.suffix)}.npz"
    if entry.is_file():
        try:
            return read_parts(entry)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            logger.warning("cached mesh %s of %s does not read (%s); parsing the file again", entry, path, exc)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parts = parse()
    for warning in caught:  # passed on as they came, through the caller's filters
        warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    if caught or not parts or not cacheable():  # a texture that does not decode: parsed (and warned about) at every load
        return parts
    try:
        write_parts(entry, parts)
        evict(entry.parent, MAX_CACHE_BYTES)
    except OSError as exc:  # a read-only or full cache slows the next load, nothing more
        logger.warning("cannot cache the parsed mesh of %s in %s (%s)", path, entry, exc)
    return parts


def write_parts(entry: Path, parts: list[MeshPart]) -> None:
    """Write ``parts`` to ``entry`` (an uncompressed ``.npz``), atomically."""
    arrays: dict[str, Any] = {}
    meta = []
    for i, part in enumerate(parts):
        arrays[f"{i}.vertices"], arrays[f"{i}.normals"], arrays[f"{i}.faces"] = part.vertices, part.normals, part.faces
        arrays[f"{i}.base_color"] = part.base_color
        for name in _OPTIONAL:
            value = getattr(part, name)
            if value is not None:
                arrays[f"{i}.{name}"] = value
        meta.append({"name": part.name, "has": [n for n in _OPTIONAL if getattr(part, n) is not None]})
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    entry.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(entry, lambda f: np.savez(f, **arrays))


def read_parts(entry: Path) -> list[MeshPart]:
    """The parts :func:`write_parts` wrote to ``entry``; raises on a damaged or foreign file."""
    with np.load(entry, allow_pickle=False) as data:
        meta = json.loads(bytes(data["meta"]).decode())
        parts = []
        for i, info in enumerate(meta):
            optional = {name: data[f"{i}.{name}"] if name in info["has"] else None for name in _OPTIONAL}
            parts.append(
                MeshPart(
                    vertices=data[f"{i}.vertices"],
                    normals=data[f"{i}.normals"],
                    faces=data[f"{i}.faces"],
                    base_color=data[f"{i}.base_color"],
                    name=str(info["name"]),
                    **optional,
                )
            )
    return parts


def evict(folder: Path, max_bytes: int) -> None:
    """Remove the oldest ``.npz`` entries of ``folder`` (by modification time) until at most ``max_bytes`` remain."""
    entries = []
    for entry in folder.glob("*.npz"):
        with contextlib.suppress(OSError):
            st = entry.stat()
            entries.append((st.st_mtime, st.st_size, entry))
    total = sum(size for _, size, _ in entries)
    for _, size, entry in sorted(entries):
        if total <= max_bytes:
            break
        with contextlib.suppress(OSError):
            os.unlink(entry)
            total -= size
