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
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .._files import file_sha256
from ..errors import ViewvoteError, WeightsUnavailableError, unknown_name
from ..settings import DEFAULT_BATCH_SIZE, DEFAULT_RUNTIME, REDUCED_PRECISION_RUNTIMES, ProgressCallback
from .labels import IMAGENET_1K, LabelSet, label_set_of
from .labels import resolve_target as resolve_in_label_set
from .runners import Runner
from .runtimes import OnnxRunner, OpenVinoRunner, make_runner, num_threads, prepared_runner
from .spec import NetworkSpec
from .weights import resolve_weights

_REGISTRY: dict[str, NetworkSpec] = {}


class NetworkSource(Protocol):
    """Networks that are not in the zoo: a user's model cards (see :mod:`.user_networks`)."""

    def resolve(self, name: str) -> NetworkSpec | None:
        """The spec of ``name`` (a card path, or a name the source knows), None when it is not the source's."""
        ...

    def names(self) -> list[str]:
        """The names it knows, for :func:`list_networks`."""
        ...


_SOURCES: list[NetworkSource] = []


def register_source(source: NetworkSource) -> None:
    """Let :func:`get_network_spec` and :func:`list_networks` ask ``source`` for networks beyond the zoo."""
    _SOURCES.append(source)


def is_builtin(name: str) -> bool:
    """Whether ``name`` is a network of the zoo (every zoo module is imported to know)."""
    load_zoo()
    spec = _REGISTRY.get(name)
    return spec is not None and spec.weights.digest is None


def register_network(spec: NetworkSpec) -> NetworkSpec:
    """Add ``spec`` to the registry, with its weights and its label set (the one registration call).

    Raises
    ------
    ViewvoteError
        The name is registered already, or another label set has the name of ``spec.classes``.
    """
    if spec.name in _REGISTRY:
        raise ViewvoteError(f"network {spec.name!r} is already registered")
    known = label_sets().get(spec.label_set, spec.classes)
    if known.load is not spec.classes.load or known.wnids is not spec.classes.wnids:
        raise ViewvoteError(f"another label set is already called {spec.label_set!r}")
    _REGISTRY[spec.name] = spec
    return spec


def register_networks(specs: Iterable[NetworkSpec]) -> list[NetworkSpec]:
    """:func:`register_network` for each of ``specs`` (a zoo module's table of entries)."""
    return [register_network(spec) for spec in specs]


def list_networks() -> list[str]:
    """Registered network names, sorted: the zoo's and the model cards registered with ``viewvote networks add``."""
    load_zoo()
    return sorted(set(_REGISTRY).union(*(source.names() for source in _SOURCES)))


def get_network_spec(name: str) -> NetworkSpec:
    """The spec of a network: a registry name, a registered card's name, or the path of a model card or file.

    Unknown names get the closest suggestions; a card that cannot be used raises its
    :class:`~.formats.CardError`.
    """
    key = name.strip().lower().replace("-", "_")
    if key in _REGISTRY and _REGISTRY[key].weights.digest is None:
        return _REGISTRY[key]
    for source in _SOURCES:  # a path, or a card registered by name
        spec = source.resolve(name)
        if spec is not None:
            return spec
    if key not in _REGISTRY:
        load_zoo(until=key)
    if key not in _REGISTRY:
        raise unknown_name("network", name, list_networks())
    return _REGISTRY[key]


def register_card_spec(spec: NetworkSpec) -> NetworkSpec:
    """Put a model card's spec under its name (replacing an earlier version of a card of that name).

    Raises
    ------
    ViewvoteError
        A network of the zoo has that name.
    """
    known = _REGISTRY.get(spec.name)
    if known is not None and known.weights.digest is None:
        raise ViewvoteError(f"network {spec.name!r} is a built-in network; give the card another name (name = ...)")
    _REGISTRY[spec.name] = spec
    return spec


def display_name(network: str) -> str:
    """The network's display name, or ``network`` itself when it is not registered (any more)."""
    try:
        return get_network_spec(network).display_name
    except ViewvoteError:
        return network


