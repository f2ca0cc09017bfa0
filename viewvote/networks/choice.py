"""The classifier choice as one value: which network, with which weights file, on which runtime.

A :class:`NetworkChoice` is what travels from the public API (``network=``, ``weights=``,
``runtime=``), the CLI options, a study's ``[[networks]]`` entry or a scene's settings down to
the :class:`~viewvote.pipeline.classifier.ViewClassifier`: its name, class names, input size and
weights id are known without building the network, and :meth:`NetworkChoice.build` builds it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

from ..errors import SettingsError
from ..settings import DEFAULT_NETWORK, DEFAULT_RUNTIME, ProgressCallback
from .registry import Network, get_network, get_network_spec, weights_id_for
from .runtimes import normalise_runtime
from .spec import NetworkSpec


@dataclass(frozen=True)
class NetworkChoice:
    """A network (registry name, model card path or built :class:`~viewvote.networks.Network`), its weights and runtime.

    Parameters
    ----------
    network : str or Network
        A name from :func:`~viewvote.networks.list_networks`, a model card (or a model file with
        its card beside it), or a network already built (whose own weights and runtime count).
    weights : path, optional
        A weights file instead of the network's default source (names only).
    runtime : str
        Inference runtime of a network given by name (see :mod:`viewvote.networks.runtimes`).

    Raises
    ------
    SettingsError
        An unknown runtime, or ``weights`` given with a built network.
    """

    network: str | Network = DEFAULT_NETWORK
    weights: str | os.PathLike[str] | None = None
    runtime: str = DEFAULT_RUNTIME

    def __post_init__(self) -> None:
        object.__setattr__(self, "runtime", normalise_runtime(self.runtime))
        if self.weights is not None and isinstance(self.network, Network):
            raise SettingsError(f"weights {os.fspath(self.weights)!r} given with an already built network {self.network.name!r}")

    @classmethod
    def of(
        cls,
        network: NetworkInput,
        weights: str | os.PathLike[str] | None = None,
        runtime: str = DEFAULT_RUNTIME,
    ) -> NetworkChoice:
        """``network`` itself if it is a choice, else the choice of ``network`` with ``weights`` and ``runtime``.

        ``weights`` are dropped for a built network (it carries its own), as the API always did.
        """
        if isinstance(network, NetworkChoice):
            return network
        return cls(network, weights if isinstance(network, str) else None, runtime)

    @classmethod
    def named(
        cls,
        network: NetworkInput,
        weights: Mapping[str, str | os.PathLike[str]] | None = None,
        runtime: str = DEFAULT_RUNTIME,
    ) -> NetworkChoice:
        """:meth:`of` with the weights file looked up by name in ``weights`` (network name -> file)."""
        return cls.of(network, (weights or {}).get(network) if isinstance(network, str) else None, runtime)

    @property
    def name(self) -> str:
        """The network's name (a card path as given: the registry resolves it)."""
        return self.network.name if isinstance(self.network, Network) else self.network

    @cached_property
    def spec(self) -> NetworkSpec:
        """The registry entry (nothing is built)."""
        return self.network.spec if isinstance(self.network, Network) else get_network_spec(self.network)

    @property
    def labels(self) -> tuple[str, ...]:
        """The class names, in output order."""
        return self.network.labels if isinstance(self.network, Network) else self.spec.labels

    @property
    def input_size(self) -> int:
        """The network's input image side, pixels."""
        return self.network.input_size if isinstance(self.network, Network) else self.spec.input_size

    @cached_property
    def weights_id(self) -> str:
        """The id under which this choice's predictions are cached (:func:`~viewvote.networks.registry.weights_id_for`)."""
        if isinstance(self.network, Network):
            return self.network.weights_id
        return weights_id_for(self.spec, self.weights or None, self.runtime)

    def build(self, progress: ProgressCallback | None = None) -> Network:
        """The network, built with its weights on its runtime (a built one is returned as it is)."""
        if isinstance(self.network, Network):
            return self.network
        return get_network(self.network, weights=self.weights, runtime=self.runtime, progress=progress)


NetworkInput = NetworkChoice | str | Network
"""What the API takes for a network: a choice, a name (or card path), or a built network."""
