"""3MF files read with lib3mf: every build item's meshes, components and transforms, with their colours and textures.

trimesh reads a 3MF's geometry but drops its colours and textures; this reads the package with
lib3mf (the 3MF Consortium's library) and turns what the Materials and Properties extension gives
each triangle into trimesh visuals :func:`~viewvote.model.model3d.load_model` converts:

- base materials (their ``displaycolor``), color groups and composite materials (their base
  materials' colours mixed in the composite's proportions): vertex colours, on vertices split
  where the corners of the triangles around a vertex differ (a colour seam stays sharp);
- texture2d groups: a UV per corner and the texture image from the package, checked from its
  header against the :class:`~viewvote.model.image_limits.ImageLimits` before it is decoded;
  3MF's ``tex2coord`` has its origin at the image's bottom left, as OBJ's ``vt`` (Materials
  extension, 3.1), so the coordinates are kept as they are;
- multiproperties: the layer that shows most, the first texture layer, else the first colour
  group, else the first layer (the layers are not blended);
- the object's default property (``pid``/``pindex``) for triangles without one.

A mesh whose triangles use several property groups becomes one trimesh per group. Vertex normals
are those of the whole welded mesh, so a colour or texture seam does not show as a crease.
Tile styles other than ``wrap`` render as ``wrap`` and a texture's filter is the renderer's own.
Objects of type ``support`` (a slicer's support structures) are left out.

Broken files fail with one line naming the problem: the zip container and its package
relationships are checked first (:func:`check_package`), lib3mf's errors (which all carry the same
generic error code) are put in words from their messages (:func:`lib3mf_problem`). Nested
components multiply: a 2 KB file can place 10^8 cubes, which lib3mf's reader alone would walk for
minutes, so their instances are counted from the model's tags before lib3mf reads it, and the
build's meshes and triangles before any is read (:data:`MAX_PLACED_MESHES`, :data:`MAX_PLACED_TRIANGLES`).

lib3mf's Python binding returns arrays as lists of ctypes structures (a 10 MB texture took 0.9 s);
the arrays are read with the same C functions straight into buffers (:func:`_array`).
"""

from __future__ import annotations

import ctypes
import functools
import posixpath
import re
import warnings
import xml.etree.ElementTree as ET
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote

import numpy as np
from numpy.typing import DTypeLike, NDArray

from ..errors import ModelLoadError
from .image_limits import ImageLimits, OversizeImageError, bounded_decode, open_header
from .mesh_files import MissingTextureWarning

if TYPE_CHECKING:
    import trimesh
    from PIL import Image

MODEL_RELATIONSHIP = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"
"""The OPC relationship type of the package's 3D model part (from ``_rels/.rels``)."""
TEXTURE_RELATIONSHIP = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dtexture"
"""The relationship type by which a model part names a texture part."""
MAX_RELS_BYTES = 16 << 20
"""Largest relationships part (``*.rels``) that :func:`check_package` parses, bytes (uncompressed)."""
MAX_DEPTH = 32
"""Deepest nesting of components objects read."""
MAX_PLACED_TRIANGLES = 20_000_000
"""Most triangles the build may place, instances counted: nested components multiply (a few KB can place billions)."""
MAX_PLACED_MESHES = 10_000
"""Most mesh instances the build may place (each becomes a trimesh of its own, about a millisecond each)."""
UNITS = ("micron", "millimeter", "centimeter", "inch", "foot", "meter")
"""The 3MF ``unit`` names by lib3mf's ``ModelUnit`` value."""

_CONSTITUENT = np.dtype([("pid", "<u4"), ("ratio", "<f8")])
"""lib3mf's packed ``CompositeConstituent``: a base material's property ID and its mixing ratio."""

