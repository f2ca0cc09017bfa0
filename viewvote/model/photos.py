"""Negative images: photos that do not show the object, scored against its rendered views.

The paper judges a network on one object by the scores of the object's generated views (the
positives) and of negative images (photos of other things): a threshold on the target score
must accept the views and reject the negatives (see :mod:`viewvote.evaluate.sweep`).

Preprocessing policy
--------------------
Rendered views are produced at the network's input size and are taken as rendered: the
renderer has already framed them (fill fraction, crop). Negatives are photos of any size and
get the network's evaluation transform, exactly like any other image
(:class:`~viewvote.networks.preprocess.Preprocessing`: the shorter side is resized to
``input_size / crop_pct``, then the centre is cropped to ``input_size``). Nothing here resizes
them; :func:`load_negative_images` only decodes them to RGB.

Size limit
----------
A photo is decoded within the texture limit (:class:`~viewvote.model.image_limits.ImageLimits`, 16.8 MP
by default), by the rule textures follow (:func:`~viewvote.model.image_limits.bounded_decode`): its size
is read from the header first; a larger JPEG is decoded reduced (1/2, 1/4 or 1/8 scale) and
resized to fit, other formats are decoded whole only within the hard cap and resized, with an
:class:`~viewvote.model.image_limits.OversizeImageWarning`; beyond that (or with ``oversize='refuse'``)
the photo does not decode, with a one-line reason. A decompression bomb never reaches a decode.

Decoding
--------
Files are decoded with Pillow. The EXIF orientation is honoured; greyscale, palette, CMYK and
16-bit images are converted to 8-bit RGB; images with transparency (RGBA, LA, palettes or
greyscale with a transparent colour) are composited onto white, the background of the renders,
so that a transparent negative does not differ from the views by its background alone.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageOps, UnidentifiedImageError

from .._extras import package_file
from .._files import write_bytes_atomic
from ..errors import ImageDecodeError
from .image_limits import DEFAULT_LIMITS, ImageLimits, OversizeImageError, bounded_decode, open_header

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp", ".bmp")
_SIXTEEN_BIT_MODES = ("I", "I;16", "I;16B", "I;16L", "I;16N")
_LISTED_FAILURES = 5
_DECODE_ERRORS = (OSError, ValueError, EOFError, SyntaxError, Image.DecompressionBombError, OversizeImageError)

# Real photos shipped inside installed packages: (name, package, file inside the package).
_BUNDLED_PHOTOS = (
    ("astronaut", "skimage.data", "astronaut.png"),
    ("brick", "skimage.data", "brick.png"),
    ("camera", "skimage.data", "camera.png"),
    ("chelsea", "skimage.data", "chelsea.png"),
    ("coffee", "skimage.data", "coffee.png"),
    ("coins", "skimage.data", "coins.png"),
    ("grass", "skimage.data", "grass.png"),
    ("gravel", "skimage.data", "gravel.png"),
    ("hubble_deep_field", "skimage.data", "hubble_deep_field.jpg"),
    ("motorcycle", "skimage.data", "motorcycle_left.png"),
    ("rocket", "skimage.data", "rocket.jpg"),
    ("china", "sklearn.datasets", "images/china.jpg"),
    ("flower", "sklearn.datasets", "images/flower.jpg"),
    ("grace_hopper", "matplotlib", "mpl-data/sample_data/grace_hopper.jpg"),
)


@dataclass
class NegativeImages:
    """Decoded negative images.

    Attributes
    ----------
    images : list of (H_i, W_i, 3) uint8
        RGB, any size, in the order of ``paths``.
    paths : list of str
        The file of each image.
    failed : list of (str, str)
        ``(path, one-line reason)`` of each file that does not decode.
    """

    images: list[NDArray[np.uint8]] = field(default_factory=list)
    paths: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.images)


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """PNG bytes of an (H, W, 3) or (H, W) uint8 image."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def write_png(path: str | os.PathLike[str], image: NDArray[np.uint8]) -> None:
    """Write ``image`` as a PNG file, atomically (a reader never sees half a file)."""
    write_bytes_atomic(path, encode_png(image))


