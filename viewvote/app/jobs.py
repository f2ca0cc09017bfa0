"""Background jobs: a queue served one at a time, with progress, cancelling and isolation.

A job is a call of a runner function with the job's payload and a progress callback. Jobs run
one after the other, by default in a separate worker *process* (``multiprocessing`` spawn): it
has its own OpenGL context and its own torch, so a job can neither disturb the server's live
previews nor bring the server down, even by crashing the interpreter; a worker that dies is
replaced for the next job. Whatever a job raises is caught and recorded on that job
(``failed``, with a one-line message). ``isolate=False`` runs jobs in a thread of the server
instead (for runners that cannot be pickled). Job ids come from :func:`secrets.token_urlsafe`
and cannot be guessed.

With a ``journal`` file the queue writes every job's public state there (atomically, on each
change of status; bounded to the remembered jobs) and reads it back at start: a job that was
queued or running when the server stopped (killed, crashed, power cut) shows as ``failed`` with
the reason, and a finished job keeps its result reference (its runs are in the store), so its
links keep working after a restart. Nothing stays ``running`` for ever.

Every message a client sees passes :func:`public_message`: one line, with server paths cut to
their last part (a loader error about ``/tmp/.../uploads/abc/model.obj`` names ``model.obj``).
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import queue
import re
import secrets
import signal
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._files import write_json_atomic
from ..errors import ViewvoteError
from ..settings import ProgressCallback, use_passive_openmp
from .offload import name_process

log = logging.getLogger("viewvote.app")

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
FINISHED = (DONE, FAILED, CANCELLED)

Runner = Callable[[Any, ProgressCallback], Any]
"""``runner(payload, progress) -> result``: what a job calls."""

JOB_WORKER_NAME = "viewvote-jobs"
"""The job worker process's name (``/proc/<pid>/comm``)."""
STOPPED_RUNNING = "the server stopped while this job ran; start it again"
STOPPED_QUEUED = "the server stopped before this job ran; start it again"
JOURNAL_VERSION = 1

# An absolute POSIX path (or one under ~): a run of "/"-separated parts not preceded by a word
# character, a colon or a slash (so URLs and relative names stay), and not the app's own routes.
_PATH = re.compile(r"(?<![\w/.:~-])~?/(?!api/|static/)(?:[^\s'\"`:,;()\[\]<>|]+/)+([^\s'\"`:,;()\[\]<>|/]*)")


def scrub_paths(text: str) -> str:
    """``text`` with every absolute path replaced by its last part (``/tmp/x/uploads/a/m.obj`` -> ``m.obj``)."""
    return _PATH.sub(lambda m: m.group(1) or "...", text)


def public_message(text: str, limit: int = 500) -> str:
    """One line of at most ``limit`` characters, without server paths: what a client may read."""
    return " ".join(scrub_paths(str(text)).split())[:limit]


class JobCancelled(Exception):
    """Raised inside a running job (from its progress callback) when it is cancelled."""


class QueueFullError(ViewvoteError):
    """Too many jobs waiting (answered with 429)."""


class NoSuchDownloadError(ViewvoteError):
    """A download that this kind of result does not have (answered with 404)."""


class UnknownJobError(ViewvoteError):
    """A job id that is not known (answered with 404)."""


@dataclass
class Job:
    """One queued, running or finished job.

    Attributes
    ----------
    id : str
        ``secrets.token_urlsafe(16)``.
    title : str
        What the job does, for people.
    params : dict
        The request as the client sent it (public).
    payload : object
        What the runner needs (server-side; never sent to clients).
    status : {'queued', 'running', 'done', 'failed', 'cancelled'}
    stage, done, total : str, int, int
        The latest progress report.
    error : str or None
        One line when the job failed.
    result : object
        The runner's return value when done.
    version : int
        Increases with every change (for clients that wait for news).
    """

    id: str
    title: str
    params: dict[str, Any]
    payload: Any = field(repr=False)
    status: str = QUEUED
    stage: str = ""
    done: int = 0
    total: int = 0
    stages_done: int = 0
    error: str | None = None
    result: Any = field(default=None, repr=False)
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    version: int = 0
    cancel_requested: threading.Event = field(default_factory=threading.Event, repr=False)

    def snapshot(self) -> dict[str, Any]:
        """The public state (JSON types)."""
        return {
            "id": self.id,
            "title": self.title,
            "params": self.params,
            "status": self.status,
            "stage": self.stage,
            "done": self.done,
            "total": self.total,
            "stages_done": self.stages_done,
            "error": self.error,
            "created": self.created,
            "started": self.started,
            "finished": self.finished,
            "version": self.version,
            "cancel_requested": self.cancel_requested.is_set(),
        }


