"""Images out of the renderer: view file names, view files, contact sheets (PNG encoding: :mod:`viewvote.model.photos`)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .._files import atomic_path
from ..errors import SettingsError
from ..model.photos import encode_png
from ..views import View


def view_filename(view: View) -> str:
    """``NNNN_azAAA.AA_poPPP.PP.png``: a view's file name, sorting in view order."""
    return f"{view.index:04d}_az{view.azimuth:06.2f}_po{view.polar:06.2f}.png"


def save_views(views: Sequence[View], images: NDArray[np.uint8], folder: str | os.PathLike[str]) -> None:
    """Write every view's image as ``folder/<view_filename>``."""
    os.makedirs(folder, exist_ok=True)
    for view, image in zip(views, images, strict=True):
        data = encode_png(image)
        with atomic_path(os.path.join(folder, view_filename(view))) as tmp:  # renamed into place; no fsync per view
            tmp.write_bytes(data)


def contact_sheet(
    images: NDArray[np.uint8], columns: int | None = None, labels: Sequence[str] | None = None, tile: int | None = None
) -> NDArray[np.uint8]:
    """Tile images (N, H, W, 3) uint8 into one (rows*h, columns*w, 3) uint8 sheet.

    Parameters
    ----------
    images : (N, H, W, 3) uint8
    columns : int, optional
        Tiles per row (default: about sqrt(N)).
    labels : sequence of str, optional
        A caption drawn on each tile.
    tile : int, optional
        Downscale every tile to this side, pixels.
    """
    from PIL import Image, ImageDraw

    n = len(images)
    if n == 0:
        raise SettingsError("contact sheet needs at least one image")
    columns = columns or math.ceil(math.sqrt(n))
    rows = math.ceil(n / columns)
    h, w = images.shape[1:3]
    if tile:
        h, w = tile, round(tile * images.shape[2] / images.shape[1])
    sheet = Image.new("RGB", (columns * w, rows * h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, image in enumerate(images):
        im = Image.fromarray(image)
        if im.size != (w, h):
            im = im.resize((w, h), Image.Resampling.LANCZOS)
        x, y = (i % columns) * w, (i // columns) * h
        sheet.paste(im, (x, y))
        if labels is not None:  # black on a white box: readable on dark tiles too
            text = str(labels[i])[:40]
            box = draw.textbbox((x + 3, y + 2), text)
            draw.rectangle((box[0] - 2, box[1] - 1, box[2] + 2, box[3] + 1), fill=(255, 255, 255))
            draw.text((x + 3, y + 2), text, fill=(0, 0, 0))
    return np.asarray(sheet)
