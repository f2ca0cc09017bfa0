"""Frozen networks as feature extractors: a classifier's penultimate features beside its class scores.

A classifier ends in one linear layer (EfficientNet's ``_fc``, ResNet's ``fc``, ViT's ``head``) on
pooled features; its input is what recognition by example compares, as in MVCNN and SimpleShot.
:class:`FeatureRunner` runs the torch module once per batch and keeps both: the softmax of the
logits (what :class:`~viewvote.networks.Runner` returns, so the ImageNet votes come from the same
pass) and the features the last linear layer received. Nothing is retrained or changed.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError
from ..networks import Network, get_network, get_network_spec
from ..networks.card_runners import TORCH_FORMATS, FileRunner, card_of
from ..networks.preprocess import Preprocessing
from ..networks.runners import FEATURE_LAYERS, TORCH_CPU_CHUNK
from ..settings import RuntimeName

DEFAULT_LAYER = FEATURE_LAYERS[0]


def last_linear(module: Any, num_classes: int) -> Any:
    """The last ``torch.nn.Linear`` of ``module`` with ``num_classes`` outputs (its classifier head).

    Raises
    ------
    SettingsError
        The module has no such layer (a detector, a zero-shot or non-torch model).
    """
    import torch

    heads = [m for m in module.modules() if isinstance(m, torch.nn.Linear) and m.out_features == num_classes]
    if not heads:
        raise SettingsError(
            f"{type(module).__name__} has no linear classifier head with {num_classes} outputs to take features from"
        )
    return heads[-1]


class FeatureRunner:
    """A torch classifier that returns class probabilities and keeps each batch's features.

    Parameters
    ----------
    module : torch.nn.Module
        (B, 3, S, S) float32 -> (B, C) logits, ending in a linear layer.
    preprocessing : Preprocessing
        Normalises the images (as :class:`~viewvote.networks.runners.TorchRunner`).
    num_classes : int
        C, to find the classifier head.
    device : str

    Attributes
    ----------
    runtime : str
        ``'torch'``.
    dimension : int
        D, the penultimate feature width.
    layers : tuple of str
        What :meth:`take` returns: :data:`FEATURE_LAYERS`.
    """

    layers = FEATURE_LAYERS

    def __init__(self, module: Any, preprocessing: Preprocessing, num_classes: int, device: str = "cpu") -> None:
        import torch

        self.preprocessing = preprocessing
        self.device = device
        self.module = module.eval().to(device, memory_format=torch.channels_last)
        self.head = last_linear(self.module, num_classes)
        self.dimension = int(self.head.in_features)
        self.runtime = RuntimeName.TORCH
        self._features: list[NDArray[np.float32]] = []
        self._logits: list[NDArray[np.float32]] = []

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, C) float32 probabilities of (B, S, S, 3) uint8 images; their features are kept (:meth:`take`)."""
        import torch

        x = self.preprocessing.normalise(images)
        chunk = TORCH_CPU_CHUNK if self.device == "cpu" else max(1, len(x))
        seen: list[Any] = []
        hook = self.head.register_forward_pre_hook(lambda _m, inputs: seen.append(inputs[0].detach()))
        scores = []
        try:
            for start in range(0, len(x), chunk):
                part = torch.from_numpy(x[start : start + chunk]).to(self.device).contiguous(memory_format=torch.channels_last)
                with torch.inference_mode():
                    logits = self.module(part).float()
                self._logits.append(logits.cpu().numpy())
                scores.append(torch.softmax(logits, dim=1).cpu().numpy())
        finally:
            hook.remove()
        self._features.extend(f.float().reshape(len(f), -1).cpu().numpy() for f in seen)
        return np.concatenate(scores) if scores else np.zeros((0, 0), np.float32)

    def take(self) -> dict[str, NDArray[np.float32]]:
        """Layer -> (N, D) float32 features (``'penultimate'``) and (N, C) logits of every image since the last call.

        In the order the images came; then they are forgotten.
        """
        out = {
            "penultimate": np.concatenate(self._features) if self._features else np.zeros((0, self.dimension), np.float32),
            "logits": np.concatenate(self._logits) if self._logits else np.zeros((0, self.head.out_features), np.float32),
        }
        self._features, self._logits = [], []
        return out


def feature_network(network: str | Network, weights: str | os.PathLike[str] | None = None, device: str | None = None) -> Network:
    """``network`` with a :class:`FeatureRunner` (torch), under the same name and weights id.

    A model card's file that runs in its own runtime (ONNX, OpenVINO IR, TFLite, Keras) keeps its
    raw output instead (:class:`~viewvote.networks.card_runners.FileRunner`, layer ``'logits'``).

    Raises
    ------
    SettingsError
        The network is not a classifier whose torch module ends in a linear head.
    """
    card = None if isinstance(network, Network) else card_of(get_network_spec(network))
    if isinstance(network, Network):
        built = network
    else:  # a card's ONNX, OpenVINO, TFLite or Keras file runs only in its own runtime
        runtime = "auto" if card is not None and card.format not in TORCH_FORMATS else "torch"
        built = get_network(network, weights=weights, device=device, runtime=runtime)
    if isinstance(built.runner, FeatureRunner):
        return built
    if isinstance(built.runner, FileRunner):  # a card's file in its own runtime: its output layer
        return Network(built.spec, built.runner.keeping_outputs(), built._labels, built.runtime, built.weights_id)
    module = built.module
    if module is None or built.spec.kind != "classifier":
        raise SettingsError(
            f"network {built.name!r} ({built.spec.kind}) gives no features: choose a classifier such as efficientnet_lite0"
        )
    runner = FeatureRunner(module, built.spec.preprocessing, len(built.labels), getattr(built.runner, "device", device or "cpu"))
    return Network(built.spec, runner, built._labels, "torch", built.weights_id, built.weights_path, module)