_PROBLEMS = (
    ("could not read zip", "not a 3MF file (not a readable zip archive)"),
    ("reading from a stream was not possible", "a damaged zip archive: a part of it does not decompress"),
    ("could not create opc part", "the package names a part that is not in the archive"),
    ("no model node", "its 3D model part is no 3MF model (no <model> element)"),
    ("no resources in model", "its 3D model has no <resources> in the 3MF core namespace (not a 3MF model, or a truncated one)"),
    ("no build section", "its 3D model has no <build> section (a truncated or invalid model)"),
    ("xml", "its 3D model is not well-formed XML"),
    ("invalid model node index", "a triangle refers to a vertex that its mesh does not have"),
    ("invalid model coordinate", "a vertex coordinate is not a finite number"),
    ("convert empty string", "an attribute holds no valid number"),
    ("to double", "an attribute holds no valid number"),
    ("build item", "a build item refers to an object that the model does not define"),
    ("associated to component", "a component refers to an object that the model does not define (or defines after it)"),
    ("invalid texture", "the model references a texture that is not in the package"),
    ("no valid model resource", "a property group or texture refers to a resource that the model does not define"),
)
"""lib3mf error messages (lower case, a part of them) -> what is wrong in the file, in words."""


@dataclass
class _Mesh:
    """One mesh object as read: (V, 3) float64 vertices (file units, object frame), (F, 3) int64 faces, per triangle
    its property group's unique resource ID (F,) (0: none) and the property ID of each corner (F, 3)."""

    name: str
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    resource: NDArray[np.int64]
    pids: NDArray[np.int64]


@dataclass
class _Property:
    """A property group as lookup tables indexed by property ID: (N, 4) uint8 RGBA colours, or (N, 2) float64 UVs and
    the texture (None when it does not decode). Unknown property IDs look up entry 0 (white, UV (0, 0))."""

    colors: NDArray[np.uint8] | None = None
    uv: NDArray[np.float64] | None = None
    texture: Image.Image | None = None

    @property
    def size(self) -> int:
        table = self.colors if self.colors is not None else self.uv
        return 1 if table is None else len(table)


def read_3mf(path: Path, limits: ImageLimits) -> list[trimesh.Trimesh]:
    """Read a 3MF file: the meshes its build places, in the 3MF's world frame, with their colours and textures.

    Coordinates stay in the file's units (its ``unit`` attribute: millimetres by default; it is in
    each mesh's ``metadata['unit']``), with every build item's and (nested) component's transform
    applied. A transform that mirrors (negative determinant) has its triangles' winding reversed,
    so that they keep facing outward.

    Parameters
    ----------
    path : Path
        The ``.3mf`` file.
    limits : ImageLimits
        Largest texture and what one over it gets (:func:`~viewvote.model.image_limits.bounded_decode`).

    Returns
    -------
    list of trimesh.Trimesh
        One per placed mesh object and property group (not processed: vertices as the file has
        them, split per colour or UV where the corners differ). Visuals: ``ColorVisuals`` with
        (V, 4) uint8 vertex colours, ``TextureVisuals`` with (V, 2) UVs (origin bottom left) and a
        ``PBRMaterial`` whose ``baseColorTexture`` is the decoded image, or none. ``vertex_normals``
        (V, 3) are those of the welded mesh. ``metadata``: ``name`` (the object's name, else
        ``'object ID'``) and ``unit``. Empty when the build places no triangles.

    Raises
    ------
    ModelLoadError
        One line, ``'{path}: {problem}'``: not a zip archive, a truncated or damaged one, a zip
        without a 3D model, invalid model XML or references, a texture not in the package, one
        over the limit with ``oversize='refuse'`` (or too large to decode), a build placing more
        than :data:`MAX_PLACED_MESHES` meshes or :data:`MAX_PLACED_TRIANGLES` (counted before any is read).

    Warns
    -----
    MissingTextureWarning
        A texture does not decode; its triangles render in plain white.
    OversizeImageWarning
        A texture over the limit was downscaled.
    """
    check_package(path)
    import lib3mf

    wrapper = _wrapper()
    model = wrapper.CreateModel()
    try:
        # from bytes: lib3mf's ReadFromFile turns the name into UTF-16, which fails for names that are not UTF-8, and the
        # binding's ReadFromBuffer copies the bytes through a Python list
        data = bytearray(path.read_bytes())
        reader = model.QueryReader("3mf")
        buffer = (ctypes.c_uint8 * len(data)).from_buffer(data)
        wrapper.checkError(reader, wrapper.lib.lib3mf_reader_readfrombuffer(reader._handle, len(data), buffer))
        return _Reader(path, limits, model).build()
    except lib3mf.ELib3MFException as exc:
        message = " ".join(str(exc.get_error_message() or exc).split())
        raise ModelLoadError(f"{path}: {lib3mf_problem(message)} (lib3mf: {message or exc.get_error_name()})") from None


