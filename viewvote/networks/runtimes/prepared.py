"""Prepared runners: a validated artifact found again by a later process, without torch.

The long way to a runner builds the torch module, hashes its state dict for the
:class:`~.artifacts.ArtifactKey` and verifies the artifact: about 4 s of imports and hashing
before the first view. Once an exported runner has been built and validated, a small *index*
record remembers where its artifact is, under a key that can be computed without importing
torch (:func:`prepared_key`: the network, its weights id and a fingerprint of the weights file,
the input size, the runtime and device, and the installed versions of the libraries that made
the artifact). A later process that finds the record checks the artifact's files against their
recorded hashes and its validation record, and loads the model straight into ONNX Runtime or
OpenVINO. Anything that does not match sends it the long way.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import logging
import os
from pathlib import Path
from typing import Any

from ..._files import write_json_atomic
from ...errors import ViewvoteError
from ...settings import RuntimeName
from ..spec import NetworkSpec
from .artifacts import BUILD_COUNTS, FORMAT_VERSION, read_json, safe_name, verified_meta
from .machine import family
from .onnx import ONNX_FILES, OnnxRunner, onnx_session
from .openvino import OPENVINO_FILES, OpenVinoRunner, read_openvino_model

logger = logging.getLogger(__name__)

PreparedRunner = OnnxRunner | OpenVinoRunner
"""The runners an index record can bring back."""

_RUNTIME_DISTRIBUTIONS = {"onnx": ("onnxruntime", "onnx"), "openvino": ("openvino",)}
"""The distributions whose versions an artifact of a runtime family depends on (besides torch)."""


def distribution_version(name: str) -> str | None:
    """The installed version of distribution ``name`` (from its metadata, nothing imported), or None."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def weights_fingerprint(spec: NetworkSpec, weights: str | os.PathLike[str] | None) -> dict[str, Any] | None:
    """What identifies the weights without reading them, or None when that is not known cheaply.

    A weights file given by path: its absolute path, size and modification time (ns). A model
    card's file: its hash. The weights a pip package ships: the package and its version. Other sources (downloads into a
    library's cache) return None, so their runners are always built the long way.
    """
    if weights is not None:
        path = Path(weights).resolve()
        try:
            stat = path.stat()
        except OSError:
            return None
        return {"file": str(path), "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}
    if spec.weights.digest is not None:  # a model card's file, hashed when the card was read
        return {"sha256": spec.weights.digest}
    if spec.weights.package is not None:
        version = distribution_version(spec.weights.package)
        return {"package": spec.weights.package, "version": version} if version is not None else None
    return None


def prepared_key(spec: NetworkSpec, weights: str | os.PathLike[str] | None, runtime: str, device: str) -> dict[str, Any] | None:
    """The index key of ``spec``'s runner for ``runtime`` on ``device``, or None when it has none.

    Parameters
    ----------
    spec : NetworkSpec
    weights : path, optional
        A weights file instead of the network's own.
    runtime : str
        A canonical runtime name other than ``'auto'`` and ``'torch'``.
    device : str
    """
    fingerprint = weights_fingerprint(spec, weights)
    if fingerprint is None or family(runtime) not in _RUNTIME_DISTRIBUTIONS:
        return None
    libraries = ("viewvote", "torch", spec.source, *_RUNTIME_DISTRIBUTIONS[family(runtime)])
    if runtime == RuntimeName.OPENVINO_INT8:
        libraries += ("nncf",)
    size = spec.preprocessing.input_size
    return {
        "network": spec.name,
        "weights_id": spec.weights_id,
        "weights": fingerprint,
        "input_shape": [size, size, 3],
        "preprocessing": spec.preprocessing.to_dict(),
        "runtime": runtime,
        "device": device,
        "versions": {name: distribution_version(name) for name in libraries},
        "format_version": FORMAT_VERSION,
    }


def index_path(root: Path, key: dict[str, Any]) -> Path:
    """Where the index record of ``key`` lives: ``<root>/prepared/<network>-<digest>.json``."""
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:24]
    return root / "prepared" / f"{safe_name(key['network'])}-{key['runtime']}-{digest}.json"


def remember(root: Path, key: dict[str, Any] | None, runner: Any) -> None:
    """Write the index record of a freshly built exported ``runner`` (nothing for other runners)."""
    if key is None or not isinstance(runner, (OnnxRunner, OpenVinoRunner)) or not runner.validation:
        return
    record = {
        "key": key,
        "folder": str(runner.path.parent),
        "validation": runner.validation,
        "precision": runner.precision,
    }
    write_json_atomic(index_path(root, key), record)


def load_prepared(root: Path, key: dict[str, Any] | None, spec: NetworkSpec, device: str) -> PreparedRunner | None:
    """The runner of the artifact that the index records for ``key``, verified; None on any mismatch.

    The artifact's ``meta.json`` must list the same files with the same hashes as on disk, and
    the index's validation record must have passed for that artifact.
    """
    if key is None:
        return None
    record = read_json(index_path(root, key))
    if record is None or record.get("key") != key:
        return None
    folder = Path(str(record.get("folder", "")))
    runtime = key["runtime"]
    meta = verified_meta(folder, None, ONNX_FILES if runtime == RuntimeName.ONNX else OPENVINO_FILES)
    validation = record.get("validation") or {}
    if meta is None or not validation.get("passed") or validation.get("artifact_sha256") != meta.get("sha256"):
        logger.info("%s: the prepared %s artifact in %s no longer matches; building it again", spec.name, runtime, folder)
        return None
    try:
        runner = _runner_of(folder, runtime, spec, device, str(record.get("precision", "fp32")))
    except (OSError, RuntimeError, ViewvoteError) as exc:
        logger.warning(
            "%s: the prepared %s artifact in %s does not load (%s); building it again", spec.name, runtime, folder, exc
        )
        return None
    runner.validation = validation
    BUILD_COUNTS["prepared_hit"] += 1
    logger.info("%s: using the prepared %s artifact in %s", spec.name, runtime, folder)
    return runner


def _runner_of(folder: Path, runtime: str, spec: NetworkSpec, device: str, precision: str) -> PreparedRunner:
    if runtime == RuntimeName.ONNX:
        path = folder / "model.onnx"
        return OnnxRunner(onnx_session(path, device), spec.preprocessing, path)
    model = read_openvino_model(folder, spec.preprocessing.input_size)
    return OpenVinoRunner(model, spec.preprocessing, precision, folder / "model.xml")