class JobQueue:
    """Jobs run one at a time, in a worker process (default) or a worker thread.

    Parameters
    ----------
    runner : callable
        ``runner(payload, progress) -> result``; ``progress(stage, done, total)`` raises
        :class:`JobCancelled` once the job is cancelled. With ``isolate`` it must be a
        module-level function, and payload and result must pickle.
    max_pending : int
        Most jobs waiting at once (:class:`QueueFullError` beyond).
    keep_finished : int
        Finished jobs remembered (the oldest are forgotten first).
    isolate : bool
        Run jobs in a worker process (see the module docstring).
    cancel_grace_s : float
        How long a cancelled job in a worker process may take to reach its next progress
        report before the worker is killed.
    journal : path, optional
        A JSON file of the jobs' public states (see the module docstring); read at start.
    """

    def __init__(
        self,
        runner: Runner,
        max_pending: int = 16,
        keep_finished: int = 200,
        isolate: bool = True,
        cancel_grace_s: float = 20.0,
        journal: str | Path | None = None,
    ) -> None:
        self.runner = runner
        self.max_pending = max_pending
        self.keep_finished = keep_finished
        self.isolate = isolate
        self.cancel_grace_s = cancel_grace_s
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._queue: queue.Queue[Job | None] = queue.Queue()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._worker: _WorkerProcess | None = None
        self.journal = Path(journal) if journal is not None else None
        if self.journal is not None:
            self._load_journal()

    # -- the journal -----------------------------------------------------------------------------

    def _load_journal(self) -> None:
        """Read the journal: finished jobs as they were, queued and running ones as failed."""
        assert self.journal is not None
        try:
            data = json.loads(self.journal.read_text(encoding="utf-8"))
            entries = data["jobs"] if isinstance(data, dict) and data.get("version") == JOURNAL_VERSION else []
        except FileNotFoundError:
            return
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("the job journal %s is unreadable (%s); starting without it", self.journal, exc)
            return
        changed = False
        for entry in entries:
            try:
                job = _job_from_entry(entry)
            except (KeyError, TypeError, ValueError):
                continue
            if job.status in (QUEUED, RUNNING):
                job.status, job.error = FAILED, STOPPED_RUNNING if job.status == RUNNING else STOPPED_QUEUED
                job.finished, job.version = time.time(), job.version + 1
                changed = True
            self._jobs[job.id] = job
        self._forget_old()
        if changed:
            self._save()

    def _save(self) -> None:
        """Forget the oldest finished jobs beyond ``keep_finished`` and write the journal.

        Called with the lock held, on each change of a job's status.
        """
        self._forget_old()
        if self.journal is None:
            return
        entries = [{**job.snapshot(), "result": job.result if job.status == DONE else None} for job in self._jobs.values()]
        try:
            write_json_atomic(self.journal, {"version": JOURNAL_VERSION, "jobs": entries})
        except (OSError, TypeError, ValueError) as exc:  # a full disk must not fail the job itself
            log.warning("cannot write the job journal %s: %s", self.journal, exc)

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the dispatcher (and, isolated, the worker process, so that it is warm); idempotent."""
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._work, name="viewvote-jobs", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Cancel what runs, stop the worker after it, and wait up to ``timeout`` seconds."""
        with self._lock:
            for job in self._jobs.values():
                if job.status in (QUEUED, RUNNING):
                    job.cancel_requested.set()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self._worker is not None:
            self._worker.stop(timeout)
            self._worker = None

    # -- the public side -------------------------------------------------------------------------

    def submit(self, title: str, params: dict[str, Any], payload: Any) -> Job:
        """Queue a job; returns it at once (status ``queued``)."""
        with self._lock:
            pending = sum(1 for j in self._jobs.values() if j.status == QUEUED)
            if pending >= self.max_pending:
                raise QueueFullError(f"{pending} jobs are waiting (limit {self.max_pending}); wait or cancel one")
            job = Job(secrets.token_urlsafe(16), title, params, payload)
            self._jobs[job.id] = job
            self._forget_old()
            self._save()
            self._queue.put(job)  # inside the lock: two jobs submitted at once run in the order of their creation
        return job

    def get(self, job_id: str) -> Job:
        with self._lock:
            job = self._jobs.get(job_id) if isinstance(job_id, str) else None
        if job is None:
            raise UnknownJobError(f"unknown job id {str(job_id)[:80]!r}")
        return job

    def list(self) -> list[Job]:
        """All remembered jobs, newest first."""
        with self._lock:
            return list(reversed(self._jobs.values()))

    def cancel(self, job_id: str) -> Job:
        """Cancel a queued job at once, or ask a running one to stop at its next progress report."""
        job = self.get(job_id)
        with self._lock:
            if job.status == QUEUED:
                self._finish(job, CANCELLED)
                self._save()
            elif job.status == RUNNING:
                job.cancel_requested.set()
                job.version += 1
        return job

    # -- the dispatcher --------------------------------------------------------------------------

    def _forget_old(self) -> None:
        finished = [j for j in self._jobs.values() if j.status in FINISHED]
        for job in finished[: max(0, len(finished) - self.keep_finished)]:
            del self._jobs[job.id]

    def _finish(self, job: Job, status: str, error: str | None = None, result: Any = None) -> None:
        job.status, job.error, job.result, job.finished = status, error, result, time.time()
        job.version += 1

    def _record(self, job: Job, stage: str, done: int, total: int) -> None:
        with self._lock:
            if stage != job.stage and job.stage:
                job.stages_done += 1
            job.stage, job.done, job.total = stage, int(done), int(total)
            job.version += 1

    def _work(self) -> None:
        if self.isolate:
            self._worker_process()  # spawn it now: the first job need not wait for the imports
        while True:
            job = self._queue.get()
            if job is None:
                return
            with self._lock:
                if job.status != QUEUED:
                    continue
                job.status, job.started = RUNNING, time.time()
                job.version += 1
                self._save()
            outcome = self._run_isolated(job) if self.isolate else self._run_here(job)
            with self._lock:
                self._finish(job, *outcome)
                self._save()

    def _run_here(self, job: Job) -> tuple[str, str | None, Any]:
        def progress(stage: str, done: int, total: int) -> None:
            if job.cancel_requested.is_set():
                raise JobCancelled()
            self._record(job, stage, done, total)

        try:
            return DONE, None, self.runner(job.payload, progress)
        except BaseException as exc:  # recorded on this job only
            return _outcome_of(exc, job.id)

    def _worker_process(self) -> _WorkerProcess:
        if self._worker is None or not self._worker.alive:
            self._worker = _WorkerProcess(self.runner)
        return self._worker

    def _run_isolated(self, job: Job) -> tuple[str, str | None, Any]:
        worker = self._worker_process()
        try:
            worker.send(("run", job.id, job.payload))
        except Exception as exc:  # the payload does not pickle, or the pipe broke
            reason = f"{type(exc).__name__}: {public_message(str(exc))}"
            return FAILED, f"the job could not be handed to the worker process ({reason})", None
        cancel_sent: float | None = None
        while True:
            if job.cancel_requested.is_set() and cancel_sent is None:
                worker.send(("cancel", job.id))
                cancel_sent = time.monotonic()
            if cancel_sent is not None and time.monotonic() - cancel_sent > self.cancel_grace_s:
                worker.kill()
                return CANCELLED, None, None
            message = worker.receive(0.1)
            if message is None:
                continue
            if message[0] == "progress":
                self._record(job, *message[1:])
            elif message[0] == "died":
                return FAILED, _died_message(message[1]), None
            else:
                return message[0], message[1], message[2]


