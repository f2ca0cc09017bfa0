"""Inference runtimes: torch eager, ONNX Runtime and OpenVINO behind one :class:`Runner` interface.

:func:`make_runner` is the one place where a built torch module (logits out) becomes a
:class:`~viewvote.networks.runners.Runner`. The runtimes (:data:`RUNTIMES`):

``torch``
    :class:`~viewvote.networks.runners.TorchRunner`: channels-last, inference mode.
``onnx``
    The module is exported with ``torch.onnx.export`` (the torch.export-based exporter,
    ``dynamo=True``, opset :data:`ONNX_OPSET`, dynamic batch axis; the TorchScript exporter
    is the fallback for modules that torch.export cannot capture; both gave byte-identical
    files on repeated exports here) and run by ONNX Runtime with intra-op threads = cores,
    no spin-waiting under ``OMP_WAIT_POLICY=PASSIVE``, batches split into one chunk per core
    (see :class:`OnnxRunner`); the ``CUDAExecutionProvider`` (no TF32) when ``device`` is
    CUDA and the provider is installed, else the CPU with a logged warning.
``openvino`` / ``openvino-bf16``
    The module is converted by ``openvino.convert_model`` (traced with an example input,
    dynamic batch axis), saved as OpenVINO IR and compiled for the CPU, once per batch size
    met (static shapes, one stream per core: see :class:`OpenVinoRunner`), with ``INFERENCE_PRECISION_HINT``
    ``f32`` (OpenVINO's own default is bf16 on AMX CPUs) or, for ``openvino-bf16``, ``bf16``
    where ``OPTIMIZATION_CAPABILITIES`` lists ``BF16`` (else f32, with a logged note).
``auto``
    The fastest fp32 runtime for this network on this machine, *measured* once (see
    :func:`pick_runtime`) and remembered in the cache. bf16 is never picked on the CPU:
    it changed the top-1 label of 9 of 420 rendered views (EfficientNet-Lite0) here; ask for
    ``openvino-bf16`` explicitly. On CUDA,
    torch runs with float16 autocast (the usual GPU practice) and competes with ONNX
    Runtime's CUDA provider when that is installed.

Every runner normalises with ``spec.preprocessing.normalise`` before the model and applies
the softmax after it, in numpy (the exported graphs end at the logits, like the module).

Artifacts (ONNX files, OpenVINO IR) are cached under :func:`cache_root`
(``$VIEWVOTE_CACHE/runtimes``, default ``~/.cache/viewvote/runtimes``), one folder per
:class:`ArtifactKey`: network name, ``spec.weights_id``, a SHA-256 of the state dict (so a
``--weights`` file gets its own artifact), the input shape, the runtime and the versions of
the libraries that wrote it. A folder holds the model file(s), ``meta.json`` (written last,
with the SHA-256 of every file: a missing, partial or corrupt artifact is rebuilt) and one
``validation-<precision>-<target>.json`` per precision and target device. Each file is
written atomically, and a build holds ``<folder>.lock`` so that concurrent processes build
once. When an artifact is first built (or met without a validation record)
it is validated against torch eager on :func:`validation_images`: top-1 agreement and the
largest absolute probability difference are logged and stored; beyond the tolerance
(:data:`FP32_TOLERANCE`, :data:`BF16_TOLERANCE`) :class:`ArtifactValidationError` is raised.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import importlib.util
import json
import logging
import os
import platform
import shutil
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import SettingsError, ViewvoteError
from ..._files import atomic_path, write_json_atomic
from ..preprocess import Preprocessing
from ..runners import Runner, TorchRunner

logger = logging.getLogger(__name__)

RUNTIMES = ("auto", "torch", "onnx", "openvino", "openvino-bf16")
"""Names accepted by :func:`make_runner` (and ``--runtime``)."""

FP32_TOLERANCE = 1e-4
"""Largest absolute probability difference from torch eager accepted for an fp32 artifact."""

BF16_TOLERANCE = 0.1
"""Likewise for bf16 inference (it changed 2% of the top-1 labels of real rendered views here)."""

ONNX_OPSET = 18
FORMAT_VERSION = 1
"""Bumped when the artifact layout or export settings change: old artifacts are then ignored."""

AUTO_BATCH = 8
"""Batch size that :func:`pick_runtime` times."""

MAX_CHUNK = 4
"""Most images per request when a CPU batch is split across cores (small chunks keep the
activations in cache: at batch 32, chunks of 4 ran up to 1.2x faster than chunks of 16 here)."""

MAX_COMPILED_BATCHES = 3
"""OpenVINO compiled models kept per runner (one per batch size met, least recently used dropped)."""

BUILD_COUNTS: collections.Counter[str] = collections.Counter()
"""How often this process exported (``'onnx_export'``), converted (``'openvino_convert'``),
loaded from the cache (``'cache_hit'``), rebuilt a corrupt artifact (``'rebuilt'``),
validated (``'validation'``) and timed runtimes (``'auto_measure'``)."""


class RuntimeUnavailableError(ViewvoteError):
    """The packages a runtime needs are not installed."""


class ArtifactValidationError(ViewvoteError):
    """An exported or compiled model disagrees with torch eager beyond the tolerance."""


_REQUIREMENTS = {  # runtime family: (modules, pip packages)
    "onnx": (("onnxruntime", "onnx"), "onnxruntime onnx onnxscript"),
    "openvino": (("openvino",), "openvino"),
}


# --------------------------------------------------------------------------------------- entry point


def make_runner(module: Any, spec: Any, runtime: str = "torch", device: str = "cpu", *,
                cache_dir: str | os.PathLike[str] | None = None) -> Runner:
    """Wrap ``module`` (a torch classifier returning logits) for ``runtime``.

    Parameters
    ----------
    module : torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits.
    spec : NetworkSpec
        Gives the name, weights id and preprocessing (input size, normalisation).
    runtime : str
        One of :data:`RUNTIMES`.
    device : str
        ``'cpu'`` or a CUDA device; OpenVINO always runs on the CPU.
    cache_dir : path, optional
        Artifact cache; default :func:`cache_root`.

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
    if name == "auto":
        return pick_runtime(module, spec, device, root)
    return _build(name, module, spec, device, root)


