"""Choosing a runtime: the runner of a named one, and ``auto``, which measures the installed ones.

``auto`` picks the fastest fp32 runtime for this network on this machine, *measured* once
(:func:`pick_runtime`) and remembered in the cache. bf16 is never picked on the CPU: it changed
the top-1 label of 9 of 420 rendered views (EfficientNet-Lite0) here; ask for ``openvino-bf16``
explicitly. On CUDA, torch runs with float16 autocast (the usual GPU practice) and competes with
ONNX Runtime's CUDA provider when that is installed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..._files import write_json_atomic
from ...settings import ONE_TIME_STAGE, RuntimeName
from ..runners import Runner, TorchRunner
from ..spec import NetworkSpec
from .artifacts import BUILD_COUNTS, FORMAT_VERSION, build_notice, cache_root, read_json, safe_name
from .machine import family, machine_id, require_runtime, runtime_installed
from .onnx import OnnxRunner, build_onnx_runner
from .openvino import OpenVinoRunner, build_openvino_runner
from .quantize import build_int8_runner
from .validate import validation_images

logger = logging.getLogger(__name__)

AUTO_BATCH = 8
"""Batch size that :func:`pick_runtime` times."""

BuiltRunner = TorchRunner | OnnxRunner | OpenVinoRunner
"""The runners of the named runtimes (each a :class:`~viewvote.networks.runners.Runner`)."""


def build_runner(name: str, module: Any, spec: NetworkSpec, device: str, root: Path) -> BuiltRunner:
    """The runner of one named runtime (not ``auto``) for ``module``.

    Parameters
    ----------
    name : str
        A canonical runtime name other than ``'auto'``.
    module : torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits.
    spec : NetworkSpec
    device : str
    root : Path
        Artifact cache.

    Raises
    ------
    RuntimeUnavailableError
        The runtime's packages are missing.
    """
    if name == RuntimeName.TORCH:
        return TorchRunner(module, spec.preprocessing, device)
    require_runtime(family(name))
    if name == RuntimeName.ONNX:
        return build_onnx_runner(module, spec, device, root)
    if name == RuntimeName.OPENVINO_INT8:
        return build_int8_runner(module, spec, root)
    precision = "bf16" if name == RuntimeName.OPENVINO_BF16 else "fp32"
    if device.startswith("cuda"):
        logger.info("OpenVINO runs %s on the CPU (its GPU plugin is for Intel GPUs)", spec.name)
    return build_openvino_runner(module, spec, precision, root)


def auto_candidates(device: str) -> list[str]:
    """Runtimes ``auto`` chooses among on ``device`` (installed ones, fp32 on the CPU).

    On CUDA: ``'torch'`` (float16 autocast) and ``'onnx'`` when ONNX Runtime's CUDA provider
    is installed. On the CPU: ``'torch'``, ``'onnx'`` and ``'openvino'``, as installed.
    """
    if device.startswith("cuda"):
        candidates = [RuntimeName.TORCH]
        if runtime_installed("onnx"):
            import onnxruntime as ort

            if "CUDAExecutionProvider" in ort.get_available_providers():
                candidates.append("onnx")
        return candidates
    return [r for r in (RuntimeName.ONNX, RuntimeName.OPENVINO, RuntimeName.TORCH) if runtime_installed(r)]


def _candidate_runner(name: str, module: Any, spec: NetworkSpec, device: str, root: Path) -> BuiltRunner:
    if name == RuntimeName.TORCH and device.startswith("cuda"):
        return TorchRunner(module, spec.preprocessing, device, half=True)
    return build_runner(name, module, spec, device, root)


def time_runner(runner: Runner, size: int, batch: int = AUTO_BATCH, repeats: int = 2) -> float:
    """Images per second of ``runner`` on a (batch, S, S, 3) batch: one warm-up, best of ``repeats``."""
    images = np.resize(validation_images(size), (batch, size, size, 3))
    runner.predict(images)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        runner.predict(images)
        best = min(best, time.perf_counter() - start)
    return batch / best


def auto_record_path(
    spec: NetworkSpec, device: str, root: Path, candidates: list[str] | None = None
) -> tuple[Path, dict[str, Any]]:
    """Where ``auto`` keeps its measurement for ``spec`` on ``device``, and what it is keyed by.

    Keyed by network, input size, :func:`machine_id`, device kind, the candidates
    (:func:`auto_candidates` by default) and the batch timed.
    """
    size = spec.preprocessing.input_size
    ident = {
        "network": spec.name,
        "input_shape": [size, size, 3],
        "machine": machine_id(device),
        "device": device.split(":")[0],
        "candidates": auto_candidates(device) if candidates is None else candidates,
        "batch": AUTO_BATCH,
        "format_version": FORMAT_VERSION,
    }
    digest = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]
    return root / "auto" / f"{safe_name(spec.name)}-{size}-{digest}.json", ident


def remembered_choice(spec: NetworkSpec, device: str, root: Path) -> tuple[str | None, dict[str, Any]]:
    """The runtime ``auto`` chose for ``spec`` on ``device`` before (None if never measured) and its record."""
    path, _ = auto_record_path(spec, device, root)
    record = read_json(path) or {}
    choice = record.get("choice")
    return (choice if choice in record.get("candidates", ()) else None), record


def pick_runtime(module: Any, spec: NetworkSpec, device: str = "cpu", root: Path | None = None) -> BuiltRunner:
    """The runner of the fastest runtime in :func:`auto_candidates` for this network here.

    The first call on a machine times each candidate on a batch of :data:`AUTO_BATCH` images
    at the network's input size (:func:`time_runner`; this builds and caches every
    candidate's artifact) and stores the result in ``<cache>/auto/``, keyed by network,
    input size, :func:`machine_id`, device and the candidates; later calls build only the
    winner. The runner's ``auto`` attribute holds the record.
    """
    root = root or cache_root()
    candidates = auto_candidates(device)
    path, ident = auto_record_path(spec, device, root, candidates)
    record = read_json(path) or {}
    runner: BuiltRunner | None = None
    if record.get("choice") in candidates:
        try:
            runner = _candidate_runner(record["choice"], module, spec, device, root)
        except Exception as exc:  # e.g. other weights whose export fails validation: measure again
            logger.warning(
                "auto: the remembered choice %s does not build for %s (%s); measuring again", record["choice"], spec.name, exc
            )
    if runner is None:
        with build_notice(f"measuring {', '.join(candidates)} on {spec.name} to pick the fastest{ONE_TIME_STAGE}"):
            runner, record = _measure(module, spec, device, root, candidates, ident)
        write_json_atomic(path, record)
    logger.info(
        "auto runtime for %s on %s: %s (images/s at batch %d: %s)",
        spec.name,
        ident["machine"],
        record["choice"],
        AUTO_BATCH,
        record["images_per_s"],
    )
    runner.auto = record
    return runner


def _measure(
    module: Any, spec: NetworkSpec, device: str, root: Path, candidates: list[str], ident: dict[str, Any]
) -> tuple[BuiltRunner, dict[str, Any]]:
    """Build and time every candidate; the fastest runner and the record of all speeds."""
    BUILD_COUNTS["auto_measure"] += 1
    best: tuple[float, str, BuiltRunner] | None = None
    speeds: dict[str, float] = {}
    failures: dict[str, str] = {}
    for name in candidates:  # torch last: its runner switches the module to channels-last in place
        try:
            runner = _candidate_runner(name, module, spec, device, root)
        except Exception as exc:
            if name == RuntimeName.TORCH:
                raise
            failures[name] = str(exc)
            logger.warning("auto: %s is not usable for %s: %s", name, spec.name, exc)
            continue
        speeds[name] = round(time_runner(runner, spec.preprocessing.input_size), 3)
        if best is None or speeds[name] > best[0]:
            best = (speeds[name], name, runner)
    assert best is not None  # torch always builds
    record = {
        **ident,
        "choice": best[1],
        "images_per_s": speeds,
        "failures": failures,
        "measured": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    return best[2], record