def _died_message(exit_code: int | None) -> str:
    """Why a job failed whose worker process ended under it (a crash, the OOM killer, a ``kill -9``)."""
    if exit_code is not None and exit_code < 0:
        try:
            how = f"was killed by signal {signal.Signals(-exit_code).name}"
        except ValueError:
            how = f"was killed by signal {-exit_code}"
    else:
        how = f"stopped unexpectedly (exit code {exit_code})"
    return f"the job's worker process {how}; it is restarted for the next job"


def _job_from_entry(entry: dict[str, Any]) -> Job:
    """A :class:`Job` from its journal entry (no payload: it is never run again)."""
    job = Job(str(entry["id"]), str(entry["title"]), dict(entry["params"]), None)
    job.status = str(entry["status"])
    if job.status not in (QUEUED, RUNNING, *FINISHED):
        raise ValueError(f"unknown status {job.status!r}")
    job.stage, job.done, job.total = str(entry.get("stage", "")), int(entry.get("done", 0)), int(entry.get("total", 0))
    job.stages_done = int(entry.get("stages_done", 0))
    job.error = None if entry.get("error") is None else str(entry["error"])
    job.result = entry.get("result") if job.status == DONE else None
    job.created = float(entry.get("created", time.time()))
    job.started = None if entry.get("started") is None else float(entry["started"])
    job.finished = None if entry.get("finished") is None else float(entry["finished"])
    job.version = int(entry.get("version", 0))
    if job.status == DONE and not isinstance(job.result, dict):
        job.status, job.error = FAILED, "the job's result reference was lost"
    return job


