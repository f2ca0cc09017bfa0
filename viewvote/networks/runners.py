"""Runners: what turns a batch of network-ready images into class scores.

Every network, whatever its library, is used through a :class:`Runner`: ``predict`` takes images
already resized and cropped to the network's input, (B, S, S, 3) uint8 RGB, and returns (B, C)
float32 scores (softmax probabilities for classifiers, best detection confidences for detectors,
zero-shot probabilities for CLIP-style models). Normalisation happens inside the runner, so a
runner can also be an exported ONNX or OpenVINO model.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..settings import RuntimeName
from .preprocess import Preprocessing


@runtime_checkable
class Runner(Protocol):
    """Maps (B, S, S, 3) uint8 images to (B, C) float32 scores."""

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]: ...


OUTPUT_LAYER = "logits"
FEATURE_LAYERS = ("penultimate", OUTPUT_LAYER)
"""What a descriptor is made of: the input of a classifier's last linear layer, or its output (a runner's raw output)."""

TORCH_CPU_CHUNK = 8
"""Most images per torch forward pass on the CPU: EfficientNet-Lite0 ran at about 2x the images/s at
batch 4-8 than at batch 32 here (activations that fit in cache), so larger batches are split."""


class TorchRunner:
    """A torch classifier (logits out) in eval mode: normalise, channels-last, inference mode, softmax.

    Parameters
    ----------
    module : torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits.
    preprocessing : Preprocessing
        Its ``mean`` and ``std`` normalise the images.
    device : str
        Torch device (``'cpu'``, ``'cuda'``).
    half : bool
        Run in float16 autocast (CUDA only).

    Attributes
    ----------
    runtime : str
        ``'torch'``, as every runner of :mod:`viewvote.networks.runtimes` names its runtime.
    auto : dict or None
        The measurements, when the ``auto`` runtime chose this runner.
    """

    auto: dict[str, Any] | None = None

    def __init__(self, module: Any, preprocessing: Preprocessing, device: str = "cpu", half: bool = False) -> None:
        import torch

        self.preprocessing = preprocessing
        self.device = device
        self.half = half and device.startswith("cuda")
        self.module = module.eval().to(device, memory_format=torch.channels_last)
        self.runtime = RuntimeName.TORCH

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, C) float32 probabilities; on the CPU in chunks of at most :data:`TORCH_CPU_CHUNK` images."""
        import torch

        x = self.preprocessing.normalise(images)
        chunk = TORCH_CPU_CHUNK if self.device == "cpu" else max(1, len(x))
        scores = []
        for start in range(0, len(x), chunk):
            part = torch.from_numpy(x[start : start + chunk]).to(self.device).contiguous(memory_format=torch.channels_last)
            with torch.inference_mode(), torch.autocast("cuda", dtype=torch.float16, enabled=self.half):
                logits = self.module(part)
            scores.append(torch.softmax(logits.float(), dim=1).cpu().numpy())
        return np.concatenate(scores) if scores else np.zeros((0, 0), np.float32)


def softmax(logits: NDArray[np.floating]) -> NDArray[np.float32]:
    """Row-wise softmax in float32, stable for large logits.

    Parameters
    ----------
    logits : (B, C) float

    Returns
    -------
    (B, C) float32
        Rows sum to 1.
    """
    z = np.asarray(logits, np.float32)
    z = z - z.max(axis=1, keepdims=True)
    np.exp(z, out=z)
    z /= z.sum(axis=1, keepdims=True)
    return z
