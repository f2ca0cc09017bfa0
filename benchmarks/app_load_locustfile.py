"""Locust users of the app's load benchmark (run by ``benchmarks/bench_app_load.py``, never imported by it).

Locust runs on gevent, which monkey-patches the standard library, so this file lives in locust's
own process. ``bench_app_load.py`` starts ``locust -f benchmarks/app_load_locustfile.py`` headless
against a ``viewvote app`` it started on 127.0.0.1 and passes its settings in the JSON file named
by ``VIEWVOTE_LOAD_CONFIG``:

``records``
    A JSON-lines file this process appends one line to per request (its route, group, status,
    latency, size and outcome), per job accepted or refused, per job seen finished, and per error
    in a user's own code; the benchmark computes every statistic from it.
``uploads``
    ``[{"name": ..., "path": ...}]``: the model files the uploading users send (the bundled frying
    pan as a zip, a real scan from the test assets as a zip).
``job``
    The job requests' knobs: ``azimuth_steps``, ``polar_step``, ``fill`` (a [low, high] range drawn
    from, so that almost every job misses the result store and really renders and classifies),
    ``network``, ``bursts``, ``follow_events`` (the share of bursts whose first job is
    followed over server-sent events, as the page does, instead of polled), ``max_poll_s``.
``seed``
    Seeds each user's random choices (``seed + user number``).

Three kinds of user (weights 2 : 2 : 1, each kind present once there are 3 users):

* :class:`BrowsingUser` loads the page and its static files, lists models, networks, runs, jobs
  and studies, opens a run's result and a few of its view images, a model and its 3D preview,
  a network's labels and a target's resolution;
* :class:`JobUser` submits a burst of 1-4 small classification jobs (``bursts``) of the sample or of
  an uploaded model and polls each one's progress (or follows its server-sent events) until it has
  finished, then reads its result and one view image; a 429 (the job queue is full) is an expected
  answer, recorded as ``queue_full``, and the user backs off;
* :class:`UploadingUser` uploads the zips and reads the new model back.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import time
from typing import Any

from locust import HttpUser, between, events, task

CONFIG: dict[str, Any] = json.loads(open(os.environ["VIEWVOTE_LOAD_CONFIG"], encoding="utf-8").read())
_RECORDS = open(CONFIG["records"], "a", encoding="utf-8", buffering=1)  # closed when locust quits
_NUMBERS = itertools.count(1)
_LAST_END: dict[Any, float] = {}
UPLOADS = [(u["name"], open(u["path"], "rb").read()) for u in CONFIG["uploads"]]
STATIC_FILES = [
    "/static/app.css",
    "/static/app.js",
    "/static/charts.js",
    "/static/viewer.js",
    "/static/favicon.svg",
    "/static/vendor/three/three.module.js",
]
SUBMIT = "POST /api/jobs"


def group_of(name: str) -> str:
    """The route group of a request name (``'GET /api/runs/{id}'`` -> ``'api:runs'``).

    Parameters
    ----------
    name : str
        ``'METHOD path'`` with ids replaced by ``{id}``-style placeholders.

    Returns
    -------
    str
        ``'page'``, ``'static'`` or ``'api:<group>'``.
    """
    method, path = name.split(" ", 1)
    if path == "/":
        return "page"
    if path.startswith("/static/") or path == "/favicon.ico":
        return "static"
    if path.startswith("/api/runs/") and "/images/" in path:
        return "api:run-images"
    if path.startswith("/api/jobs"):
        if method == "POST":
            return "api:job-submit"
        if path.endswith("/result") or "/images/" in path:
            return "api:job-result"
        if path.endswith("/events"):
            return "api:job-events"
        return "api:job-poll" if "{id}" in path else "api:jobs"
    if path.startswith("/api/models"):
        if method == "POST":
            return "api:upload"
        return "api:model-preview" if path.endswith("preview.glb") else "api:models"
    for prefix in ("networks", "targets", "runs", "studies", "config", "health"):
        if path.startswith(f"/api/{prefix}"):
            return "api:networks" if prefix == "targets" else f"api:{prefix}"
    return "api:other"


def _write(record: dict[str, Any]) -> None:
    _RECORDS.write(json.dumps(record, separators=(",", ":")) + "\n")


@events.request.add_listener
def _on_request(
    request_type: str,
    name: str,
    response_time: float,
    response_length: int,
    response: Any = None,
    context: dict[str, Any] | None = None,
    exception: BaseException | None = None,
    start_time: float | None = None,
    **_: Any,
) -> None:
    """One line per request: a 429 of the job queue is ``queue_full`` (expected), any other error a failure."""
    status = getattr(response, "status_code", 0) or 0
    context = context or {}
    label = f"{request_type} {name}"
    user = context.get("user")
    end = (start_time or time.time()) + response_time / 1000
    previous = _LAST_END.get(user)
    _LAST_END[user] = end
    if exception is None:
        outcome = "queue_full" if label == SUBMIT and status == 429 else "ok"
    else:
        outcome = "failure"
    record = {
        "type": "request",
        "t": start_time,
        "ms": response_time,
        "name": label,
        "group": group_of(label),
        "status": status,
        "bytes": response_length,
        "outcome": outcome,
        "user": user,
        "role": context.get("role"),
        # since this user's previous request ended: its session's connection was idle that long
        "idle_s": None if previous is None or start_time is None else start_time - previous,
    }
    if exception is not None:
        cause = getattr(response, "error", None)  # the transport's own exception when no answer came (status 0)
        if status == 0 and cause is not None and cause is not exception:
            exception = cause
        record["error"] = " ".join(str(exception).split())[:300]
        record["error_type"] = type(exception).__name__
    _write(record)


@events.user_error.add_listener
def _on_user_error(user_instance: Any, exception: BaseException, tb: Any = None, **_: Any) -> None:
    """An exception in a user's own code is a failure too (it would otherwise only be logged)."""
    record = {"type": "user_error", "t": time.time(), "user": getattr(user_instance, "number", None)}
    _write({**record, "error_type": type(exception).__name__, "error": " ".join(str(exception).split())[:300]})


