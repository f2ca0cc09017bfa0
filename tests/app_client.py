"""What the app's API tests share: a test client of a fresh app, the wait for a job, a zip of files to upload."""

from __future__ import annotations

import io
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

from fastapi.testclient import TestClient

from viewvote.app.jobs import FINISHED
from viewvote.app.server import create_app


def app_client(folder: Path) -> Iterator[TestClient]:
    """A client of an app whose store and uploads lie in ``folder`` (its job worker started; jobs run in a process)."""
    app = create_app(folder / "viewvote.db", folder / "uploads")
    with TestClient(app, base_url="http://127.0.0.1") as client:
        yield client


def wait_done(client: TestClient, job_id: str, timeout: float = 300.0) -> dict:
    """The job's JSON once it is finished (done, failed or cancelled); fails after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] in FINISHED:
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} did not finish in {timeout} s")


def zip_bytes(members: dict[str, bytes]) -> bytes:
    """A zip (deflated) of ``members``: name inside the zip -> content."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buffer.getvalue()
