"""Images opened bounded: a texture or a photo decoded within a pixel limit, never a decompression bomb.

A 100 KB PNG can decode to 350 MB. Every texture of a model and every photo viewvote decodes
goes through :func:`open_header` (the file's header only: its format and size, no pixels) and
:func:`bounded_decode`, the one rule for images larger than :attr:`ImageLimits.max_texture_mp`:

- at most the limit: decoded as it is (the pixels are those of a plain decode);
- over it, with ``oversize='downscale'`` (the default), reduced to fit the limit with a
  :class:`OversizeImageWarning` naming the file and both sizes. A JPEG is decoded reduced
  (Pillow's ``draft``: the decoder's 1/2, 1/4 or 1/8 scale, the largest that still covers the
  target size), then resized; the full image is never in memory. Formats that decode only
  whole (PNG, BMP, TGA, WebP, ...) are decoded whole and resized only when the decode holds at
  most :func:`decode_cap` pixels (:data:`DECODE_FACTOR` times the limit, and never more than
  Pillow's own decompression-bomb limit ``PIL.Image.MAX_IMAGE_PIXELS``); a larger one is
  refused with an :class:`OversizeImageError`;
- over it, with ``oversize='refuse'`` (the app), refused with an :class:`OversizeImageError`.

The errors are one line naming the file, its size in pixels, the limit and how to raise it.
Pillow's own ``DecompressionBombError`` and ``DecompressionBombWarning`` never reach the user:
the header is read without Pillow's check, since the rule above is checked before any decode.
"""

from __future__ import annotations

import io
import math
import os
import warnings
from dataclasses import dataclass
from typing import IO

from PIL import Image

from ..errors import SettingsError, ViewvoteError
from ..settings import (
    DEFAULT_MAX_TEXTURE_MP,
    DEFAULT_OVERSIZE,
    OVERSIZE_ACTIONS,
    OversizeAction,
    as_floats,
    check_options,
    setting,
)

DECODE_FACTOR = 4
"""Largest whole decode of an image that can only decode whole, in multiples of the limit (see :func:`decode_cap`)."""

ImageSource = str | os.PathLike[str] | bytes
"""An image file's path, or its bytes."""


class OversizeImageWarning(UserWarning):
    """An image (a texture, a photo) larger than the limit was downscaled to fit it when loaded."""


class OversizeImageError(ViewvoteError):
    """An image larger than the limit that is refused, or too large to decode within the hard cap."""


@dataclass(frozen=True)
class ImageLimits:
    """How large a decoded texture or photo may be (the CLI's, the studies' and the app's setting).

    Attributes
    ----------
    max_texture_mp : float
        Largest image, megapixels (10^6 pixels, width x height). The default is just above 4096 x
        4096 (16.78 MP), the largest texture of the bundled example and of both benchmark suites
        and the largest side the renderer keeps, so that no suite model is changed by it.
    oversize : {'downscale', 'refuse'}
        What an image over the limit gets: downscaled to fit with a warning, or refused with an error.
    """

    max_texture_mp: float = setting(
        DEFAULT_MAX_TEXTURE_MP,
        "largest texture or photo, megapixels; larger ones are downscaled on load (or refused)",
        metavar="MP",
        gt=0,
    )
    oversize: str = setting(
        DEFAULT_OVERSIZE,
        "what a texture or photo over --max-texture-mp gets: downscaled with a warning, or refused",
        choices=OVERSIZE_ACTIONS,
        flag="--oversize-textures",
    )

    def __post_init__(self) -> None:
        as_floats(self)
        if not isinstance(self.max_texture_mp, float) or not math.isfinite(self.max_texture_mp):
            raise SettingsError(f"max_texture_mp must be a finite number of megapixels, got {self.max_texture_mp!r}")
        check_options(self)

    @property
    def max_pixels(self) -> int:
        """The limit in pixels (at least 1)."""
        return max(1, int(self.max_texture_mp * 1e6))


DEFAULT_LIMITS = ImageLimits()
"""The default limits (16.8 MP, downscale)."""


def decode_cap(max_pixels: int) -> int:
    """Most pixels a whole decode may hold: :data:`DECODE_FACTOR` x ``max_pixels``, at most Pillow's bomb limit.

    Parameters
    ----------
    max_pixels : int
        The limit, pixels.

    Returns
    -------
    int
        Pixels (an RGBA decode takes 4 bytes each: 268 MB at the default limit's 67 MP cap).
    """
    pillow = Image.MAX_IMAGE_PIXELS
    return DECODE_FACTOR * max_pixels if pillow is None else min(DECODE_FACTOR * max_pixels, int(pillow))


def pillow_opens(size: tuple[int, int]) -> bool:
    """Whether ``PIL.Image.open`` opens an image of ``size`` (W, H) at all: its error is at twice ``MAX_IMAGE_PIXELS``."""
    pillow = Image.MAX_IMAGE_PIXELS
    return pillow is None or max(1, size[0]) * max(1, size[1]) <= 2 * pillow


def fit_size(size: tuple[int, int], max_pixels: int) -> tuple[int, int]:
    """The size (W, H) that ``size`` is downscaled to: the aspect kept, at most ``max_pixels`` pixels, sides >= 1."""
    width, height = size
    if width * height <= max_pixels:
        return width, height
    factor = math.sqrt(max_pixels / (width * height))
    fitted = max(1, math.floor(width * factor)), max(1, math.floor(height * factor))
    return fitted


def _stream(source: ImageSource) -> IO[bytes] | str | os.PathLike[str]:
    """What ``Image.open`` is given: a path (Pillow then closes the file once a one-frame image is loaded) or bytes."""
    return io.BytesIO(source) if isinstance(source, bytes) else source


