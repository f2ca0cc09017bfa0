"""What is wrong in a model file, said in one line: the checks made before a parse, and a parse's failure explained.

Readers fail on a broken file with whatever their code hit (``AssertionError``, ``IndexError:
index 11 is out of bounds``), which says nothing to the user. :func:`check_before_parse` checks
what can be checked cheaply first (a glTF's structure: its version, that every buffer, buffer
view and accessor lies inside the one it points into, that its indices point at something; an
OFF's counts against its size) and names the problem; :func:`parse_error` turns a reader's
exception into a message about the file, the exception's type in parentheses;
:func:`why_no_geometry` says why a file that parsed gave nothing to render.
"""

from __future__ import annotations

import json
import re
import struct
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

from .._extras import available
from ..errors import ModelLoadError
from .image_limits import ImageLimits
from .textures import asset_file, check_embedded_images, gltf_document

FORMAT_NAMES = {
    ".obj": "OBJ",
    ".ply": "PLY",
    ".stl": "STL",
    ".off": "OFF",
    ".glb": "GLB",
    ".gltf": "glTF",
    ".dae": "COLLADA",
    ".3mf": "3MF",
    ".urdf": "URDF",
    ".xml": "MJCF",
}
"""Suffix -> the format's name in messages."""

GLTF_ARRAYS = ("accessors", "bufferViews", "buffers", "meshes", "nodes", "scenes", "materials", "images", "textures")

UNREAD_GLTF_EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression", "EXT_mesh_gpu_instancing")
"""Required glTF extensions whose meshes trimesh would read wrong (compressed buffers, instances)."""

_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_LINE_MODES = {1: "lines", 2: "line loops", 3: "line strips"}


def format_name(path: Path) -> str:
    """The format's name for messages: ``'COLLADA'`` for ``x.dae``, the suffix in capitals otherwise."""
    return FORMAT_NAMES.get(path.suffix.lower(), path.suffix[1:].upper() or "model")


def check_before_parse(path: Path, limits: ImageLimits) -> None:
    """Refuse, before a reader parses ``path``, a file whose structure is broken, naming what is broken.

    Raises
    ------
    ModelLoadError
        One line: the file and the problem.
    """
    suffix = path.suffix.lower()
    if suffix in (".glb", ".gltf"):
        check_gltf(path)
        check_embedded_images(path, limits)
    elif suffix == ".off":
        check_off_header(path)


def _fail(path: Path, problem: str) -> ModelLoadError:
    return ModelLoadError(f"{path}: {problem}")


def check_gltf(path: Path) -> None:
    """Check a glTF/GLB document's structure: version 2, arrays of objects, every reference and byte range in bounds.

    Raises
    ------
    ModelLoadError
        The first problem found, e.g. ``bufferView 2 (bytes 504-936) ends past buffer 0 (514 bytes)``.
    """
    raw = path.read_bytes()
    if path.suffix.lower() == ".glb" and raw[:4] != b"glTF":
        raise _fail(path, "not a binary glTF file (it does not start with 'glTF')")
    if raw[:4] == b"glTF" and len(raw) >= 8 and struct.unpack_from("<I", raw, 4)[0] != 2:
        version = struct.unpack_from("<I", raw, 4)[0]
        raise _fail(path, f"binary glTF version {version}; only glTF 2.0 is read (convert it, e.g. with Blender)")
    try:
        document, chunk = gltf_document(path)
    except json.JSONDecodeError as exc:
        raise _fail(path, f"not a glTF file: its JSON does not parse at line {exc.lineno} ({exc.msg})") from None
    except (ValueError, struct.error, UnicodeDecodeError) as exc:
        raise _fail(path, f"not a glTF file ({' '.join(str(exc).split())[:120]})") from None
    asset = document.get("asset")
    version = str(asset.get("version", "")) if isinstance(asset, dict) else ""
    if not version.startswith("2"):
        raise _fail(path, f"glTF {version or '(no asset version)'}; only glTF 2.0 is read (convert it, e.g. with Blender)")
    required = document.get("extensionsRequired", [])
    unread = [e for e in required if e in UNREAD_GLTF_EXTENSIONS] if isinstance(required, list) else []
    if unread:
        raise _fail(path, f"needs the glTF extension {unread[0]}, which trimesh does not read (re-export it without)")
    if "KHR_draco_mesh_compression" in required and not available("DracoPy"):
        raise _fail(path, "its meshes are Draco-compressed and DracoPy is not installed (pip install DracoPy)")
    for key in GLTF_ARRAYS:
        value = document.get(key, [])
        if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
            raise _fail(path, f"not a valid glTF: {key!r} must be an array of objects")
    if "scene" in document and not _index_in(document["scene"], document.get("scenes", [])):
        raise _fail(path, f"not a valid glTF: 'scene' is {document['scene']!r}, not the index of one of its scenes")
    buffer_sizes = _buffer_sizes(path, document, len(chunk))
    views = document.get("bufferViews", [])
    for i, view in enumerate(views):
        start, length = _int(view.get("byteOffset", 0)), _int(view.get("byteLength"))
        if not _index_in(view.get("buffer"), buffer_sizes) or start is None or length is None:
            raise _fail(path, f"not a valid glTF: bufferView {i} has no valid buffer, byteOffset and byteLength")
        size = buffer_sizes[view["buffer"]]
        if start + length > size:
            raise _fail(path, f"bufferView {i} (bytes {start}-{start + length}) ends past buffer {view['buffer']} ({size} bytes)")
    for i, accessor in enumerate(document.get("accessors", [])):
        _check_accessor(path, i, accessor, views)
    _check_meshes_and_nodes(path, document)