def normalise_runtime(runtime: str) -> str:
    """``runtime`` in its canonical spelling; :class:`SettingsError` listing the choices if unknown."""
    key = str(runtime).strip().lower().replace("_", "-")
    if key not in RUNTIMES:
        raise SettingsError(f"unknown runtime {runtime!r}; use one of {', '.join(RUNTIMES)}")
    return key


def available_runtimes() -> list[str]:
    """The runtimes whose packages are installed (``auto`` and ``torch`` always are)."""
    return [r for r in RUNTIMES if r in ("auto", "torch") or _missing(_family(r)) is None]


def cache_root() -> Path:
    """``$VIEWVOTE_CACHE/runtimes``; ``~/.cache/viewvote/runtimes`` when the variable is unset."""
    base = os.environ.get("VIEWVOTE_CACHE") or os.path.join("~", ".cache", "viewvote")
    return Path(base).expanduser() / "runtimes"


def _build(name: str, module: Any, spec: Any, device: str, root: Path) -> Runner:
    """The runner of one concrete runtime (not ``auto``)."""
    if name == "torch":
        runner = TorchRunner(module, spec.preprocessing, device)
        runner.runtime = "torch"  # type: ignore[attr-defined]
        return runner
    _require(_family(name))
    if name == "onnx":
        return build_onnx_runner(module, spec, device, root)
    precision = "bf16" if name == "openvino-bf16" else "fp32"
    if device.startswith("cuda"):
        logger.info("OpenVINO runs %s on the CPU (its GPU plugin is for Intel GPUs)", spec.name)
    return build_openvino_runner(module, spec, precision, root)