def open_header(source: ImageSource) -> Image.Image:
    """Open an image file reading its header only (format, mode, size): no pixel is decoded.

    Unlike ``PIL.Image.open`` it opens images beyond Pillow's decompression-bomb limit, without its
    warning: the caller checks the size (:func:`bounded_decode`) before anything is decoded.

    Parameters
    ----------
    source : path or bytes

    Returns
    -------
    PIL.Image.Image
        Not loaded; ``size`` is (W, H) pixels. Close it (or use it as a context manager).

    Raises
    ------
    OSError, ValueError, SyntaxError
        Not an image Pillow identifies (``PIL.UnidentifiedImageError`` is an OSError).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            return Image.open(_stream(source))
        except Image.DecompressionBombError:
            return _open_unchecked(io.BytesIO(source) if isinstance(source, bytes) else open(source, "rb"))


def _open_unchecked(fp: IO[bytes]) -> Image.Image:
    """``Image.open`` without its size check: the first registered format plugin that accepts the bytes."""
    Image.init()
    prefix = fp.read(16)
    for name in Image.ID:
        factory, accept = Image.OPEN[name]
        accepted = accept(prefix) if accept is not None else True
        if not accepted or isinstance(accepted, str):  # a str: "looks like the format, but unsupported"
            continue
        fp.seek(0)
        try:
            return factory(fp, "")
        except (SyntaxError, IndexError, TypeError, ValueError, OSError):
            continue
    fp.close()
    raise Image.UnidentifiedImageError("cannot identify image file")


def bounded_decode(
    im: Image.Image, name: str, limits: ImageLimits = DEFAULT_LIMITS, what: str = "texture", stacklevel: int = 2
) -> Image.Image:
    """Decode an opened (not yet loaded) image within ``limits``: as it is, downscaled, or refused.

    Parameters
    ----------
    im : PIL.Image.Image
        From :func:`open_header` (or ``PIL.Image.open``), not loaded.
    name : str
        The file, for messages.
    limits : ImageLimits
    what : str
        What the image is, for messages (``'texture'``, ``'photo'``).
    stacklevel : int
        Of the warning, as for :func:`warnings.warn`, counted from the caller.

    Returns
    -------
    PIL.Image.Image
        Loaded; at most ``limits.max_pixels`` pixels. An image within the limit is ``im`` itself,
        loaded. A downscaled one has the size :func:`fit_size` gives, resized with Lanczos.

    Raises
    ------
    OversizeImageError
        Over the limit with ``oversize='refuse'``, or too large to decode within :func:`decode_cap`.
    OSError, ValueError, SyntaxError
        The pixels do not decode.

    Warns
    -----
    OversizeImageWarning
        It was downscaled (the message names the file and both sizes).
    """
    size, limit = im.size, limits.max_pixels
    if size[0] * size[1] <= limit:
        im.load()
        return im
    width, height = size
    megapixels = width * height / 1e6
    if limits.oversize == OversizeAction.REFUSE:
        raise OversizeImageError(
            f"{name}: {what} of {width} x {height} pixels ({megapixels:.1f} MP) is larger than the limit of "
            f"{limits.max_texture_mp:g} MP; make it smaller, or raise max_texture_mp to at least {megapixels:.1f}"
        )
    target = fit_size(size, limit)
    if im.format == "JPEG" and im.mode in ("RGB", "L", "CMYK", "YCbCr"):
        im.draft(im.mode, target)  # the decoder's own reduction: the smallest 1/2**k scale not below the target
    decoded = im.size[0] * im.size[1]
    if decoded > decode_cap(limit):
        raise OversizeImageError(
            f"{name}: {what} of {width} x {height} pixels ({megapixels:.1f} MP) is too large to decode: over "
            f"{decode_cap(limit) / 1e6:.1f} MP, {DECODE_FACTOR}x the limit of {limits.max_texture_mp:g} MP (or Pillow's "
            f"bomb limit); make it smaller, or raise max_texture_mp to at least {megapixels:.1f}"
        )
    im.load()
    full = im.convert("RGBA" if im.mode in ("P", "PA") else "L") if im.mode in ("P", "PA", "1") else im
    small = full.resize(target, Image.Resampling.LANCZOS)  # palette and bilevel images would resize by nearest pixel
    warnings.warn(
        f"{name}: {what} of {width} x {height} pixels ({megapixels:.1f} MP) downscaled to {target[0]} x {target[1]} "
        f"(limit max_texture_mp={limits.max_texture_mp:g})",
        OversizeImageWarning,
        stacklevel=stacklevel + 1,
    )
    small.info.update(im.info)
    return small


def open_bounded(
    source: ImageSource, name: str | None = None, limits: ImageLimits = DEFAULT_LIMITS, what: str = "image"
) -> Image.Image:
    """:func:`open_header` then :func:`bounded_decode`: an image file decoded within ``limits``.

    Parameters
    ----------
    source : path or bytes
    name : str, optional
        The file, for messages (default: ``source`` when it is a path).
    limits : ImageLimits
    what : str
        What the image is, for messages.

    Returns
    -------
    PIL.Image.Image
        Loaded, at most ``limits.max_pixels`` pixels.

    Raises
    ------
    OversizeImageError
        As :func:`bounded_decode`.
    OSError, ValueError, SyntaxError
        Not an image, or its pixels do not decode.
    """
    label = name if name is not None else ("image" if isinstance(source, bytes) else os.fspath(source))
    im = open_header(source)
    try:
        decoded = bounded_decode(im, label, limits, what, stacklevel=3)
    except BaseException:
        im.close()
        raise
    if decoded is not im:
        im.close()
    return decoded
