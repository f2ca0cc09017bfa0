"""Where a study's tasks run: in this process, or on a Dask distributed cluster.

:class:`InProcess` runs the tasks one after another here (``--workers 0``; also the reference
that the cluster's results are compared with). :class:`DaskCluster` starts a ``LocalCluster`` of
N single-threaded worker processes (``--workers N``, default one per core) or connects to a
running scheduler (``--scheduler tcp://HOST:PORT``). Either gives ``submit`` and
``completed``: the client submits every missing task and receives each output as it
finishes (``distributed.as_completed``), so the study stores it at once.

On a cluster the client scatters each model's files once (a :class:`~.tasks.FileBundle`); the
workers need viewvote installed, no shared file system. A worker that dies mid-task loses only
that task, which the scheduler runs again on another worker (up to
``distributed.scheduler.allowed-failures`` times); the results are the same bits, because a
task's output depends only on its inputs and the worker's runtime settings (set here:
``VIEWVOTE_THREADS`` = cores / workers, passive OpenMP). A task whose scattered files were lost with
their worker is submitted again with the files scattered anew, up to :data:`MAX_ATTEMPTS` times, so a
study survives workers killed again and again. A scheduler that is lost mid-study (killed, its
machine gone) ends the study with a :class:`ClusterLostError`: the tasks finished so far are in the
result store, and the same command run again resumes from there.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Hashable, Iterator
from contextlib import suppress
from typing import Any, Self

from .._extras import available
from ..errors import SettingsError, ViewvoteError
from ..networks.runtimes import num_threads
from ..settings import OMP_WAIT_POLICY
from .tasks import (
    FileBundle,
    PhotosTask,
    TaskOutput,
    ViewsTask,
    WorkerState,
    run_photos_task,
    run_views_task,
    study_worker_plugin,
)

Task = ViewsTask | PhotosTask
Submitted = tuple[Task, Hashable, Hashable | None]
"""A task with the keys of its file bundle and weights bytes."""

_QUIET_LOGGERS = ("distributed.client",)
"""Loggers silenced below CRITICAL while a study runs: a lost scheduler is reported once, as a :class:`ClusterLostError`,
not as the client's tracebacks of its attempts to reconnect."""

MAX_ATTEMPTS = 6
"""Submissions of a task whose scattered input was lost with a worker (each loss gives the task a new key,
so the scheduler's ``allowed-failures`` count starts again: this bounds a task that kills every worker)."""


class ClusterLostError(ViewvoteError, ConnectionError):
    """The Dask scheduler was lost mid-study; the tasks finished so far are in the result store (rerun to resume)."""

    def __str__(self) -> str:  # OSError would print "[Errno N] ..." with several arguments
        return str(self.args[0]) if self.args else ""


def _runner(task: Task) -> Callable[..., TaskOutput]:
    return run_views_task if isinstance(task, ViewsTask) else run_photos_task


class InProcess:
    """Runs the tasks in this process, in the order submitted (one OpenGL context, networks built once)."""

    description = "in process"
    dashboard_link: str | None = None

    def __init__(self) -> None:
        self._data: dict[Hashable, Any] = {}
        self._queue: list[Submitted] = []
        self.state = WorkerState()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.state.close()

    @property
    def n_workers(self) -> int:
        return 1

    def put(self, key: Hashable, data: Callable[[], FileBundle | bytes]) -> Hashable:
        """Keep ``data()`` (a bundle, weights bytes) for the tasks that name ``key``."""
        if key not in self._data:
            self._data[key] = data()
        return key

    def submit(self, task: Task, bundle: Hashable, weights: Hashable | None = None) -> None:
        self._queue.append((task, bundle, weights))

    def completed(self) -> Iterator[TaskOutput]:
        """Run the submitted tasks; yields each output as it is done."""
        while self._queue:
            task, bundle, weights = self._queue.pop(0)
            yield _runner(task)(task, self._data[bundle], self._data.get(weights) if weights else None, self.state)


