"""Validation of an exported model against torch eager, before it is used and once per artifact.

When an artifact is first built (or met without a validation record) it is run on
:func:`validation_images`; top-1 agreement and the largest absolute probability difference are
logged and stored beside it (``validation-<precision>-<target>.json``); beyond the tolerance
(:data:`FP32_TOLERANCE`, :data:`BF16_TOLERANCE`) :class:`ArtifactValidationError` is raised.
An int8 model is validated on real renders instead (:func:`bundled_renders`), by its top-1
agreement (:data:`INT8_MIN_AGREEMENT`): quantization moves every probability a little, so a
tolerance on the largest difference would refuse every int8 model.
"""

from __future__ import annotations

import json
import logging
import time
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._files import write_json_atomic
from ...errors import ViewvoteError
from ..preprocess import Preprocessing
from ..runners import Runner, softmax
from ..spec import NetworkSpec
from .artifacts import BUILD_COUNTS, read_json

logger = logging.getLogger(__name__)

FP32_TOLERANCE = 1e-4
"""Largest absolute probability difference from torch eager accepted for an fp32 artifact."""

BF16_TOLERANCE = 0.1
"""Likewise for bf16 inference (it changed 2% of the top-1 labels of real rendered views here)."""


INT8_MIN_AGREEMENT = 0.95
"""Least top-1 agreement with torch eager fp32, on the validation renders, accepted for an int8
model: below it, quantization changes the answer of more than one view in twenty."""

CALIBRATION_FILE = Path(__file__).resolve().parents[2] / "data" / "calibration" / "renders.npz"
"""The bundled renders (``tools/calibration_renders.py``): (N, 224, 224, 3) uint8 ``images`` and
their ``model`` index into ``manifest.json`` beside it, which marks each model's ``split``."""

RENDER_SPLITS = ("calibration", "validation")


class ArtifactValidationError(ViewvoteError):
    """An exported or compiled model disagrees with torch eager beyond the tolerance."""


def validation_images(size: int, n: int = 4, seed: int = 0) -> NDArray[np.uint8]:
    """``n`` deterministic (S, S, 3) uint8 test images: smooth colour fields with fine noise.

    Smooth structure gives peaked, network-like outputs (pure noise gives near-uniform ones);
    the same seed gives the same images on every machine.
    """
    from PIL import Image

    rng = np.random.default_rng(seed)
    images = []
    for i in range(n):
        cells = 2 + 3 * i
        coarse = rng.integers(0, 256, (cells, cells, 3), dtype=np.uint8)
        smooth = np.asarray(Image.fromarray(coarse).resize((size, size), Image.Resampling.BILINEAR), np.int16)
        noise = rng.integers(-12, 13, smooth.shape, dtype=np.int16)
        images.append(np.clip(smooth + noise, 0, 255).astype(np.uint8))
    return np.stack(images)


@cache
def _bundled(size: int, split: str) -> NDArray[np.uint8]:
    from PIL import Image

    manifest = json.loads(CALIBRATION_FILE.with_name("manifest.json").read_text(encoding="utf-8"))
    keep = [i for i, model in enumerate(manifest["models"]) if model["split"] == split]
    with np.load(CALIBRATION_FILE) as data:
        images = data["images"][np.isin(data["model"], keep)]
    if images.shape[1] != size:
        images = np.stack([np.asarray(Image.fromarray(im).resize((size, size), Image.Resampling.BILINEAR)) for im in images])
    images.setflags(write=False)
    return images


def bundled_renders(size: int, split: str) -> NDArray[np.uint8]:
    """Renders of furniture models that are in no benchmark suite, at ``size`` px.

    Parameters
    ----------
    size : int
        Network input size; the 224 px renders are resized (bilinear) to it.
    split : {'calibration', 'validation'}
        The models that calibrate a quantization, or the others, which only validate it.

    Returns
    -------
    (N, size, size, 3) uint8, read-only
        4 views per model: 128 calibration images of 32 models, 64 validation images of 16.
    """
    if split not in RENDER_SPLITS:
        raise ValueError(f"split must be one of {RENDER_SPLITS}, not {split!r}")
    return _bundled(size, split)


def torch_reference(module: Any, preprocessing: Preprocessing, images: NDArray[np.uint8]) -> NDArray[np.float32]:
    """Probabilities of torch eager fp32 (the ground truth the artifacts are checked against)."""
    import torch

    param = next(iter(module.parameters()), None)
    x = torch.from_numpy(preprocessing.normalise(images))
    if param is not None:
        x = x.to(param.device)
    with torch.inference_mode():
        logits = module(x)
    return softmax(logits.float().cpu().numpy())