def _family(runtime: str) -> str:
    return "openvino" if runtime.startswith("openvino") else runtime


def _missing(family: str) -> str | None:
    """pip packages to install for ``family``, or None when all are importable."""
    modules, packages = _REQUIREMENTS[family]
    return None if all(importlib.util.find_spec(m) is not None for m in modules) else packages


def _require(family: str) -> None:
    packages = _missing(family)
    if packages:
        raise RuntimeUnavailableError(f"runtime {family!r} needs packages that are not installed: pip install {packages}"
                                      f" (or pip install 'viewvote[{family}]')")


# --------------------------------------------------------------------------------------- small helpers


def softmax(logits: NDArray[np.floating]) -> NDArray[np.float32]:
    """Row-wise softmax in float32, stable for large logits."""
    z = np.asarray(logits, np.float32)
    z = z - z.max(axis=1, keepdims=True)
    np.exp(z, out=z)
    z /= z.sum(axis=1, keepdims=True)
    return z


def num_threads() -> int:
    """Threads for the runtimes: ``$VIEWVOTE_THREADS``, else the cores this process may use."""
    if os.environ.get("VIEWVOTE_THREADS"):
        return max(1, int(os.environ["VIEWVOTE_THREADS"]))
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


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


def state_dict_sha256(module: Any) -> str:
    """SHA-256 of a module's state dict (names, dtypes, shapes and values; memory layout ignored)."""
    import torch

    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        t = tensor.detach().to("cpu").contiguous()
        digest.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        if t.numel():
            digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _versions(family: str) -> dict[str, str]:
    import torch

    versions = {"torch": torch.__version__.split("+")[0]}
    if family == "openvino":
        import openvino

        versions["openvino"] = openvino.__version__.split("-")[0]
    return versions


# --------------------------------------------------------------------------------------- artifacts


@dataclass(frozen=True)
class ArtifactKey:
    """What an exported artifact depends on; its digest names the cache folder.

    Attributes
    ----------
    network : str
    architecture : str
        The module's class (``module.qualname``).
    weights_id : str
        ``spec.weights_id``.
    state_sha256 : str
        :func:`state_dict_sha256` of the module.
    input_shape : tuple of int
        Network input (S, S, 3); the batch axis is dynamic.
    runtime : {'onnx', 'openvino'}
        OpenVINO's fp32 and bf16 share the IR (precision is a compile option); their
        validation records are separate.
    versions : tuple of (str, str)
        Library versions that wrote it.
    format_version : int
    """

    network: str
    architecture: str
    weights_id: str
    state_sha256: str
    input_shape: tuple[int, int, int]
    runtime: str
    versions: tuple[tuple[str, str], ...]
    format_version: int = FORMAT_VERSION

    @classmethod
    def for_module(cls, module: Any, spec: Any, runtime: str) -> ArtifactKey:
        size = spec.preprocessing.input_size
        architecture = f"{type(module).__module__}.{type(module).__qualname__}"
        return cls(spec.name, architecture, spec.weights_id, state_dict_sha256(module), (size, size, 3), runtime,
                   tuple(sorted(_versions(runtime).items())))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["input_shape"] = list(self.input_shape)
        d["versions"] = dict(self.versions)
        return d

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def folder(self, root: Path) -> Path:
        return root / _safe(self.network) / f"{self.runtime}-{self.digest[:20]}"


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def load_or_build(key: ArtifactKey, root: Path, files: tuple[str, ...], build: Callable[[Path], str],
                  load: Callable[[Path], Any]) -> tuple[Any, dict[str, Any]]:
    """Load the cached artifact of ``key``, or (re)build it when missing, partial or corrupt.

    Parameters
    ----------
    key : ArtifactKey
    root : Path
        Cache root.
    files : tuple of str
        The artifact's file names inside its folder.
    build : callable
        ``build(folder) -> exporter name``; writes ``files`` into the folder, each atomically.
    load : callable
        ``load(folder) -> object`` (a session or model); raises on a bad file.

    Returns
    -------
    object, dict
        What ``load`` returned and the artifact's metadata (``meta.json``).
    """
    folder = key.folder(root)
    with _build_lock(folder):  # another process building the same artifact: wait, then load its result
        meta = _verified_meta(folder, key, files)
        if meta is not None:
            try:
                loaded = load(folder)
            except Exception as exc:  # noqa: BLE001 - a file that hashes right but does not load: rebuild it too
                logger.warning("cached %s artifact in %s does not load (%s); rebuilding", key.runtime, folder, exc)
            else:
                BUILD_COUNTS["cache_hit"] += 1
                logger.info("%s: loaded the cached %s artifact from %s", key.network, key.runtime, folder)
                return loaded, meta
        if folder.exists():
            BUILD_COUNTS["rebuilt"] += 1
            _clear(folder)
        folder.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        exporter = build(folder)
        meta = {"key": key.to_dict(), "digest": key.digest, "exporter": exporter,
                "build_s": round(time.perf_counter() - start, 3), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "files": {name: _file_sha256(folder / name) for name in files}}
        meta["sha256"] = _combined_sha(meta["files"])
        write_json_atomic(folder / "meta.json", meta)  # last: the artifact is complete once this exists
    logger.info("%s: built the %s artifact in %.1f s (%s) at %s", key.network, key.runtime, meta["build_s"], exporter, folder)
    return load(folder), meta


