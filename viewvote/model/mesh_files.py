"""Read one mesh file with trimesh: its triangle meshes and point geometry, posed, textures bounded.

This is the one place trimesh parses a model file (OBJ, PLY, STL, OFF, glTF/GLB, COLLADA). What
comes back is in the file's own units with the scene graph's transforms applied:

- triangle meshes (``trimesh.Trimesh``, their materials and textures as trimesh read them);
- point geometry: a vertex-only OBJ (``v`` and ``p`` statements), glTF ``POINTS`` primitives,
  as :class:`~viewvote.model.pointcloud.PointCloud` (their colours where the file has them);
- the number of line geometries (an OBJ's ``l``, glTF ``LINES``), which are not rendered: a file
  holding only lines is refused saying so.

A parse that fails becomes a one-line :class:`~viewvote.errors.ModelLoadError` that names the
problem in the file (:mod:`.file_checks` for the checks made before the parse).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ModelLoadError
from .file_checks import check_before_parse, parse_error
from .image_limits import ImageLimits
from .pointcloud import PointCloud, as_point_cloud
from .textures import TEXTURE_ATTRIBUTES, asset_file, bound_images, bounded_resolver

if TYPE_CHECKING:
    import trimesh

TRIMESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off", ".dae")
"""Mesh formats trimesh parses (COLLADA through pycollada)."""

NOT_IMAGES = (".mtl", ".bin", ".dae", *TRIMESH_SUFFIXES)
"""Suffixes of the files trimesh asks its resolver for that are no images (materials, glTF buffers, meshes)."""


class MissingTextureWarning(UserWarning):
    """A material names a texture file that does not exist or does not decode; the part renders untextured."""


@dataclass
class FileGeometry:
    """What one mesh file holds, in the file's units, every scene transform applied.

    Attributes
    ----------
    meshes : list of trimesh.Trimesh
        Triangle meshes with their visuals; ``metadata['name']`` is the geometry's name.
    clouds : list of PointCloud
        Point geometry (vertex-only OBJ, glTF points).
    n_lines : int
        Line geometries found, which are not rendered.
    """

    meshes: list[trimesh.Trimesh] = field(default_factory=list)
    clouds: list[PointCloud] = field(default_factory=list)
    n_lines: int = 0


_OBJ_ELEMENT = re.compile(rb"^[ \t]*(f|l|p)[ \t]", re.MULTILINE)


def _obj_elements(path: Path) -> set[bytes]:
    """The element statements an OBJ file uses among ``f`` (faces), ``l`` (lines) and ``p`` (points)."""
    return {m.group(1) for m in _OBJ_ELEMENT.finditer(path.read_bytes())}


_MTLLIB = re.compile(rb"^mtllib[ \t]+(.+?)\s*$", re.MULTILINE)
_MAP = re.compile(r"^\s*map_Kd\s+(.+?)\s*$", re.MULTILINE)


def mtl_files(obj_path: Path) -> list[tuple[str, Path | None]]:
    """The MTL files an OBJ names: (name as written, the file inside the OBJ's folder or None)."""
    names = [m.group(1).decode("utf-8", "replace") for m in _MTLLIB.finditer(obj_path.read_bytes())]
    return [(name, asset_file(obj_path.parent, name)) for name in names]


def missing_textures(obj_path: Path) -> list[tuple[Path, str]]:
    """Texture files that an OBJ's materials name but that do not exist.

    Returns
    -------
    list of (mtl file, texture name) pairs.
    """
    missing: list[tuple[Path, str]] = []
    for name, mtl in mtl_files(obj_path):
        if mtl is None:
            missing.append((obj_path, Path(name).name or name))
            continue
        for tex in _MAP.findall(mtl.read_text("utf-8", "replace")):
            name = tex.split()[-1]  # options such as "-s 1 1 1" come before the file name
            if texture_file(mtl, name) is None:
                missing.append((mtl, name))
    return missing


def texture_file(mtl: Path, name: str) -> Path | None:
    """The texture file ``name`` of material file ``mtl`` as trimesh finds it, or None.

    The same for any file that names files beside it (a glTF's buffers and images, a COLLADA's
    images). The name relative to the MTL's folder, else its file name alone in that folder (exporters
    write absolute paths of their author's machine, which trimesh falls back from). Only regular
    files inside that folder count, as for trimesh: a name that leads out of it (``..``, an
    absolute path, a link) or to a folder, FIFO or device is no texture.
    """
    for candidate in (name.strip(), name.strip().lstrip("/"), Path(name.replace("\\", "/")).name):
        found = asset_file(mtl.parent, candidate) if candidate else None
        if found is not None:
            return found
    return None


def warn_missing_textures(obj_path: Path, stacklevel: int = 2) -> None:
    """Warn (:class:`MissingTextureWarning`) about each texture an OBJ's materials name that does not exist."""
    for mtl, name in missing_textures(obj_path):
        warnings.warn(
            f"{mtl}: texture file {name!r} is missing; rendering untextured", MissingTextureWarning, stacklevel=stacklevel + 1
        )


def obj_assets(obj_path: Path) -> list[Path]:
    """The MTL files an OBJ names and the textures they name, those that exist (each once, in order)."""
    found: list[Path] = []
    for _, mtl in mtl_files(obj_path):
        if mtl is not None:
            found.append(mtl)
            textures = (texture_file(mtl, t.split()[-1]) for t in _MAP.findall(mtl.read_text("utf-8", "replace")))
            found += [t for t in textures if t is not None]
    return list(dict.fromkeys(found))


def read_geometry(path: Path, limits: ImageLimits) -> FileGeometry:
    """The triangle meshes and point geometry trimesh reads from ``path``, every texture within ``limits``.

    Parameters
    ----------
    path : Path
        A file of one of :data:`TRIMESH_SUFFIXES`.
    limits : ImageLimits
        Every texture is checked from its header against them before it is decoded.

    Raises
    ------
    ModelLoadError
        The file does not parse, or a texture is over the limit and refused; one line naming the
        file and what is wrong in it.
    """
    import trimesh
    from PIL import Image

    check_before_parse(path, limits)
    refused: list[str] = []
    try:
        with warnings.catch_warnings():  # the limits are checked here; Pillow's own bomb warning says nothing more
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            loaded = trimesh.load(str(path), process=False, resolver=bounded_resolver(path, limits, refused, NOT_IMAGES))
    except Exception as exc:  # trimesh raises many types for corrupt files
        if refused:
            raise ModelLoadError(refused[0]) from None
        raise parse_error(path, exc) from exc
    if refused:  # trimesh drops a texture its resolver refuses: the load fails instead, saying why
        raise ModelLoadError(refused[0])
    try:
        return _posed_geometry(path, loaded, limits)
    except ModelLoadError:
        raise
    except Exception as exc:  # a scene graph of broken transforms or geometry trimesh parsed
        raise parse_error(path, exc) from exc


def _posed_geometry(path: Path, loaded: Any, limits: ImageLimits) -> FileGeometry:
    import trimesh
    from trimesh.path import Path3D

    if isinstance(loaded, trimesh.Scene):
        bound_images([g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)], path, limits)
        posed = [(loaded.graph[node][0], loaded.graph[node][1]) for node in loaded.graph.nodes_geometry]
        items = [(transform, loaded.geometry[name], name) for transform, name in posed]
    else:
        if isinstance(loaded, trimesh.Trimesh):
            bound_images([loaded], path, limits)
        items = [(np.eye(4), loaded, str((getattr(loaded, "metadata", None) or {}).get("name", "")))]
    found = FileGeometry()
    for transform, geometry, name in items:
        if isinstance(geometry, trimesh.Trimesh):
            mesh = _copy_geometry(geometry, path)
            mesh.apply_transform(transform)
            mesh.metadata["name"] = name
            found.meshes.append(mesh)
        elif isinstance(geometry, trimesh.PointCloud):
            found.clouds.append(_posed_cloud(geometry, transform))
        elif isinstance(geometry, Path3D):
            found.n_lines += 1
    if path.suffix.lower() == ".obj" and not found.meshes and found.clouds:
        elements = _obj_elements(path)
        if b"l" in elements and b"p" not in elements:  # trimesh reads an OBJ of lines as its vertices
            return FileGeometry(n_lines=len(found.clouds))
    return found