@events.quitting.add_listener
def _on_quitting(**_: Any) -> None:
    _RECORDS.flush()
    _RECORDS.close()


class AppUser(HttpUser):
    """What every user shares: a number, a role and a seeded random generator."""

    abstract = True
    role = "user"

    def on_start(self) -> None:
        self.number = next(_NUMBERS)
        self.rng = random.Random(CONFIG["seed"] * 1000 + self.number)

    def context(self) -> dict[str, Any]:
        return {"user": self.number, "role": self.role}

    def get_json(self, path: str, name: str | None = None) -> Any:
        """GET ``path`` (under the request name ``name``); its JSON, or None when it failed."""
        with self.client.get(path, name=name or path, catch_response=True) as response:
            if response.status_code != 200:
                response.failure(f"HTTP {response.status_code}: {response.text[:200]}")
                return None
            try:
                return response.json()
            except ValueError:
                response.failure("the answer is not JSON")
                return None

    def get_bytes(self, path: str, name: str, magic: bytes = b"") -> bytes | None:
        """GET ``path``; its body, which must start with ``magic`` (e.g. a PNG signature)."""
        with self.client.get(path, name=name, catch_response=True) as response:
            if response.status_code != 200:
                response.failure(f"HTTP {response.status_code}: {response.text[:200]}")
                return None
            if not response.content.startswith(magic):
                response.failure(f"the body does not start with {magic!r}")
                return None
            return response.content


class BrowsingUser(AppUser):
    """Someone looking around: the page, its static files, lists, past runs and their images."""

    weight = 2
    role = "browse"
    wait_time = between(0.3, 1.5)

    def on_start(self) -> None:
        super().on_start()
        self.page_load()  # a browser opens the page first; then the tasks are drawn at random

    @task(2)
    def page_load(self) -> None:
        self.get_bytes("/", "/", b"<!DOCTYPE html>")
        for path in STATIC_FILES:
            self.get_bytes(path, path)
        for path in ("/api/config", "/api/models", "/api/networks", "/api/runs", "/api/jobs", "/api/studies"):
            self.get_json(path)

    @task(4)
    def open_run(self) -> None:
        runs = (self.get_json("/api/runs") or {}).get("runs") or []
        if not runs:
            return
        run = self.rng.choice(runs)
        self.get_json(f"/api/runs/{run['id']}", "/api/runs/{id}")
        for index in self.rng.sample(range(run.get("n_views") or 1), min(3, run.get("n_views") or 1)):
            self.get_bytes(f"/api/runs/{run['id']}/images/{index}", "/api/runs/{id}/images/{i}", b"\x89PNG")

    @task(1)
    def open_model(self) -> None:
        models = (self.get_json("/api/models") or {}).get("models") or []
        if not models:
            return
        model = self.rng.choice(models)
        self.get_json(f"/api/models/{model['id']}", "/api/models/{id}")
        self.get_bytes(f"/api/models/{model['id']}/preview.glb?up={model['up']}", "/api/models/{id}/preview.glb", b"glTF")

    @task(1)
    def networks(self) -> None:
        network = CONFIG["job"]["network"]
        self.get_json("/api/networks")
        self.get_json(f"/api/networks/{network}/labels", "/api/networks/{name}/labels")
        target = self.rng.choice(["frying pan", "pan", "plate", "cup"])
        self.get_json(f"/api/targets?network={network}&target={target}", "/api/targets")


