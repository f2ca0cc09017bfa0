"""Safe uploads: bounded request bodies, file types told by content, and zip extraction that
cannot escape its folder or fill the disk.

Nothing here trusts what the client says about a file: the name it sends is only a label, the
type is read from the bytes (magic numbers, then a parse), and every server-side file name is
chosen here. A zip member is extracted only when its name is a plain relative path (no absolute
path, drive letter, ``..`` or empty component), it is a regular file (no symlink, device or
encrypted entry), and the archive stays within a file count, a total size and a compression
ratio, counted on the bytes actually inflated rather than on the sizes the archive claims.
"""

from __future__ import annotations

import os
import re
import shutil
import zipfile
from collections.abc import AsyncIterable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .._files import MiB
from ..errors import ViewvoteError
from ..model.archive import ZIP_ERRORS, ArchiveError, ArchiveLimits, extract_members, one_line
from ..model.model3d import SUFFIXES as MODEL_SUFFIXES

ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a local file header, or an empty archive's end record
_SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]+")
# Model files in a zip, strongest first: OBJ parts win over a stray .txt (often a readme).
_MODEL_PRIORITY = (
    (".urdf",),
    (".xml",),
    (".obj",),
    (".glb", ".gltf"),
    (".dae",),
    (".3mf",),
    (".ply",),
    (".stl",),
    (".off",),
    (".pcd", ".npy", ".xyz", ".pts"),
    (".txt",),
)
"""Which files of a zip are the model, first match first: a description (URDF, MJCF) before the meshes it places."""
_XML_ROOTS = {"COLLADA": ".dae", "robot": ".urdf", "mujoco": ".xml"}
"""Root element of an XML model file -> its suffix."""
_XML_ROOT = re.compile(rb"<([A-Za-z_][\w.-]*)[\s>/]")
_IMAGE_MAGIC = ((b"\x89PNG\r\n\x1a\n", ".png"), (b"\xff\xd8\xff", ".jpg"), (b"BM", ".bmp"))


class UploadError(ViewvoteError):
    """An upload that is refused; ``status`` is the HTTP status to answer with."""

    def __init__(self, message: str, status: int = 422) -> None:
        super().__init__(message)
        self.status = status

    def __reduce__(self) -> tuple[type[UploadError], tuple[str, int]]:  # keeps the status across processes
        return type(self), (str(self), self.status)


@dataclass(frozen=True)
class UploadLimits:
    """Bounds on what a client may send.

    Attributes
    ----------
    max_upload_bytes : int
        Largest request body (a model file, a zip, an image), bytes.
    max_zip_files : int
        Most members in a zip.
    max_unzipped_bytes : int
        Largest total size of a zip's members once inflated, bytes.
    max_compression_ratio : float
        Largest inflated/compressed size ratio of one member (members under 1 MiB exempt):
        a zip bomb inflates by a factor of thousands, real scans and textures by less than 20.
    max_negative_images : int
        Most images in one negative set.
    max_image_pixels : int
        Largest negative image, pixels (Pillow's own bomb check uses its global limit).
    """

    max_upload_bytes: int = 512 * MiB
    max_zip_files: int = ArchiveLimits.max_files
    max_unzipped_bytes: int = ArchiveLimits.max_bytes
    max_compression_ratio: float = ArchiveLimits.max_compression_ratio
    max_negative_images: int = 2000
    max_image_pixels: int = 64_000_000

    def archive_limits(self) -> ArchiveLimits:
        """The zip rules of :mod:`viewvote.model.archive` under these limits."""
        return ArchiveLimits(self.max_zip_files, self.max_unzipped_bytes, self.max_compression_ratio)


def safe_name(name: str, default: str = "upload", max_length: int = 64) -> str:
    """A file-name stem made of ``[A-Za-z0-9._-]`` from a client-supplied name (a label only)."""
    stem = PurePosixPath(name.replace("\\", "/")).name
    stem = _SAFE_NAME.sub("_", stem).strip("._-")[:max_length]
    return stem or default


def display_name(name: str | None, default: str = "upload") -> str:
    """A one-line label from a client-supplied name: no folders, no control characters, bounded."""
    if not name:
        return default
    base = PurePosixPath(name.replace("\\", "/")).name
    text = "".join(ch for ch in base if ch.isprintable()).strip()[:120]
    return text or default


async def receive_to_file(chunks: AsyncIterable[bytes], dest: Path, limit: int) -> int:
    """Stream a request body into ``dest``, stopping as soon as it exceeds ``limit`` bytes.

    Returns
    -------
    int
        The number of bytes written.

    Raises
    ------
    UploadError
        413 when the body is larger than ``limit`` (``dest`` is removed), 400 when empty.
    """
    size = 0
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        with open(dest, "wb") as f:
            async for chunk in chunks:
                size += len(chunk)
                if size > limit:
                    raise UploadError(f"upload too large: more than {limit} bytes (limit {limit // MiB} MiB)", 413)
                f.write(chunk)
    except BaseException:
        dest.unlink(missing_ok=True)
        raise
    if size == 0:
        dest.unlink(missing_ok=True)
        raise UploadError("empty upload: send the file's bytes as the request body", 400)
    return size