_UP_AXIS = re.compile(rb"<up_axis>\s*([XYZ])_UP\s*</up_axis>")


def collada_up_axis(path: Path) -> str | None:
    """The up axis a COLLADA file declares in its ``<asset><up_axis>`` (``'y'`` for ``Y_UP``), or None.

    trimesh keeps the file's coordinates as they are; the axis tells which of them is up (``--up``).
    """
    with open(path, "rb") as f:
        found = _UP_AXIS.search(f.read(1 << 16))
    return found.group(1).decode().lower() if found else None


def _posed_cloud(cloud: trimesh.PointCloud, transform: np.ndarray) -> PointCloud:
    points = np.asarray(cloud.vertices, np.float64)
    points = points @ transform[:3, :3].T + transform[:3, 3]
    colors = np.asarray(cloud.colors) if cloud.colors is not None and len(cloud.colors) == len(points) else None
    return as_point_cloud(points, colors, None)


def _copy_geometry(geometry: trimesh.Trimesh, path: Path) -> trimesh.Trimesh:
    """``geometry.copy()``; a texture that does not decode (the copy decodes it) is dropped with a warning."""
    try:
        return geometry.copy()
    except (OSError, ValueError, SyntaxError) as exc:
        material = getattr(geometry.visual, "material", None)
        for name in TEXTURE_ATTRIBUTES:
            if getattr(material, name, None) is not None:
                setattr(material, name, None)
        why = " ".join(str(exc).split()) or type(exc).__name__
        warnings.warn(f"{path}: a texture does not decode ({why}); rendering untextured", MissingTextureWarning, stacklevel=4)
        return geometry.copy()