class JobUser(AppUser):
    """Someone classifying: submit a burst of small jobs, follow their progress, read their results, repeat."""

    weight = 2
    role = "jobs"
    wait_time = between(0.3, 0.8)  # also the polling interval

    def on_start(self) -> None:
        super().on_start()
        self.jobs: list[dict[str, Any]] = []
        self.models = ["sample-frying_pan"]

    @task
    def step(self) -> None:
        if not self.jobs:
            for _ in range(self.rng.choice(CONFIG["job"]["bursts"])):
                if not self.submit():
                    break
            if self.jobs and self.rng.random() < CONFIG["job"]["follow_events"]:
                self.follow(self.jobs[0])  # as the page does: server-sent events until the job has finished
        else:
            for job in list(self.jobs):
                self.poll(job)

    def submit(self) -> bool:
        """Submit one job; False when the queue was full (after backing off) or the request failed."""
        knobs = CONFIG["job"]
        if self.rng.random() < 0.2:  # now and then, see what has been uploaded
            listed = (self.get_json("/api/models") or {}).get("models") or []
            self.models = [m["id"] for m in listed] or self.models
        body = {
            "model": self.rng.choice(self.models),
            "views": {"azimuth_step": self.rng.choice(knobs["azimuth_steps"]), "polar_step": knobs["polar_step"]},
            "render": {"fill": round(self.rng.uniform(*knobs["fill"]), 4)},
            "networks": [knobs["network"]],
            "bootstrap": 0,
        }
        sent = time.time()
        accepted = None
        with self.client.post("/api/jobs", json=body, name="/api/jobs", catch_response=True) as response:
            if response.status_code == 429:
                response.success()  # the queue is full: a correct answer, counted apart from failures
                _write({"type": "job_refused", "t": sent, "user": self.number, "role": self.role})
            elif response.status_code != 202:
                response.failure(f"HTTP {response.status_code}: {response.text[:200]}")
            else:
                accepted = response.json()
        if response.status_code == 429:
            time.sleep(self.rng.uniform(1.0, 3.0))  # back off (gevent's sleep)
        if accepted is None:
            return False
        job = {"id": accepted["id"], "sent": sent, "accepted": time.time()}
        self.jobs.append(job)
        _write({"type": "job", "t": sent, "t_accepted": job["accepted"], "id": job["id"], "user": self.number})
        return True

    def poll(self, job: dict[str, Any]) -> None:
        job_id = job["id"]
        data = self.get_json(f"/api/jobs/{job_id}", "/api/jobs/{id}")
        if data is None:
            return
        if data["status"] in ("queued", "running"):
            if time.time() - job["accepted"] > CONFIG["job"]["max_poll_s"]:
                _write({"type": "job_gave_up", "t": time.time(), "id": job_id, "user": self.number, "status": data["status"]})
                self.jobs.remove(job)
            return
        self.finished(job, data)

    def follow(self, job: dict[str, Any]) -> None:
        """Read ``/api/jobs/{id}/events`` until an event says the job has finished (or the stream ends)."""
        last: dict[str, Any] | None = None
        path = f"/api/jobs/{job['id']}/events"
        timeout = (10, CONFIG["job"]["max_poll_s"])
        with self.client.get(path, name="/api/jobs/{id}/events", stream=True, timeout=timeout, catch_response=True) as response:
            if response.status_code != 200 or not response.headers.get("content-type", "").startswith("text/event-stream"):
                response.failure(f"HTTP {response.status_code} {response.headers.get('content-type')}: {response.text[:200]}")
                return
            for line in response.iter_lines(decode_unicode=True):
                if line and line.startswith("data: "):
                    last = json.loads(line[6:])
                    if last["status"] not in ("queued", "running"):
                        break
            if last is None or last["status"] in ("queued", "running"):
                response.failure(f"the event stream ended before the job finished (last: {last and last['status']})")
                return
        self.finished(job, last)

    def finished(self, job: dict[str, Any], data: dict[str, Any]) -> None:
        """A job seen finished (by polling or by its events): read its result and a view image, or record its failure."""
        job_id = job["id"]
        _write({"type": "job_seen", "t": time.time(), "id": job_id, "user": self.number, "status": data["status"]})
        self.jobs.remove(job)
        if data["status"] != "done":
            with self.client.get(f"/api/jobs/{job_id}", name="/api/jobs/{id} (finished)", catch_response=True) as response:
                response.failure(f"job {data['status']}: {data.get('error')}")
            return
        self.get_json(data["result_url"], "/api/jobs/{id}/result")
        if data.get("run_ids"):
            self.get_bytes(f"/api/runs/{data['run_ids'][0]}/images/0", "/api/runs/{id}/images/{i}", b"\x89PNG")


class UploadingUser(AppUser):
    """Someone bringing models: upload a zip (the sample, or a real scan), read the new model back."""

    weight = 1
    role = "upload"
    # Think times stay under uvicorn's keep-alive timeout (5 s): a connection reused after 5 s idle is
    # closed by the server as the request arrives, and requests retries no POST (a client-side race,
    # reported apart; it is not what this benchmark measures).
    wait_time = between(1.0, 4.0)

    @task
    def upload(self) -> None:
        name, data = self.rng.choice(UPLOADS)
        with self.client.post(f"/api/models?name={name}", data=data, name="/api/models", catch_response=True) as response:
            if response.status_code != 201:
                response.failure(f"HTTP {response.status_code}: {response.text[:200]}")
                return
            entry = response.json()
        self.get_json(f"/api/models/{entry['id']}", "/api/models/{id}")
