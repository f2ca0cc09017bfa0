"""Inference runtimes: torch eager, ONNX Runtime and OpenVINO behind one :class:`Runner` interface.

:func:`make_runner` is the one place where a built torch module (logits out) becomes a
:class:`~viewvote.networks.runners.Runner`. The runtimes (:data:`~viewvote.settings.RUNTIMES`):

``torch``
    :class:`~viewvote.networks.runners.TorchRunner`: channels-last, inference mode.
``onnx``
    Exported with ``torch.onnx.export`` and run by ONNX Runtime (:mod:`.onnx`).
``openvino`` / ``openvino-bf16``
    Converted to OpenVINO IR and compiled for the CPU in fp32 or bf16 (:mod:`.openvino`).
``auto``
    The fastest fp32 runtime for this network on this machine, measured once and remembered
    (:mod:`.auto`).

Every runner normalises with ``spec.preprocessing.normalise`` before the model and applies the
softmax after it, in numpy (the exported graphs end at the logits, like the module). Exported
models are cached and verified by :mod:`.artifacts` and checked against torch eager by
:mod:`.validate` before they are used; :mod:`.machine` knows the cores and the installed runtimes.
All log under ``viewvote.networks.runtimes``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ...errors import SettingsError
from ...settings import DEFAULT_RUNTIME, RUNTIMES, ProgressCallback, RuntimeName
from ..runners import Runner, softmax
from ..spec import NetworkSpec
from .artifacts import (
    BUILD_COUNTS,
    BUILD_PROGRESS,
    FORMAT_VERSION,
    ArtifactKey,
    build_notice,
    cache_root,
    load_or_build,
    state_dict_sha256,
)
from .auto import AUTO_BATCH, auto_candidates, build_runner, pick_runtime, remembered_choice, time_runner
from .machine import MAX_CHUNK, RuntimeUnavailableError, machine_id, num_threads, runtime_installed
from .onnx import ONNX_OPSET, OnnxRunner, build_onnx_runner, export_onnx, onnx_session
from .openvino import MAX_COMPILED_BATCHES, OpenVinoRunner, build_openvino_runner, convert_openvino, cpu_supports_bf16
from .prepared import PreparedRunner, load_prepared, prepared_key, remember
from .validate import (
    BF16_TOLERANCE,
    FP32_TOLERANCE,
    ArtifactValidationError,
    compare,
    ensure_validated,
    torch_reference,
    validate,
    validation_images,
)

__all__ = [
    "AUTO_BATCH",
    "BF16_TOLERANCE",
    "BUILD_COUNTS",
    "BUILD_PROGRESS",
    "FORMAT_VERSION",
    "FP32_TOLERANCE",
    "MAX_CHUNK",
    "MAX_COMPILED_BATCHES",
    "ONNX_OPSET",
    "RUNTIMES",
    "ArtifactKey",
    "ArtifactValidationError",
    "OnnxRunner",
    "OpenVinoRunner",
    "RuntimeUnavailableError",
    "auto_candidates",
    "available_runtimes",
    "build_notice",
    "build_onnx_runner",
    "build_openvino_runner",
    "build_runner",
    "cache_root",
    "compare",
    "convert_openvino",
    "cpu_supports_bf16",
    "ensure_validated",
    "export_onnx",
    "load_or_build",
    "machine_id",
    "make_runner",
    "normalise_runtime",
    "num_threads",
    "onnx_session",
    "pick_runtime",
    "prepared_runner",
    "softmax",
    "state_dict_sha256",
    "time_runner",
    "torch_reference",
    "validate",
    "validation_images",
]


def make_runner(
    module: Any,
    spec: NetworkSpec,
    runtime: str = DEFAULT_RUNTIME,
    device: str = "cpu",
    *,
    cache_dir: str | os.PathLike[str] | None = None,
    weights: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
) -> Runner:
    """Wrap ``module`` (a torch classifier returning logits) for ``runtime``.

    Parameters
    ----------
    module : torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits.
    spec : NetworkSpec
        Gives the name, weights id and preprocessing (input size, normalisation).
    runtime : str
        One of :data:`~viewvote.settings.RUNTIMES`.
    device : str
        ``'cpu'`` or a CUDA device; OpenVINO always runs on the CPU.
    cache_dir : path, optional
        Artifact cache; default :func:`~.artifacts.cache_root`.
    weights : path, optional
        The weights file ``module`` was loaded from, when not the network's own: with it the
        artifact is found again by :func:`prepared_runner`.
    progress : callable, optional
        Announces a one-time export or measurement (see :data:`~.artifacts.BUILD_PROGRESS`).

    Returns
    -------
    Runner
        With a ``runtime`` attribute naming the runtime that runs it (the one picked, for
        ``'auto'``).

    Raises
    ------
    SettingsError
        Unknown runtime.
    RuntimeUnavailableError
        The runtime's packages are missing.
    ArtifactValidationError
        The exported model disagrees with torch eager.
    """
    name = normalise_runtime(runtime)
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    module = module.eval()
    token = BUILD_PROGRESS.set(progress)
    try:
        runner: Runner = (
            pick_runtime(module, spec, device, root)
            if name == RuntimeName.AUTO
            else build_runner(name, module, spec, device, root)
        )
    finally:
        BUILD_PROGRESS.reset(token)
    chosen = getattr(runner, "runtime", name)
    if chosen not in (RuntimeName.AUTO, RuntimeName.TORCH):
        remember(root, prepared_key(spec, weights, chosen, device), runner)
    return runner


def prepared_runner(
    spec: NetworkSpec,
    runtime: str = DEFAULT_RUNTIME,
    device: str = "cpu",
    *,
    weights: str | os.PathLike[str] | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> PreparedRunner | None:
    """The runner of an artifact built and validated before, loaded without torch; None when there is none.

    For ``'auto'``, the runtime it chose before (when that is an exported one). See :mod:`.prepared`.

    Parameters
    ----------
    spec : NetworkSpec
    runtime : str
        One of :data:`~viewvote.settings.RUNTIMES`.
    device : str
    weights : path, optional
        The weights file the network is built with, when not its own.
    cache_dir : path, optional
        Artifact cache; default :func:`~.artifacts.cache_root`.
    """
    name = normalise_runtime(runtime)
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    record: dict[str, Any] | None = None
    if name == RuntimeName.AUTO:
        choice, record = remembered_choice(spec, device, root)
        if choice is None:
            return None
        name = choice
    if name == RuntimeName.TORCH or not runtime_installed(name):
        return None
    runner = load_prepared(root, prepared_key(spec, weights, name, device), spec, device)
    if runner is not None and record is not None:
        runner.auto = record
    return runner


def normalise_runtime(runtime: str) -> str:
    """``runtime`` in its canonical spelling; :class:`SettingsError` listing the choices if unknown."""
    key = str(runtime).strip().lower().replace("_", "-")
    if key not in RUNTIMES:
        raise SettingsError(f"unknown runtime {runtime!r}; use one of {', '.join(RUNTIMES)}")
    return key


def available_runtimes() -> list[str]:
    """The runtimes whose packages are installed (``auto`` and ``torch`` always are)."""
    return [r for r in RUNTIMES if runtime_installed(r)]
