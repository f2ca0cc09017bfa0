"""Validation of an exported model against torch eager, before it is used and once per artifact.

When an artifact is first built (or met without a validation record) it is run on
:func:`validation_images`; top-1 agreement and the largest absolute probability difference are
logged and stored beside it (``validation-<precision>-<target>.json``); beyond the tolerance
(:data:`FP32_TOLERANCE`, :data:`BF16_TOLERANCE`) :class:`ArtifactValidationError` is raised.
"""

from __future__ import annotations

import logging
import time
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


def validate(runner: Runner, module: Any, spec: NetworkSpec, precision: str) -> dict[str, Any]:
    """Compare ``runner`` with torch eager on :func:`validation_images`, at batch 4 and batch 1."""
    BUILD_COUNTS["validation"] += 1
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
            "%s %s %s on %s vs torch eager: top-1 agreement %.3f, max abs probability difference %.2e (tolerance %.0e)",
            spec.name,
            record["runtime"],
            precision,
            target,
            record["top1_agreement"],
            record["max_abs_prob_diff"],
            record["tolerance"],
        )
    if not record["passed"]:
        raise ArtifactValidationError(
            f"{spec.name}: the {record['runtime']} {precision} model disagrees with torch eager "
            f"(top-1 agreement {record['top1_agreement']:.3f}, max abs probability difference "
            f"{record['max_abs_prob_diff']:.2e} > tolerance {record['tolerance']:.0e}); see {path}; use the torch runtime"
        )
    return record
