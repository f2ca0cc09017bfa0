"""Model files inside zip archives: ``ARCHIVE!/MEMBER`` paths, extracted once into the cache.

A model that comes zipped (a Sweet Home 3D furniture catalog ``.sh3f``, a downloaded ``.zip`` of
OBJ + MTL + textures) is named by the archive and the member's path inside it, joined by ``!/``
as Java's jar URLs (and Sweet Home 3D itself) write them::

    /usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f!/blendswap-cc-0/armchair/armchair.obj

:func:`materialize` extracts the member's folder (the OBJ and the MTL and textures beside it:
a model never reads files outside its own folder, see
:func:`~viewvote.model.mesh_files.texture_file`) into ``$VIEWVOTE_CACHE/archives/<key>/`` the first
time, and returns the extracted member's path; later calls find it there. The key is a hash of
the archive's file name and the names, sizes and CRC-32s of the extracted members, so a changed
archive is extracted anew and an unchanged one is never re-read. A folder appears complete or not
at all (extracted beside it, then renamed).

Every archive is read under the rules of :func:`check_member` (also those of the app's uploads):
a member is extracted only when its name is a plain relative path (no absolute path, drive letter,
``..`` or empty component), it is a regular file (no symlink, device or encrypted entry), and the
extraction stays within a file count, a total size and a compression ratio (:class:`ArchiveLimits`),
counted on the bytes actually inflated rather than on the sizes the archive claims.
"""

from __future__ import annotations

import hashlib
import lzma
import os
import re
import shutil
import stat
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePosixPath

from .._files import MiB, cache_dir, write_error
from ..errors import ModelLoadError, closest_names

SEPARATOR = "!/"
"""Between an archive's path and a member's path inside it."""

ZIP_SUFFIX = ".zip"
SH3F_SUFFIX = ".sh3f"
"""A Sweet Home 3D furniture catalog (:mod:`viewvote.model.sh3f`): a zip archive."""
ARCHIVE_SUFFIXES = (ZIP_SUFFIX, SH3F_SUFFIX)
"""Archives whose members may be named with :data:`SEPARATOR`."""

ZIP_ERRORS = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    OSError,
    EOFError,
    RuntimeError,
    NotImplementedError,
    ValueError,
    zlib.error,
    lzma.LZMAError,
    struct.error,
)
"""What :mod:`zipfile` raises for a broken archive or member: its own errors, and those of the
decompressors and of :mod:`struct` that it lets through (a corrupt deflate stream is a
``zlib.error``, a bad header field a ``struct.error`` or ``ValueError``, a member name that is not
UTF-8 a ``UnicodeDecodeError``)."""

_CHUNK = 1 << 16


class ArchiveError(ModelLoadError):
    """A zip archive, or a member of it, that breaks a rule or cannot be read.

    ``too_large`` is set when a size limit is what was broken (an HTTP 413 for the app).
    """

    def __init__(self, message: str, too_large: bool = False) -> None:
        super().__init__(message)
        self.too_large = too_large


@dataclass(frozen=True)
class ArchiveLimits:
    """Bounds on what one extraction may write.

    Attributes
    ----------
    max_files : int
        Most members.
    max_bytes : int
        Largest total size of the members once inflated, bytes.
    max_compression_ratio : float
        Largest inflated/compressed size ratio of one member (members under 1 MiB exempt): a zip
        bomb inflates by a factor of thousands, real scans and textures by less than 20.
    """

    max_files: int = 2000
    max_bytes: int = 2048 * MiB
    max_compression_ratio: float = 200.0


def one_line(exc: BaseException) -> str:
    """An exception as one short line for a message."""
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def member_path(info: zipfile.ZipInfo) -> PurePosixPath:
    """The member's name as a safe relative path.

    Raises
    ------
    ArchiveError
        An absolute name, a drive letter, a ``.`` or ``..`` component, a NUL byte, or an over-long name.
    """
    raw = info.filename
    name = raw.replace("\\", "/")
    if "\x00" in name or len(name) > 1024:
        raise ArchiveError(f"zip member {raw[:80]!r}: invalid name")
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        raise ArchiveError(f"zip member {raw!r}: absolute paths are not allowed")
    parts = [p for p in name.split("/") if p]
    if any(p in (".", "..") for p in parts):
        raise ArchiveError(f"zip member {raw!r}: '..' and '.' components are not allowed")
    if not parts or any(len(p) > 255 for p in parts):
        raise ArchiveError(f"zip member {raw[:80]!r}: invalid name")
    return PurePosixPath(*parts)


