"""Load 3D models with trimesh and normalise them for rendering.

A :class:`Model3D` is a list of :class:`MeshPart` in *normalised* coordinates: the model's up
axis turned onto +Z, its bounding-box centre at the origin and every vertex inside the unit
sphere. ``scale`` and ``offset`` record how to get back to the file's units
(``original = normalised / scale + offset``, before the up rotation is undone).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import trimesh

from .._files import hash_file
from ..errors import ModelLoadError, SettingsError, ViewvoteError
from ..settings import DEFAULT_MAX_TEXTURE_MP, DEFAULT_OVERSIZE, DEFAULT_UP, UP_AXES
from .archive import ARCHIVE_SUFFIXES, materialize, whole_archive_error
from .file_checks import parse_error, why_no_geometry
from .image_limits import ImageLimits
from .mesh_cache import cached_parts
from .mesh_files import (
    TRIMESH_SUFFIXES,
    FileGeometry,
    MissingTextureWarning,
    obj_assets,
    read_geometry,
    texture_file,
    warn_missing_textures,
)
from .mjcf import read_mjcf
from .mjcf_assets import mjcf_files
from .parts import MeshPart
from .pointcloud import (
    DEFAULT_MAX_POINTS,
    POINT_SUFFIXES,
    PointCloud,
    PointCloudNoteWarning,
    check_ply_header,
    read_point_cloud,
    voxel_downsample,
)
from .textures import gltf_document
from .threemf import read_3mf
from .urdf import read_urdf, urdf_files

DESCRIPTION_SUFFIXES = (".urdf", ".xml")
"""Robot and object descriptions that place mesh files and primitives: URDF, MJCF (MuJoCo's XML)."""
MESH_SUFFIXES = (*TRIMESH_SUFFIXES, ".3mf", *DESCRIPTION_SUFFIXES)
SUFFIXES = MESH_SUFFIXES + POINT_SUFFIXES
MAX_TEXTURE_SIZE = 4096
"""Largest side of a texture as the renderer keeps it, pixels (a larger one is resized after decoding)."""


@dataclass
class Model3D:
    """A normalised, renderable 3D model.

    Attributes
    ----------
    parts : list of MeshPart
        Triangle meshes.
    clouds : list of PointCloud
        Point clouds (rendered as splats), in normalised units.
    source : tuple of str
        The file(s) it was loaded from.
    sha256 : str
        Hash of the bytes of the source files, MTL and textures included (:func:`model_sha256`).
    up : str
        The file's up axis that was turned onto +Z.
    scale : float
        Normalised units per file unit.
    offset : (3,) float64
        Bounding-box centre after the up rotation, file units.
    """

    parts: list[MeshPart]
    clouds: list[PointCloud] = field(default_factory=list)
    source: tuple[str, ...] = ()
    sha256: str = ""
    up: str = DEFAULT_UP
    scale: float = 1.0
    offset: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    @property
    def n_vertices(self) -> int:
        return sum(len(p.vertices) for p in self.parts)

    @property
    def n_points(self) -> int:
        return sum(len(c) for c in self.clouds)

    @property
    def n_faces(self) -> int:
        return sum(len(p.faces) for p in self.parts)

    @property
    def is_textured(self) -> bool:
        return any(p.texture is not None for p in self.parts)

    def all_vertices(self) -> NDArray[np.float32]:
        """All mesh vertices and cloud points stacked, (V, 3) float32."""
        return np.concatenate([p.vertices for p in self.parts] + [c.points for c in self.clouds])

    def hull_vertices(self) -> NDArray[np.float64]:
        """Vertices of the convex hull, (K, 3) float64: enough to bound every projection."""
        points = self.all_vertices().astype(np.float64)
        try:
            from scipy.spatial import ConvexHull

            return points[ConvexHull(points).vertices]
        except Exception:  # flat or degenerate point sets: the points themselves bound it
            return points


def is_closed_surface(vertices: NDArray[np.floating], faces: NDArray[np.integer]) -> bool:
    """Whether triangles bound a volume with outward-facing counter-clockwise winding.

    With vertices merged at equal positions (texture seams duplicate them), the surface must be
    watertight (every edge shared by exactly two triangles), consistently wound (the two use it in
    opposite directions, so every directed edge occurs once) and enclose a positive volume (front
    faces outward). From outside such a surface no back face is ever visible, so the renderer may
    cull them. The same answer as trimesh's ``is_watertight``, ``is_winding_consistent`` and
    ``volume > 0`` after its vertex merge (tested), in numpy: trimesh's import costs 0.6 s of start-up.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
        Vertex indices of the triangles.
    """
    points = np.asarray(vertices, np.float64)
    if len(faces) < 4 or not len(points):
        return False
    _, merged = np.unique(np.round(points, 8), axis=0, return_inverse=True)
    tri = merged.reshape(-1)[np.asarray(faces, np.int64)]
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    if (directed[:, 0] == directed[:, 1]).any():  # a degenerate triangle: an edge from a vertex to itself
        return False
    n = int(merged.max()) + 1
    undirected = np.sort(directed, axis=1)
    _, per_edge = np.unique(undirected[:, 0] * n + undirected[:, 1], return_counts=True)
    _, per_directed = np.unique(directed[:, 0] * n + directed[:, 1], return_counts=True)
    if not ((per_edge == 2).all() and (per_directed == 1).all()):
        return False
    v0, v1, v2 = (points[np.asarray(faces, np.int64)[:, i]] for i in range(3))
    return bool(np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() > 0)


def rotation_to_z(up: str) -> NDArray[np.float64]:
    """Rotation matrix (3, 3) that turns the named axis (``'y'``, ``'-x'``...) onto +Z."""
    if up not in UP_AXES:
        raise SettingsError(f"unknown up axis {up!r}; use one of {', '.join(UP_AXES)}")
    axis = np.zeros(3)
    axis["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(axis, z):
        return np.eye(3)
    if np.allclose(axis, -z):
        return np.diag([1.0, -1.0, -1.0])  # half turn about X
    k = np.cross(axis, z)
    k /= np.linalg.norm(k)
    angle = math.acos(float(np.clip(axis @ z, -1, 1)))
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _file_hash(paths: Sequence[Path]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        hash_file(digest, path)
    return digest.hexdigest()


def source_files(paths: Sequence[str | os.PathLike[str]], package_paths: Sequence[str | os.PathLike[str]] = ()) -> list[Path]:
    """Every file a model is read from: each given file, an OBJ's MTL and textures, the files a glTF
    or COLLADA names, and the mesh files (with theirs) a URDF or MJCF description places.

    Missing files are left out (the load reports them).

    Parameters
    ----------
    paths : sequence of path
    package_paths : sequence of path
        Folders that ``package://NAME/...`` URIs of a URDF resolve against (see :func:`load_model`).
    """
    files: list[Path] = []
    for path in map(materialize, paths):
        files.append(path)
        if not path.is_file():
            continue
        suffix = path.suffix.lower()
        if suffix == ".obj":
            files += obj_assets(path)
        elif suffix in (".gltf", ".dae"):
            files += named_files(path)
        elif suffix in DESCRIPTION_SUFFIXES:
            placed = urdf_files(path, [Path(p) for p in package_paths]) if suffix == ".urdf" else mjcf_files(path)
            files += source_files([p for p in placed if p != path])
    return files


_DAE_FILE = re.compile(rb"<init_from>\s*([^<]+?)\s*</init_from>")


def named_files(path: Path) -> list[Path]:
    """The files beside a glTF (its buffer and image URIs) or COLLADA file (its ``<init_from>`` images) that exist."""
    if path.suffix.lower() == ".dae":
        names = [m.group(1).decode("utf-8", "replace") for m in _DAE_FILE.finditer(path.read_bytes())]
    else:
        try:
            document, _ = gltf_document(path)
            names = [str(item.get("uri", "")) for key in ("buffers", "images") for item in document.get(key, [])]
        except (OSError, ValueError, AttributeError, TypeError):
            names = []
    found = (texture_file(path, unquote(n.removeprefix("file://"))) for n in names if n.strip() and not n.startswith("data:"))
    return list(dict.fromkeys(f for f in found if f is not None))  # where trimesh's resolver looks, as for an MTL's textures


def model_sha256(
    paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], package_paths: Sequence[str | os.PathLike[str]] = ()
) -> str:
    """SHA-256 over the bytes of every file of a model (:func:`source_files`), without loading it.

    It identifies the model in caches: a changed texture, or a URDF's mesh found in another package
    folder, changes it too.
    """
    path_list = [materialize(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    for path in path_list:
        if not path.is_file():
            raise ModelLoadError(f"{path}: no such file")
    return _file_hash(source_files(path_list, package_paths))


def _image_array(image: object) -> NDArray[np.uint8] | None:
    if image is None:
        return None
    from PIL import Image

    if not isinstance(image, Image.Image):
        return None
    try:
        image.load()  # a truncated or corrupt texture fails here, not in the renderer
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        name = image.info.get("file_path", "texture")
        why = " ".join(str(exc).split()) or type(exc).__name__
        warnings.warn(f"texture {name!r} does not decode ({why}); rendering untextured", MissingTextureWarning, stacklevel=2)
        return None
    if image.mode not in ("RGB", "RGBA"):
        image = image.convert("RGBA" if "A" in image.mode or image.mode == "P" else "RGB")
    if max(image.size) > MAX_TEXTURE_SIZE:
        factor = MAX_TEXTURE_SIZE / max(image.size)
        image = image.resize(
            (max(1, round(image.width * factor)), max(1, round(image.height * factor))), Image.Resampling.LANCZOS
        )
    return np.asarray(image, dtype=np.uint8)


def _material(visual: object) -> tuple[NDArray[np.float32], NDArray[np.uint8] | None]:
    """Base colour (4,) in [0, 1] and texture of a trimesh visual's material."""
    material = getattr(visual, "material", None)
    color = np.ones(4, np.float32)
    texture = None
    if material is None:
        return color, None
    if hasattr(material, "baseColorFactor"):  # PBRMaterial (glTF)
        factor = material.baseColorFactor
        texture = _image_array(material.baseColorTexture)
    else:  # SimpleMaterial (OBJ/MTL)
        factor = getattr(material, "diffuse", None)
        texture = _image_array(getattr(material, "image", None))
    if factor is not None:
        factor = np.asarray(factor, dtype=np.float32).ravel()
        if factor.max(initial=0) > 1.0:
            factor = factor / 255.0
        color[: len(factor)] = factor[:4]
    if texture is not None and getattr(material, "diffuse", None) is not None and not hasattr(material, "baseColorFactor"):
        # OBJ's Kd is usually a default grey next to a texture: show the texture as scanned.
        color[:3] = 1.0
    return color, texture


def _part_from_trimesh(mesh: trimesh.Trimesh, rotation: NDArray[np.float64], path: Path) -> MeshPart | None:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0 or len(vertices) == 0:
        return None
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(vertices):
        where = f"mesh {mesh.metadata.get('name')!r}" if mesh.metadata.get("name") else "a mesh"
        raise ModelLoadError(
            f"{path}: {where} has faces that refer to vertices outside 0..{len(vertices) - 1} (of its {len(vertices)})"
        )
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
    visual: Any = mesh.visual  # ColorVisuals or TextureVisuals, told apart by .kind below
    uv = vertex_colors = texture = None
    base_color = np.ones(4, np.float32)
    if visual.kind == "texture" or getattr(visual, "uv", None) is not None:
        base_color, texture = _material(visual)
        raw_uv = getattr(visual, "uv", None)
        raw_uv = None if raw_uv is None else np.asarray(raw_uv, dtype=np.float32)
        uv_fits = raw_uv is not None and raw_uv.ndim == 2 and raw_uv.shape[0] == len(vertices) and raw_uv.shape[1] >= 2
        if raw_uv is not None and uv_fits and texture is not None:
            uv = np.nan_to_num(raw_uv[:, :2], nan=0.0, posinf=0.0, neginf=0.0)  # "vt u v w": w dropped; "vt u" is no UV
        else:
            texture = None
    elif visual.kind in ("vertex", "face"):
        vertex_colors = np.asarray(visual.vertex_colors, dtype=np.uint8)
    elif getattr(visual, "main_color", None) is not None and visual.kind is not None:
        base_color = np.asarray(visual.main_color, np.float32) / 255.0
    return MeshPart(
        vertices=(vertices @ rotation.T).astype(np.float32),
        normals=(normals @ rotation.T).astype(np.float32),
        faces=faces.astype(np.uint32),
        uv=uv,
        texture=texture,
        vertex_colors=vertex_colors,
        base_color=base_color,
        name=str(mesh.metadata.get("name", "")),
    )


def load_model(
    paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    up: str = DEFAULT_UP,
    max_points: int = DEFAULT_MAX_POINTS,
    sha256: str | None = None,
    *,
    max_texture_mp: float = DEFAULT_MAX_TEXTURE_MP,
    oversize: str = DEFAULT_OVERSIZE,
    package_paths: Sequence[str | os.PathLike[str]] = (),
) -> Model3D:
    """Load one model from one file, or from several files that are its parts.

    Parameters
    ----------
    paths : path or sequence of paths
        Meshes: OBJ (+ MTL + textures), PLY (vertex colours), GLB/glTF, COLLADA (DAE), 3MF, STL,
        OFF. Descriptions that place meshes and primitives: URDF (every link's visual geometry),
        MJCF (MuJoCo's ``.xml``: every visual geom). Point clouds: PLY without faces, a vertex-only
        OBJ, glTF points, PCD, XYZ/TXT/PTS columns, NPY. Several files are merged into one
        model (e.g. a bottle's body, label and cork, or several scans). A file inside a zip
        archive (a Sweet Home 3D catalog ``.sh3f`` or a ``.zip``) is ``ARCHIVE!/MEMBER``
        (:mod:`viewvote.model.archive`: extracted once into the cache).
    up : {'x', 'y', 'z', '-x', '-y', '-z'}
        The file's up axis; it is turned onto +Z so that polar angle 0 looks down on the
        object's top. GSO scans are ``'z'``, many OBJ exports (and glTF) ``'y'``.
    max_points : int
        Point clouds larger than this are voxel-downsampled to at most this many points (with
        a :class:`~viewvote.model.pointcloud.PointCloudNoteWarning`).
    sha256 : str, optional
        The files' :func:`model_sha256` when the caller has it already (it is not computed again).
    max_texture_mp : float
        Largest texture, megapixels (:class:`~viewvote.model.image_limits.ImageLimits`). Each texture's
        size is read from its header before it is decoded (an MTL's, a PLY's, a glTF's, embedded
        ones included); a larger one is handled as ``oversize`` says.
    oversize : {'downscale', 'refuse'}
        ``'downscale'``: a texture over the limit is decoded reduced (JPEG) or whole within the
        hard cap of :func:`~viewvote.model.image_limits.decode_cap` and resized to fit, with an
        :class:`~viewvote.model.image_limits.OversizeImageWarning`; beyond the cap the load fails.
        ``'refuse'`` (the app): the load fails.
    package_paths : sequence of path
        Folders that a URDF's ``package://NAME/rest`` URIs resolve against (``FOLDER/NAME/rest``,
        or ``FOLDER/rest`` for a folder named NAME), after the folders of ``$ROS_PACKAGE_PATH``
        and before the URDF's own folder and its parents.

    Returns
    -------
    Model3D
        Centred on its bounding-box centre and scaled so that every vertex lies in the unit
        sphere (the farthest vertex at distance 1).

    Raises
    ------
    ModelLoadError
        A file that is missing, of an unsupported type, unreadable, without triangles or
        points, or with non-finite mesh coordinates; a texture over ``max_texture_mp`` with
        ``oversize='refuse'``, or too large to decode. The message (one line) names the file.

    Warns
    -----
    MissingTextureWarning
        A material's texture file is missing; that part renders in its material colour.
    OversizeImageWarning
        A texture over ``max_texture_mp`` was downscaled (the file and both sizes named).
    """
    try:
        limits = ImageLimits(max_texture_mp, oversize)
    except (ViewvoteError, TypeError) as exc:
        raise SettingsError(f"load_model: {exc}") from None
    path_list = [materialize(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    if not path_list:
        raise ModelLoadError("no model file given")
    packages = [Path(p) for p in package_paths]
    rotation = rotation_to_z(up)
    parts: list[MeshPart] = []
    clouds: list[PointCloud] = []
    hashes: list[str] = []
    for path in path_list:
        suffix = _check_file(path)
        if suffix in POINT_SUFFIXES or (suffix == ".ply" and check_ply_header(path).get("face", 0) == 0):
            clouds.append(_rotated_cloud(_limited(read_point_cloud(path), max_points, path), rotation))
            continue
        # one file's hash is the model's (the same bytes in the same order): the caller's is reused
        hashes.append(sha256 if sha256 is not None and len(path_list) == 1 else _file_hash(source_files([path], packages)))
        file_parts, file_clouds = _file_geometry(path, rotation, hashes[-1], limits, packages)
        parts.extend(file_parts)
        clouds.extend(_rotated_cloud(_limited(cloud, max_points, path), rotation) for cloud in file_clouds)
    if sha256 is None:
        sha256 = hashes[0] if len(path_list) == 1 and hashes else model_sha256(path_list, packages)
    return normalise(Model3D(parts, clouds, tuple(str(p) for p in path_list), sha256, up))


def _check_file(path: Path) -> str:
    """Refuse a model file that is missing, empty or of no type :func:`load_model` reads; its suffix, lower case."""
    if not path.is_file():
        raise ModelLoadError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix in ARCHIVE_SUFFIXES:
        raise whole_archive_error(path, SUFFIXES)
    if suffix not in SUFFIXES:
        raise ModelLoadError(f"{path}: unsupported file type {path.suffix or '(none)'}; use one of {', '.join(SUFFIXES)}")
    if path.stat().st_size == 0:
        raise ModelLoadError(f"{path}: file is empty")
    if suffix == ".obj":  # before the cache, which would skip the parse: every load says so
        warn_missing_textures(path, stacklevel=3)
    if suffix == ".ply":
        check_ply_header(path)
    return suffix


def _read_file(path: Path, limits: ImageLimits, package_paths: Sequence[Path]) -> FileGeometry:
    """The geometry of one mesh file or description, by its format's reader."""
    suffix = path.suffix.lower()
    if suffix == ".urdf":
        return FileGeometry(read_urdf(path, limits, package_paths))
    if suffix == ".xml":
        return FileGeometry(read_mjcf(path, limits))
    if suffix == ".3mf":
        return FileGeometry(read_3mf(path, limits))
    return read_geometry(path, limits)


def _file_geometry(
    path: Path, rotation: NDArray[np.float64], files_sha256: str, limits: ImageLimits, package_paths: Sequence[Path]
) -> tuple[list[MeshPart], list[PointCloud]]:
    """The mesh parts (parsed once: :mod:`.mesh_cache`, keyed by the texture limit too) and point clouds (file
    units) of one file; what a reader read but cannot be turned into parts is a :class:`ModelLoadError`."""
    found = FileGeometry()

    def parse() -> list[MeshPart]:
        nonlocal found
        found = _read_file(path, limits, package_paths)
        try:
            return [p for p in (_part_from_trimesh(m, rotation, path) for m in found.meshes) if p is not None]
        except ModelLoadError:
            raise
        except Exception as exc:  # trimesh computes normals and visuals lazily, from what it parsed
            raise parse_error(path, exc) from exc

    parts = cached_parts(
        path, files_sha256, rotation, parse, max_texture_mp=limits.max_texture_mp, cacheable=lambda: not found.clouds
    )
    if not parts and not found.clouds:
        raise ModelLoadError(f"{path}: {why_no_geometry(path, found.n_lines)}")
    for part in parts:
        if not np.isfinite(part.vertices).all():
            raise ModelLoadError(f"{path}: non-finite (NaN or infinite) vertex coordinates")
    return parts, found.clouds


def _limited(cloud: PointCloud, max_points: int, path: Path) -> PointCloud:
    if len(cloud) <= max_points:
        return cloud
    small, side = voxel_downsample(cloud, max_points)
    warnings.warn(
        f"{path}: {len(cloud)} points voxel-downsampled to {len(small)} (voxel {side:.4g} file units; "
        f"limit max_points={max_points})",
        PointCloudNoteWarning,
        stacklevel=3,
    )
    return small


def _rotated_cloud(cloud: PointCloud, rotation: NDArray[np.float64]) -> PointCloud:
    normals = None if cloud.normals is None else (cloud.normals @ rotation.T).astype(np.float32)
    return PointCloud((cloud.points.astype(np.float64) @ rotation.T).astype(np.float32), cloud.colors, normals)


def normalise(model: Model3D) -> Model3D:
    """Centre ``model`` on its bounding-box centre and scale it into the unit sphere (in place)."""
    vertices = model.all_vertices().astype(np.float64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center = (lo + hi) / 2
    radius = float(np.linalg.norm(vertices - center, axis=1).max())
    if not radius > 0:
        raise ModelLoadError(f"{', '.join(model.source) or 'model'}: all vertices coincide (zero size)")
    for part in model.parts:
        part.vertices = ((part.vertices - center) / radius).astype(np.float32)
        lengths = np.linalg.norm(part.normals, axis=1, keepdims=True)
        part.normals = np.divide(part.normals, lengths, out=np.zeros_like(part.normals), where=lengths > 0)
    for cloud in model.clouds:
        cloud.points = ((cloud.points - center) / radius).astype(np.float32)
    model.scale = 1.0 / radius
    model.offset = center
    return model