def _outcome_of(exc: BaseException, job_id: str) -> tuple[str, str | None, Any]:
    """(status, error, result) of a job that raised ``exc``."""
    if isinstance(exc, JobCancelled):
        return CANCELLED, None, None
    if isinstance(exc, ViewvoteError):
        return FAILED, public_message(str(exc)) or type(exc).__name__, None
    if isinstance(exc, KeyboardInterrupt):  # the user stopping the server, not the job failing
        raise exc
    log.error("job %s failed:\n%s", job_id, "".join(traceback.format_exception(exc)))
    return FAILED, f"{type(exc).__name__}: {public_message(str(exc))}", None


class _WorkerProcess:
    """One spawned process that runs jobs sent over a pipe (see :func:`_worker_main`)."""

    def __init__(self, runner: Runner) -> None:
        context = multiprocessing.get_context("spawn")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker_main, args=(child, runner), name="viewvote-job-worker", daemon=True)
        self.process.start()
        child.close()

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def send(self, message: tuple[Any, ...]) -> None:
        self.conn.send(message)

    def receive(self, timeout: float) -> tuple[Any, ...] | None:
        """The next message, None after ``timeout``, or ``('died', exit code)``."""
        try:
            if self.conn.poll(timeout):
                return self.conn.recv()
        except (EOFError, OSError):
            pass
        else:
            if self.process.is_alive():
                return None
        self.process.join(1.0)
        return ("died", self.process.exitcode)

    def kill(self) -> None:
        self.process.kill()
        self.process.join(2.0)
        self.conn.close()

    def stop(self, timeout: float) -> None:
        try:
            self.conn.send(("stop",))
        except (OSError, ValueError):
            pass
        self.process.join(timeout)
        if self.process.is_alive():
            self.kill()
        self.conn.close()


def _worker_main(conn: Any, runner: Runner) -> None:
    """The worker process: run each ``('run', id, payload)`` and answer with progress and the outcome."""
    use_passive_openmp()  # this process's own setting, before a job imports torch
    name_process(JOB_WORKER_NAME)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        if message[0] != "run":
            if message[0] == "stop":
                return
            continue  # a late cancel of a job that already ended
        _, job_id, payload = message

        def progress(stage: str, done: int, total: int, job_id: str = job_id) -> None:
            while conn.poll():
                if conn.recv() == ("cancel", job_id):
                    raise JobCancelled()
            conn.send(("progress", stage, int(done), int(total)))

        outcome: tuple[str, str | None, Any]
        try:
            outcome = (DONE, None, runner(payload, progress))
        except BaseException as exc:  # recorded in the outcome
            if isinstance(exc, KeyboardInterrupt):
                return
            outcome = _outcome_of(exc, job_id)
        try:
            conn.send(outcome)
        except Exception as exc:  # a result that does not pickle
            conn.send(
                (FAILED, f"the job's result could not be returned ({type(exc).__name__}: {public_message(str(exc))})", None)
            )