def compare(reference: NDArray[np.float32], candidate: NDArray[np.float32], tolerance: float) -> dict[str, Any]:
    """Top-1 agreement and largest absolute probability difference of two (N, C) arrays.

    ``passed`` needs the difference within ``tolerance`` and the same top-1 class on every
    row whose reference top-1 leads the runner-up by more than ``2 * tolerance`` (closer
    rows are ties that any rounding may flip).
    """
    top_ref, top_cand = reference.argmax(axis=1), candidate.argmax(axis=1)
    two = np.sort(reference, axis=1)[:, -2:]
    decisive = (two[:, 1] - two[:, 0]) > 2 * tolerance
    max_diff = float(np.abs(reference.astype(np.float64) - candidate).max())
    agree = top_ref == top_cand
    return {
        "n": len(reference),
        "top1_agreement": float(agree.mean()),
        "max_abs_prob_diff": max_diff,
        "tolerance": tolerance,
        "passed": bool(max_diff <= tolerance and agree[decisive].all()),
    }


def compare_agreement(reference: NDArray[np.float32], candidate: NDArray[np.float32], least: float) -> dict[str, Any]:
    """Top-1 agreement of two (N, C) arrays, and their largest absolute probability difference.

    ``passed`` needs the share of rows with the same top-1 class to be at least ``least``.
    """
    agreement = float((reference.argmax(axis=1) == candidate.argmax(axis=1)).mean())
    return {
        "n": len(reference),
        "top1_agreement": agreement,
        "max_abs_prob_diff": float(np.abs(reference.astype(np.float64) - candidate).max()),
        "min_agreement": least,
        "passed": agreement >= least,
    }


def validate(runner: Runner, module: Any, spec: NetworkSpec, precision: str) -> dict[str, Any]:
    """Compare ``runner`` with torch eager: on :func:`validation_images` at batch 4 and batch 1, or,
    for ``precision='int8'``, on the validation split of :func:`bundled_renders` at batch 16."""
    BUILD_COUNTS["validation"] += 1
    if precision == "int8":
        renders = bundled_renders(spec.preprocessing.input_size, "validation")
        reference = torch_reference(module, spec.preprocessing, renders)
        candidate = np.concatenate([runner.predict(renders[i : i + 16]) for i in range(0, len(renders), 16)])
        return compare_agreement(reference, candidate, INT8_MIN_AGREEMENT)
    images = validation_images(spec.preprocessing.input_size)
    reference = torch_reference(module, spec.preprocessing, images)
    candidate = np.concatenate([runner.predict(images), runner.predict(images[:1])])
    tolerance = BF16_TOLERANCE if precision == "bf16" else FP32_TOLERANCE
    return compare(np.concatenate([reference, reference[:1]]), candidate, tolerance)


def ensure_validated(
    runner: Runner, module: Any, spec: NetworkSpec, folder: Path, meta: dict[str, Any], precision: str, target: str
) -> dict[str, Any]:
    """The artifact's validation record for ``precision`` on ``target``, validating now if there is none.

    Raises
    ------
    ArtifactValidationError
        The runner disagrees with torch eager beyond the tolerance.
    """
    path = folder / f"validation-{precision}-{target}.json"
    record = read_json(path)
    if not (record and record.get("artifact_sha256") == meta["sha256"] and record.get("passed")):
        start = time.perf_counter()
        record = {
            "network": spec.name,
            "runtime": meta["key"]["runtime"],
            "precision": precision,
            "target": target,
            "artifact_sha256": meta["sha256"],
            **validate(runner, module, spec, precision),
            "seconds": 0.0,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        record["seconds"] = round(time.perf_counter() - start, 3)
        write_json_atomic(path, record)
        log = logger.info if record["passed"] else logger.error
        log(
            "%s %s %s on %s vs torch eager: top-1 agreement %.3f, max abs probability difference %.2e (%s)",
            spec.name,
            record["runtime"],
            precision,
            target,
            record["top1_agreement"],
            record["max_abs_prob_diff"],
            _bound(record),
        )
    if not record["passed"]:
        raise ArtifactValidationError(
            f"{spec.name}: the {record['runtime']} {precision} model disagrees with torch eager "
            f"(top-1 agreement {record['top1_agreement']:.3f}, max abs probability difference "
            f"{record['max_abs_prob_diff']:.2e}; needed: {_bound(record)}); see {path}; use the torch runtime"
        )
    return record


def _bound(record: dict[str, Any]) -> str:
    if "min_agreement" in record:
        return f"top-1 agreement at least {record['min_agreement']:.2f}"
    return f"max abs probability difference within {record['tolerance']:.0e}"
