"""OpenVINO on the CPU: convert to IR, compile per batch size, fp32 or bf16.

The module is converted by ``openvino.convert_model`` (traced with an example input, dynamic batch
axis), saved as OpenVINO IR and compiled for the CPU once per batch size met (static shapes, one
stream per core: see :class:`OpenVinoRunner`), with ``INFERENCE_PRECISION_HINT`` ``f32``
(OpenVINO's own default is bf16 on AMX CPUs) or, for ``openvino-bf16``, ``bf16`` where
``OPTIMIZATION_CAPABILITIES`` lists ``BF16`` (else f32, with a logged note).
"""

from __future__ import annotations

import collections
import logging
import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import ViewvoteError
from ...settings import RuntimeName
from ..preprocess import Preprocessing
from ..runners import softmax
from ..spec import NetworkSpec
from .artifacts import BUILD_COUNTS, ArtifactKey, cache_root, example_input, load_or_build, move_atomically, quiet_exporters
from .machine import chunk_size, num_threads
from .validate import ensure_validated

logger = logging.getLogger(__name__)

OPENVINO_FILES = ("model.xml", "model.bin")
"""The files of an OpenVINO artifact (the IR)."""

RUNTIME_OF_PRECISION = {"fp32": RuntimeName.OPENVINO, "bf16": RuntimeName.OPENVINO_BF16, "int8": RuntimeName.OPENVINO_INT8}
"""The runtime a runner of each precision is: bf16 is a compile option of the fp32 IR, int8 a
quantized IR of its own (:mod:`.quantize`) compiled like an fp32 one."""

MAX_COMPILED_BATCHES = 3
"""OpenVINO compiled models kept per runner (one per batch size met, least recently used dropped)."""

_CORE: Any = None
_CORE_LOCK = threading.Lock()


def openvino_core() -> Any:
    """The process's ``openvino.Core`` (created once)."""
    global _CORE
    with _CORE_LOCK:
        if _CORE is None:
            import openvino

            _CORE = openvino.Core()
        return _CORE


def cpu_supports_bf16() -> bool:
    """Whether OpenVINO's CPU plugin lists ``BF16`` in its optimisation capabilities."""
    return "BF16" in openvino_core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")


class OpenVinoRunner:
    """An OpenVINO model (logits out) compiled for the CPU: normalise, infer, softmax.

    Compiled with static shapes, once per batch size met (the last
    :data:`MAX_COMPILED_BATCHES` kept). A batch of at least two images is split into equal
    chunks of at most :data:`MAX_CHUNK` images (the last padded), inferred concurrently on
    ``streams`` CPU streams (data parallel: measured here about 2x the throughput of one
    stream using both cores); a single image runs as one latency-optimised request. ``predict`` is
    thread-safe (it serialises on a lock).

    Parameters
    ----------
    model : openvino.Model
        With a dynamic batch axis.
    preprocessing : Preprocessing
    precision : {'fp32', 'bf16', 'int8'}
    path : Path
        The IR's ``.xml`` file.
    streams : int, optional
        Default :func:`num_threads`; 1 runs every batch as one request.
    layout : {'NCHW', 'NHWC'}
        The model's input layout (files a user brings may take channels last).
    """

    def __init__(
        self,
        model: Any,
        preprocessing: Preprocessing,
        precision: str,
        path: Path,
        streams: int | None = None,
        layout: str = "NCHW",
    ) -> None:
        self.model = model
        self.layout = layout
        self.preprocessing = preprocessing
        self.precision = precision
        self.runtime = RUNTIME_OF_PRECISION[precision]
        self.path = path
        self.streams = streams or num_threads()
        self.validation: dict[str, Any] = {}
        self.auto: dict[str, Any] | None = None  # the measurements, when the auto runtime chose this runner
        self._compiled: collections.OrderedDict[int, _Compiled] = collections.OrderedDict()
        self._lock = threading.Lock()

    def config(self, streams: int) -> dict[str, Any]:
        """The CPU plugin's properties for ``streams`` concurrent streams."""
        config: dict[str, Any] = {
            "INFERENCE_PRECISION_HINT": "bf16" if self.precision == "bf16" else "f32",
            "INFERENCE_NUM_THREADS": num_threads(),
        }
        if streams > 1:
            config["NUM_STREAMS"] = streams
        else:
            config["PERFORMANCE_HINT"] = "LATENCY"
        return config

    def _get(self, batch: int) -> _Compiled:
        if batch in self._compiled:
            self._compiled.move_to_end(batch)
            return self._compiled[batch]
        import openvino

        streams = max(1, min(self.streams, batch))
        chunk = chunk_size(batch, streams)
        size = self.preprocessing.input_size
        model = self.model.clone()
        model.reshape([chunk, 3, size, size] if self.layout == "NCHW" else [chunk, size, size, 3])
        compiled = openvino_core().compile_model(model, "CPU", self.config(streams))
        entry = _Compiled(
            chunk,
            streams,
            compiled.create_infer_request() if streams == 1 else None,
            openvino.AsyncInferQueue(compiled, streams) if streams > 1 else None,
        )
        self._compiled[batch] = entry
        while len(self._compiled) > MAX_COMPILED_BATCHES:
            self._compiled.popitem(last=False)
        return entry

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        return softmax(self.logits(self.preprocessing.normalise(images)))

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """The model's first output for a batch of network input (normalised, in ``layout``)."""
        with self._lock:
            return self._get(len(x)).run(np.ascontiguousarray(x))


