"""What viewvote knows about a network before building it: one :class:`NetworkSpec`.

A spec carries everything the registry records about a network, its :class:`~.weights.Weights`
and its :class:`~.labels.LabelSet` included, so that registering a network is one call of
:func:`~viewvote.networks.registry.register_network` (as torchvision's ``register_model`` with its
``Weights`` enum, or timm's ``register_model`` with its pretrained config).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .._extras import hint, missing_modules
from ..errors import SettingsError
from ..settings import NETWORK_KINDS
from .labels import LabelSet
from .preprocess import Preprocessing
from .weights import Weights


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
    classes : LabelSet
        What its output indices mean (:data:`~.labels.IMAGENET_1K`, ``COCO``...); for zero-shot
        models, the default labels.
    num_params : int
        Parameter count.
    dataset : str
        Training data of the weights.
    weights : Weights
        Its pre-trained weights: id (part of every cache key), download source or package.
    build : callable
        ``build(weights_path or None, **options)`` -> a torch module returning logits (wrapped
        by the chosen runtime), or a ready :class:`~viewvote.networks.runners.Runner`.
    kind : {'classifier', 'detector', 'zero-shot'}
        Classifiers give softmax probabilities; detectors the best detection confidence per
        class; zero-shot models probabilities over labels given at build time.
    extra : str or None
        The pip extra the network needs (a key of :data:`viewvote._extras.EXTRAS`), if any.
    """

    name: str
    display_name: str
    source: str
    preprocessing: Preprocessing
    classes: LabelSet
    num_params: int
    dataset: str
    weights: Weights
    build: Callable[..., Any] = field(repr=False, compare=False)
    kind: str = "classifier"
    extra: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in NETWORK_KINDS:
            raise SettingsError(f"network {self.name}: unknown kind {self.kind!r}; use one of {', '.join(NETWORK_KINDS)}")

    @property
    def input_size(self) -> int:
        """Side of the square network input, pixels."""
        return self.preprocessing.input_size

    @property
    def label_set(self) -> str:
        """The name of its label set (``'imagenet-1k'``)."""
        return self.classes.name

    @property
    def labels(self) -> tuple[str, ...]:
        """Its class names in output order."""
        return self.classes.labels

    @property
    def num_classes(self) -> int:
        """The number of its classes (of :attr:`labels`)."""
        return len(self.labels)

    @property
    def weights_id(self) -> str:
        """Identifies the weights in caches (``weights.id``)."""
        return self.weights.id

    @property
    def extra_hint(self) -> str:
        """The install line of its extra, with the licence terms that come with it; ``''`` without one."""
        if self.extra is None:
            return ""
        return f"{hint(self.extra)} ({self.weights.licence})" if self.weights.licence else hint(self.extra)

    @property
    def weights_hint(self) -> str:
        """How to get the weights when they are missing (the extra first, where it needs one)."""
        return f"{self.extra_hint}; then {self.weights.hint}" if self.extra else self.weights.hint

    def availability(self) -> str:
        """Whether it can be built here, for ``viewvote networks``, without touching the network.

        Returns
        -------
        str
            ``'needs extra: pip install ...'`` when its extra is missing, else the weights'
            :meth:`~.weights.Weights.availability` (``'present'``, ``'would download'``, ...).
        """
        if self.extra is not None and missing_modules(self.extra):
            return f"needs extra: {self.extra_hint}"
        return self.weights.availability()