def _to_rgb(im: Image.Image) -> NDArray[np.uint8]:
    """Convert an oriented image to (H, W, 3) uint8 RGB, transparency composited onto white."""
    if im.mode in _SIXTEEN_BIT_MODES:
        grey = np.rint(np.asarray(im, dtype=np.float64) * (255.0 / 65535.0))
        return np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    if im.has_transparency_data:
        white = Image.new("RGBA", im.size, (255, 255, 255, 255))
        im = Image.alpha_composite(white, im.convert("RGBA"))
    return np.asarray(im.convert("RGB"))


def _reason(exc: Exception) -> str:
    """One-line reason why a file does not decode."""
    if isinstance(exc, UnidentifiedImageError):
        return "not an image Pillow can identify"
    if isinstance(exc, OversizeImageError):  # it names the file: the reason is what follows
        return str(exc).split(": ", 1)[-1]
    return " ".join(str(exc).split()) or type(exc).__name__


def read_rgb(path: str | os.PathLike[str], limits: ImageLimits = DEFAULT_LIMITS) -> NDArray[np.uint8]:
    """Decode one image file to RGB, within the size limit (see the module docstring).

    Parameters
    ----------
    path : path-like
    limits : ImageLimits
        Largest photo and what a larger one gets (default: downscaled to 16.8 MP with a warning).

    Returns
    -------
    (H, W, 3) uint8
        Upright (EXIF orientation applied), transparency composited onto white.

    Raises
    ------
    ImageDecodeError
        The file does not decode (or is over the limit and refused); the message names it.

    Warns
    -----
    OversizeImageWarning
        It was downscaled to the limit.
    """
    try:
        return _decode(path, limits)
    except _DECODE_ERRORS as exc:
        raise ImageDecodeError(f"cannot decode image {path}: {_reason(exc)}") from exc


def _decode(path: str | os.PathLike[str], limits: ImageLimits) -> NDArray[np.uint8]:
    """:func:`read_rgb` that lets Pillow's errors (and :class:`OversizeImageError`) through."""
    with open_header(path) as im:
        decoded = bounded_decode(im, os.fspath(path), limits, "photo", stacklevel=4)
        return _to_rgb(ImageOps.exif_transpose(decoded))


def _is_hidden(name: str) -> bool:
    return name.startswith(".")


def _folder_images(folder: Path, recursive: bool) -> list[Path]:
    """Image files in ``folder`` (sorted; hidden files and folders skipped)."""
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not _is_hidden(d)) if recursive else []
        found += [Path(root) / f for f in files if not _is_hidden(f) and Path(f).suffix.lower() in IMAGE_SUFFIXES]
    return sorted(found)


def _decode_all(paths: Sequence[Path], limits: ImageLimits) -> NegativeImages:
    out = NegativeImages()
    for path in paths:
        try:
            out.images.append(_decode(path, limits))
        except _DECODE_ERRORS as exc:
            out.failed.append((str(path), _reason(exc)))
        else:
            out.paths.append(str(path))
    return out


def _none_decodes(failed: list[tuple[str, str]], where: str, base: Path | None) -> ImageDecodeError:
    """The error for a source where no file decodes, listing the first failures."""

    def name(path: str) -> str:
        return str(Path(path).relative_to(base)) if base is not None else path

    listed = ", ".join(f"{name(p)} ({reason})" for p, reason in failed[:_LISTED_FAILURES])
    more = f", and {len(failed) - _LISTED_FAILURES} more" if len(failed) > _LISTED_FAILURES else ""
    return ImageDecodeError(f"none of the {len(failed)} images {where}decodes: {listed}{more}")