@dataclass
class _Compiled:
    """One compiled shape of an :class:`OpenVinoRunner`: a request, or a queue of ``streams``
    requests that the batch's chunks of ``chunk`` images go through."""

    chunk: int
    streams: int
    request: Any
    queue: Any

    def run(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        n = len(x)
        requests = -(-n // self.chunk)
        padded = (
            x if n == self.chunk * requests else np.concatenate([x, np.zeros((self.chunk * requests - n, *x.shape[1:]), x.dtype)])
        )
        outputs: list[Any] = [None] * requests
        if self.request is not None:  # one stream: the chunks one after the other
            for i in range(requests):
                self.request.infer({0: padded[i * self.chunk : (i + 1) * self.chunk]}, share_inputs=True)
                outputs[i] = np.array(self.request.get_output_tensor(0).data, np.float32, copy=True)
            return np.concatenate(outputs)[:n]

        def done(request: Any, index: int) -> None:
            outputs[index] = np.array(request.get_output_tensor(0).data, np.float32, copy=True)

        self.queue.set_callback(done)
        for i in range(requests):
            self.queue.start_async({0: padded[i * self.chunk : (i + 1) * self.chunk]}, userdata=i, share_inputs=True)
        self.queue.wait_all()
        return np.concatenate(outputs)[:n]


def convert_openvino(module: Any, size: int, folder: Path) -> str:
    """Convert ``module`` to OpenVINO IR (``model.xml`` + ``model.bin``, fp32 weights) in ``folder``."""
    import openvino
    import torch

    BUILD_COUNTS["openvino_convert"] += 1
    with quiet_exporters(), torch.no_grad():
        model = openvino.convert_model(module, example_input=example_input(module, size))
    model.reshape([-1, 3, size, size])
    save_openvino_model(model, folder)
    return "openvino.convert_model (traced)"


def save_openvino_model(model: Any, folder: Path) -> None:
    """Write ``model`` as IR (``model.xml`` + ``model.bin``, weights uncompressed) into ``folder``, each file atomically."""
    import openvino

    scratch = Path(tempfile.mkdtemp(prefix=".build-", dir=folder))
    try:
        openvino.save_model(model, str(scratch / "model.xml"), compress_to_fp16=False)
        for name in ("model.bin", "model.xml"):
            move_atomically(scratch / name, folder / name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def read_openvino_model(folder: Path, size: int) -> Any:
    """The IR in ``folder`` (``model.xml`` + ``model.bin``), checked to take (B, 3, size, size) input.

    Raises
    ------
    ViewvoteError
        Another input shape.
    """
    model = openvino_core().read_model(str(folder / "model.xml"), str(folder / "model.bin"))
    shape = model.inputs[0].get_partial_shape()
    if shape.rank.get_length() != 4 or list(shape)[1:] != [3, size, size]:
        raise ViewvoteError(f"{folder / 'model.xml'}: unexpected input shape {shape}")
    return model


def build_openvino_runner(module: Any, spec: NetworkSpec, precision: str = "fp32", root: Path | None = None) -> OpenVinoRunner:
    """Convert (or load from the cache), validate and wrap ``module`` for OpenVINO on the CPU.

    ``precision='bf16'`` falls back to fp32, with a logged note, on CPUs without bf16.
    """
    if precision == "bf16" and not cpu_supports_bf16():
        logger.warning("this CPU has no bf16 support in OpenVINO; %s runs in fp32", spec.name)
        precision = "fp32"
    root = root or cache_root()
    key = ArtifactKey.for_module(module, spec, "openvino")
    size = spec.preprocessing.input_size

    def build(folder: Path) -> str:
        return convert_openvino(module, size, folder)

    model, meta = load_or_build(key, root, OPENVINO_FILES, build, lambda folder: read_openvino_model(folder, size))
    runner = OpenVinoRunner(model, spec.preprocessing, precision, key.folder(root) / "model.xml")
    runner.validation = ensure_validated(runner, module, spec, key.folder(root), meta, precision, "cpu")
    return runner
