"""The network registry: one :class:`~.spec.NetworkSpec` per network, built on demand.

Adding a network is one call of :func:`register_network` with its spec, which carries its
weights and its label set too (see ``zoo/efficientnet_lite.py``); the CLI, the API and the app
list and build networks only through :func:`list_networks` and :func:`get_network`, and read
label sets through :func:`get_labels`.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._extras import available
from ..errors import ViewvoteError, WeightsUnavailableError, unknown_name
from ..settings import DEFAULT_BATCH_SIZE, DEFAULT_RUNTIME
from .labels import LABEL_SETS, add_label_set
from .runners import Runner
from .runtimes import make_runner
from .spec import NetworkSpec
from .weights import resolve_weights

_REGISTRY: dict[str, NetworkSpec] = {}


def register_network(spec: NetworkSpec) -> NetworkSpec:
    """Add ``spec`` to the registry, with its weights and its label set (the one registration call).

    Raises
    ------
    ViewvoteError
        The name is registered already, or another label set has the name of ``spec.classes``.
    """
    if spec.name in _REGISTRY:
        raise ViewvoteError(f"network {spec.name!r} is already registered")
    add_label_set(spec.classes)
    _REGISTRY[spec.name] = spec
    return spec


def register_networks(specs: Iterable[NetworkSpec]) -> list[NetworkSpec]:
    """:func:`register_network` for each of ``specs`` (a zoo module's table of entries)."""
    return [register_network(spec) for spec in specs]


def list_networks() -> list[str]:
    """Registered network names, sorted."""
    load_zoo()
    return sorted(_REGISTRY)


def get_network_spec(name: str) -> NetworkSpec:
    """The spec of a registered network; unknown names get the closest suggestions."""
    load_zoo()
    key = name.strip().lower().replace("-", "_")
    if key not in _REGISTRY:
        raise unknown_name("network", name, _REGISTRY)
    return _REGISTRY[key]


# Modules that register networks on import; a family is one module here.
ZOO_MODULES = ("efficientnet_lite", "torchvision", "timm", "keras", "detectors", "clip")


def load_zoo() -> None:
    """Import every zoo module (each registers its networks, with their weights and label sets)."""
    for module in ZOO_MODULES:
        if available(f"{__package__}.zoo.{module}"):
            importlib.import_module(f"{__package__}.zoo.{module}")


def get_labels(label_set: str) -> tuple[str, ...]:
    """Class names of a named label set (e.g. ``'imagenet-1k'``, ``'coco'``).

    Raises
    ------
    UnknownNameError
        No registered network has that label set (the message suggests close names).
    """
    if label_set not in LABEL_SETS:  # the networks of the zoo bring theirs
        load_zoo()
    if label_set not in LABEL_SETS:
        raise unknown_name("label set", label_set, LABEL_SETS)
    return LABEL_SETS[label_set].labels


def fetch(name: str) -> Path:
    """Put a network's weights into its library's cache (``viewvote networks fetch NAME``).

    Parameters
    ----------
    name : str
        A registered network name.

    Returns
    -------
    Path
        The cached file; already cached weights are not downloaded again.

    Raises
    ------
    UnknownNameError
        No such network.
    WeightsUnavailableError
        The network's weights do not come from a download, or the download is impossible here.
    """
    spec = get_network_spec(name)
    if spec.weights.source is None:
        how = f": {spec.weights_hint}" if spec.weights_hint else ""
        raise WeightsUnavailableError(f"{spec.name}: viewvote does not download these weights{how}")
    return resolve_weights(spec.weights.source)


def default_device() -> str:
    """``'cuda'`` when torch sees a GPU, else ``'cpu'``."""
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


class Network:
    """A built network: preprocessing, a runner and its class names.

    Use :func:`get_network` to make one.

    Parameters
    ----------
    spec : NetworkSpec
    runner : Runner
        Maps (B, S, S, 3) uint8 network input to (B, C) float32 scores.
    labels : tuple of str, optional
        Class names when they are chosen at build time (zero-shot models); default the spec's.
    runtime : str
        The runtime that executes it.
    weights_id : str, optional
        Identifies the weights in caches; default the spec's (see :func:`explicit_weights_id`).
    """

    def __init__(
        self,
        spec: NetworkSpec,
        runner: Runner,
        labels: tuple[str, ...] | None = None,
        runtime: str = DEFAULT_RUNTIME,
        weights_id: str | None = None,
    ) -> None:
        self.spec = spec
        self.runner = runner
        self.runtime = runtime
        self._labels = labels
        self.weights_id = weights_id or spec.weights_id

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels if self._labels is not None else self.spec.labels

    @property
    def input_size(self) -> int:
        return self.spec.input_size

    @property
    def module(self) -> Any:
        """The torch module, for runners that have one (else None)."""
        return getattr(self.runner, "module", None)

    def predict_proba(
        self, images: NDArray[np.uint8] | list[NDArray[np.uint8]], batch_size: int = DEFAULT_BATCH_SIZE
    ) -> NDArray[np.float32]:
        """Class scores of a batch of images.

        Parameters
        ----------
        images : (N, H, W, 3) uint8 or list of (H_i, W_i, 3) uint8
            RGB images; any size (see :class:`Preprocessing`).
        batch_size : int

        Returns
        -------
        (N, C) float32
            Probabilities (rows sum to 1) for classifiers; see :attr:`NetworkSpec.kind`.
        """
        if not len(images):
            return np.zeros((0, len(self.labels)), np.float32)
        return np.concatenate(list(self.iter_proba(images, batch_size)))

    def iter_proba(
        self, images: NDArray[np.uint8] | list[NDArray[np.uint8]], batch_size: int = DEFAULT_BATCH_SIZE
    ) -> Iterator[NDArray[np.float32]]:
        """Yield (b, C) float32 scores, ``batch_size`` images at a time."""
        for start in range(0, len(images), batch_size):
            yield self.runner.predict(self.spec.preprocessing.crop_batch(images[start : start + batch_size]))


def get_network(
    name: str,
    weights: str | os.PathLike[str] | None = None,
    device: str | None = None,
    runtime: str = DEFAULT_RUNTIME,
    **options: Any,
) -> Network:
    """Build a registered network with its pre-trained weights.

    Parameters
    ----------
    name : str
        A name from :func:`list_networks`.
    weights : path, optional
        A weights file to use instead of the network's default source.
    device : str, optional
        Torch device; default ``'cuda'`` when available, else ``'cpu'``.
    runtime : str
        Inference runtime (see :mod:`viewvote.networks.runtimes`).
    **options
        Passed to the network's builder (e.g. the labels of a zero-shot model).

    Raises
    ------
    UnknownNameError
        The name is not registered (the message suggests close names).
    WeightsUnavailableError
        The weights are not on disk and cannot be downloaded.
    """
    _configure_threads()
    spec = get_network_spec(name)
    device = device or default_device()
    if "device" in inspect.signature(spec.build).parameters:  # builders that return a ready runner
        options.setdefault("device", device)
    built = spec.build(None if weights is None else os.fspath(weights), **options)
    weights_id = explicit_weights_id(weights) if weights is not None else spec.weights_id
    if options.get("random_weights"):
        weights_id = "random"
    if isinstance(built, Runner):
        labels = getattr(built, "labels", None)
        if spec.kind == "zero-shot" and labels is not None:  # the prompts are part of what was computed
            prompts = json.dumps([list(labels), list(getattr(built, "templates", []))])
            weights_id += ":labels-" + hashlib.sha256(prompts.encode()).hexdigest()[:16]
        return Network(spec, built, labels, getattr(built, "runtime", "torch"), weights_id)
    runner = make_runner(built, spec, runtime, device)
    chosen = getattr(runner, "runtime", runtime)
    if "bf16" in chosen:  # reduced precision changes some labels: keep its results apart in caches
        weights_id += f"@{chosen}"
    return Network(spec, runner, runtime=chosen, weights_id=weights_id)


def explicit_weights_id(path: str | os.PathLike[str]) -> str:
    """``'file:<name>:<sha256 prefix>'`` of a weights file: caches keep results of other weights apart."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return f"file:{os.path.basename(os.fspath(path))}:{digest.hexdigest()[:16]}"


def _configure_threads() -> None:
    import torch

    if os.environ.get("VIEWVOTE_THREADS"):
        torch.set_num_threads(int(os.environ["VIEWVOTE_THREADS"]))


def describe(names: Iterable[str] | None = None) -> list[dict[str, object]]:
    """One dict per network (name, display name, source, input size, classes, params, dataset, weights status)."""
    rows = []
    for name in names or list_networks():
        spec = get_network_spec(name)
        rows.append(
            {
                "name": spec.name,
                "display_name": spec.display_name,
                "source": spec.source,
                "input_size": spec.input_size,
                "label_set": spec.label_set,
                "num_classes": spec.num_classes,
                "num_params": spec.num_params,
                "dataset": spec.dataset,
                "weights": spec.weights_id,
                "kind": spec.kind,
                "extra": spec.extra,
                "availability": spec.availability(),
            }
        )
    return rows