def load_negative_images(
    source: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    recursive: bool = True,
    limits: ImageLimits = DEFAULT_LIMITS,
) -> NegativeImages:
    """Decode the negative images of a folder or of a list of files.

    Parameters
    ----------
    source : path-like or sequence of path-like
        A folder, whose ``.jpg/.jpeg/.png/.webp/.bmp`` files (any case) are loaded in sorted
        path order; other files and hidden files or folders are ignored. Or explicit image
        files, loaded in the given order whatever their suffix.
    recursive : bool
        Also load the images of sub-folders (folder sources only).
    limits : ImageLimits
        Largest photo (see the module docstring); a refused one is listed in ``failed``.

    Returns
    -------
    NegativeImages
        Files that do not decode are listed in ``failed``; callers should report them.

    Raises
    ------
    ImageDecodeError
        The folder or a listed file is missing, the folder holds no image files, or none of
        the images decodes.
    """
    paths = list_negative_files(source, recursive)
    loaded = _decode_all(paths, limits)
    if not loaded.images:
        folder = Path(source) if isinstance(source, (str, os.PathLike)) else None
        raise _none_decodes(loaded.failed, f"in {folder} " if folder else "", folder)
    return loaded


def list_negative_files(source: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], recursive: bool = True) -> list[Path]:
    """The image files a negative source names, without decoding them.

    A folder gives its ``.jpg/.jpeg/.png/.webp/.bmp`` files in sorted order (hidden ones
    skipped); a sequence gives its files in the given order.

    Raises
    ------
    ImageDecodeError
        The folder or a listed file is missing, or there is no image file.
    """
    if isinstance(source, (str, os.PathLike)):
        folder = Path(source)
        if not folder.is_dir():
            problem = "is not a folder" if folder.exists() else "does not exist"
            raise ImageDecodeError(f"negative image folder {folder} {problem}")
        paths = _folder_images(folder, recursive)
        if not paths:
            raise ImageDecodeError(f"no images (jpg/png/webp/bmp) in {folder}")
        return paths
    paths = [Path(p) for p in source]
    if not paths:
        raise ImageDecodeError("no negative images given")
    for path in paths:
        if not path.is_file():
            raise ImageDecodeError(f"negative image {path} does not exist")
    return paths


def bundled_photo_files() -> list[Path]:
    """The files of :func:`bundled_photo_negatives` (those of installed packages), sorted by name."""
    found = [(name, package_file(package, *relative.split("/"))) for name, package, relative in _BUNDLED_PHOTOS]
    return [path for _, path in sorted(found) if path is not None]


def bundled_photo_negatives() -> list[tuple[str, NDArray[np.uint8]]]:
    """Real photos shipped inside installed packages, for use as negatives.

    The photos of scikit-image (``skimage.data``: astronaut, cat, coffee, rocket, motorcycle,
    textures, ...), scikit-learn's sample images (``china``, ``flower``) and matplotlib's
    ``grace_hopper``. Only files inside the installed packages are read (nothing is
    downloaded); photos of packages that are not installed are skipped.

    Returns
    -------
    list of (str, (H, W, 3) uint8)
        ``(name, RGB image)`` sorted by name; greyscale photos are converted to RGB.
    """
    found = []
    for name, package, relative in _BUNDLED_PHOTOS:
        path = package_file(package, *relative.split("/"))
        if path is not None:
            found.append((name, read_rgb(path)))
    return sorted(found, key=lambda item: item[0])


def write_negative_folder(dest: str | os.PathLike[str]) -> Path:
    """Write :func:`bundled_photo_negatives` as ``<name>.png`` files into ``dest``.

    Parameters
    ----------
    dest : path-like
        Folder, created if missing; existing files of the same names are replaced atomically.

    Returns
    -------
    Path
        ``dest``.

    Raises
    ------
    ImageDecodeError
        No bundled photo is installed.
    """
    folder = Path(dest)
    photos = bundled_photo_negatives()
    if not photos:
        raise ImageDecodeError("no bundled photos found: install scikit-image, scikit-learn or matplotlib")
    folder.mkdir(parents=True, exist_ok=True)
    for name, image in photos:
        write_png(folder / f"{name}.png", image)
    return folder