def check_member(info: zipfile.ZipInfo, limits: ArchiveLimits) -> None:
    """Refuse a symbolic link, a special file, an encrypted member or a likely zip bomb (:class:`ArchiveError`)."""
    mode = info.external_attr >> 16
    if stat.S_ISLNK(mode):
        raise ArchiveError(f"zip member {info.filename!r} is a symbolic link; links are not allowed")
    kind = stat.S_IFMT(mode)  # 0 when the archiver stored no Unix file type (Windows tools, bare permissions)
    if kind and kind not in (stat.S_IFREG, stat.S_IFDIR):
        raise ArchiveError(f"zip member {info.filename!r} is not a regular file")
    if info.flag_bits & 0x1:
        raise ArchiveError(f"zip member {info.filename!r} is encrypted")
    if info.file_size > MiB and info.file_size > limits.max_compression_ratio * max(info.compress_size, 1):
        raise ArchiveError(
            f"zip member {info.filename!r} inflates {info.file_size / max(info.compress_size, 1):.0f}x "
            f"(limit {limits.max_compression_ratio:.0f}x): refusing a possible zip bomb",
            too_large=True,
        )


def is_skipped(path: PurePosixPath) -> bool:
    """Resource forks and hidden files that archivers add (``__MACOSX/``, ``.DS_Store``)."""
    return path.parts[0] == "__MACOSX" or any(p.startswith(".") for p in path.parts)


def extract_members(archive: zipfile.ZipFile, infos: Sequence[zipfile.ZipInfo], dest: Path, limits: ArchiveLimits) -> list[Path]:
    """Extract ``infos`` of ``archive`` under ``dest`` (which must exist), checking every rule first.

    Directories, resource forks and hidden files are skipped. Returns the written files.

    Raises
    ------
    ArchiveError
        A rule or limit broken (nothing is cleaned up here: the caller removes ``dest``).
    """
    if len(infos) > limits.max_files:
        raise ArchiveError(f"the zip holds {len(infos)} entries (limit {limits.max_files})", too_large=True)
    planned = [(info, member_path(info)) for info in infos]
    for info, _ in planned:
        check_member(info, limits)
    if sum(info.file_size for info, _ in planned) > limits.max_bytes:
        raise ArchiveError(f"the zip inflates to more than {limits.max_bytes // MiB} MiB", too_large=True)
    root = dest.resolve()
    written: list[Path] = []
    budget = [limits.max_bytes]
    for info, relative in planned:
        if info.is_dir() or is_skipped(relative):
            continue
        target = (root / relative).resolve()
        if root not in target.parents:
            raise ArchiveError(f"zip member {info.filename!r} leaves the extraction folder")
        if target.exists():
            raise ArchiveError(f"zip member {info.filename!r} appears twice")
        target.parent.mkdir(parents=True, exist_ok=True)
        _copy_member(archive, info, target, budget)
        written.append(target)
    return written


def _copy_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, target: Path, budget: list[int]) -> None:
    """Inflate one member, counting real bytes against its declared size and the total budget."""
    size = 0
    try:
        with archive.open(info) as src, open(target, "xb") as out:
            while chunk := src.read(_CHUNK):
                size += len(chunk)
                budget[0] -= len(chunk)
                if size > info.file_size or budget[0] < 0:
                    raise ArchiveError(
                        f"zip member {info.filename!r} inflates beyond its declared or allowed size", too_large=True
                    )
                out.write(chunk)
    except ZIP_ERRORS as exc:
        raise ArchiveError(f"zip member {info.filename!r} cannot be extracted ({one_line(exc)})") from exc


def open_archive(path: Path) -> zipfile.ZipFile:
    """Open a zip archive; a missing or broken one is an :class:`ArchiveError` that names it."""
    if not path.is_file():
        raise ArchiveError(f"{path}: no such file")
    try:
        return zipfile.ZipFile(path)
    except ZIP_ERRORS as exc:
        raise ArchiveError(f"{path}: not a readable zip archive ({one_line(exc)})") from exc


def split_archive_path(path: str | os.PathLike[str]) -> tuple[Path, str] | None:
    """``'a/b.zip!/x/y.obj'`` -> ``(Path('a/b.zip'), 'x/y.obj')``; None when ``path`` names no archive member.

    The archive is the part before the first :data:`SEPARATOR` that ends in one of
    :data:`ARCHIVE_SUFFIXES` or is an existing file.
    """
    text = os.fspath(path)
    start = text.find(SEPARATOR)
    while start > 0:
        archive = text[:start]
        if archive.lower().endswith(ARCHIVE_SUFFIXES) or Path(archive).is_file():
            return Path(archive), text[start + len(SEPARATOR) :]
        start = text.find(SEPARATOR, start + 1)
    return None


def archive_member_path(archive: str | os.PathLike[str], member: str) -> str:
    """The path that names ``member`` of ``archive`` (the inverse of :func:`split_archive_path`)."""
    return f"{os.fspath(archive)}{SEPARATOR}{member.lstrip('/')}"


def file_identity(path: Path) -> tuple[int, int]:
    """``(size, mtime_ns)`` of ``path``: what tells a changed file from the one a cache read.

    Raises
    ------
    ArchiveError
        No such file.
    """
    try:
        st = path.stat()
    except (OSError, ValueError) as exc:
        raise ArchiveError(f"{path}: no such file") from exc
    if not stat.S_ISREG(st.st_mode):
        raise ArchiveError(f"{path}: no such file")
    return st.st_size, st.st_mtime_ns


@dataclass(frozen=True)
class _Member:
    name: str
    """As stored in the archive (the name ``ZipFile.getinfo`` takes)."""
    size: int
    crc: int
    is_dir: bool


