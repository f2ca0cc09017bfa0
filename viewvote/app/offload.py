"""The server's heavy work, done in helper processes so that the server itself holds metadata only.

Reading an uploaded model to prove that it loads, building its preview GLB, rendering preview
views, checking a scene upload, and everything that imports a network zoo (the network table,
a network's labels, target names, the networks of a job request) allocate hundreds of MB: a
4096 px scan's texture decodes to 50 MB and its trimesh objects to several times that, and the
zoo imports torch. Done in the server, that memory stayed there after the load ended (the load
benchmark saw the server at 2.9 GB), because freed memory is not returned to the system.

:class:`Offload` runs these functions in a small pool of spawned processes instead
(:class:`concurrent.futures.ProcessPoolExecutor`): at most ``workers`` at once (further calls
wait), each worker replaced after ``tasks_per_worker`` calls, and the pool shut down after
``idle_s`` seconds without a call, so that its memory goes back to the system while the app is
idle; the next call starts it again. A worker that dies (killed for memory, a crash in a native
library) fails only the call it ran, with a one-line :class:`~viewvote.app.uploads.UploadError`,
and the pool is rebuilt. What a function raises reaches the caller with its type and message.

The functions below are what the server sends; their arguments and results are small and
picklable (paths, settings, JSON-like dicts, PNG bytes), never a loaded model.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import multiprocessing
import pickle
import signal
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, TypeVar

from .._files import write_bytes_atomic
from ..errors import ViewvoteError
from ..model.model3d import Model3D, load_model, source_files
from ..networks import get_network_spec, labels, resolve_target, wordnet
from ..networks.cards import looks_like_path
from ..networks.registry import describe, is_builtin, list_networks
from ..networks.user_networks import registered_cards
from ..render import encode_png, render_views
from ..scene import load_scene
from ..settings import OversizeAction, use_passive_openmp
from .glb import model_glb
from .uploads import UploadError

T = TypeVar("T")

HELPER_PROCESS_NAME = "viewvote-models"
"""The helper processes' name (``/proc/<pid>/comm``), so that tools tell them from the job worker."""
MAX_WORKERS = 2
"""Most helper processes at once (model loads and preview builds in parallel)."""
TASKS_PER_WORKER = 50
"""Calls a helper process serves before it is replaced (what it could not free goes with it)."""
IDLE_S = 60.0
"""Seconds without a call after which the helper processes stop."""
MALLOC_ARENAS = 2
"""glibc malloc arenas of the server process (:func:`limit_malloc_arenas`)."""
MODELS_KEPT = 3
"""Loaded models a helper process keeps for further previews of the same model."""


class Offload:
    """A pool of helper processes for the server's heavy calls (see the module docstring).

    Parameters
    ----------
    workers : int
        Most processes at once.
    isolate : bool
        Run calls in helper processes; False runs them in the calling thread (tests that serve
        jobs in a thread, too).
    idle_s : float
        Seconds without a call after which the processes stop.
    tasks_per_worker : int
        Calls one process serves before it is replaced.
    """

    def __init__(
        self,
        workers: int = MAX_WORKERS,
        isolate: bool = True,
        idle_s: float = IDLE_S,
        tasks_per_worker: int = TASKS_PER_WORKER,
    ) -> None:
        self.workers = workers
        self.isolate = isolate
        self.idle_s = idle_s
        self.tasks_per_worker = tasks_per_worker
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._active = 0
        self._last_call = time.monotonic()
        self._closed = False
        self._reaper: threading.Thread | None = None

    def call(self, function: Callable[..., T], *args: Any) -> T:
        """``function(*args)`` in a helper process; what it raises is raised here.

        Raises
        ------
        UploadError
            500 when the helper process died while it ran the call.
        """
        if not self.isolate:
            return function(*args)
        with self._lock:
            pool = self._start()
            self._active += 1
        try:
            future = pool.submit(_call, function, args)
            try:
                return future.result()
            except BrokenProcessPool:
                self._discard(pool)
                raise UploadError(
                    f"the app's helper process stopped while it ran {function.__name__.replace('_', ' ')} "
                    "(killed for memory?); the request was not done",
                    500,
                ) from None
        finally:
            with self._lock:
                self._active -= 1
                self._last_call = time.monotonic()

    def pids(self) -> list[int]:
        """The helper processes now running (for tests and benchmarks)."""
        with self._lock:
            processes = getattr(self._pool, "_processes", None) or {}
            return sorted(p.pid for p in processes.values() if p.is_alive() and p.pid is not None)

    def close(self) -> None:
        """Stop the helper processes (the app's lifespan ends); later calls run none."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _start(self) -> ProcessPoolExecutor:
        if self._closed:
            raise UploadError("the app is stopping", 503)
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_helper,
                max_tasks_per_child=self.tasks_per_worker,
            )
        if self._reaper is None or not self._reaper.is_alive():
            self._reaper = threading.Thread(target=self._reap, name="viewvote-offload-idle", daemon=True)
            self._reaper.start()
        return self._pool

    def _discard(self, pool: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._pool is pool:
                self._pool = None
        pool.shutdown(wait=False, cancel_futures=True)

    def _reap(self) -> None:
        """Stop the pool once it has been idle ``idle_s`` seconds; the thread ends with it."""
        while True:
            time.sleep(min(5.0, self.idle_s / 4))
            with self._lock:
                if self._pool is None or self._closed:
                    return
                if self._active or time.monotonic() - self._last_call < self.idle_s:
                    continue
                pool, self._pool = self._pool, None
            pool.shutdown(wait=True)
            return


# -- in the helper process ----------------------------------------------------------------------


def _start_helper() -> None:
    """Name the process, leave Ctrl+C to the server (which stops the pool), and keep OpenMP passive."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    use_passive_openmp()
    name_process(HELPER_PROCESS_NAME)