# -- telling file types by content --------------------------------------------------------------


def _head(path: Path, n: int = 65536) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def _text_lines(head: bytes, n: int = 200) -> list[str] | None:
    """The first lines of a text file, or None for binary data (NUL bytes, not UTF-8/Latin-1)."""
    if b"\x00" in head:
        return None
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = head.decode("latin-1")
    return [line.strip() for line in text.splitlines()[:n]]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _looks_like_obj(lines: list[str]) -> bool:
    keys = {line.split(maxsplit=1)[0] for line in lines if line and not line.startswith("#")}
    return "v" in keys and keys <= {
        "v",
        "vt",
        "vn",
        "vp",
        "f",
        "l",
        "p",
        "o",
        "g",
        "s",
        "usemtl",
        "mtllib",
        "cstype",
        "deg",
        "curv",
        "surf",
        "parm",
        "end",
        "mg",
    }


def _looks_like_columns(lines: list[str]) -> bool:
    rows = [line.replace(",", " ").split() for line in lines if line and not line.startswith(("#", "//"))]
    rows = rows[:50]
    return bool(rows) and all(3 <= len(r) <= 12 and all(_is_number(x) for x in r) for r in rows)


def _is_binary_stl(path: Path, head: bytes) -> bool:
    if len(head) < 84:
        return False
    count = int.from_bytes(head[80:84], "little")
    return 84 + 50 * count == path.stat().st_size


def sniff_model(path: Path) -> str | None:
    """The model format of a file from its bytes, as a suffix (``'.ply'``), or None.

    Recognised: GLB (``glTF`` magic), PLY (``ply`` header), NPY (``\\x93NUMPY``), PCD (header
    with ``FIELDS``), binary STL (size matches the triangle count), ASCII STL (``solid`` ...
    ``facet``), OFF, OBJ (text of OBJ statements with vertices) and XYZ-style point columns.
    """
    head = _head(path)
    if is_3mf(path):
        return ".3mf"
    xml_root = _xml_root(head)
    if xml_root is not None:
        return _XML_ROOTS.get(xml_root)
    if head.startswith(b"glTF") and len(head) >= 12 and int.from_bytes(head[4:8], "little") == 2:
        return ".glb"
    if head.startswith((b"ply\n", b"ply\r\n")):
        return ".ply"
    if head.startswith(b"\x93NUMPY"):
        return ".npy"
    if _is_binary_stl(path, head):
        return ".stl"
    lines = _text_lines(head)
    if lines is None:
        return None
    first = next((line for line in lines if line), "")
    if first.startswith("solid") and any(line.startswith("facet") for line in lines):
        return ".stl"
    if first.split()[:1] in (["OFF"], ["COFF"], ["NOFF"]):
        return ".off"
    if first.startswith("# .PCD") or (first.startswith("VERSION") and any(line.startswith("FIELDS") for line in lines)):
        return ".pcd"
    if _looks_like_obj(lines):
        return ".obj"
    if _looks_like_columns(lines):
        return ".xyz"
    return None


def _xml_root(head: bytes) -> str | None:
    """The root element's name of an XML file from its first bytes (past the declaration, comments, a BOM), or None."""
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if not text.startswith(b"<"):
        return None
    text = re.sub(rb"<\?.*?\?>|<!--.*?-->|<!DOCTYPE[^>]*>", b"", text, flags=re.DOTALL).lstrip()
    found = _XML_ROOT.match(text)
    return found.group(1).decode("ascii", "replace").rpartition(":")[2] if found else None


def content_matches_suffix(path: Path) -> bool:
    """Whether a named model file inside a zip holds what its suffix says."""
    suffix = path.suffix.lower()
    if suffix == ".gltf":
        head = _head(path, 4096).lstrip()
        return head.startswith(b"{")
    if suffix in (".xyz", ".pts", ".txt"):
        return _looks_like_columns(_text_lines(_head(path)) or [])
    return sniff_model(path) == suffix


def sniff_image(path: Path) -> str | None:
    """The image format of a file from its magic bytes (``'.png'``, ``'.jpg'``, ``'.bmp'``, ``'.webp'``), or None."""
    head = _head(path, 16)
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return ".webp"
    return next((suffix for magic, suffix in _IMAGE_MAGIC if head.startswith(magic)), None)


