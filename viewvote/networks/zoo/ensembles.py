"""Network ensembles and test-time flips: the mean of several predictions of each image, as one network.

An ensemble is a registry entry like any other (``get_network('efficientnet_lite_ensemble')``,
``--network efficientnet_lite_ensemble``, a study's network list): its members share a label set,
views are rendered once at the largest member's input size, and each member sees them resized
(bicubic, anti-aliased) to its own input size, as if rendered for it. Its cost is the sum of its
members' (``viewvote networks`` lists it; the README's suite table gives the measured accuracy).

Networks
--------
- ``efficientnet_lite_ensemble``: EfficientNet-Lite0, Lite1 and Lite2 (224, 240 and 260 px), the
  weights that install offline; input 260 px.
- ``efficientnet_lite0_flip`` (and ``_lite1_``, ``_lite2_``): the network on each view and on its
  mirror image (left-right), probabilities averaged: test-time flips, at twice the network's cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import SettingsError
from ...settings import DEFAULT_RUNTIME
from ..preprocess import Preprocessing
from ..registry import Network, get_network, get_network_spec, register_networks
from ..spec import NetworkSpec
from ..weights import Weights

ENSEMBLES: dict[str, tuple[str, ...]] = {
    "efficientnet_lite_ensemble": ("efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2"),
}
"""Ensemble name -> its members' registry names."""

FLIPPED: dict[str, str] = {f"{name}_flip": name for name in ENSEMBLES["efficientnet_lite_ensemble"]}
"""Test-time-flip entry -> the network it mirrors the views for."""


def resize_square(images: NDArray[np.uint8], size: int) -> NDArray[np.uint8]:
    """(B, S, S, 3) uint8 images resized to (B, size, size, 3), bicubic with anti-aliasing (PIL)."""
    from PIL import Image

    if images.shape[1] == size:
        return images
    return np.stack([np.asarray(Image.fromarray(im).resize((size, size), Image.Resampling.BICUBIC)) for im in images])


class EnsembleRunner:
    """The mean of its members' probabilities on the same images.

    Parameters
    ----------
    members : sequence of Network
        Built classifiers of one label set.
    """

    def __init__(self, members: Sequence[Network]) -> None:
        if len({m.labels for m in members}) != 1:
            raise SettingsError("the members of an ensemble must share their class names")
        self.members = list(members)
        self.runtime = "+".join(dict.fromkeys(m.runtime for m in members))

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 -> (B, C) float32, the mean of the members' probabilities."""
        total = np.zeros((len(images), len(self.members[0].labels)), np.float64)
        for member in self.members:
            total += member.runner.predict(resize_square(images, member.input_size))
        return (total / len(self.members)).astype(np.float32)


class FlipRunner:
    """The mean of a network's probabilities on each image and on its left-right mirror.

    Parameters
    ----------
    network : Network
    """

    def __init__(self, network: Network) -> None:
        self.network = network
        self.runtime = network.runtime

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 -> (B, C) float32."""
        both = self.network.runner.predict(np.concatenate([images, images[:, :, ::-1]]))
        return ((both[: len(images)].astype(np.float64) + both[len(images) :]) / 2).astype(np.float32)


def _build_flip(
    name: str, weights_path: str | None, device: str = "cpu", runtime: str = DEFAULT_RUNTIME, **options: Any
) -> FlipRunner:
    """``NetworkSpec.build`` of a test-time-flip entry."""
    return FlipRunner(get_network(name, weights_path, device=device, runtime=runtime, **options))


def flip_spec_of(name: str) -> NetworkSpec:
    """The registry entry of test-time-flip entry ``name``."""
    base = get_network_spec(FLIPPED[name])
    return replace(
        base,
        name=name,
        display_name=f"{base.display_name} + flips",
        weights=Weights(f"{base.weights_id}:flip", package=base.weights.package, licence=base.weights.licence),
        build=partial(_build_flip, FLIPPED[name]),
    )


def _build(
    members: tuple[str, ...], weights_path: str | None, device: str = "cpu", runtime: str = DEFAULT_RUNTIME, **options: Any
) -> EnsembleRunner:
    """``NetworkSpec.build`` of an ensemble: each member built with its own weights and the chosen runtime."""
    if weights_path is not None:
        raise SettingsError("an ensemble takes its members' own weights; a weights file cannot be given")
    return EnsembleRunner([get_network(name, device=device, runtime=runtime, **options) for name in members])


def spec_of(name: str) -> NetworkSpec:
    """The registry entry of ensemble ``name`` (its members must be registered already)."""
    specs = [get_network_spec(member) for member in ENSEMBLES[name]]
    largest = max(specs, key=lambda s: s.input_size)
    return NetworkSpec(
        name=name,
        display_name=" + ".join(s.display_name for s in specs) + " (mean)",
        source="viewvote ensemble of " + ", ".join(dict.fromkeys(s.source for s in specs)),
        preprocessing=Preprocessing(largest.input_size, crop_pct=largest.preprocessing.crop_pct, interpolation="bicubic"),
        classes=specs[0].classes,
        num_params=sum(s.num_params for s in specs),
        dataset=specs[0].dataset,
        weights=Weights("+".join(s.weights_id for s in specs)),
        build=partial(_build, ENSEMBLES[name]),
        extra=next((s.extra for s in specs if s.extra), None),
    )


register_networks([*(spec_of(name) for name in ENSEMBLES), *(flip_spec_of(name) for name in FLIPPED)])
