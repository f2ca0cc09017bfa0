"""ONNX Runtime: export with ``torch.onnx.export``, a tuned session, data-parallel CPU batches.

The module is exported with the torch.export-based exporter (``dynamo=True``, opset
:data:`ONNX_OPSET`, dynamic batch axis); the TorchScript exporter is the fallback for modules
that torch.export cannot capture (both gave byte-identical files on repeated exports here). ONNX
Runtime runs it with intra-op threads = cores, no spin-waiting under ``OMP_WAIT_POLICY=PASSIVE``,
batches split into one chunk per core (see :class:`OnnxRunner`); with the
``CUDAExecutionProvider`` (no TF32) when ``device`` is CUDA and the provider is installed, else
on the CPU with a logged warning.
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._files import atomic_path
from ...settings import OMP_WAIT_POLICY, RuntimeName
from ..preprocess import Preprocessing
from ..runners import softmax
from ..spec import NetworkSpec
from .artifacts import BUILD_COUNTS, ArtifactKey, cache_root, example_input, load_or_build, quiet_exporters
from .machine import MAX_CHUNK, chunk_size, num_threads
from .validate import ensure_validated

logger = logging.getLogger(__name__)

ONNX_OPSET = 18
"""The ONNX opset of exported files."""

ONNX_FILES = ("model.onnx",)
"""The files of an ONNX artifact."""


class OnnxRunner:
    """An ONNX model (logits out) run by ONNX Runtime: normalise, run, softmax.

    On the CPU a batch of at least two images is split into chunks of at most
    :data:`MAX_CHUNK` images, run one per core at a time on a single-threaded session (data
    parallel: measured here 1.3-2x faster than one session using both cores on the whole
    batch); single images use all cores.

    Parameters
    ----------
    session : onnxruntime.InferenceSession
        Using :func:`num_threads` intra-op threads (or the CUDA provider).
    preprocessing : Preprocessing
    path : Path
        The ONNX file.
    streams : int, optional
        Concurrent chunks per batch on the CPU; default :func:`num_threads`; 1 turns it off.
    """

    runtime = RuntimeName.ONNX
    precision = "fp32"
    auto: dict[str, Any] | None = None  # the measurements, when the auto runtime chose this runner

    def __init__(self, session: Any, preprocessing: Preprocessing, path: Path, streams: int | None = None) -> None:
        self.session = session
        self.preprocessing = preprocessing
        self.path = path
        self.providers = list(session.get_providers())
        on_cpu = self.providers[0] == "CPUExecutionProvider"
        self.streams = (streams or num_threads()) if on_cpu else 1
        self._input = session.get_inputs()[0].name
        batch = session.get_inputs()[0].shape[0]
        self.batch_limit: int | None = batch if isinstance(batch, int) and batch > 0 else None
        self._output = session.get_outputs()[0].name
        self._single: Any = None  # the single-threaded session for chunks, made on first use
        self._pool: Any = None
        self._lock = threading.Lock()
        self.validation: dict[str, Any] = {}

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        return softmax(self.logits(self.preprocessing.normalise(images)))

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """The model's first output for a batch of network input (normalised, in the model's own layout)."""
        if self.batch_limit is not None:  # a file exported with a fixed batch size (usually 1)
            return np.concatenate([self._run(x[i : i + self.batch_limit]) for i in range(0, len(x), self.batch_limit)])
        if self.streams < 2 or len(x) < 2:
            # in chunks: the same logits, a little faster, and the session's memory arena grows to a chunk's
            # activations, not a batch's (Lite2 at batch 32 kept 600 MB more, in every worker of a study)
            parts = np.array_split(x, max(1, -(-len(x) // MAX_CHUNK)))
            return np.concatenate([self._run(c) for c in parts])
        session, pool = self._parallel()
        chunks = np.array_split(x, -(-len(x) // chunk_size(len(x), self.streams)))
        futures = [pool.submit(session.run, [self._output], {self._input: c}) for c in chunks]
        return np.concatenate([np.asarray(f.result()[0], np.float32) for f in futures])

    def _run(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        return np.asarray(self.session.run([self._output], {self._input: x})[0], np.float32)

    def _parallel(self) -> tuple[Any, Any]:
        with self._lock:
            if self._single is None:
                from concurrent.futures import ThreadPoolExecutor

                self._single = onnx_session(self.path, "cpu", threads=1)
                self._pool = ThreadPoolExecutor(self.streams, thread_name_prefix="viewvote-onnx")
            return self._single, self._pool


def export_onnx(module: Any, size: int, path: Path) -> str:
    """Export ``module`` to an ONNX file (input ``'input'`` (B, 3, S, S), output ``'logits'``).

    Returns
    -------
    str
        The exporter used: ``'dynamo'`` (torch.export-based), or ``'torchscript'`` when that
        one fails on the module.
    """
    import torch

    BUILD_COUNTS["onnx_export"] += 1
    example = example_input(module, size)
    common: dict[str, Any] = {"input_names": ["input"], "output_names": ["logits"], "opset_version": ONNX_OPSET, "verbose": False}
    scripted = isinstance(module, torch.jit.ScriptModule) or any(isinstance(m, torch.jit.ScriptModule) for m in module.modules())
    try:
        if scripted:  # torch.export cannot capture TorchScript (a user's .pt file)
            raise TypeError("a TorchScript module")
        with quiet_exporters():
            torch.onnx.export(
                module,
                (example,),
                str(path),
                dynamo=True,
                external_data=False,
                dynamic_shapes=({0: torch.export.Dim("batch", min=1)},),
                **common,
            )
        return "dynamo"
    except Exception as exc:  # e.g. data-dependent control flow, or onnxscript missing
        log = logger.info if scripted else logger.warning
        log(
            "torch.export-based ONNX export failed (%s); using the TorchScript exporter",
            str(exc).splitlines()[0] if str(exc) else type(exc).__name__,
        )
    with quiet_exporters():
        torch.onnx.export(
            module, (example,), str(path), dynamo=False, dynamic_axes={"input": {0: "batch"}, "logits": {0: "batch"}}, **common
        )
    return "torchscript"


def onnx_session(path: Path, device: str = "cpu", threads: int | None = None) -> Any:
    """An ONNX Runtime session for ``path``: CUDA provider on a CUDA device when installed, else CPU.

    ``threads`` intra-op threads (default :func:`num_threads`).
    """
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads or num_threads()
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    if os.environ.get("OMP_WAIT_POLICY", "").upper() == OMP_WAIT_POLICY:  # as for torch: no spin-waiting on busy machines
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if device.startswith("cuda"):
        if "CUDAExecutionProvider" in ort.get_available_providers():
            index = int(device.split(":", 1)[1]) if ":" in device else 0
            # no TF32: the artifact is validated against fp32 at 1e-4 (older releases lack the option)
            for cuda_options in ({"device_id": index, "use_tf32": 0}, {"device_id": index}):
                try:
                    return ort.InferenceSession(
                        str(path), options, providers=[("CUDAExecutionProvider", cuda_options), "CPUExecutionProvider"]
                    )
                except Exception as exc:  # an unknown option or a broken CUDA install
                    error = exc
            logger.warning("ONNX Runtime's CUDA provider failed (%s); running on the CPU", error)
        else:
            logger.warning("ONNX Runtime has no CUDAExecutionProvider here (pip install onnxruntime-gpu); running on the CPU")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def build_onnx_runner(module: Any, spec: NetworkSpec, device: str = "cpu", root: Path | None = None) -> OnnxRunner:
    """Export (or load from the cache), validate and wrap ``module`` for ONNX Runtime."""
    key = ArtifactKey.for_module(module, spec, "onnx")
    size = spec.preprocessing.input_size

    def build(folder: Path) -> str:
        with atomic_path(folder / "model.onnx") as tmp:
            exporter = export_onnx(module, size, tmp)
        return exporter

    session, meta = load_or_build(
        key, root or cache_root(), ONNX_FILES, build, lambda folder: onnx_session(folder / "model.onnx", device)
    )
    runner = OnnxRunner(session, spec.preprocessing, key.folder(root or cache_root()) / "model.onnx")
    target = "cuda" if runner.providers[0] == "CUDAExecutionProvider" else "cpu"
    runner.validation = ensure_validated(runner, module, spec, key.folder(root or cache_root()), meta, "fp32", target)
    return runner
