"""The app survives being killed: a real ``viewvote app`` server, a real job, ``SIGKILL``, a restart.

* The job's worker process killed (``SIGKILL``) in the middle of a job: that job shows ``failed``
  with a message that says so, and the next job runs to ``done`` in a new worker.
* The whole server (its process group: the server and its job worker) killed while a job runs,
  then restarted on the same store: the job shows ``failed`` with the journal's one-line reason
  (nothing stays ``running``), a job that had finished keeps its result link, the store passes
  ``PRAGMA integrity_check``, and a new job runs to ``done``.

Every job is real: the bundled frying pan, a small view sphere, the default network; each job's
sphere differs, so that none is answered from the store's cache of predictions.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")
import httpx
import psutil

from viewvote.app.jobs import JOB_WORKER_NAME, STOPPED_RUNNING

START_TIMEOUT_S = 60.0
JOB_TIMEOUT_S = 240.0
FINISHED = ("done", "failed", "cancelled")


class AppProcess:
    """``viewvote app --port 0 --store STORE`` in its own process group (so that a kill takes its worker too)."""

    def __init__(self, store: Path, log: Path) -> None:
        self.log = log
        self.log_file = open(log, "ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "viewvote", "app", "--port", "0", "--store", str(store)],
            stdout=self.log_file,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.url = self._wait_for_url()
        self.client = httpx.Client(base_url=self.url, timeout=30)

    def _wait_for_url(self) -> str:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            found = re.search(r"viewvote app: (http://127\.0\.0\.1:\d+)/", self.log.read_text(errors="replace"))
            if found:
                url = found.group(1)
                try:
                    if httpx.get(f"{url}/api/health", timeout=5).status_code == 200:
                        return url
                except httpx.TransportError:
                    pass
            if self.process.poll() is not None:
                break
            time.sleep(0.1)
        self.stop()
        raise AssertionError(f"the app did not start: {self.log.read_text(errors='replace')[-2000:]}")

    def group(self) -> list[psutil.Process]:
        """The live processes of the server's process group."""
        found = []
        for proc in psutil.process_iter():
            try:
                if os.getpgid(proc.pid) == self.process.pid and proc.status() != psutil.STATUS_ZOMBIE:
                    found.append(proc)
            except (psutil.Error, ProcessLookupError):
                continue
        return found

    def worker(self) -> psutil.Process:
        """The job worker process (the child of the server that names itself so; the model helpers are others)."""
        for child in psutil.Process(self.process.pid).children(recursive=True):
            if child.name() == JOB_WORKER_NAME:
                return child
        raise AssertionError("no job worker process")

    def kill(self) -> None:
        """SIGKILL the whole process group (server and worker), and wait until none of it is left."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait(10)
        deadline = time.monotonic() + 10
        while self.group() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not self.group()

    def stop(self) -> None:
        if self.process.poll() is None or self.group():
            self.kill()
        self.log_file.close()
        client = getattr(self, "client", None)
        if client is not None:
            client.close()

    # -- the API --------------------------------------------------------------------------------

    def submit(self, azimuth_step: float) -> str:
        response = self.client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": azimuth_step}})
        assert response.status_code == 202, response.text
        return str(response.json()["id"])

    def job(self, job_id: str) -> dict[str, Any]:
        response = self.client.get(f"/api/jobs/{job_id}")
        assert response.status_code == 200, response.text
        return dict(response.json())

    def wait(self, job_id: str, until: Any, timeout: float = JOB_TIMEOUT_S) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = self.job(job_id)
            if until(job):
                return job
            time.sleep(0.05)
        raise AssertionError(f"job {job_id} did not get there in {timeout} s: {self.job(job_id)}")

    def wait_finished(self, job_id: str) -> dict[str, Any]:
        return self.wait(job_id, lambda job: job["status"] in FINISHED)

    def wait_rendering(self, job_id: str) -> dict[str, Any]:
        """Until the job is running and has classified its first views (mid-job, not at its start or end)."""
        job = self.wait(job_id, lambda job: job["status"] in FINISHED or (job["status"] == "running" and job["done"] > 0))
        assert job["status"] == "running" and job["done"] < job["total"], job
        return job


@pytest.fixture
def apps(tmp_path: Path) -> Iterator[Any]:
    """Start ``viewvote app`` processes on ``tmp_path/viewvote.db``; every one is killed at the end."""
    started: list[AppProcess] = []

    def start() -> AppProcess:
        app = AppProcess(tmp_path / "viewvote.db", tmp_path / f"server-{len(started)}.log")
        started.append(app)
        return app

    yield start
    for app in started:
        app.stop()


def integrity(store: Path) -> str:
    with sqlite3.connect(store) as db:
        return str(db.execute("PRAGMA integrity_check").fetchone()[0])


def test_a_killed_worker_fails_only_its_job(apps: Any) -> None:
    app = apps()
    first = app.submit(60)
    app.wait_rendering(first)
    worker = app.worker()
    worker.send_signal(signal.SIGKILL)
    failed = app.wait_finished(first)
    assert failed["status"] == "failed", failed
    assert "worker process was killed by signal SIGKILL" in failed["error"] and "restarted" in failed["error"]
    assert "\n" not in failed["error"]
    second = app.wait_finished(app.submit(45))
    assert second["status"] == "done", second
    assert app.client.get(f"/api/jobs/{second['id']}/result").status_code == 200
    assert app.worker().pid != worker.pid


def test_the_server_killed_mid_job_then_restarted(apps: Any, tmp_path: Path) -> None:
    store = tmp_path / "viewvote.db"
    app = apps()
    finished = app.wait_finished(app.submit(60))
    assert finished["status"] == "done", finished
    running = app.submit(40)
    app.wait_rendering(running)
    worker = app.worker()
    app.kill()  # the server and its worker, mid-job
    assert not psutil.pid_exists(worker.pid) or worker.status() == psutil.STATUS_ZOMBIE

    journal = json.loads((tmp_path / "viewvote.uploads" / "jobs.json").read_text())
    assert {j["id"]: j["status"] for j in journal["jobs"]} == {finished["id"]: "done", running: "running"}
    assert integrity(store) == "ok"

    again = apps()
    stopped = again.job(running)
    assert stopped["status"] == "failed" and stopped["error"] == STOPPED_RUNNING, stopped
    assert again.job(finished["id"])["status"] == "done"
    result = again.client.get(f"/api/jobs/{finished['id']}/result")
    assert result.status_code == 200 and result.json()["kind"] == "classification", result.text
    assert again.client.get(f"/api/jobs/{finished['id']}/download/views.csv").status_code == 200
    assert again.client.get(f"/api/jobs/{running}/result").status_code == 409
    assert {j["status"] for j in again.client.get("/api/jobs").json()["jobs"]} <= {"done", "failed"}

    new = again.wait_finished(again.submit(36))
    assert new["status"] == "done", new
    assert integrity(store) == "ok"
    with sqlite3.connect(store) as db:
        assert db.execute("SELECT count(*) FROM runs").fetchone()[0] >= 2


# -- the journal itself ---------------------------------------------------------------------------------


def _quick(payload: Any, progress: Any) -> dict[str, Any]:
    progress("work", 1, 1)
    return {"kind": "classification", "ids": [str(payload)], "target": None}


def test_journal_turns_queued_jobs_into_failed_ones_and_keeps_finished_ones(tmp_path: Path) -> None:
    from viewvote.app.jobs import DONE, FAILED, STOPPED_QUEUED, JobQueue

    journal = tmp_path / "jobs.json"
    first = JobQueue(_quick, isolate=False, journal=journal)
    first.start()
    done = first.submit("a", {"n": 1}, "run-a")
    deadline = time.monotonic() + 10
    while first.get(done.id).status != DONE and time.monotonic() < deadline:
        time.sleep(0.01)
    first.stop()
    waiting = first.submit("b", {"n": 2}, "run-b")  # the dispatcher is gone: it stays queued, as at a crash
    saved = json.loads(journal.read_text())
    assert [(j["id"], j["status"]) for j in saved["jobs"]] == [(done.id, DONE), (waiting.id, "queued")]
    assert "payload" not in json.dumps(saved)

    second = JobQueue(_quick, isolate=False, journal=journal)
    assert second.get(waiting.id).status == FAILED and second.get(waiting.id).error == STOPPED_QUEUED
    assert second.get(done.id).status == DONE and second.get(done.id).result == {
        "kind": "classification",
        "ids": ["run-a"],
        "target": None,
    }
    assert json.loads(journal.read_text())["jobs"][1]["status"] == FAILED  # written back at once


def test_journal_is_bounded_and_a_broken_one_is_ignored(tmp_path: Path) -> None:
    from viewvote.app.jobs import DONE, JobQueue

    journal = tmp_path / "jobs.json"
    queue = JobQueue(_quick, isolate=False, keep_finished=3, journal=journal)
    queue.start()
    ids = [queue.submit(f"job {i}", {}, f"run-{i}").id for i in range(8)]
    deadline = time.monotonic() + 20
    while any(j.status != DONE for j in queue.list()) and time.monotonic() < deadline:
        time.sleep(0.01)
    queue.stop()
    saved = json.loads(journal.read_text())["jobs"]
    assert len(saved) <= 4 and saved[-1]["id"] == ids[-1]
    for broken in (b"{not json", b'{"version": 1, "jobs": [{"id": 3}]}', b"[]", b"\xff\xfe"):
        journal.write_bytes(broken)
        assert JobQueue(_quick, isolate=False, journal=journal).list() == []