def _int(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def _index_in(value: Any, items: list) -> bool:
    return _int(value) is not None and value < len(items)


def _buffer_sizes(path: Path, document: dict, chunk_bytes: int) -> list[int]:
    """The bytes each buffer really has (its file's, its data URI's or the GLB chunk's), checked against its byteLength."""
    sizes = []
    for i, buffer in enumerate(document.get("buffers", [])):
        declared, uri = _int(buffer.get("byteLength")), buffer.get("uri")
        if declared is None:
            raise _fail(path, f"not a valid glTF: buffer {i} has no valid byteLength")
        if uri is None:
            have = chunk_bytes
        elif not isinstance(uri, str):
            raise _fail(path, f"not a valid glTF: buffer {i}'s uri is a {type(uri).__name__}, not a string")
        elif uri.startswith("data:"):
            have = declared  # decoded by the reader, which reports a broken one
        else:
            found = asset_file(path.parent, uri)
            if found is None:
                raise _fail(path, f"buffer {i} names the file {uri!r}, which is not beside it")
            have = found.stat().st_size
        if have < declared:
            raise _fail(path, f"buffer {i} holds {have} bytes, fewer than the {declared} it declares (a truncated file)")
        sizes.append(declared)
    return sizes


def _check_accessor(path: Path, i: int, accessor: dict, views: list[dict]) -> None:
    count = _int(accessor.get("count"))
    width = _COMPONENT_BYTES.get(accessor.get("componentType", -1)) if isinstance(accessor.get("componentType"), int) else None
    components = _TYPE_COMPONENTS.get(str(accessor.get("type")))
    if count is None or width is None or components is None:
        raise _fail(path, f"not a valid glTF: accessor {i} has no valid count, componentType and type")
    if "bufferView" not in accessor:
        return  # all zeros (or sparse): nothing to bound
    if not _index_in(accessor["bufferView"], views):
        raise _fail(path, f"accessor {i} points at bufferView {accessor['bufferView']!r}, which does not exist")
    view = views[accessor["bufferView"]]
    start = _int(accessor.get("byteOffset", 0))
    if start is None:
        raise _fail(path, f"not a valid glTF: accessor {i} has an invalid byteOffset")
    element = width * components
    stride = _int(view.get("byteStride")) or element
    need = start + (stride * (count - 1) + element if count else 0)
    if need > view["byteLength"]:
        raise _fail(
            path,
            f"accessor {i} ({count} x {accessor['type']}) needs {need} bytes of bufferView {accessor['bufferView']}, "
            f"which has {view['byteLength']}",
        )


def _check_meshes_and_nodes(path: Path, document: dict) -> None:
    n_accessors, meshes, nodes = len(document.get("accessors", [])), document.get("meshes", []), document.get("nodes", [])
    for m, mesh in enumerate(meshes):
        primitives = mesh.get("primitives")
        if not isinstance(primitives, list) or not all(isinstance(p, dict) for p in primitives):
            raise _fail(path, f"not a valid glTF: mesh {m}'s primitives must be an array of objects")
        for primitive in primitives:
            attributes = primitive.get("attributes", {})
            refs = [*(attributes.values() if isinstance(attributes, dict) else [None])]
            refs += [primitive["indices"]] if "indices" in primitive else []
            if not all(_int(r) is not None and r < n_accessors for r in refs):
                raise _fail(path, f"mesh {m} refers to an accessor that does not exist (of {n_accessors})")
    materials, textures = document.get("materials", []), document.get("textures", [])
    for m, mesh in enumerate(meshes):
        for primitive in mesh["primitives"]:
            if "material" in primitive and not _index_in(primitive["material"], materials):
                raise _fail(path, f"mesh {m} uses material {primitive['material']!r}, which does not exist")
    for m, material in enumerate(materials):
        pbr = material.get("pbrMetallicRoughness", {})
        if not isinstance(pbr, dict):
            raise _fail(path, f"not a valid glTF: material {m}'s pbrMetallicRoughness must be an object")
        factor = pbr.get("baseColorFactor", [1, 1, 1, 1])
        if not isinstance(factor, list) or len(factor) != 4 or not all(isinstance(v, int | float) for v in factor):
            raise _fail(path, f"not a valid glTF: material {m}'s baseColorFactor must be 4 numbers")
        ref = pbr.get("baseColorTexture")  # the one texture rendered: a wrong index would show another image
        if ref is not None and not (isinstance(ref, dict) and _index_in(ref.get("index"), textures)):
            raise _fail(path, f"material {m}'s baseColorTexture is not a reference to one of its {len(textures)} textures")
    for n, node in enumerate(nodes):
        children = node.get("children", [])
        if not isinstance(children, list) or not all(_index_in(c, nodes) for c in children):
            raise _fail(path, f"node {n} has children that are not nodes of the file")
        if "mesh" in node and not _index_in(node["mesh"], meshes):
            raise _fail(path, f"node {n} places mesh {node['mesh']!r}, which does not exist")


def gltf_modes(path: Path) -> Counter[int]:
    """How many primitives of each glTF mode (0 points, 1-3 lines, 4-6 triangles) the file holds; empty when unreadable."""
    try:
        document, _ = gltf_document(path)
        return Counter(int(p.get("mode", 4)) for m in document.get("meshes", []) for p in m.get("primitives", []))
    except (OSError, ValueError, TypeError, AttributeError, struct.error):
        return Counter()


def why_no_geometry(path: Path, n_lines: int) -> str:
    """Why a file that parsed gives nothing to render, for the message after ``f'{path}: '``."""
    if path.suffix.lower() in (".glb", ".gltf"):
        modes = gltf_modes(path)
        if not modes:
            return "holds no meshes"
        if set(modes) <= set(_LINE_MODES):
            return f"holds only {', '.join(_LINE_MODES[m] for m in sorted(modes))}, no triangles or points to render"
        if 6 in modes:
            return "its triangles are triangle fans (glTF mode 6), which trimesh's glTF reader skips; re-export as triangles"
        return "no node of its scene places a mesh"
    if path.suffix.lower() == ".dae":
        return _why_no_collada_geometry(path)
    if path.suffix.lower() == ".off":
        return "its faces hold no triangle (a face line is 'n i1 ... in' with n >= 3 vertex indices)"
    if n_lines:
        return f"holds only lines ({n_lines} line geometr{'y' if n_lines == 1 else 'ies'}), no triangles or points to render"
    return "contains no triangles"


def _why_no_collada_geometry(path: Path) -> str:
    """Why trimesh's COLLADA reader (pycollada) placed no geometry: a broken document, no geometry, a skin, a broken reference."""
    import collada
    from lxml import etree

    try:
        collada.Collada(str(path), ignore=[collada.common.DaeUnsupportedError, collada.common.DaeBrokenRefError])
    except collada.common.DaeError as exc:
        detail = " ".join(str(exc).split()).removeprefix(f"{type(exc).__name__}: ")[:160]
        return f"not a valid COLLADA document: {_bad_number(path) or detail} ({type(exc).__name__})"
    except etree.XMLSyntaxError as exc:
        return f"not well-formed XML: {' '.join(str(exc).split())[:160]} (XMLSyntaxError)"
    root = etree.parse(str(path)).getroot()

    def named(tag: str) -> list[Any]:
        return [e for e in root.iter() if isinstance(e.tag, str) and etree.QName(e).localname == tag]

    if not named("geometry"):
        return "holds no geometry (its scene has only cameras, lights or empty nodes)"
    if named("instance_controller"):
        return "its geometry is bound through a skin controller (<instance_controller>), which trimesh's COLLADA reader skips"
    ids = {e.get("id") for e in root.iter() if isinstance(e.tag, str) and e.get("id")}
    for tag, attribute in (("instance_geometry", "url"), ("instance_material", "target")):
        for element in named(tag):
            ref = str(element.get(attribute, "")).lstrip("#")
            if ref and ref not in ids:
                kind = tag.removeprefix("instance_")
                return f"its scene binds the {kind} '#{ref}', which the file does not define, so nothing is placed"
    return f"its scene places none of its {len(named('geometry'))} geometries"


def _bad_number(path: Path) -> str | None:
    """The first ``<color>``/``<float_array>`` of a COLLADA file whose text is not numbers, described (or None)."""
    from lxml import etree

    for element in etree.parse(str(path)).getroot().iter():
        if isinstance(element.tag, str) and etree.QName(element).localname in ("color", "float_array"):
            text = (element.text or "").strip()
            try:
                [float(word) for word in text.split()]
            except ValueError:
                comma = " (a decimal comma?)" if re.search(r"\d,\d", text) else ""
                return f"<{etree.QName(element).localname}> {text[:40]!r} on line {element.sourceline} is not numbers{comma}"
    return None


_OFF_MIN_BYTES = (6, 8)
"""Fewest bytes an ASCII OFF vertex ("0 0 0\\n") and face ("3 0 1 2\\n") take."""


def check_off_header(path: Path) -> None:
    """Refuse an OFF file whose header declares more vertices and faces than its bytes can hold (before allocating)."""
    with open(path, "rb") as f:
        head = f.read(4096)
    words = re.sub(rb"#[^\n]*", b"", head).split()
    if not words or not words[0].endswith(b"OFF"):
        raise _fail(path, "not an OFF file (it does not start with 'OFF')")
    counts = words[1:3]
    if len(counts) < 2 or not all(c.isdigit() for c in counts):
        raise _fail(path, "not an OFF file (no vertex and face counts after 'OFF')")
    n_vertices, n_faces = int(counts[0]), int(counts[1])
    size = path.stat().st_size
    if n_vertices * _OFF_MIN_BYTES[0] + n_faces * _OFF_MIN_BYTES[1] > size:
        raise _fail(path, f"OFF header declares {n_vertices} vertices and {n_faces} faces, more than its {size} bytes can hold")


def parse_error(path: Path, exc: BaseException) -> ModelLoadError:
    """A reader's exception as one line about the file: the problem first, the exception's type in parentheses."""
    kind = format_name(path)
    name = type(exc).__name__
    detail = " ".join(str(exc).split()).removeprefix(f"{name}: ")[:160]
    if isinstance(exc, FileNotFoundError):
        missing = exc.filename or detail
        problem = f"names the file {str(missing)!r}, which is not beside it"
    elif isinstance(exc, UnicodeDecodeError):
        problem = f"not a text {kind} file: byte {exc.start} is not {exc.encoding}"
    elif name == "XMLSyntaxError" or name == "ParseError":
        problem = f"not well-formed XML: {detail}"
    elif name.startswith("Dae"):  # pycollada's DaeError family
        problem = f"not a valid COLLADA document: {detail}"
    elif isinstance(exc, IndexError) and path.suffix.lower() == ".obj":
        problem = f"a face refers to a vertex, texture coordinate or normal the file does not define ({detail})"
    elif isinstance(exc, IndexError):
        problem = f"an index in the file points past the end of its data ({detail})"
    elif isinstance(exc, ValueError) and "reshape" in detail:
        problem = f"declares more elements than the file holds ({detail})"
    elif isinstance(exc, KeyError):
        problem = f"lacks the field {detail} that its reader needs"
    elif not detail:  # a bare assertion: where it failed is all there is to say
        frame = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" at {Path(frame.filename).name}:{frame.lineno}" if frame else ""
        problem = f"fails a consistency check of the {kind} reader{where}: its data do not fit together"
    else:
        problem = f"cannot read {kind} file: {detail}"
    return ModelLoadError(f"{path}: {problem} ({name})")