def verify_image(path: Path, max_pixels: int) -> None:
    """Check that an image decodes and is not larger than ``max_pixels``.

    Raises
    ------
    UploadError
        415 for something that is not a PNG/JPEG/WebP/BMP, 422 for a broken or huge image.
    """
    from PIL import Image

    if sniff_image(path) is None:
        raise UploadError("not an image: negatives must be PNG, JPEG, WebP or BMP files (checked by content)", 415)
    try:
        with Image.open(path) as im:
            if im.width * im.height > max_pixels:
                raise UploadError(f"image too large: {im.width}x{im.height} pixels (limit {max_pixels})", 413)
            im.verify()
    except UploadError:
        raise
    except Exception as exc:  # Pillow raises many types for broken files
        raise UploadError(f"the image does not decode: {' '.join(str(exc).split()) or type(exc).__name__}") from exc


# -- zips -------------------------------------------------------------------------------------


def is_zip(path: Path) -> bool:
    return _head(path, 4) in ZIP_MAGIC


def is_3mf(path: Path) -> bool:
    """Whether a file is a 3MF package: a zip holding a 3D model part (``3D/*.model``), which is one model, not a folder."""
    if not is_zip(path):
        return False
    try:
        with zipfile.ZipFile(path) as archive:
            return any(n.lower().startswith("3d/") and n.lower().endswith(".model") for n in archive.namelist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return False


def safe_extract(zip_path: Path, dest: Path, limits: UploadLimits) -> list[Path]:
    """Extract a zip into ``dest`` under the rules of this module's docstring.

    Returns
    -------
    list of Path
        The extracted files (inside ``dest``).

    Raises
    ------
    UploadError
        The archive is broken, breaks a rule, or exceeds a limit; ``dest`` is removed then.
    """
    try:
        archive = zipfile.ZipFile(zip_path)
    except ZIP_ERRORS as exc:  # UnicodeDecodeError (a member name that is not UTF-8) is a ValueError
        raise UploadError(f"not a readable zip archive ({one_line(exc)})", 415) from exc
    dest.mkdir(parents=True, exist_ok=True)
    try:
        with archive:
            return _extract_all(archive, dest, limits)
    except BaseException:
        shutil.rmtree(dest, ignore_errors=True)
        raise


def _extract_all(archive: zipfile.ZipFile, dest: Path, limits: UploadLimits) -> list[Path]:
    try:
        return extract_members(archive, archive.infolist(), dest, limits.archive_limits())
    except ArchiveError as exc:
        raise UploadError(str(exc).replace("extraction folder", "upload folder"), 413 if exc.too_large else 422) from exc


# -- models and images out of an upload ---------------------------------------------------------


def model_files_in(files: list[Path], root: Path) -> list[Path]:
    """The model file(s) of an extracted zip: every OBJ (parts of one model), else the single mesh or cloud.

    Raises
    ------
    UploadError
        No model file, several models of one kind, or a file whose content is not its type.
    """
    for group in _MODEL_PRIORITY:
        found = sorted(f for f in files if f.suffix.lower() in group)
        if group == (".xml",):  # an XML file is a model only when it is MJCF
            found = [f for f in found if sniff_model(f) == ".xml"]
        if not found:
            continue
        if group != (".obj",) and len(found) > 1:
            names = ", ".join(str(f.relative_to(root)) for f in found[:5])
            raise UploadError(f"the zip holds several models ({names}); upload one model per zip")
        for f in found:
            if not content_matches_suffix(f):
                raise UploadError(f"{f.relative_to(root)}: the content is not a {f.suffix[1:].upper()} file", 415)
        return found
    kinds = ", ".join(sorted(MODEL_SUFFIXES))
    raise UploadError(f"the zip holds no 3D model ({kinds})", 415)


def place_single_model(upload: Path, folder: Path, name: str) -> Path:
    """Move a single uploaded model file into ``folder`` under a name whose suffix comes from its content.

    Raises
    ------
    UploadError
        415 when the bytes are no supported model format.
    """
    suffix = sniff_model(upload)
    if suffix is None:
        raise UploadError(
            "unsupported file type: the content is not a zip (OBJ + MTL + textures, a URDF or MJCF with its meshes), "
            "PLY, GLB, COLLADA, 3MF, STL, OFF, OBJ or point cloud (PCD, XYZ, NPY)",
            415,
        )
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{safe_name(Path(name).stem if name else '', 'model')}{suffix}"
    shutil.move(os.fspath(upload), target)
    return target


def place_image(upload: Path, folder: Path, index: int, limits: UploadLimits) -> Path:
    """Verify an uploaded image and move it to ``folder/NNNNN<suffix from content>``."""
    verify_image(upload, limits.max_image_pixels)
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{index:05d}{sniff_image(upload)}"
    shutil.move(os.fspath(upload), target)
    return target