class DaskCluster:
    """A Dask distributed client over a ``LocalCluster`` it starts, or over a running scheduler.

    Parameters
    ----------
    workers : int, optional
        Start a ``LocalCluster`` of this many single-threaded worker processes (default: one per core).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running scheduler instead (its workers are used as they are).
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        if workers is not None and workers < 1:
            raise SettingsError(f"--workers must be >= 1 for a cluster, got {workers}")
        self.workers, self.address = workers, scheduler
        self._cluster: Any = None
        self._client: Any = None
        self._data: dict[Hashable, Any] = {}
        self._makers: dict[Hashable, Callable[[], FileBundle | bytes]] = {}
        self._pending: dict[str, tuple[Any, Submitted, int]] = {}
        """Dask key -> (future, what was submitted, attempt)."""
        self.description = ""
        self.dashboard_link: str | None = None
        """The scheduler's Dask dashboard once connected; None where it serves none (:func:`served_dashboard`)."""
        self._log_levels: dict[str, int] = {}

    def __enter__(self) -> Self:
        from distributed import Client, LocalCluster

        for name in _QUIET_LOGGERS:
            self._log_levels[name] = logging.getLogger(name).level
            logging.getLogger(name).setLevel(logging.CRITICAL)
        try:
            if self.address is not None:
                self._client = Client(self.address, timeout="20s")
                self.description = f"scheduler {self.address}"
            else:
                n = self.workers or len(os.sched_getaffinity(0))  # one per core this process may use
                threads = max(1, num_threads() // n)
                env = {
                    "VIEWVOTE_THREADS": str(threads),
                    "OMP_NUM_THREADS": str(threads),
                    "LP_NUM_THREADS": str(threads),  # Mesa llvmpipe's render threads
                    "OMP_WAIT_POLICY": OMP_WAIT_POLICY,
                }
                self._cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address="127.0.0.1:0" if _has_bokeh() else None,  # this machine only, as the scheduler
                    env=env,
                    silence_logs=40,  # errors only: a study's output is its own progress
                )
                self._client = Client(self._cluster)
                self.description = f"{n} local worker processes"
        except OSError as exc:
            self.__exit__()
            raise ViewvoteError(f"cannot reach the Dask scheduler {self.address or 'of the local cluster'}: {exc}") from None
        self._client.register_plugin(study_worker_plugin())
        self.dashboard_link = served_dashboard(self._client)
        return self

    def __exit__(self, *exc: object) -> None:
        lost = self._client is not None and self._client.status not in ("running", "newly-created")
        if self._pending and self._client is not None and not lost:
            with suppress(OSError):
                self._client.cancel([future for future, _, _ in self._pending.values()])
        for part in (self._client, self._cluster):
            if part is not None:
                with suppress(OSError, RuntimeError):  # a lost scheduler: nothing is left to close there
                    part.close(timeout=5) if lost else part.close()
        self._client = self._cluster = None
        self.dashboard_link = None
        for name, level in self._log_levels.items():
            logging.getLogger(name).setLevel(level)

    def _lost(self, exc: BaseException | None = None) -> ClusterLostError:
        """The error of a scheduler that can no longer be reached."""
        where = self.address or "of the local cluster"
        reason = f": {type(exc).__name__}: {exc}" if exc is not None and str(exc) else ""
        what = f"the Dask scheduler {where} has no workers left" if self._connected() else f"lost the Dask scheduler {where}"
        return ClusterLostError(f"{what}{reason}; the finished tasks are in the result store, rerun the same command to resume")

    def _connected(self) -> bool:
        return self._client is not None and self._client.status == "running"

    @property
    def n_workers(self) -> int:
        return max(1, len(self._client.scheduler_info().get("workers", {}))) if self._client is not None else 1

    def put(self, key: Hashable, data: Callable[[], FileBundle | bytes]) -> Hashable:
        """Scatter ``data()`` to the cluster once; the tasks that name ``key`` receive it.

        ``data`` is called again to scatter anew when the worker that held it dies.
        """
        if key not in self._data:
            self._makers[key] = data
            self._data[key] = self._client.scatter(data(), hash=False)
        return key

    def _scattered(self, key: Hashable) -> Any:
        """The scattered data of ``key``, scattered again when it was lost with its worker."""
        if self._data[key].status != "finished":
            self._data[key] = self._client.scatter(self._makers[key](), hash=False)
        return self._data[key]

    def submit(self, task: Task, bundle: Hashable, weights: Hashable | None = None) -> None:
        self._submit((task, bundle, weights), attempt=1)

    def _submit(self, submitted: Submitted, attempt: int) -> Any:
        task, bundle, weights = submitted
        future = self._client.submit(
            _runner(task),
            task,
            self._scattered(bundle),
            self._scattered(weights) if weights is not None else None,
            key=f"{type(task).__name__}-{task.key}-{attempt}",
            pure=False,
        )
        self._pending[future.key] = (future, submitted, attempt)
        return future

    def completed(self) -> Iterator[TaskOutput]:
        """Each output as it arrives (``distributed.as_completed``).

        A task whose worker died is run again by the scheduler; one whose scattered files were
        lost with their worker is submitted again here with the files scattered anew (up to
        :data:`MAX_ATTEMPTS` times). A task that raised gives an output with the error.
        """
        from distributed import as_completed

        try:
            pending = as_completed([future for future, _, _ in self._pending.values()])
            for future in pending:
                output = self._output(future, pending)
                if output is not None:
                    yield output
        except ClusterLostError:
            raise
        except OSError as exc:  # the connection to the scheduler (distributed's CommClosedError, a timeout)
            raise self._lost(exc) from None

    def _output(self, future: Any, pending: Any) -> TaskOutput | None:
        """The output of a finished ``future``; ``None`` when it was submitted again (added to ``pending``)."""
        try:
            _, submitted, attempt = self._pending.pop(future.key)
            if future.status == "finished":
                return future.result()
            if future.status == "cancelled" and not self._connected():  # cancelled because the scheduler is gone
                raise self._lost()
            if future.status == "cancelled" and attempt < MAX_ATTEMPTS:  # its scattered input was lost with a worker
                pending.add(self._submit(submitted, attempt + 1))
                return None
            exc = future.exception() if future.status == "error" else None
            reason = (
                f"{type(exc).__name__}: {exc}"
                if exc is not None
                else f"its worker was lost {attempt} times (killed, or out of memory); rerun the study to try it again"
            )
            return TaskOutput(submitted[0].key, error=reason)
        finally:
            future.release()


