"""Image preprocessing that matches each network's evaluation transform."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

_RESAMPLE = {"bicubic": 3, "bilinear": 2, "nearest": 0, "lanczos": 1}  # PIL.Image.Resampling values

INTERPOLATIONS = tuple(_RESAMPLE)
"""The resampling filters a resize may use."""

RESIZE_MODES = ("crop", "stretch")
"""How an image is fitted to the input: shorter side + centre crop, or both sides stretched to it."""


@dataclass(frozen=True)
class Preprocessing:
    """A network's evaluation transform.

    An image is resized so that its shorter side is ``round(input_size / crop_pct)``, centre
    cropped to ``input_size`` x ``input_size``, scaled to [0, 1] and normalised with ``mean``
    and ``std`` (per RGB channel). Images that already have exactly the input size are taken
    as they are: the renderer has framed them (fill fraction, crop), and a second crop would
    cut away ``1 - crop_pct`` of that framing.

    Parameters
    ----------
    input_size : int
        Side of the square network input, pixels.
    crop_pct : float
        Share of the resized image kept by the centre crop (0.875 for the ImageNet standard
        224 / 256).
    interpolation : {'bicubic', 'bilinear', 'nearest', 'lanczos'}
    mean, std : tuple of 3 float
        Normalisation of [0, 1] RGB values; ``(0.5, 0.5, 0.5)`` for both gives ``x * 2 - 1``.
    resize : {'crop', 'stretch'}
        ``'crop'``: the shorter side resized and centre cropped as above; ``'stretch'``: the whole
        image resized to ``input_size`` x ``input_size`` (``crop_pct`` unused), as many exported
        models expect.
    """

    input_size: int
    crop_pct: float = 0.875
    interpolation: str = "bicubic"
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    resize: str = RESIZE_MODES[0]

    @property
    def resize_size(self) -> int:
        """Shorter side after the resize, pixels."""
        return round(self.input_size / self.crop_pct)

    def crop_image(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Resize and centre-crop one (H, W, 3) uint8 RGB image to (S, S, 3) uint8."""
        from PIL import Image

        size = self.input_size
        if image.shape[0] == size and image.shape[1] == size:
            return image
        im = Image.fromarray(np.ascontiguousarray(image))
        if self.resize == "stretch":
            return np.asarray(im.resize((size, size), _RESAMPLE[self.interpolation]))
        short = self.resize_size
        # the long side is truncated, as torchvision.transforms.Resize and timm do
        if im.width <= im.height:
            new_w, new_h = short, int(short * im.height / im.width)
        else:
            new_w, new_h = int(short * im.width / im.height), short
        im = im.resize((new_w, new_h), _RESAMPLE[self.interpolation])
        left, top = round((new_w - size) / 2.0), round((new_h - size) / 2.0)
        return np.asarray(im.crop((left, top, left + size, top + size)))

    def normalise(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(N, S, S, 3) uint8 -> (N, 3, S, S) float32, normalised."""
        x = images.astype(np.float32) * np.float32(1 / 255)
        x -= np.asarray(self.mean, np.float32)
        x /= np.asarray(self.std, np.float32)
        return np.ascontiguousarray(x.transpose(0, 3, 1, 2))

    def crop_batch(self, images: NDArray[np.uint8] | Sequence[NDArray[np.uint8]]) -> NDArray[np.uint8]:
        """(N, H, W, 3) uint8 or a list of (H_i, W_i, 3) -> (N, S, S, 3) uint8 network input."""
        if isinstance(images, np.ndarray) and images.ndim == 4 and images.shape[1:3] == (self.input_size,) * 2:
            return images
        return np.stack([self.crop_image(np.asarray(im)) for im in images])

    def __call__(self, images: NDArray[np.uint8] | Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """Preprocess a batch: (N, H, W, 3) uint8 or a list of (H_i, W_i, 3) -> (N, 3, S, S) float32."""
        return self.normalise(self.crop_batch(images))

    def to_dict(self) -> dict[str, object]:
        """Its fields as JSON values (``resize`` only when it is not the default, so older cache keys stay valid)."""
        fields: dict[str, object] = {
            "input_size": self.input_size,
            "crop_pct": self.crop_pct,
            "interpolation": self.interpolation,
            "mean": list(self.mean),
            "std": list(self.std),
        }
        if self.resize != RESIZE_MODES[0]:
            fields["resize"] = self.resize
        return fields
