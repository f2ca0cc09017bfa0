"""The cache of exported models (ONNX files, OpenVINO IR): keys, verified loading, build locks.

Artifacts live under :func:`cache_root` (``$VIEWVOTE_CACHE/runtimes``, default
``~/.cache/viewvote/runtimes``), one folder per :class:`ArtifactKey`: network name,
``spec.weights_id``, a SHA-256 of the state dict (so a weights file of one's own gets its own
artifact), the input shape, the runtime and the versions of the libraries that wrote it. A folder
holds the model file(s), ``meta.json`` (written last, with the SHA-256 of every file: a missing,
partial or corrupt artifact is rebuilt) and the validation records of :mod:`.validate`. Each file
is written atomically, and a build holds ``<folder>.lock`` so that concurrent processes build once.
"""

from __future__ import annotations

import collections
import contextlib
import contextvars
import hashlib
import json
import logging
import os
import shutil
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ..._files import atomic_path, cache_dir, file_sha256, write_json_atomic
from ...settings import ONE_TIME_STAGE, ProgressCallback, RuntimeName
from ..spec import NetworkSpec

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1
"""Bumped when the artifact layout or export settings change: old artifacts are then ignored."""


BUILD_COUNTS: collections.Counter[str] = collections.Counter()
"""How often this process exported (``'onnx_export'``), converted (``'openvino_convert'``),
loaded from the cache (``'cache_hit'``), rebuilt a corrupt artifact (``'rebuilt'``),
validated (``'validation'``) and timed runtimes (``'auto_measure'``)."""


BUILD_PROGRESS: contextvars.ContextVar[ProgressCallback | None] = contextvars.ContextVar("viewvote_build_progress", default=None)
"""Where the one-time preparation of an artifact is announced (``progress(stage, 0, 1)`` before,
``(stage, 1, 1)`` after): set by :func:`~viewvote.networks.runtimes.make_runner` from its caller's
progress callback, so the terminal says why the first use of a network takes seconds."""

RUNTIME_NAMES = {"onnx": "ONNX Runtime", "openvino": "OpenVINO"}
"""How the runtime families are named in messages."""


@contextlib.contextmanager
def build_notice(stage: str) -> Iterator[None]:
    """Announce ``stage`` through :data:`BUILD_PROGRESS` (if set) while the block runs."""
    progress = BUILD_PROGRESS.get()
    if progress is not None:
        progress(stage, 0, 1)
    yield
    if progress is not None:
        progress(stage, 1, 1)


def cache_root() -> Path:
    """``$VIEWVOTE_CACHE/runtimes``; ``~/.cache/viewvote/runtimes`` when the variable is unset."""
    return cache_dir("runtimes")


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


def read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def library_versions(family: str) -> dict[str, str]:
    import torch

    versions = {"torch": torch.__version__.split("+")[0]}
    if family == RuntimeName.OPENVINO:
        import openvino

        versions["openvino"] = openvino.__version__.split("-")[0]
    return versions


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
    def for_module(cls, module: Any, spec: NetworkSpec, runtime: str) -> ArtifactKey:
        size = spec.preprocessing.input_size
        architecture = f"{type(module).__module__}.{type(module).__qualname__}"
        return cls(
            spec.name,
            architecture,
            spec.weights_id,
            state_dict_sha256(module),
            (size, size, 3),
            runtime,
            tuple(sorted(library_versions(runtime).items())),
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["input_shape"] = list(self.input_shape)
        d["versions"] = dict(self.versions)
        return d

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def folder(self, root: Path) -> Path:
        return root / safe_name(self.network) / f"{self.runtime}-{self.digest[:20]}"


def safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def load_or_build(
    key: ArtifactKey, root: Path, files: tuple[str, ...], build: Callable[[Path], str], load: Callable[[Path], Any]
) -> tuple[Any, dict[str, Any]]:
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
        meta = verified_meta(folder, key, files)
        if meta is not None:
            try:
                loaded = load(folder)
            except Exception as exc:  # a file that hashes right but does not load: rebuild it too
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
        with build_notice(f"preparing {key.network} for {RUNTIME_NAMES.get(key.runtime, key.runtime)}{ONE_TIME_STAGE}"):
            exporter = build(folder)
        meta = {
            "key": key.to_dict(),
            "digest": key.digest,
            "exporter": exporter,
            "build_s": round(time.perf_counter() - start, 3),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "files": {name: file_sha256(folder / name) for name in files},
        }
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


def verified_meta(folder: Path, key: ArtifactKey | None, files: tuple[str, ...]) -> dict[str, Any] | None:
    """The folder's metadata when it is complete and every file matches its recorded hash.

    With ``key``, the metadata must also be that key's (its digest); None skips that check (a
    folder found through :mod:`.prepared`'s index, whose key was checked there).
    """
    what = key.runtime if key is not None else "runtime"
    meta = read_json(folder / "meta.json")
    if meta is None:
        if folder.exists() and any(folder.iterdir()):
            logger.warning("incomplete cached %s artifact in %s (no readable meta.json); rebuilding", what, folder)
        return None
    recorded = meta.get("files")
    if (key is not None and meta.get("digest") != key.digest) or not isinstance(recorded, dict) or set(recorded) != set(files):
        logger.warning("cached %s artifact in %s does not match its key; rebuilding", what, folder)
        return None
    for name in files:
        path = folder / name
        if not path.is_file() or file_sha256(path) != recorded[name]:
            logger.warning("cached %s artifact file %s is missing or corrupt; rebuilding", what, path)
            return None
    return meta


def _clear(folder: Path) -> None:
    for entry in folder.iterdir():
        if entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)


def move_atomically(source: Path, target: Path) -> None:
    with atomic_path(target) as tmp:
        os.replace(source, tmp)


@contextlib.contextmanager
def quiet_exporters() -> Iterator[None]:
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
        for log, level in zip(chatty, levels, strict=True):
            log.setLevel(level)


def example_input(module: Any, size: int) -> Any:
    """A (2, 3, S, S) zero batch on the module's device (size 2: torch.export specialises size-1 axes)."""
    import torch

    param = next(iter(module.parameters()), None)
    return torch.zeros(2, 3, size, size, device=param.device if param is not None else "cpu")