def name_process(name: str) -> None:
    """Set this process's name as ``ps``, ``top`` and ``/proc/<pid>/comm`` show it (Linux; at most 15 bytes)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME


def _call(function: Callable[..., T], args: tuple[Any, ...]) -> T:
    """Run ``function`` and give freed memory back; an exception that would not survive pickling becomes an UploadError."""
    try:
        return function(*args)
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise _transportable(exc) from None
    finally:
        trim_memory()


def _transportable(exc: BaseException) -> BaseException:
    try:
        copy = pickle.loads(pickle.dumps(exc))
    except Exception:
        copy = None
    if copy is not None and type(copy) is type(exc) and str(copy) == str(exc):
        return exc
    reason = " ".join(str(exc).split())[:300] or type(exc).__name__
    return UploadError(reason if isinstance(exc, ViewvoteError) else f"{type(exc).__name__}: {reason}", 500)


def trim_memory() -> None:
    """Give the memory this process has freed back to the system (glibc's ``malloc_trim``; nothing elsewhere).

    glibc keeps freed memory in its arenas (one per thread that allocated) for later use; after
    a burst of requests that keeps a server's RSS high for ever, although nothing uses it.
    """
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


def limit_malloc_arenas(n: int = MALLOC_ARENAS) -> None:
    """Let glibc's malloc use at most ``n`` arenas in this process (``mallopt(M_ARENA_MAX)``; nothing elsewhere).

    By default glibc gives threads up to 8 arenas per core, and each keeps its own freed memory:
    a server whose request threads each allocate ends up holding some of it in every arena.
    """
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").mallopt(-8, n)  # M_ARENA_MAX


def trim_memory_every(interval_s: float, stop: threading.Event) -> None:
    """Collect cyclic garbage and :func:`trim_memory` every ``interval_s`` seconds until ``stop`` is set (the server's own)."""
    while not stop.wait(interval_s):
        gc.collect()
        trim_memory()


_models: OrderedDict[tuple[tuple[str, ...], str], Model3D] = OrderedDict()


def _load(paths: Sequence[str], up: str) -> Model3D:
    """The model of ``paths`` (the last :data:`MODELS_KEPT` kept in this process); a texture over the limit is refused.

    The app refuses what the command line would downscale (``oversize='refuse'`` of
    :func:`~viewvote.model.model3d.load_model`): an upload is checked here once, and a model
    that passed loads unchanged in the job worker.
    """
    key = (tuple(paths), up)
    if key in _models:
        _models.move_to_end(key)
        return _models[key]
    model = load_model([Path(p) for p in paths], up=up, oversize=OversizeAction.REFUSE)
    _models[key] = model
    while len(_models) > MODELS_KEPT:
        _models.popitem(last=False)
    return model


def model_info(model: Model3D) -> dict[str, Any]:
    """Public facts about a loaded model."""
    return {
        "n_vertices": model.n_vertices,
        "n_faces": model.n_faces,
        "n_points": model.n_points,
        "n_parts": len(model.parts),
        "n_clouds": len(model.clouds),
        "textured": model.is_textured,
        "sha256": model.sha256,
    }


def check_model(paths: Sequence[str], up: str, root: str | None = None) -> dict[str, Any]:
    """The facts of an uploaded model (:func:`model_info`); its load error otherwise.

    With ``root`` (the upload's folder), a model that would read a file outside it is refused before it
    is loaded: a URDF's ``package://`` mesh resolved in the server's folders, an MJCF's ``../`` texture.
    """
    if root is not None:
        inside = Path(root).resolve()
        outside = [f for f in source_files(paths) if not f.resolve().is_relative_to(inside)]
        if outside:
            name = Path(paths[0]).name
            raise UploadError(f"{name} reads '{outside[0].name}' from outside its upload; upload it with its files")
    return model_info(_load(paths, up))


def check_scene(paths: Sequence[str]) -> dict[str, Any]:
    """``n_points``, ``n_files``, ``extent`` (metres) and ``viewpoint`` of an uploaded scene.

    Raises
    ------
    UploadError
        The scene does not load, or holds no points.
    """
    try:
        cloud = load_scene([Path(p) for p in paths] if len(paths) > 1 else Path(paths[0]))
    except ViewvoteError:
        raise
    except Exception as exc:  # a reader's own error about a malformed file
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise UploadError(f"the scene does not load ({type(exc).__name__}: {reason})", 422) from exc
    if len(cloud) == 0:
        raise UploadError("the scene holds no points", 422)
    extent = cloud.points.max(axis=0) - cloud.points.min(axis=0)
    return {
        "n_points": len(cloud),
        "n_files": len(paths),
        "extent": [round(float(x), 4) for x in extent],
        "viewpoint": cloud.viewpoint is not None,
    }


def write_preview_glb(paths: Sequence[str], up: str, target: str) -> None:
    """Write the GLB of the normalised model (:func:`~viewvote.app.glb.model_glb`) to ``target``, atomically."""
    write_bytes_atomic(Path(target), model_glb(_load(paths, up)))


def render_preview(paths: Sequence[str], up: str, views: Sequence[Any], settings: Any) -> list[bytes]:
    """PNG bytes of ``views`` (:class:`~viewvote.views.View`) of the model rendered with ``settings``."""
    batch = render_views(_load(paths, up), list(views), settings)
    return [encode_png(image) for image in batch.images]


def zoo_rows() -> list[dict[str, Any]]:
    """:func:`~viewvote.networks.registry.describe` of the zoo's networks, present ones first (it imports every zoo)."""
    rows = describe([name for name in list_networks() if is_builtin(name)])
    order = {"present": 0, "would download": 1}
    return sorted(rows, key=lambda r: (order.get(str(r["availability"]), 2), r["name"]))


def added_network_rows() -> list[dict[str, Any]]:
    """:func:`~viewvote.networks.registry.describe` of the networks added with ``viewvote networks add`` (read now)."""
    rows = []
    for name in sorted(registered_cards()):
        with contextlib.suppress(ViewvoteError):  # a card whose file is gone is not offered
            rows += [{**row, "added": True} for row in describe([name])]
    return rows


def network_spec(name: str) -> Any:
    """The spec of a network a client names: the zoo's or one added on the server, never a path on the server's disk.

    Raises
    ------
    UploadError
        ``name`` is a path.
    UnknownNameError
        No network has that name.
    """
    if looks_like_path(name):
        raise UploadError(
            f"network {name[:80]!r}: give a network's name (your own are added on the server with 'viewvote networks add')"
        )
    return get_network_spec(name)


def network_labels(name: str) -> dict[str, Any]:
    """A network's name, label set, class names and whether targets may name WordNet words above them."""
    spec = network_spec(name)
    hierarchy = spec.classes.wnids is not None and wordnet.missing_reason() is None
    return {"network": spec.name, "label_set": spec.label_set, "labels": list(spec.labels), "hierarchy": hierarchy}


def describe_target(name: str, target: str) -> dict[str, Any]:
    """What ``target`` resolves to in network ``name``'s labels (:func:`viewvote.networks.labels.describe_target`)."""
    spec = network_spec(name)
    return labels.describe_target(target, spec.labels, spec.classes)


def check_networks(names: Sequence[str], targets: Sequence[str], first_only: bool = False) -> list[str]:
    """The networks' canonical names, once every target resolves in each network's labels (only the first's with ``first_only``).

    Raises
    ------
    UploadError, UnknownNameError
        A path, an unknown network, or a target that names no class.
    """
    specs = [network_spec(name) for name in names]
    for spec in specs[:1] if first_only else specs:
        for target in targets:
            resolve_target(target, spec.labels, spec.classes)
    return [spec.name for spec in specs]
