"""int8 inference: OpenVINO IR quantized after training with NNCF, calibrated and validated on renders.

The ``openvino-int8`` runtime takes the network's fp32 OpenVINO IR (:mod:`.openvino`) and
quantizes it with NNCF's post-training quantization (``nncf.quantize``): activation ranges are
collected on the calibration half of the bundled renders (:func:`~.validate.bundled_renders`,
views of furniture models that are in no benchmark suite), weights are quantized per channel.
The network's first convolution, which sees the normalised image, its last layer, the
classifier, and its depthwise convolutions stay in floating point (:func:`kept_in_float`).
Measured with EfficientNet-Lite0, top-1 agreement with fp32 on the validation renders: 78 % with
only the first and last layers kept (96 % on 420 views of the bundled pan), 97 % with the
depthwise layers kept too (99 % on the pan), for 1.9x the fp32 throughput instead of 2.3x;
percentile activation ranges (36 %) and full bias correction (83 %) did worse.

The quantized IR is an artifact of its own (keyed like the fp32 one, plus the NNCF version and
the calibration set's hash), built once, and validated on the *validation* half of the bundled
renders, models the calibration never saw: it is used only when its top-1 agreement with torch
eager fp32 reaches :data:`~.validate.INT8_MIN_AGREEMENT`; otherwise
:class:`~.validate.ArtifactValidationError` says so and names the record.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._extras import require
from ..._files import file_sha256
from ...settings import RuntimeName
from ..preprocess import Preprocessing
from ..spec import NetworkSpec
from .artifacts import BUILD_COUNTS, ArtifactKey, cache_root, load_or_build
from .openvino import OPENVINO_FILES, OpenVinoRunner, build_openvino_runner, read_openvino_model, save_openvino_model
from .validate import CALIBRATION_FILE, bundled_renders, ensure_validated

INT8 = "int8"
"""The precision name of the ``openvino-int8`` runtime's runner and validation record."""

CALIBRATION_PRESET = "mixed"
"""NNCF's quantization preset: symmetric weights, asymmetric activations (the ReLU6 outputs of
EfficientNet-Lite are one-sided, so a symmetric activation range would waste half its levels)."""

WEIGHTED_OP_TYPES = ("Convolution", "GroupConvolution", "MatMul")
"""The weighted layers among which :func:`kept_in_float` finds the first and the last."""

DEPTHWISE_OP_TYPE = "GroupConvolution"
"""How OpenVINO names a depthwise convolution: one 3x3 or 5x5 filter per channel, whose few
weights and wide per-channel ranges quantize worst (and which gain least from int8: they are
bound by memory, not arithmetic)."""


RECIPE = f"{CALIBRATION_PRESET} preset; first, last and depthwise layers in float"
"""How the int8 model is made (part of its artifact key: a changed recipe builds a new one)."""


def kept_in_float(model: Any) -> list[str]:
    """The names of the layers that stay in floating point: the first and last weighted ones and every depthwise one.

    Parameters
    ----------
    model : openvino.Model

    Returns
    -------
    list of str
        Friendly names, in topological order: the first and last operation of a type in
        :data:`WEIGHTED_OP_TYPES`, and every :data:`DEPTHWISE_OP_TYPE` operation.
    """
    ops = model.get_ordered_ops()
    weighted = [op.get_friendly_name() for op in ops if op.get_type_name() in WEIGHTED_OP_TYPES]
    if not weighted:
        return []
    depthwise = [op.get_friendly_name() for op in ops if op.get_type_name() == DEPTHWISE_OP_TYPE]
    return list(dict.fromkeys([weighted[0], *depthwise, weighted[-1]]))


def quantize_openvino(model: Any, preprocessing: Preprocessing, images: NDArray[np.uint8]) -> Any:
    """The int8 model of an fp32 OpenVINO ``model``, calibrated on ``images``.

    Parameters
    ----------
    model : openvino.Model
        fp32, (B, 3, S, S) normalised input.
    preprocessing : Preprocessing
        Normalises the calibration images as at inference.
    images : (N, S, S, 3) uint8
        Calibration images at the network's input size; each is one calibration sample.

    Returns
    -------
    openvino.Model
        With FakeQuantize operations; compiled for the CPU, they run as int8 kernels.
    """
    nncf = require("nncf", "int8", "the openvino-int8 runtime")
    BUILD_COUNTS["int8_quantize"] += 1
    samples = [preprocessing.normalise(images[i : i + 1]) for i in range(len(images))]
    return nncf.quantize(
        model,
        nncf.Dataset(samples),
        preset=nncf.QuantizationPreset(CALIBRATION_PRESET),
        subset_size=len(samples),
        ignored_scope=nncf.IgnoredScope(names=kept_in_float(model)),
    )


def int8_key(fp32_key: ArtifactKey) -> ArtifactKey:
    """The int8 artifact's key: the fp32 IR's, plus NNCF's version, the calibration set's hash and :data:`RECIPE`."""
    versions = (
        *fp32_key.versions,
        ("calibration", file_sha256(CALIBRATION_FILE)[:16]),
        ("nncf", importlib.metadata.version("nncf")),
        ("recipe", RECIPE),
    )
    return replace(fp32_key, runtime=RuntimeName.OPENVINO_INT8, versions=tuple(sorted(versions)))


def build_int8_runner(module: Any, spec: NetworkSpec, root: Path | None = None) -> OpenVinoRunner:
    """Quantize (or load from the cache) and validate ``module`` for int8 inference in OpenVINO.

    Parameters
    ----------
    module : torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits.
    spec : NetworkSpec
    root : Path, optional
        Artifact cache; default :func:`~.artifacts.cache_root`.

    Raises
    ------
    MissingExtraError
        NNCF is not installed (``pip install 'viewvote[int8]'``).
    ArtifactValidationError
        The int8 model's top-1 agreement with torch eager is below the bound.
    """
    require("nncf", "int8", "the openvino-int8 runtime")
    root = root or cache_root()
    fp32 = build_openvino_runner(module, spec, "fp32", root)
    key = int8_key(ArtifactKey.for_module(module, spec, RuntimeName.OPENVINO))
    size = spec.preprocessing.input_size

    def build(folder: Path) -> str:
        save_openvino_model(quantize_openvino(fp32.model, spec.preprocessing, bundled_renders(size, "calibration")), folder)
        return f"nncf.quantize ({RECIPE})"

    model, meta = load_or_build(key, root, OPENVINO_FILES, build, lambda folder: read_openvino_model(folder, size))
    runner = OpenVinoRunner(model, spec.preprocessing, INT8, key.folder(root) / "model.xml")
    runner.validation = ensure_validated(runner, module, spec, key.folder(root), meta, INT8, "cpu")
    return runner