@contextlib.contextmanager
def _build_lock(folder: Path) -> Iterator[None]:
    """An exclusive lock on ``<folder>.lock`` (POSIX ``flock``; no lock where that is missing)."""
    try:
        import fcntl
    except ImportError:  # Windows
        yield
        return
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.with_name(folder.name + ".lock"), "a+b") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _combined_sha(files: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()


def _verified_meta(folder: Path, key: ArtifactKey, files: tuple[str, ...]) -> dict[str, Any] | None:
    """The folder's metadata when it is complete and every file matches its recorded hash."""
    meta = _read_json(folder / "meta.json")
    if meta is None:
        if folder.exists() and any(folder.iterdir()):
            logger.warning("incomplete cached %s artifact in %s (no readable meta.json); rebuilding", key.runtime, folder)
        return None
    recorded = meta.get("files")
    if meta.get("digest") != key.digest or not isinstance(recorded, dict) or set(recorded) != set(files):
        logger.warning("cached %s artifact in %s does not match its key; rebuilding", key.runtime, folder)
        return None
    for name in files:
        path = folder / name
        if not path.is_file() or _file_sha256(path) != recorded[name]:
            logger.warning("cached %s artifact file %s is missing or corrupt; rebuilding", key.runtime, path)
            return None
    return meta


def _clear(folder: Path) -> None:
    for entry in folder.iterdir():
        if entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)


def _move_atomically(source: Path, target: Path) -> None:
    with atomic_path(target) as tmp:
        os.replace(source, tmp)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the exporters' deprecation and tracer warnings and their INFO logging."""
    chatty = [logging.getLogger(name) for name in ("onnxscript", "onnx_ir", "torch.onnx", "torch.export")]
    levels = [log.level for log in chatty]
    try:
        for log in chatty:
            log.setLevel(max(log.getEffectiveLevel(), logging.WARNING))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for log, level in zip(chatty, levels):
            log.setLevel(level)


def _example_input(module: Any, size: int) -> Any:
    """A (2, 3, S, S) zero batch on the module's device (size 2: torch.export specialises size-1 axes)."""
    import torch

    param = next(iter(module.parameters()), None)
    return torch.zeros(2, 3, size, size, device=param.device if param is not None else "cpu")


# --------------------------------------------------------------------------------------- validation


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
    return {"n": len(reference), "top1_agreement": float(agree.mean()), "max_abs_prob_diff": max_diff,
            "tolerance": tolerance, "passed": bool(max_diff <= tolerance and agree[decisive].all())}


