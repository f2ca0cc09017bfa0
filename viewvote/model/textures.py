"""A mesh file's textures checked before anything decodes them (see :mod:`viewvote.model.image_limits`).

trimesh reads a texture when it parses the file that names it: an MTL's ``map_Kd``, a PLY's
``TextureFile``, a glTF's image files (through its *resolver*), or an image embedded in a GLB or a
``data:`` URI. :func:`bounded_resolver` serves the files beside a model, each image checked from its
header against the limits first; :func:`check_embedded_images` checks the embedded ones before the
parse; :func:`bound_images` replaces the images trimesh opened (lazily: the header only) by bounded
decodes, before anything decodes them. It also keeps the resolver to regular files of at most
:data:`MAX_ASSET_BYTES` (a FIFO named as a texture blocked the load for ever).
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import os
import stat
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ModelLoadError
from ..settings import OversizeAction
from .image_limits import ImageLimits, OversizeImageError, bounded_decode, open_header, pillow_opens

if TYPE_CHECKING:
    import trimesh

MAX_ASSET_BYTES = 1 << 30
"""Largest file a model may pull in beside itself (an MTL, a texture, a glTF buffer), bytes."""

TEXTURE_ATTRIBUTES = (
    "image",
    "baseColorTexture",
    "normalTexture",
    "emissiveTexture",
    "metallicRoughnessTexture",
    "occlusionTexture",
)


def regular_file(path: Path) -> bool:
    """Whether ``path`` is a regular file (not a folder, FIFO or device) that can be stat-ed; never raises."""
    try:
        return stat.S_ISREG(path.stat().st_mode)
    except (OSError, ValueError):  # too long a name, a NUL byte, no permission
        return False


def asset_file(folder: Path, name: str) -> Path | None:
    """The regular file ``name`` inside ``folder`` (no escape by ``..``, an absolute path or a link), or None."""
    try:
        root = folder.resolve()
        candidate = (root / name).resolve()
    except (OSError, ValueError, RuntimeError):
        return None
    return candidate if candidate.is_relative_to(root) and regular_file(candidate) else None


def bounded_resolver(
    path: Path, limits: ImageLimits, refused: list[str], not_images: tuple[str, ...]
) -> trimesh.resolvers.FilePathResolver:
    """trimesh's resolver for the files beside ``path``, serving regular files of at most :data:`MAX_ASSET_BYTES` only.

    trimesh's own opens whatever exists under the folder: a FIFO named as a texture blocks the load forever.
    An image it serves (an MTL's ``map_Kd``, a PLY's ``TextureFile``, a glTF's image file) is checked
    from its header against ``limits`` before trimesh sees it (:func:`_bounded_texture_bytes`); the
    one-line reason of one refused is appended to ``refused`` (trimesh swallows a resolver's errors).
    Files whose suffix is in ``not_images`` (materials, glTF buffers, meshes) are served as they are.
    """
    from trimesh.resolvers import FilePathResolver

    class _RegularFiles(FilePathResolver):
        def get(self, name: str) -> bytes:
            for candidate in (name.strip(), name.strip().lstrip("/"), os.path.split(name)[-1]):
                try:
                    found = self.absolute(candidate)
                except (ValueError, OSError, RuntimeError):
                    continue
                if regular_file(found) and found.stat().st_size <= MAX_ASSET_BYTES:
                    data = found.read_bytes()
                    if found.suffix.lower() in not_images:
                        return data
                    try:
                        return _bounded_texture_bytes(data, str(found), limits)
                    except OversizeImageError as exc:
                        refused.append(str(exc))
                        raise
            raise FileNotFoundError(name)

    return _RegularFiles(str(path))


def _bounded_texture_bytes(data: bytes, name: str, limits: ImageLimits) -> bytes:
    """``data`` itself when it is no image or an image within ``limits``, else the PNG of it downscaled (warns).

    Only the header is read for the check; an image over the limit is decoded reduced or within
    the hard cap (:func:`~viewvote.model.image_limits.bounded_decode`) and handed to trimesh re-encoded.

    Raises
    ------
    OversizeImageError
        Over the limit and refused, or too large to decode.
    """
    try:
        im = open_header(data)
    except (OSError, ValueError, SyntaxError):  # not an image: trimesh decides what it is
        return data
    with im:
        if im.width * im.height <= limits.max_pixels:
            return data
        small = bounded_decode(im, name, limits, "texture", stacklevel=5)
        out = io.BytesIO()
        small.save(out, format="PNG", compress_level=1)
    return out.getvalue()


def gltf_document(path: Path) -> tuple[dict, bytes]:
    """A glTF file's JSON document and, for a GLB, its binary chunk (``b''`` for a ``.gltf``).

    Raises
    ------
    OSError, ValueError, struct.error
        The file does not read, or is no JSON / GLB container.
    """
    raw = path.read_bytes()
    chunk = b""
    if raw[:4] == b"glTF":
        length = struct.unpack_from("<I", raw, 12)[0]
        header = json.loads(raw[20 : 20 + length])
        rest = 20 + length
        if len(raw) >= rest + 8 and raw[rest + 4 : rest + 8] == b"BIN\x00":
            chunk = raw[rest + 8 : rest + 8 + struct.unpack_from("<I", raw, rest)[0]]
    else:
        header = json.loads(raw)
    if not isinstance(header, dict):
        raise ValueError(f"the JSON document is a {type(header).__name__}, not an object")
    return header, chunk


def _gltf_embedded_images(path: Path) -> list[tuple[str, bytes]]:
    """The images embedded in a glTF file (a GLB's binary chunk, ``data:`` URIs): ``(label, bytes)`` each.

    Images in files of their own are served by the resolver (checked there). Best effort: a file
    this does not parse is left to trimesh, which reports it.
    """
    try:
        header, chunk = gltf_document(path)

        def buffer(index: int) -> bytes:
            uri = header["buffers"][index].get("uri")
            if uri is None:
                return chunk
            if uri.startswith("data:"):
                return base64.b64decode(uri.split(",", 1)[1])
            found = asset_file(path.parent, uri)
            return found.read_bytes() if found is not None and found.stat().st_size <= MAX_ASSET_BYTES else b""

        found_images = []
        for i, image in enumerate(header.get("images", [])):
            label = f"{path} (image {i})"
            if "bufferView" in image:
                view = header["bufferViews"][image["bufferView"]]
                start = int(view.get("byteOffset", 0))
                found_images.append((label, buffer(int(view["buffer"]))[start : start + int(view["byteLength"])]))
            elif str(image.get("uri", "")).startswith("data:"):
                found_images.append((label, base64.b64decode(image["uri"].split(",", 1)[1])))
        return found_images
    except (OSError, ValueError, KeyError, IndexError, TypeError, AttributeError, struct.error, binascii.Error):
        return []


def check_embedded_images(path: Path, limits: ImageLimits) -> None:
    """Refuse, before trimesh parses ``path``, an embedded image that could not be decoded within ``limits``.

    An image over the limit is refused here with ``oversize='refuse'``; with ``'downscale'``, one
    that ``PIL.Image.open`` itself refuses (trimesh would drop it without a word) is refused here,
    the others are downscaled after the parse (:func:`_bound_images`).
    """
    for label, data in _gltf_embedded_images(path):
        try:
            im = open_header(data)
        except (OSError, ValueError, SyntaxError):
            continue
        with im:
            if im.width * im.height <= limits.max_pixels:
                continue
            if limits.oversize == OversizeAction.REFUSE or not pillow_opens(im.size):
                try:
                    bounded_decode(im, label, ImageLimits(limits.max_texture_mp, OversizeAction.REFUSE), "texture")
                except OversizeImageError as exc:
                    if limits.oversize == OversizeAction.REFUSE:
                        raise ModelLoadError(str(exc)) from None
                    raise ModelLoadError(
                        f"{label}: texture of {im.width} x {im.height} pixels is too large to decode "
                        f"({im.width * im.height / 1e6:.1f} MP, limit max_texture_mp={limits.max_texture_mp:g})"
                    ) from None


def bound_images(meshes: Sequence[trimesh.Trimesh], path: Path, limits: ImageLimits) -> None:
    """Replace the textures over ``limits`` that trimesh opened (not yet decoded) by bounded decodes, in place.

    trimesh opens textures lazily (the header only); this runs before anything decodes them.
    """
    from PIL import Image

    done: dict[int, Image.Image] = {}
    for mesh in meshes:
        material = getattr(mesh.visual, "material", None)
        for name in TEXTURE_ATTRIBUTES:
            image = getattr(material, name, None)
            if not isinstance(image, Image.Image) or image.width * image.height <= limits.max_pixels:
                continue
            if id(image) not in done:
                label = str(image.info.get("file_path") or f"{path} ({name})")
                try:
                    done[id(image)] = bounded_decode(image, label, limits, "texture", stacklevel=4)
                except OversizeImageError as exc:
                    raise ModelLoadError(str(exc)) from None
            setattr(material, name, done[id(image)])