@functools.cache
def _wrapper() -> Any:
    """lib3mf's wrapper (the loaded shared library and its function table), loaded once."""
    import lib3mf

    return lib3mf.get_wrapper()


def lib3mf_problem(message: str) -> str:
    """What is wrong in a file, in words, from the message of lib3mf's ``ELib3MFException``."""
    lowered = message.lower()
    for part, problem in _PROBLEMS:
        if part in lowered:
            return problem
    return "not a valid 3MF file"


def _fail(path: Path, problem: str) -> ModelLoadError:
    return ModelLoadError(f"{path}: {problem}")


ZIP_ERRORS = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    EOFError,
    NotImplementedError,
    OSError,
    RuntimeError,
    ValueError,
    zlib.error,
)
"""What Python's zipfile raises on a damaged archive."""


def check_package(path: Path) -> None:
    """Refuse a file that is no zip archive, or a zip that holds no 3D model or lacks a texture its model names.

    The 3MF package (Open Packaging Conventions): ``_rels/.rels`` names the 3D model part; a
    model's relationships part (``3D/_rels/3dmodel.model.rels``) names its textures.

    Raises
    ------
    ModelLoadError
        E.g. ``'not a 3MF file (not a zip archive)'``, ``'a truncated 3MF file: ...'``, ``'a zip
        archive without a 3D model: ...'``, ``'the model references a texture that is not in the
        package (/3D/Textures/a.png)'``.
    """
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as f:
            head = f.read(4)
        if head == b"PK\x03\x04":
            raise _fail(path, "a truncated 3MF file: its zip archive ends before the directory at its end")
        raise _fail(path, "not a 3MF file (not a zip archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            names = {name.lower() for name in archive.namelist()}
            relationships = _relationships(path, archive, "_rels/.rels")
            if relationships is None:
                raise _fail(path, "a zip archive without a 3D model: it has no _rels/.rels naming one (not a 3MF file)")
            models = [target for kind, target in relationships if kind == MODEL_RELATIONSHIP]
            if not models:
                raise _fail(path, "a zip archive without a 3D model: its _rels/.rels names none (not a 3MF file)")
            for target in models:
                if target.lower() not in names:
                    raise _fail(path, f"a zip archive without its 3D model: _rels/.rels names /{target}, which is not in it")
            if "[content_types].xml" not in names:
                raise _fail(path, "a zip archive without [Content_Types].xml, which a 3MF package must have")
            for rels in sorted(n for n in archive.namelist() if n.lower().endswith(".rels") and n.lower() != "_rels/.rels"):
                for kind, target in _relationships(path, archive, rels) or []:
                    if kind == TEXTURE_RELATIONSHIP and target.lower() not in names:
                        raise _fail(path, f"the model references a texture that is not in the package (/{target})")
            _check_instances(path, archive)
    except ZIP_ERRORS as exc:  # ValueError: a member's name that is not UTF-8 although its flag says so
        raise _fail(path, f"a damaged zip archive ({' '.join(str(exc).split()) or type(exc).__name__})") from None


_TAG = re.compile(rb"<(?:[\w.-]+:)?(object|component)\s([^>]*)>")
_ATTRIBUTE = re.compile(rb'(?:^|\s)(?:[\w.-]+:)?(id|objectid|path)\s*=\s*"([^"]*)"')


def _check_instances(path: Path, archive: zipfile.ZipFile) -> None:
    """Refuse components that place more than :data:`MAX_PLACED_MESHES` mesh instances, before lib3mf reads them.

    lib3mf's reader walks every instance of nested components (eight levels of ten copies, a 2 KB
    file, took it a second; each level more ten times longer), so their number is counted here
    first, from the ``<object>`` and ``<component>`` tags of each model part that has components.
    """
    children: dict[tuple[str, bytes], list[tuple[str, bytes]]] = {}
    for info in archive.infolist():
        if not info.filename.lower().endswith(".model"):
            continue
        with archive.open(info) as stream:
            data, tail, found = bytearray(), b"", False
            while chunk := stream.read(1 << 20):
                found = found or b"component" in tail + chunk
                data += chunk
                tail = chunk[-16:]
        if not found:
            continue
        part, current = "/" + info.filename.lstrip("/"), None
        for tag in _TAG.finditer(data):
            attributes = dict(_ATTRIBUTE.findall(tag.group(2)))
            if tag.group(1) == b"object":
                current = (part, attributes.get(b"id", b""))
                children.setdefault(current, [])
            elif current is not None:
                target = attributes.get(b"path", b"").decode("utf-8", "replace") or part
                children[current].append((target, attributes.get(b"objectid", b"")))
    counts: dict[tuple[str, bytes], int] = {}

    def count(node: tuple[str, bytes], depth: int) -> int:
        if node not in counts:
            counts[node] = 1  # a reference to itself or to no object counts once (lib3mf refuses both)
            if depth <= MAX_DEPTH and children.get(node):
                counts[node] = sum(count(child, depth + 1) for child in children[node])
        return counts[node]

    most = max(children, key=lambda node: count(node, 0), default=None)
    if most is not None and counts[most] > MAX_PLACED_MESHES:
        raise _fail(
            path,
            f"its components place {counts[most]:,} mesh instances (object {most[1].decode('utf-8', 'replace')} alone), "
            f"over the limit of {MAX_PLACED_MESHES:,}",
        )


def _relationships(path: Path, archive: zipfile.ZipFile, name: str) -> list[tuple[str, str]] | None:
    """The (type, target part name without the leading '/') of each internal relationship in the part ``name``,
    or None when the archive has no such part. Targets resolve against the folder the ``_rels`` folder is in."""
    info = next((i for i in archive.infolist() if i.filename.lower() == name.lower()), None)
    if info is None:
        return None
    if info.file_size > MAX_RELS_BYTES:
        raise _fail(path, f"its relationships part {info.filename} is {info.file_size} bytes, over {MAX_RELS_BYTES}")
    try:
        root = ET.fromstring(archive.read(info))
    except ET.ParseError as exc:
        raise _fail(path, f"its relationships part {info.filename} is not well-formed XML ({exc})") from None
    base = posixpath.dirname(posixpath.dirname(info.filename))
    found = []
    for element in root.iter():
        if not element.tag.endswith("Relationship") or element.get("TargetMode", "").lower() == "external":
            continue
        target = unquote(element.get("Target", "")).replace("\\", "/")
        resolved = target.lstrip("/") if target.startswith("/") else posixpath.join(base, target)
        found.append((element.get("Type", ""), posixpath.normpath(resolved).lstrip("/")))
    return found


def _matrix(transform: Any) -> NDArray[np.float64]:
    """A lib3mf ``Transform`` (4 rows of 3: the 3 x 3 part, then the translation) as a 4 x 4 matrix for row vectors
    (``[x y z 1] @ M``, 3MF's convention: a component's matrix then its parent's is ``C @ P``)."""
    matrix = np.eye(4)
    matrix[:, :3] = np.array([list(row) for row in transform.Fields], dtype=np.float64)
    return matrix


def _array(obj: Any, function: str, struct: Any, dtype: DTypeLike, width: int, *args: int) -> NDArray[Any]:
    """The array a lib3mf bulk getter (``handle, *args, count, needed, buffer``) fills, read in two calls.

    The binding's own methods (``GetVertices``...) return Python lists of ctypes structures, 10-80x
    slower (a 10 MB texture took 0.9 s); this calls the same C function with the binding's handle,
    the first time with no buffer (the binding's ``GetComposite`` and ``GetMultiProperty`` pass an
    empty one, which lib3mf refuses as too small).

    Returns
    -------
    (N, width) array of ``dtype`` (the structure's packed fields), or (N,) for ``width`` 0.
    """
    if ctypes.sizeof(struct) != np.dtype(dtype).itemsize * max(width, 1):
        raise RuntimeError(f"lib3mf's {struct.__name__} is {ctypes.sizeof(struct)} bytes, not {width} x {dtype}")
    wrapper, call = obj._wrapper, getattr(obj._wrapper.lib, function)
    needed = ctypes.c_uint64(0)
    wrapper.checkError(obj, call(obj._handle, *args, 0, needed, None))
    buffer = (struct * needed.value)()
    wrapper.checkError(obj, call(obj._handle, *args, needed.value, needed, buffer))
    values = np.frombuffer(buffer, dtype) if len(buffer) else np.zeros(0, dtype)
    return values.reshape(-1, width) if width else values


def _per_id(group: Any, function: str, struct: Any, dtype: str, ids: list[int]) -> NDArray[Any]:
    """What a lib3mf per-property getter (``handle, property ID, out``) gives for each of ``ids``: (len(ids), k) ``dtype``.

    There is no bulk getter for colours and texture coordinates: one C call each (0.8 us), not
    the binding's method (which allocates a structure per call).
    """
    wrapper, call, handle = group._wrapper, getattr(group._wrapper.lib, function), group._handle
    out, raw = struct(), bytearray()
    width = ctypes.sizeof(struct) // np.dtype(dtype).itemsize
    for pid in ids:
        error = call(handle, pid, out)
        if error:
            wrapper.checkError(group, error)
        raw += bytes(out)
    return np.frombuffer(bytes(raw), dtype).reshape(len(ids), width)


def _dense(ids: list[int], values: NDArray[Any], default: Any) -> NDArray[Any]:
    """A table indexed by property ID: ``values[i]`` at ``ids[i]``, ``default`` elsewhere (entry 0 included)."""
    table = np.empty((max(ids, default=0) + 1, *values.shape[1:]), values.dtype)
    table[...] = default
    table[np.asarray(ids, np.int64)] = values
    return table


class _Reader:
    """The meshes a read lib3mf model places; mesh objects, property groups and textures read once each."""

    def __init__(self, path: Path, limits: ImageLimits, model: Any) -> None:
        import lib3mf

        self.lib3mf = lib3mf
        self.path, self.limits, self.model = path, limits, model
        unit = int(model.GetUnit())
        self.unit = UNITS[unit] if 0 <= unit < len(UNITS) else "millimeter"
        self.meshes: dict[int, _Mesh] = {}
        self.properties: dict[int, _Property | None] = {}
        self.textures: dict[int, Image.Image | None] = {}
        self.counts: dict[int, tuple[int, int]] = {}

    def build(self) -> list[trimesh.Trimesh]:
        items, meshes, triangles = [], 0, 0
        iterator = self.model.GetBuildItems()
        while iterator.MoveNext():
            item = iterator.GetCurrent()
            items.append((item.GetObjectResource(), _matrix(item.GetObjectTransform())))
            item_meshes, item_triangles = self._count(items[-1][0], 0)
            meshes, triangles = meshes + item_meshes, triangles + item_triangles
        if meshes > MAX_PLACED_MESHES or triangles > MAX_PLACED_TRIANGLES:
            raise _fail(
                self.path,
                f"its build places {meshes:,} meshes with {triangles:,} triangles (components instance objects), over the "
                f"limit of {MAX_PLACED_MESHES:,} meshes or {MAX_PLACED_TRIANGLES:,} triangles",
            )
        out: list[trimesh.Trimesh] = []
        for obj, matrix in items:
            self._place(obj, matrix, out)
        return out

    def _count(self, obj: Any, depth: int) -> tuple[int, int]:
        """How many meshes, and triangles, object ``obj`` places (counted once per object, before any is read)."""
        if depth > MAX_DEPTH:
            raise _fail(self.path, f"its components nest deeper than {MAX_DEPTH} levels")
        key = int(obj.GetUniqueResourceID())
        if key not in self.counts:
            if obj.IsComponentsObject():
                children = [
                    self._count(obj.GetComponent(i).GetObjectResource(), depth + 1) for i in range(obj.GetComponentCount())
                ]
                self.counts[key] = (sum(c[0] for c in children), sum(c[1] for c in children))
            elif obj.IsMeshObject() and obj.GetType() != self.lib3mf.ObjectType.Support:
                self.counts[key] = (1, int(obj.GetTriangleCount()))
            else:
                self.counts[key] = (0, 0)
        return self.counts[key]

    def _place(self, obj: Any, matrix: NDArray[np.float64], out: list[trimesh.Trimesh]) -> None:
        """Append the meshes of object ``obj`` (a mesh or components object) placed by ``matrix`` (4, 4) to ``out``."""
        if obj.IsComponentsObject():
            for i in range(obj.GetComponentCount()):
                component = obj.GetComponent(i)
                self._place(component.GetObjectResource(), _matrix(component.GetTransform()) @ matrix, out)
        elif obj.IsMeshObject() and obj.GetType() != self.lib3mf.ObjectType.Support:
            mesh = self._mesh(obj)
            if len(mesh.faces):
                out.extend(self._instance(mesh, matrix))

    def _mesh(self, obj: Any) -> _Mesh:
        """Mesh object ``obj``'s arrays (read once per object), the object's default property filled in."""
        key = int(obj.GetUniqueResourceID())
        if key in self.meshes:
            return self.meshes[key]
        lib3mf = self.lib3mf
        vertices = _array(obj, "lib3mf_meshobject_getvertices", lib3mf.Position, "<f4", 3).astype(np.float64)
        faces = _array(obj, "lib3mf_meshobject_gettriangleindices", lib3mf.Triangle, "<u4", 3).astype(np.int64)
        props = _array(obj, "lib3mf_meshobject_getalltriangleproperties", lib3mf.TriangleProperties, "<u4", 4).astype(np.int64)
        if len(faces) and faces.max() >= len(vertices):
            raise _fail(self.path, f"a triangle of object {obj.GetResourceID()} refers to a vertex it does not have")
        resource, pids = props[:, 0].copy(), props[:, 1:].copy()
        default_resource, default_pid, has_default = obj.GetObjectLevelProperty()
        if has_default:
            bare = resource == 0
            resource[bare], pids[bare] = default_resource, default_pid
        self._flatten_multiproperties(resource, pids)
        name = obj.GetName() or f"object {obj.GetResourceID()}"
        self.meshes[key] = _Mesh(name, vertices, faces, resource, pids)
        return self.meshes[key]

    def _kind(self, resource: int) -> Any:
        try:
            return self.model.GetPropertyTypeByID(resource)
        except self.lib3mf.ELib3MFException:  # no property group: the triangle has no property
            return self.lib3mf.PropertyType.NoPropertyType

    def _flatten_multiproperties(self, resource: NDArray[np.int64], pids: NDArray[np.int64]) -> None:
        """Replace, in place, each multiproperties reference by that of one layer: the first texture, else the first
        colour group, else the first layer."""
        kinds = self.lib3mf.PropertyType
        for rid in np.unique(resource):
            if rid == 0 or self._kind(int(rid)) != kinds.Multi:
                continue
            group = self.model.GetMultiPropertyGroupByID(int(rid))
            layers = [int(group.GetLayer(i).ResourceID) for i in range(group.GetLayerCount())]
            if not layers:
                resource[resource == rid] = 0
                continue
            layer_kinds = [self._kind(layer) for layer in layers]
            chosen = next((i for i, k in enumerate(layer_kinds) if k == kinds.TexCoord), None)
            chosen = next((i for i, k in enumerate(layer_kinds) if k == kinds.Colors), 0) if chosen is None else chosen
            ids = list(group.GetAllPropertyIDs())
            getter = "lib3mf_multipropertygroup_getmultiproperty"
            layer_pids = [_array(group, getter, ctypes.c_uint32, "<u4", 0, pid).tolist() for pid in ids]
            table = _dense(ids, np.array([p[chosen] if chosen < len(p) else 0 for p in layer_pids], np.int64), 0)
            rows = resource == rid
            resource[rows] = layers[chosen]
            pids[rows] = table[np.where(pids[rows] < len(table), pids[rows], 0)]

    def _property(self, resource: int) -> _Property | None:
        """Property group ``resource`` as lookup tables (read once), or None for no or an unsupported property."""
        if resource in self.properties:
            return self.properties[resource]
        model, lib3mf, kinds = self.model, self.lib3mf, self.lib3mf.PropertyType
        kind = self._kind(resource) if resource else kinds.NoPropertyType
        found: _Property | None = None
        if kind in (kinds.BaseMaterial, kinds.Colors):
            group = model.GetBaseMaterialGroupByID(resource) if kind == kinds.BaseMaterial else model.GetColorGroupByID(resource)
            getter = "lib3mf_basematerialgroup_getdisplaycolor" if kind == kinds.BaseMaterial else "lib3mf_colorgroup_getcolor"
            ids = list(group.GetAllPropertyIDs())
            found = _Property(colors=_dense(ids, _per_id(group, getter, lib3mf.Color, "u1", ids), 255))
        elif kind == kinds.Composite:
            found = _Property(colors=self._composite_colors(model.GetCompositeMaterialsByID(resource)))
        elif kind == kinds.TexCoord:
            group = model.GetTexture2DGroupByID(resource)
            ids = list(group.GetAllPropertyIDs())
            uv = _per_id(group, "lib3mf_texture2dgroup_gettex2coord", lib3mf.Tex2Coord, "<f8", ids)
            found = _Property(uv=_dense(ids, uv, 0.0), texture=self._texture(group.GetTexture2D()))
        self.properties[resource] = found
        return found

    def _composite_colors(self, group: Any) -> NDArray[np.uint8]:
        """(N, 4) uint8 colours of a composite materials group by property ID: its base materials' display colours
        mixed in the composite's proportions (normalised by their sum; equal parts when it is 0)."""
        base = group.GetBaseMaterialGroup()
        base_ids = list(base.GetAllPropertyIDs())
        base_table = _dense(
            base_ids, _per_id(base, "lib3mf_basematerialgroup_getdisplaycolor", self.lib3mf.Color, "u1", base_ids), 255
        )
        ids = list(group.GetAllPropertyIDs())
        mixed = np.full((len(ids), 4), 255, np.uint8)
        for row, pid in enumerate(ids):
            parts = _array(
                group, "lib3mf_compositematerials_getcomposite", self.lib3mf.CompositeConstituent, _CONSTITUENT, 0, pid
            )
            if not len(parts):
                continue
            colors = base_table[np.where(parts["pid"] < len(base_table), parts["pid"], 0)].astype(np.float64)
            weights = np.maximum(parts["ratio"], 0.0)
            weights = weights / weights.sum() if weights.sum() > 0 else np.full(len(parts), 1 / len(parts))
            mixed[row] = np.clip(np.round(weights @ colors), 0, 255).astype(np.uint8)
        return _dense(ids, mixed, 255)

    def _texture(self, texture: Any) -> Image.Image | None:
        """The decoded image of a Texture2D resource (decoded once, within the limits), or None when it does not decode."""
        key = int(texture.GetUniqueResourceID())
        if key in self.textures:
            return self.textures[key]
        attachment = texture.GetAttachment()
        part = attachment.GetPath()
        data = _array(attachment, "lib3mf_attachment_writetobuffer", ctypes.c_uint8, "u1", 0).tobytes()
        image: Image.Image | None = None
        try:
            header = open_header(data)
            image = bounded_decode(header, str(self.path), self.limits, f"texture {part}", stacklevel=6)
            image.info["file_path"] = f"{self.path} ({part})"
        except OversizeImageError as exc:
            raise ModelLoadError(str(exc)) from None
        except (OSError, ValueError, SyntaxError) as exc:
            why = (
                "not an image Pillow reads" if "cannot identify" in str(exc) else " ".join(str(exc).split()) or type(exc).__name__
            )
            warnings.warn(
                f"{self.path}: texture {part} does not decode ({why}); rendering untextured", MissingTextureWarning, stacklevel=6
            )
        self.textures[key] = image
        return image

    def _instance(self, mesh: _Mesh, matrix: NDArray[np.float64]) -> list[trimesh.Trimesh]:
        """``mesh`` placed by ``matrix`` (4, 4), as one trimesh per property group of its triangles."""
        import trimesh

        vertices = mesh.vertices @ matrix[:3, :3] + matrix[3, :3]
        faces, pids = mesh.faces, mesh.pids
        if np.linalg.det(matrix[:3, :3]) < 0:  # mirrored: reverse the winding so that the triangles face outward
            faces, pids = faces[:, ::-1], pids[:, ::-1]
        normals = np.asarray(trimesh.Trimesh(vertices, faces, process=False).vertex_normals)
        out = []
        for rid in np.unique(mesh.resource):
            rows = np.flatnonzero(mesh.resource == rid)
            part = self._part(vertices, normals, faces[rows], pids[rows], self._property(int(rid)))
            part.metadata.update(name=mesh.name, unit=self.unit)
            out.append(part)
        return out

    def _part(
        self,
        vertices: NDArray[np.float64],
        normals: NDArray[np.float64],
        faces: NDArray[np.int64],
        pids: NDArray[np.int64],
        prop: _Property | None,
    ) -> trimesh.Trimesh:
        """The triangles ``faces`` (F, 3) with corner property IDs ``pids`` (F, 3) of one group ``prop``: a vertex
        for each (vertex, property ID) pair its corners use, with the vertex's position and normal."""
        import trimesh
        from trimesh.visual import ColorVisuals, TextureVisuals
        from trimesh.visual.material import PBRMaterial

        size = 1 if prop is None or (prop.colors is None and prop.texture is None) else prop.size
        corner = np.where((pids >= 0) & (pids < size), pids, 0) if size > 1 else np.zeros_like(pids)
        used, inverse = np.unique(faces * size + corner, return_inverse=True)
        vertex, pid = used // size, used % size
        visual: Any = None
        if prop is not None and prop.colors is not None:
            visual = ColorVisuals(vertex_colors=prop.colors[pid])
        elif prop is not None and prop.uv is not None and prop.texture is not None:
            material = PBRMaterial(baseColorTexture=prop.texture, baseColorFactor=[255, 255, 255, 255])
            visual = TextureVisuals(uv=prop.uv[pid], material=material)
        return trimesh.Trimesh(
            vertices[vertex], inverse.reshape(-1, 3), vertex_normals=normals[vertex], visual=visual, process=False
        )