def validate(runner: Runner, module: Any, spec: Any, precision: str) -> dict[str, Any]:
    """Compare ``runner`` with torch eager on :func:`validation_images`, at batch 4 and batch 1."""
    BUILD_COUNTS["validation"] += 1
    images = validation_images(spec.preprocessing.input_size)
    reference = torch_reference(module, spec.preprocessing, images)
    candidate = np.concatenate([runner.predict(images), runner.predict(images[:1])])
    tolerance = BF16_TOLERANCE if precision == "bf16" else FP32_TOLERANCE
    return compare(np.concatenate([reference, reference[:1]]), candidate, tolerance)


def ensure_validated(runner: Runner, module: Any, spec: Any, folder: Path, meta: dict[str, Any], precision: str,
                     target: str) -> dict[str, Any]:
    """The artifact's validation record for ``precision`` on ``target``, validating now if there is none.

    Raises
    ------
    ArtifactValidationError
        The runner disagrees with torch eager beyond the tolerance.
    """
    path = folder / f"validation-{precision}-{target}.json"
    record = _read_json(path)
    if not (record and record.get("artifact_sha256") == meta["sha256"] and record.get("passed")):
        start = time.perf_counter()
        record = {"network": spec.name, "runtime": meta["key"]["runtime"], "precision": precision, "target": target,
                  "artifact_sha256": meta["sha256"], **validate(runner, module, spec, precision),
                  "seconds": 0.0, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        record["seconds"] = round(time.perf_counter() - start, 3)
        write_json_atomic(path, record)
        log = logger.info if record["passed"] else logger.error
        log("%s %s %s on %s vs torch eager: top-1 agreement %.3f, max abs probability difference %.2e (tolerance %.0e)",
            spec.name, record["runtime"], precision, target, record["top1_agreement"], record["max_abs_prob_diff"],
            record["tolerance"])
    if not record["passed"]:
        raise ArtifactValidationError(
            f"{spec.name}: the {record['runtime']} {precision} model disagrees with torch eager "
            f"(top-1 agreement {record['top1_agreement']:.3f}, max abs probability difference "
            f"{record['max_abs_prob_diff']:.2e} > tolerance {record['tolerance']:.0e}); see {path}; use --runtime torch")
    return record


# --------------------------------------------------------------------------------------- ONNX Runtime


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

    runtime = "onnx"
    precision = "fp32"

    def __init__(self, session: Any, preprocessing: Preprocessing, path: Path, streams: int | None = None) -> None:
        self.session = session
        self.preprocessing = preprocessing
        self.path = path
        self.providers = list(session.get_providers())
        on_cpu = self.providers[0] == "CPUExecutionProvider"
        self.streams = (streams or num_threads()) if on_cpu else 1
        self._input = session.get_inputs()[0].name
        self._output = session.get_outputs()[0].name
        self._single: Any = None  # the single-threaded session for chunks, made on first use
        self._pool: Any = None
        self._lock = threading.Lock()
        self.validation: dict[str, Any] = {}

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        x = self.preprocessing.normalise(images)
        if self.streams < 2 or len(x) < 2:
            (logits,) = self.session.run([self._output], {self._input: x})
        else:
            session, pool = self._parallel()
            chunks = np.array_split(x, -(-len(x) // _chunk_size(len(x), self.streams)))
            futures = [pool.submit(session.run, [self._output], {self._input: c}) for c in chunks]
            logits = np.concatenate([f.result()[0] for f in futures])
        return softmax(logits)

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
    example = _example_input(module, size)
    common = {"input_names": ["input"], "output_names": ["logits"], "opset_version": ONNX_OPSET, "verbose": False}
    try:
        with _quiet():
            torch.onnx.export(module, (example,), str(path), dynamo=True, external_data=False,
                              dynamic_shapes=({0: torch.export.Dim("batch", min=1)},), **common)
        return "dynamo"
    except Exception as exc:  # noqa: BLE001 - e.g. data-dependent control flow, or onnxscript missing
        logger.warning("torch.export-based ONNX export failed (%s); using the TorchScript exporter",
                       str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    with _quiet():
        torch.onnx.export(module, (example,), str(path), dynamo=False,
                          dynamic_axes={"input": {0: "batch"}, "logits": {0: "batch"}}, **common)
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
    if os.environ.get("OMP_WAIT_POLICY", "").upper() == "PASSIVE":  # as for torch: no spin-waiting on busy machines
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if device.startswith("cuda"):
        if "CUDAExecutionProvider" in ort.get_available_providers():
            index = int(device.split(":", 1)[1]) if ":" in device else 0
            # no TF32: the artifact is validated against fp32 at 1e-4 (older releases lack the option)
            for cuda_options in ({"device_id": index, "use_tf32": 0}, {"device_id": index}):
                try:
                    return ort.InferenceSession(str(path), options,
                                                providers=[("CUDAExecutionProvider", cuda_options), "CPUExecutionProvider"])
                except Exception as exc:  # noqa: BLE001 - an unknown option or a broken CUDA install
                    error = exc
            logger.warning("ONNX Runtime's CUDA provider failed (%s); running on the CPU", error)
        else:
            logger.warning("ONNX Runtime has no CUDAExecutionProvider here (pip install onnxruntime-gpu); running on the CPU")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def build_onnx_runner(module: Any, spec: Any, device: str = "cpu", root: Path | None = None) -> OnnxRunner:
    """Export (or load from the cache), validate and wrap ``module`` for ONNX Runtime."""
    key = ArtifactKey.for_module(module, spec, "onnx")
    size = spec.preprocessing.input_size

    def build(folder: Path) -> str:
        with atomic_path(folder / "model.onnx") as tmp:
            return export_onnx(module, size, tmp)

    session, meta = load_or_build(key, root or cache_root(), ("model.onnx",), build,
                                  lambda folder: onnx_session(folder / "model.onnx", device))
    runner = OnnxRunner(session, spec.preprocessing, key.folder(root or cache_root()) / "model.onnx")
    target = "cuda" if runner.providers[0] == "CUDAExecutionProvider" else "cpu"
    runner.validation = ensure_validated(runner, module, spec, key.folder(root or cache_root()), meta, "fp32", target)
    return runner


# --------------------------------------------------------------------------------------- OpenVINO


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
    precision : {'fp32', 'bf16'}
    path : Path
        The IR's ``.xml`` file.
    streams : int, optional
        Default :func:`num_threads`; 1 runs every batch as one request.
    """

    def __init__(self, model: Any, preprocessing: Preprocessing, precision: str, path: Path,
                 streams: int | None = None) -> None:
        self.model = model
        self.preprocessing = preprocessing
        self.precision = precision
        self.runtime = "openvino-bf16" if precision == "bf16" else "openvino"
        self.path = path
        self.streams = streams or num_threads()
        self.validation: dict[str, Any] = {}
        self._compiled: collections.OrderedDict[int, _Compiled] = collections.OrderedDict()
        self._lock = threading.Lock()

    def config(self, streams: int) -> dict[str, Any]:
        """The CPU plugin's properties for ``streams`` concurrent streams."""
        config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": "bf16" if self.precision == "bf16" else "f32",
                                  "INFERENCE_NUM_THREADS": num_threads()}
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
        chunk = _chunk_size(batch, streams)
        size = self.preprocessing.input_size
        model = self.model.clone()
        model.reshape([chunk, 3, size, size])
        compiled = openvino_core().compile_model(model, "CPU", self.config(streams))
        entry = _Compiled(chunk, streams, compiled.create_infer_request() if streams == 1 else None,
                          openvino.AsyncInferQueue(compiled, streams) if streams > 1 else None)
        self._compiled[batch] = entry
        while len(self._compiled) > MAX_COMPILED_BATCHES:
            self._compiled.popitem(last=False)
        return entry

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        x = self.preprocessing.normalise(images)
        with self._lock:
            entry = self._get(len(x))
            logits = entry.run(x)
        return softmax(logits)


def _chunk_size(batch: int, streams: int) -> int:
    """Images per request: the batch shared by the streams, at most :data:`MAX_CHUNK`."""
    return max(1, min(-(-batch // max(1, streams)), MAX_CHUNK))


@dataclass
class _Compiled:
    """One compiled shape of an :class:`OpenVinoRunner`: a request, or a queue of ``streams``
    requests that the batch's chunks of ``chunk`` images go through."""

    chunk: int
    streams: int
    request: Any
    queue: Any

    def run(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        if self.request is not None:
            self.request.infer({0: x}, share_inputs=True)
            return np.array(self.request.get_output_tensor(0).data, np.float32, copy=True)
        n = len(x)
        requests = -(-n // self.chunk)
        padded = x if n == self.chunk * requests else np.concatenate(
            [x, np.zeros((self.chunk * requests - n, *x.shape[1:]), x.dtype)])
        outputs: list[Any] = [None] * requests

        def done(request: Any, index: int) -> None:
            outputs[index] = np.array(request.get_output_tensor(0).data, np.float32, copy=True)

        self.queue.set_callback(done)
        for i in range(requests):
            self.queue.start_async({0: padded[i * self.chunk:(i + 1) * self.chunk]}, userdata=i, share_inputs=True)
        self.queue.wait_all()
        return np.concatenate(outputs)[:n]


def convert_openvino(module: Any, size: int, folder: Path) -> str:
    """Convert ``module`` to OpenVINO IR (``model.xml`` + ``model.bin``, fp32 weights) in ``folder``."""
    import openvino
    import torch

    BUILD_COUNTS["openvino_convert"] += 1
    with _quiet(), torch.no_grad():
        model = openvino.convert_model(module, example_input=_example_input(module, size))
    model.reshape([-1, 3, size, size])
    scratch = Path(tempfile.mkdtemp(prefix=".build-", dir=folder))
    try:
        openvino.save_model(model, str(scratch / "model.xml"), compress_to_fp16=False)
        for name in ("model.bin", "model.xml"):
            _move_atomically(scratch / name, folder / name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return "openvino.convert_model (traced)"


def build_openvino_runner(module: Any, spec: Any, precision: str = "fp32", root: Path | None = None) -> OpenVinoRunner:
    """Convert (or load from the cache), validate and wrap ``module`` for OpenVINO on the CPU.

    ``precision='bf16'`` falls back to fp32, with a logged note, on CPUs without bf16.
    """
    if precision == "bf16" and not cpu_supports_bf16():
        logger.warning("this CPU has no bf16 support in OpenVINO; %s runs in fp32", spec.name)
        precision = "fp32"
    root = root or cache_root()
    key = ArtifactKey.for_module(module, spec, "openvino")
    size = spec.preprocessing.input_size

    def load(folder: Path) -> Any:
        model = openvino_core().read_model(str(folder / "model.xml"), str(folder / "model.bin"))
        shape = model.inputs[0].get_partial_shape()
        if shape.rank.get_length() != 4 or list(shape)[1:] != [3, size, size]:
            raise ValueError(f"unexpected input shape {shape}")
        return model

    model, meta = load_or_build(key, root, ("model.xml", "model.bin"), lambda folder: convert_openvino(module, size, folder), load)
    runner = OpenVinoRunner(model, spec.preprocessing, precision, key.folder(root) / "model.xml")
    runner.validation = ensure_validated(runner, module, spec, key.folder(root), meta, precision, "cpu")
    return runner


# --------------------------------------------------------------------------------------- auto


def auto_candidates(device: str) -> list[str]:
    """Runtimes ``auto`` chooses among on ``device`` (installed ones, fp32 on the CPU).

    On CUDA: ``'torch'`` (float16 autocast) and ``'onnx'`` when ONNX Runtime's CUDA provider
    is installed. On the CPU: ``'torch'``, ``'onnx'`` and ``'openvino'``, as installed.
    """
    if device.startswith("cuda"):
        candidates = ["torch"]
        if _missing("onnx") is None:
            import onnxruntime as ort

            if "CUDAExecutionProvider" in ort.get_available_providers():
                candidates.append("onnx")
        return candidates
    return [r for r in ("onnx", "openvino", "torch") if r == "torch" or _missing(_family(r)) is None]


def _candidate_runner(name: str, module: Any, spec: Any, device: str, root: Path) -> Runner:
    if name == "torch" and device.startswith("cuda"):
        runner = TorchRunner(module, spec.preprocessing, device, half=True)
        runner.runtime = "torch"  # type: ignore[attr-defined]
        return runner
    return _build(name, module, spec, device, root)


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


def pick_runtime(module: Any, spec: Any, device: str = "cpu", root: Path | None = None) -> Runner:
    """The runner of the fastest runtime in :func:`auto_candidates` for this network here.

    The first call on a machine times each candidate on a batch of :data:`AUTO_BATCH` images
    at the network's input size (:func:`time_runner`; this builds and caches every
    candidate's artifact) and stores the result in ``<cache>/auto/``, keyed by network,
    input size, :func:`machine_id`, device and the candidates; later calls build only the
    winner. The runner's ``auto`` attribute holds the record.
    """
    root = root or cache_root()
    candidates = auto_candidates(device)
    size = spec.preprocessing.input_size
    ident = {"network": spec.name, "input_shape": [size, size, 3], "machine": machine_id(device),
             "device": device.split(":")[0], "candidates": candidates, "batch": AUTO_BATCH, "format_version": FORMAT_VERSION}
    digest = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]
    path = root / "auto" / f"{_safe(spec.name)}-{size}-{digest}.json"
    record = _read_json(path)
    runner: Runner | None = None
    if record and record.get("choice") in candidates:
        try:
            runner = _candidate_runner(record["choice"], module, spec, device, root)
        except Exception as exc:  # noqa: BLE001 - e.g. other weights whose export fails validation: measure again
            logger.warning("auto: the remembered choice %s does not build for %s (%s); measuring again",
                           record["choice"], spec.name, exc)
    if runner is None:
        runner, record = _measure(module, spec, device, root, candidates, ident)
        write_json_atomic(path, record)
    logger.info("auto runtime for %s on %s: %s (images/s at batch %d: %s)", spec.name, ident["machine"], record["choice"],
                AUTO_BATCH, record["images_per_s"])
    runner.auto = record  # type: ignore[attr-defined]
    return runner


def _measure(module: Any, spec: Any, device: str, root: Path, candidates: list[str],
             ident: dict[str, Any]) -> tuple[Runner, dict[str, Any]]:
    """Build and time every candidate; the fastest runner and the record of all speeds."""
    BUILD_COUNTS["auto_measure"] += 1
    best: tuple[float, str, Runner] | None = None
    speeds: dict[str, float] = {}
    failures: dict[str, str] = {}
    for name in candidates:  # torch last: its runner switches the module to channels-last in place
        try:
            runner = _candidate_runner(name, module, spec, device, root)
        except Exception as exc:
            if name == "torch":
                raise
            failures[name] = str(exc)
            logger.warning("auto: %s is not usable for %s: %s", name, spec.name, exc)
            continue
        speeds[name] = round(time_runner(runner, spec.preprocessing.input_size), 3)
        if best is None or speeds[name] > best[0]:
            best = (speeds[name], name, runner)
    assert best is not None  # torch always builds
    record = {**ident, "choice": best[1], "images_per_s": speeds, "failures": failures,
              "measured": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    return best[2], record
