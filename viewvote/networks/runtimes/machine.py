"""What the runtimes depend on here: cores, the CPU (and GPU) model, and which runtimes are installed."""

from __future__ import annotations

import contextlib
import os
import platform
from pathlib import Path

from ..._extras import MissingExtraError, hint, missing_modules
from ...settings import RuntimeName

MAX_CHUNK = 4
"""Most images per request when a CPU batch is split across cores (small chunks keep the
activations in cache: at batch 32, chunks of 4 ran up to 1.2x faster than chunks of 16 here)."""


class RuntimeUnavailableError(MissingExtraError):
    """The packages a runtime needs are not installed."""


def family(runtime: str) -> str:
    """The package family of a runtime name: ``'openvino-bf16'`` -> ``'openvino'``."""
    return "openvino" if runtime.startswith("openvino") else runtime


def runtime_installed(runtime: str) -> bool:
    """Whether ``runtime``'s packages are installed (``auto`` and ``torch`` always are)."""
    if runtime == RuntimeName.OPENVINO_INT8:  # NNCF quantizes it
        return not missing_modules("int8")
    return runtime in (RuntimeName.AUTO, RuntimeName.TORCH) or not missing_modules(family(runtime))


def require_runtime(family_name: str) -> None:
    """Raise :class:`RuntimeUnavailableError` naming the missing modules and the install line.

    A runtime family (``'onnx'``, ``'openvino'``) is installed by the extra of the same name.
    """
    missing = missing_modules(family_name)
    if missing:
        raise RuntimeUnavailableError(
            f"runtime {family_name!r} needs {', '.join(missing)}, which "
            f"{'is' if len(missing) == 1 else 'are'} not installed: {hint(family_name)}"
        )


def num_threads() -> int:
    """Threads for the runtimes: ``$VIEWVOTE_THREADS``, else the cores this process may use."""
    if os.environ.get("VIEWVOTE_THREADS"):
        return max(1, int(os.environ["VIEWVOTE_THREADS"]))
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def chunk_size(batch: int, streams: int) -> int:
    """Images per request: the batch shared by ``streams`` concurrent requests, at most :data:`MAX_CHUNK`."""
    return max(1, min(-(-batch // max(1, streams)), MAX_CHUNK))


def machine_id(device: str = "cpu") -> str:
    """CPU model and core count (plus the GPU's name on CUDA): what runtime speed depends on."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    ident = f"{model}, {num_threads()} cores"
    if device.startswith("cuda"):
        import torch

        ident += f", {torch.cuda.get_device_name(torch.device(device))}"
    return ident
