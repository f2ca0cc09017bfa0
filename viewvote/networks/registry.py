"""The network registry: one :class:`NetworkSpec` per network, built on demand.

Adding a network is one call of :func:`register_network` with its spec (see
``efficientnet_lite.py``); the CLI, the API and the app list and build networks only through
:func:`list_networks` and :func:`get_network`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import unknown_name
from .labels import get_labels
from .preprocess import Preprocessing


@dataclass(frozen=True)
class NetworkSpec:
    """Everything viewvote knows about one network before building it.

    Attributes
    ----------
    name : str
        Registry key, e.g. ``'efficientnet_lite0'``.
    display_name : str
        Name as in the paper's Table 1 where it appears there.
    source : str
        Library the architecture comes from.
    preprocessing : Preprocessing
        The evaluation transform (input size, resize/crop, normalisation).
    label_set : str
        Name of its class list (``'imagenet-1k'``).
    num_classes : int
    num_params : int
        Parameter count.
    dataset : str
        Training data of the weights.
    weights_id : str
        Identifies the weights (file name or hub tag): part of every cache key.
    build : callable
        ``build(weights_path or None) -> torch.nn.Module`` in eval mode, returning logits.
    weights_hint : str
        How to get the weights when they are missing.
    """

    name: str
    display_name: str
    source: str
    preprocessing: Preprocessing
    label_set: str
    num_classes: int
    num_params: int
    dataset: str
    weights_id: str
    build: Callable[[str | None], Any] = field(repr=False, compare=False)
    weights_hint: str = ""

    @property
    def input_size(self) -> int:
        return self.preprocessing.input_size

    @property
    def labels(self) -> tuple[str, ...]:
        return get_labels(self.label_set)


_REGISTRY: dict[str, NetworkSpec] = {}


def register_network(spec: NetworkSpec) -> NetworkSpec:
    """Add ``spec`` to the registry (a repeated name is an error)."""
    if spec.name in _REGISTRY:
        raise ValueError(f"network {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def list_networks() -> list[str]:
    """Registered network names, sorted."""
    _ensure_loaded()
    return sorted(_REGISTRY)


def get_network_spec(name: str) -> NetworkSpec:
    """The spec of a registered network; unknown names get the closest suggestions."""
    _ensure_loaded()
    key = name.strip().lower().replace("-", "_")
    if key not in _REGISTRY:
        raise unknown_name("network", name, _REGISTRY)
    return _REGISTRY[key]


def _ensure_loaded() -> None:
    from . import efficientnet_lite  # noqa: F401  (registers its entries on import)


def default_device() -> str:
    """``'cuda'`` when torch sees a GPU, else ``'cpu'``."""
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


class Network:
    """A built network: preprocessing, a torch module and its class names.

    Use :func:`get_network` to make one.

    Parameters
    ----------
    spec : NetworkSpec
    module : torch.nn.Module
        In eval mode, mapping (B, 3, S, S) float32 to (B, C) logits.
    device : str
    """

    def __init__(self, spec: NetworkSpec, module: Any, device: str = "cpu") -> None:
        import torch

        self.spec = spec
        self.device = device
        self.module = module.eval().to(device, memory_format=torch.channels_last)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def labels(self) -> tuple[str, ...]:
        return self.spec.labels

    @property
    def input_size(self) -> int:
        return self.spec.input_size

    def predict_proba(self, images: NDArray[np.uint8], batch_size: int = 32) -> NDArray[np.float32]:
        """Class probabilities of a batch of images.

        Parameters
        ----------
        images : (N, H, W, 3) uint8 or list of (H_i, W_i, 3) uint8
            RGB images; any size (see :class:`Preprocessing`).
        batch_size : int

        Returns
        -------
        (N, C) float32, rows summing to 1.
        """
        return np.concatenate(list(self.iter_proba(images, batch_size))) if len(images) else np.zeros((0, self.spec.num_classes), np.float32)

    def iter_proba(self, images: NDArray[np.uint8] | list[NDArray[np.uint8]], batch_size: int = 32) -> Iterator[NDArray[np.float32]]:
        """Yield (b, C) float32 probabilities, ``batch_size`` images at a time."""
        import torch

        for start in range(0, len(images), batch_size):
            x = torch.from_numpy(self.spec.preprocessing(images[start:start + batch_size]))
            x = x.to(self.device).contiguous(memory_format=torch.channels_last)
            with torch.inference_mode():
                logits = self.module(x)
            yield torch.softmax(logits.float(), dim=1).cpu().numpy()


def get_network(name: str, weights: str | os.PathLike[str] | None = None, device: str | None = None) -> Network:
    """Build a registered network with its pre-trained weights.

    Parameters
    ----------
    name : str
        A name from :func:`list_networks`.
    weights : path, optional
        A weights file to use instead of the network's default source.
    device : str, optional
        Torch device; default ``'cuda'`` when available, else ``'cpu'``.

    Raises
    ------
    UnknownNameError
        The name is not registered (the message suggests close names).
    WeightsUnavailableError
        The weights are not on disk and cannot be downloaded.
    """
    _configure_threads()
    spec = get_network_spec(name)
    module = spec.build(None if weights is None else os.fspath(weights))
    return Network(spec, module, device or default_device())


def _configure_threads() -> None:
    import torch

    if os.environ.get("VIEWVOTE_THREADS"):
        torch.set_num_threads(int(os.environ["VIEWVOTE_THREADS"]))


def describe(names: Iterable[str] | None = None) -> list[dict[str, object]]:
    """One dict per network (name, display name, source, input size, classes, params, dataset)."""
    rows = []
    for name in names or list_networks():
        spec = get_network_spec(name)
        rows.append({"name": spec.name, "display_name": spec.display_name, "source": spec.source,
                     "input_size": spec.input_size, "label_set": spec.label_set, "num_classes": spec.num_classes,
                     "num_params": spec.num_params, "dataset": spec.dataset, "weights": spec.weights_id})
    return rows