def _has_bokeh() -> bool:
    return available("bokeh")


def served_dashboard(client: Any) -> str | None:
    """The address of the Dask dashboard that ``client``'s scheduler serves, or None where it serves none.

    ``client.dashboard_link`` is not enough: every scheduler runs an HTTP server (health, metrics), which
    the client formats into a ``.../status`` link even when the scheduler runs no dashboard
    (``dask scheduler --no-dashboard``, or no bokeh on its machine). So the scheduler is asked whether
    a bokeh application is mounted on that server; a scheduler that does not answer (one that refuses
    to run functions, say) gets no link.
    """

    def serves_bokeh(dask_scheduler: Any) -> bool:  # runs on the scheduler (sent by value: it needs no viewvote there)
        try:
            from bokeh.server.tornado import BokehTornado
        except ImportError:
            return False
        applications = getattr(getattr(dask_scheduler, "http_application", None), "applications", ())
        return any(isinstance(app, BokehTornado) for app in applications)

    try:
        if not client.run_on_scheduler(serves_bokeh):
            return None
        link = client.dashboard_link
    except Exception:  # any failure to ask means no link, never a wrong one
        return None
    return link if isinstance(link, str) and link else None


def executor(workers: int | None, scheduler: str | None) -> InProcess | DaskCluster:
    """``InProcess`` for ``workers == 0``, else a :class:`DaskCluster`."""
    if workers == 0 and scheduler is None:
        return InProcess()
    if workers is not None and scheduler is not None:
        raise SettingsError("give --workers or --scheduler, not both")
    return DaskCluster(workers, scheduler)