# Modules that register networks on import; a family is one module here.
ZOO_MODULES = ("efficientnet_lite", "torchvision", "timm", "keras", "detectors", "clip", "ensembles")


def load_zoo(until: str | None = None) -> None:
    """Import the zoo modules (each registers its networks, with their weights and label sets).

    Parameters
    ----------
    until : str, optional
        Stop once this network is registered: the default EfficientNet-Lite comes first, so
        asking for it does not import torchvision and timm (whose model tables take seconds).
    """
    for module in ZOO_MODULES:
        if until is not None and until in _REGISTRY:
            return
        importlib.import_module(f"{__package__}.zoo.{module}")


def label_sets() -> dict[str, LabelSet]:
    """Name -> label set: ImageNet-1k and those of the networks registered so far."""
    known = {IMAGENET_1K.name: IMAGENET_1K}
    for spec in _REGISTRY.values():
        known.setdefault(spec.label_set, spec.classes)
    return known


def get_labels(label_set: str) -> tuple[str, ...]:
    """Class names of a named label set (e.g. ``'imagenet-1k'``, ``'coco'``).

    Raises
    ------
    UnknownNameError
        No registered network has that label set (the message suggests close names).
    """
    if label_set not in label_sets():  # the networks of the zoo bring theirs
        load_zoo()
    known = label_sets()
    if label_set not in known:
        raise unknown_name("label set", label_set, known)
    return known[label_set].labels


def resolve_target(target: str | Sequence[str], labels: Sequence[str], label_set: LabelSet | None = None) -> list[int]:
    """Class indices of one or more target names (:func:`.labels.resolve_target`).

    Without ``label_set`` (callers that hold only the class names, e.g. of stored predictions),
    the label set is the one of :func:`label_sets` with WNIDs whose class names are ``labels``.
    """
    return resolve_in_label_set(target, labels, label_set or label_set_of(labels, label_sets().values()))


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


NVIDIA_DEVICE_FILES = ("/dev/nvidiactl", "/proc/driver/nvidia/version")
"""Files an NVIDIA driver creates: without any of them no CUDA device can exist, and torch is not imported to ask."""