@lru_cache(maxsize=16)
def _index(path: Path, _identity: tuple[int, int]) -> dict[str, _Member]:
    """The archive's members by normalised name (``/`` separators, no leading or trailing ``/``).

    Cached per file version: a catalog of 2,000 members takes about 9 ms to list, and a study
    names hundreds of its members.
    """
    with open_archive(path) as archive:
        try:
            infos = archive.infolist()
        except ZIP_ERRORS as exc:
            raise ArchiveError(f"{path}: not a readable zip archive ({one_line(exc)})") from exc
    return {i.filename.replace("\\", "/").strip("/"): _Member(i.filename, i.file_size, i.CRC, i.is_dir()) for i in infos}


def members_like(path: Path, suffixes: Sequence[str]) -> list[str]:
    """The archive's members whose names end in one of ``suffixes`` (any case), in archive order."""
    wanted = tuple(s.lower() for s in suffixes)
    return [n for n, m in _index(path.resolve(), file_identity(path)).items() if not m.is_dir and n.lower().endswith(wanted)]


def whole_archive_error(path: Path, model_suffixes: Sequence[str]) -> ArchiveError:
    """The error for an archive given where a model file goes: how to name a model inside it.

    The example is a member of the first of ``model_suffixes`` that the archive holds (meshes before
    the ``.txt`` that may be a point cloud or a readme).
    """
    try:
        models = members_like(path, model_suffixes)
    except ArchiveError as exc:
        return exc
    if not models:
        return ArchiveError(f"{path}: a zip archive without a model file ({', '.join(model_suffixes)})")
    rank = {suffix.lower(): i for i, suffix in enumerate(model_suffixes)}
    example = min(models, key=lambda name: rank[Path(name).suffix.lower()])
    listed = ", ".join(models[:3]) + (f" and {len(models) - 3} more" if len(models) > 3 else "")
    return ArchiveError(
        f"{path}: a zip archive; name the model inside it, as {archive_member_path(path, example)} (it holds {listed})"
    )


def materialize(path: str | os.PathLike[str], limits: ArchiveLimits | None = None) -> Path:
    """The file ``path`` names: itself, or for ``ARCHIVE!/MEMBER`` the member extracted into the cache.

    Parameters
    ----------
    path : path
        A file, or a member of a zip archive (see the module docstring).
    limits : ArchiveLimits, optional
        Bounds on the extraction of the member's folder.

    Returns
    -------
    Path
        ``path`` unchanged when it names no archive member; else the extracted member.

    Raises
    ------
    ArchiveError
        The archive is missing, broken or breaks a rule, or holds no such member (the message
        names the archive and the closest members of the same kind).
    """
    split = split_archive_path(path)
    if split is None:
        return Path(path)
    archive_path, member = split
    member = member.strip("/")
    names = _index(archive_path.resolve(), file_identity(archive_path))
    found = names.get(member)
    if found is None or found.is_dir:
        kind = Path(member).suffix
        alike = members_like(archive_path, [kind]) if kind else []
        hint = closest_names(member, alike, 3) or alike[:3]
        suggestion = f"; did you mean {', '.join(repr(h) for h in hint)}?" if hint else ""
        raise ArchiveError(f"{archive_path}: holds no file {member!r} ({len(alike)} {kind or 'such'} files){suggestion}")
    folder = member.rpartition("/")[0]
    chosen = sorted(
        (m for n, m in names.items() if not m.is_dir and (not folder or n.startswith(folder + "/"))), key=lambda m: m.name
    )
    digest = hashlib.sha256(archive_path.name.encode())
    for m in chosen:
        digest.update(f"\0{m.name}\0{m.size}\0{m.crc}".encode())
    target = cache_dir("archives") / digest.hexdigest()[:24]
    if not (target / member).is_file():
        try:
            if target.is_dir():  # written whole or not at all: a folder without the member was tampered with
                shutil.rmtree(target)
            _extract_once(archive_path, [m.name for m in chosen], target, limits or ArchiveLimits())
        except OSError as exc:
            raise write_error(target, exc) from exc
    if not (target / member).is_file():  # a hidden file or a resource fork: never extracted
        raise ArchiveError(f"{archive_path}: {member!r} is a hidden file or a resource fork, which are not extracted")
    return target / member


def _extract_once(archive_path: Path, names: Sequence[str], target: Path, limits: ArchiveLimits) -> None:
    """Extract the members ``names`` into a fresh folder beside ``target``, then rename it onto ``target``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        try:
            with open_archive(archive_path) as archive:
                try:
                    infos = [archive.getinfo(n) for n in names]
                except KeyError as exc:  # the archive changed since it was listed
                    raise ArchiveError(f"member {exc} vanished while the archive was read") from None
                extract_members(archive, infos, scratch, limits)
        except ArchiveError as exc:
            raise ArchiveError(f"{archive_path}: {exc}", exc.too_large) from exc
        try:
            os.rename(scratch, target)
        except OSError:
            if not target.is_dir():  # another process renamed its copy there first: keep that one
                raise
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
