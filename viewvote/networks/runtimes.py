"""Inference runtimes: torch eager here; ONNX Runtime and OpenVINO are added beside it.

:func:`make_runner` is the one place where a built torch module becomes a :class:`Runner`.
"""

from __future__ import annotations

from typing import Any

from ..errors import SettingsError
from .runners import Runner, TorchRunner

RUNTIMES = ("torch",)


def make_runner(module: Any, spec: Any, runtime: str = "torch", device: str = "cpu") -> Runner:
    """Wrap ``module`` (a torch classifier returning logits) for ``runtime``.

    Parameters
    ----------
    module : torch.nn.Module
    spec : NetworkSpec
    runtime : str
        One of :data:`RUNTIMES`.
    device : str
    """
    if runtime not in RUNTIMES:
        raise SettingsError(f"unknown runtime {runtime!r}; use one of {', '.join(RUNTIMES)}")
    return TorchRunner(module, spec.preprocessing, device)