def default_device() -> str:
    """``'cuda'`` when torch sees a GPU, else ``'cpu'`` (without importing torch on machines with no NVIDIA driver)."""
    if not any(os.path.exists(path) for path in NVIDIA_DEVICE_FILES):
        return "cpu"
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
    weights_path : str, optional
        The weights file it was built with, when not the spec's own.
    module : torch.nn.Module, optional
        What an exported runner was made from (kept for :attr:`module`, so random weights stay
        the same); built from the spec on first use when not given.
    """

    def __init__(
        self,
        spec: NetworkSpec,
        runner: Runner,
        labels: tuple[str, ...] | None = None,
        runtime: str = DEFAULT_RUNTIME,
        weights_id: str | None = None,
        weights_path: str | None = None,
        module: Any = None,
    ) -> None:
        self.spec = spec
        self.runner = runner
        self.runtime = runtime
        self._labels = labels
        self.weights_id = weights_id or spec.weights_id
        self.weights_path = weights_path
        self._module = module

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
        """The runner's model object (a torch module, a Keras model); for an exported runner (ONNX,
        OpenVINO) the torch module it was exported from, built on first use."""
        own = getattr(self.runner, "module", None)
        if own is None and isinstance(self.runner, (OnnxRunner, OpenVinoRunner)):
            if self._module is None:
                self._module = self.spec.build(self.weights_path)
            return self._module
        return own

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
    *,
    progress: ProgressCallback | None = None,
    **options: Any,
) -> Network:
    """Build a registered network with its pre-trained weights.

    A network exported and validated for an ONNX Runtime or OpenVINO runtime before (the
    default ``auto`` picks the fastest such) is loaded from the artifact cache without building
    the torch module (see :func:`~viewvote.networks.runtimes.prepared_runner`).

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
    progress : callable, optional
        ``progress(stage, done, total)`` announces a one-time export of the network for its runtime.
    **options
        Passed to the network's builder (e.g. the labels of a zero-shot model).

    Raises
    ------
    UnknownNameError
        The name is not registered (the message suggests close names).
    WeightsUnavailableError
        The weights are not on disk and cannot be downloaded.
    """
    spec = get_network_spec(name)
    device = device or default_device()
    prepared = None if options else prepared_runner(spec, runtime, device, weights=weights)
    if prepared is not None:
        chosen = prepared.runtime
        path = None if weights is None else os.fspath(weights)
        return Network(spec, prepared, runtime=chosen, weights_id=weights_id_for(spec, weights, chosen), weights_path=path)
    _configure_threads()
    builder_parameters = inspect.signature(spec.build).parameters
    if "device" in builder_parameters:  # builders that return a ready runner
        options.setdefault("device", device)
    if "runtime" in builder_parameters:  # ensembles: their members run on the chosen runtime
        options.setdefault("runtime", runtime)
    built = spec.build(None if weights is None else os.fspath(weights), **options)
    random_weights = bool(options.get("random_weights"))
    if isinstance(built, Runner):
        labels = getattr(built, "labels", None)
        chosen_prompts = options.get("labels") is not None or options.get("templates") is not None
        prompts = (labels, getattr(built, "templates", ())) if labels is not None and chosen_prompts else None
        chosen = getattr(built, "runtime", "torch")
        weights_id = weights_id_for(spec, weights, chosen, random_weights=random_weights, prompts=prompts)
        return Network(spec, built, labels, chosen, weights_id)
    runner = make_runner(built, spec, runtime, device, weights=weights, progress=progress)
    chosen = getattr(runner, "runtime", runtime)
    weights_id = weights_id_for(spec, weights, chosen, random_weights=random_weights)
    path = None if weights is None else os.fspath(weights)
    return Network(spec, runner, runtime=chosen, weights_id=weights_id, weights_path=path, module=built)


def weights_id_for(
    spec: NetworkSpec,
    weights: str | os.PathLike[str] | None = None,
    runtime: str = DEFAULT_RUNTIME,
    *,
    random_weights: bool = False,
    prompts: tuple[Sequence[str], Sequence[str]] | None = None,
) -> str:
    """The weights id under which a network's predictions are cached (the one rule; nothing is built).

    Parameters
    ----------
    spec : NetworkSpec
    weights : path, optional
        A weights file instead of the network's default source (:func:`explicit_weights_id`).
    runtime : str
        The runtime that runs it: one of :data:`~viewvote.settings.REDUCED_PRECISION_RUNTIMES`
        appends ``@<runtime>`` (reduced precision changes some labels, so its results are kept apart).
    random_weights : bool
        Randomly initialised weights: ``'random'``.
    prompts : (labels, templates), optional
        The labels and prompt templates a zero-shot model was built with, when chosen at build
        time: ``:labels-<hash>`` (the default prompts add nothing).
    """
    weights_id = "random" if random_weights else explicit_weights_id(weights) if weights is not None else spec.weights_id
    if spec.kind == "zero-shot" and prompts is not None:  # the prompts are part of what was computed
        text = json.dumps([list(prompts[0]), list(prompts[1])])
        weights_id += ":labels-" + hashlib.sha256(text.encode()).hexdigest()[:16]
    if runtime in REDUCED_PRECISION_RUNTIMES:
        weights_id += f"@{runtime}"
    return weights_id


def explicit_weights_id(path: str | os.PathLike[str]) -> str:
    """``'file:<name>:<sha256 prefix>'`` of a weights file: caches keep results of other weights apart."""
    return f"file:{os.path.basename(os.fspath(path))}:{file_sha256(path)[:16]}"


def _configure_threads() -> None:
    if os.environ.get("VIEWVOTE_THREADS"):  # torch is imported only then: a card's ONNX or TFLite file runs without it
        import torch

        torch.set_num_threads(num_threads())


def describe(names: Iterable[str] | None = None) -> list[dict[str, object]]:
    """One dict per network (name, display name, source, input size, classes, params, dataset, weights status)."""
    rows = []
    for name in names or list_networks():
        try:
            spec = get_network_spec(name)
        except ViewvoteError:
            if names:
                raise
            continue  # an added card whose file is gone: ``networks list`` shows it with the problem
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
