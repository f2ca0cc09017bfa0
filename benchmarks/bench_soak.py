"""Soak test of the web app: a steady, bounded loopback load for 30+ minutes; the slopes of memory, fds, threads and the store.

Run ``python benchmarks/bench_soak.py [--minutes 30 --warmup-minutes 5 --interval-s 5 --users 3
--out benchmarks/results/soak.json]``. It

1. starts ``viewvote app`` on 127.0.0.1 (port 0) with a fresh temporary store and upload folder
   (:class:`bench_app_load.Server`: its own process group), warms it (the network table, one job,
   which starts the job worker and loads torch there) and records one study in its store (the app
   lists studies and serves their reports; it cannot run one), then samples it idle for a few seconds;
2. runs ``--users`` client threads (plain ``http.client``, one connection per request, every request
   with a timeout, only 127.0.0.1) for ``--minutes``, each paced to a fixed period, with a role taken
   in turn from :data:`ROLES`:

   * ``jobs`` (every 10 s): a small classification job (6 to 12 views, a random ``fill`` so that it
     misses the result store, as ``bench_app_load``'s :data:`~bench_app_load.JOB_KNOBS`), polled
     until it has finished, then its result and a view image; every 5th one a scene job instead
     (an uploaded scene or the sample scene, 9 views an object), its result, an object's view and,
     where the app has the route, its binary points;
   * ``browse`` (every 2 s, one visit of six in turn): the page and its static files, a model and its
     3D preview, a run and a view image, the job list and the networks, the studies and a report,
     the scenes;
   * ``uploads`` (every 30 s): the bundled frying pan as a zip (3 of 4) or a real scan of the test
     assets as a zip, read back; every 5th one a scene (a simulated table with two real scans, PLY).
     The app has no route that deletes an upload, so their number is capped (``--max-uploads``) and
     the growth of the upload folder is reported.

   A 429 of the full job queue is an expected answer (``queue_full``), anything else not 2xx a failure;
3. samples every ``--interval-s`` from the start to the end of ``--cooldown-s`` after the load: VmRSS,
   open file descriptors and threads of the server's process tree by role, summed over the processes
   of a role (server, job worker, model helper, resource tracker; any other child by the name it
   gave itself, or else by its command line), and the bytes of the store (the SQLite file with its
   ``-wal`` and ``-shm``; its predictions folder apart) and of the upload folder;
4. fits a least-squares line (``numpy.polyfit``) to each series after the warm-up
   (``--warmup-minutes`` of load) up to the end of the load: MB/min for RSS, the store and the
   uploads, 1/min for fds and threads, with each slope's standard error; and the server's RSS idle
   before the load, at its peak and 60 s after the load has ended.

The verdicts (:data:`BOUNDS`): the server's RSS slope under 1 MB/min; its fds and threads flat (slope
under 0.1/min and max - min over the window within a bound); its RSS 60 s after the load within
110 % of its idle RSS. A slope is *conclusive* when twice its standard error is under its bound (a
short run is not). MB are 10**6 bytes. The report goes to ``--out`` (JSON, written atomically), a
Markdown summary to stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import json
import os
import random
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/: the scripts run from this folder

from bench_app_load import (
    FINISHED,
    JOB_KNOBS,
    RESULTS,
    Launched,
    Server,
    _check_local,
    _role,
    _status_kb,
    get_json,
    group_members,
    machine,
    post_json,
    prepare_uploads,
    process_tree,
    request_stats,
    versions,
    wait_for_job,
    warm_every_route,
)

from viewvote._files import write_json_atomic

ROLES = ("jobs", "browse", "uploads")
"""The client threads' roles, in turn (``--users 3``: one each)."""
PERIOD_S = {"jobs": 10.0, "browse": 2.0, "uploads": 30.0}
"""Each role's pace: one step per period (the next one at once when a step took longer; no catch-up)."""
SCENE_EVERY = 5
"""Every 5th job is a scene job, every 5th upload a scene."""
SCENE_SETTINGS = {"azimuth_step": 120.0, "polar_step": 45.0}
"""3 azimuths x 3 polar rings = 9 views an object (as ``tests/test_app_scene.py``)."""
SCENE_OBJECTS = ["red_coffee_mug", "chefmate_8_frypan"]
SAMPLE_SCENE = "sample-frying_pans"
REQUEST_TIMEOUT_S = 60.0
UPLOAD_TIMEOUT_S = 180.0
JOB_TIMEOUT_S = 300.0
"""A client stops polling a job after this long (recorded as ``gave_up``)."""
POLL_S = 0.5
IDLE_S = 10.0
"""Seconds sampled idle after the warm-up, before the load (at least three samples)."""
RECOVERY_AFTER_S = 60.0
BOUNDS: dict[str, float] = {
    "rss_mb_per_min": 1.0,
    "count_per_min": 0.1,
    "range_base": 10.0,
    "range_per_user": 2.0,
    "recovery_ratio": 1.10,
}
"""The targets: RSS slope (MB/min); fd and thread slopes (1/min); RSS after the load over idle RSS.

The range (max - min) of the server's fds and of its threads may be at most ``range_base +
range_per_user * users`` (16 for 3 users): what the load holds while it runs, a socket and a
thread-pool thread per request in flight, SQLite connections, temporary files."""
MB = 1e6


# -- sampling the server's process tree and its files ------------------------------------------------------------


def role_of(pid: int, root: int) -> str:
    """A process's role in the server's tree.

    ``bench_app_load``'s role (server, job worker, model helper, resource tracker), else the name the
    process gave itself (``/proc/<pid>/comm``), else ``other:`` and its command line.
    """
    role = _role(pid, root)
    if role != "other":
        return role
    with contextlib.suppress(OSError):
        comm = Path(f"/proc/{pid}/comm").read_text(errors="replace").strip()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        return comm if not comm.startswith("python") else f"other: {cmdline[:80]}"
    return "other"


def folder_bytes(folder: Path) -> int:
    """Total size of the files under ``folder`` (files that vanish while it walks are skipped)."""
    total = 0
    for dirpath, _, names in os.walk(folder):
        for name in names:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(dirpath, name)).st_size
    return total


class Sampler(threading.Thread):
    """Every ``interval`` s: RSS, fds and threads per role of the server's tree, the store's and the uploads' bytes.

    Parameters
    ----------
    root : int
        The server's pid.
    folder : Path
        The server's folder (``viewvote.db`` and ``uploads/``, as :class:`~bench_app_load.Server` makes them).
    interval : float
        Seconds between samples.
    """

    def __init__(self, root: int, folder: Path, interval: float) -> None:
        super().__init__(name="soak-sampler", daemon=True)
        self.root, self.folder, self.interval = root, folder, interval
        self.phase = "start"
        self.samples: list[dict[str, Any]] = []
        self._stop_event = threading.Event()

    def sample(self) -> None:
        now = time.monotonic()
        rss: dict[str, float] = defaultdict(float)
        fds: dict[str, int] = defaultdict(int)
        threads: dict[str, int] = defaultdict(int)
        processes: Counter[str] = Counter()
        for pid in process_tree(self.root):
            try:
                status = _status_kb(pid)
                n_fds = len(os.listdir(f"/proc/{pid}/fd"))
            except (OSError, IndexError, ValueError):
                continue  # it has just exited
            role = role_of(pid, self.root)
            rss[role] += status.get("VmRSS", 0) * 1024 / MB
            fds[role] += n_fds
            threads[role] += status.get("Threads", 0)
            processes[role] += 1
        store = sum(p.stat().st_size for p in self.folder.glob("viewvote.db*") if p.is_file())  # with -wal and -shm
        self.samples.append(
            {
                "t": now,
                "phase": self.phase,
                "rss_mb": dict(rss),
                "fds": dict(fds),
                "threads": dict(threads),
                "processes": dict(processes),
                "store_mb": store / MB,
                "predictions_mb": folder_bytes(self.folder / "viewvote.predictions") / MB,
                "uploads_mb": folder_bytes(self.folder / "uploads") / MB,
            }
        )

    def run(self) -> None:
        while not self._stop_event.is_set():
            with contextlib.suppress(OSError):
                self.sample()
            self._stop_event.wait(self.interval)

    def stop(self) -> None:
        self._stop_event.set()
        self.join(10.0)


# -- the load ----------------------------------------------------------------------------------------------------


class Load:
    """The client threads: each paced to its role's period until ``deadline``, every request recorded.

    Parameters
    ----------
    url : str
        The server (``http://127.0.0.1:PORT``).
    uploads : list of dict
        ``[{"name", "path"}]`` of the model zips (:func:`bench_app_load.prepare_uploads`).
    scene : Path
        A scene file to upload (PLY).
    max_uploads : int
        Most uploads (models and scenes) in all.
    routes : set of str
        ``"METHOD path"`` of the app's routes (from its OpenAPI description).
    seed : int
    """

    def __init__(
        self, url: str, uploads: list[dict[str, str]], scene: Path, max_uploads: int, routes: set[str], seed: int
    ) -> None:
        _check_local(url)
        host, port = url.removeprefix("http://").split(":")
        self.host, self.port = host, int(port)
        self.files = [(u["name"], Path(u["path"]).read_bytes()) for u in uploads]
        self.scene = scene.read_bytes()
        self.max_uploads, self.routes, self.seed = max_uploads, routes, seed
        self.records: list[dict[str, Any]] = []
        self.jobs: list[dict[str, Any]] = []
        self.models = ["sample-frying_pan"]
        self.scenes = [SAMPLE_SCENE]
        self.uploaded: Counter[str] = Counter()
        self._lock = threading.Lock()
        self.stop = threading.Event()

    # one request

    def call(
        self,
        group: str,
        name: str,
        path: str,
        body: bytes | None = None,
        method: str | None = None,
        timeout: float = REQUEST_TIMEOUT_S,
    ) -> tuple[int, bytes]:
        """One request on a new connection, recorded for ``request_stats``: (status, body); status 0 when no answer came."""
        method = method or ("GET" if body is None else "POST")
        headers = {} if body is None else {"Content-Type": "application/json" if body[:1] == b"{" else "application/octet-stream"}
        start, t0 = time.time(), time.perf_counter()
        status, data, error = 0, b"", ""
        connection = http.client.HTTPConnection(self.host, self.port, timeout=timeout)
        try:
            connection.request(method, path, body=body, headers=headers)
            response = connection.getresponse()
            status, data = response.status, response.read()
        except (OSError, http.client.HTTPException) as exc:
            error = f"{type(exc).__name__}: {exc}"
        finally:
            connection.close()
        refused = status == 429 and method == "POST" and path in ("/api/jobs", "/api/scene-jobs")
        outcome = "ok" if 200 <= status < 300 else "queue_full" if refused else "failure"
        record = {"type": "request", "t": start, "ms": (time.perf_counter() - t0) * 1000, "name": name, "group": group}
        record |= {"status": status, "bytes": len(data), "outcome": outcome}
        if outcome == "failure":
            record |= {
                "error_type": "no answer" if status == 0 else "HTTP error",
                "error": error or data[:300].decode(errors="replace"),
            }
        self.records.append(record)
        return status, data

    def json(self, group: str, name: str, path: str, body: dict[str, Any] | None = None) -> Any:
        """GET (or POST ``body`` as JSON); the decoded answer, or None when it was not 2xx."""
        status, data = self.call(group, name, path, None if body is None else json.dumps(body).encode())
        return json.loads(data) if 200 <= status < 300 else None

    # the roles' steps

    def job(self, rng: random.Random, step: int) -> None:
        """Submit a job (every :data:`SCENE_EVERY` th a scene job), poll it until it has finished, read its result."""
        scene = step % SCENE_EVERY == SCENE_EVERY - 1
        if scene:
            body: dict[str, Any] = {"scene": rng.choice(self.scenes), "settings": SCENE_SETTINGS}
            submitted = self.json("api:scene-submit", "POST /api/scene-jobs", "/api/scene-jobs", body)
        else:
            views = {"azimuth_step": rng.choice(JOB_KNOBS["azimuth_steps"]), "polar_step": JOB_KNOBS["polar_step"]}
            body = {"model": rng.choice(self.models), "views": views, "bootstrap": 0, "networks": [JOB_KNOBS["network"]]}
            body["render"] = {"fill": round(rng.uniform(*JOB_KNOBS["fill"]), 4)}
            submitted = self.json("api:job-submit", "POST /api/jobs", "/api/jobs", body)
        if submitted is None:
            self.stop.wait(2.0)  # the queue is full (or the request failed): back off
            return
        job, deadline = submitted, time.monotonic() + JOB_TIMEOUT_S
        while job is None or job["status"] not in FINISHED:
            if time.monotonic() > deadline:
                self.jobs.append({"id": submitted["id"], "kind": "scene" if scene else "classify", "status": "gave_up"})
                return
            time.sleep(POLL_S)
            job = self.json("api:job-poll", "GET /api/jobs/{id}", f"/api/jobs/{submitted['id']}")
        self.jobs.append(
            {"id": job["id"], "kind": "scene" if scene else "classify", "status": job["status"], "error": job.get("error")}
        )
        if job["status"] != "done":
            return
        if scene:
            result = self.json("api:scene-result", "GET /api/jobs/{id}/result (scene)", job["result_url"]) or {}
            for obj in result.get("objects", [])[:1]:
                self.call(
                    "api:scene-view",
                    "GET /api/jobs/{id}/objects/{o}/views/{i}",
                    f"/api/jobs/{job['id']}/objects/{obj['id']}/views/0",
                )
            if "GET /api/jobs/{job_id}/points.bin" in self.routes:
                self.call("api:scene-points", "GET /api/jobs/{id}/points.bin", f"/api/jobs/{job['id']}/points.bin?n=20000")
        else:
            self.json("api:job-result", "GET /api/jobs/{id}/result", job["result_url"])
            self.call("api:run-images", "GET /api/runs/{id}/images/{i}", f"/api/runs/{job['run_ids'][0]}/images/0")

    def browse(self, rng: random.Random, step: int) -> None:
        """One visit of six in turn: the page, a model, a run, the jobs, the studies, the scenes."""
        visit = step % 6
        if visit == 0:
            for path in ("/", "/static/app.js", "/static/app.css", "/static/viewer.js"):
                self.call("page" if path == "/" else "static", f"GET {path}", path)
            self.json("api:config", "GET /api/config", "/api/config")
        elif visit == 1:
            model = rng.choice((self.json("api:models", "GET /api/models", "/api/models") or {}).get("models") or [None])
            if model is not None:
                self.json("api:models", "GET /api/models/{id}", f"/api/models/{model['id']}")
                path = f"/api/models/{model['id']}/preview.glb?up={model['up']}"
                self.call("api:model-preview", "GET /api/models/{id}/preview.glb", path)
        elif visit == 2:
            runs = [r for r in (self.json("api:runs", "GET /api/runs", "/api/runs") or {}).get("runs", []) if r.get("n_views")]
            if runs:
                run = rng.choice(runs)
                self.json("api:runs", "GET /api/runs/{id}", f"/api/runs/{run['id']}")
                self.call(
                    "api:run-images",
                    "GET /api/runs/{id}/images/{i}",
                    f"/api/runs/{run['id']}/images/{rng.randrange(run['n_views'])}",
                )
        elif visit == 3:
            self.json("api:jobs", "GET /api/jobs", "/api/jobs")
            self.json("api:networks", "GET /api/networks", "/api/networks")
        elif visit == 4:
            for study in ((self.json("api:studies", "GET /api/studies", "/api/studies") or {}).get("studies") or [])[:1]:
                self.call("api:studies", "GET /api/studies/{id}/report", f"/api/studies/{study['id']}/report")
        else:
            scenes = (self.json("api:scenes", "GET /api/scenes", "/api/scenes") or {}).get("scenes") or []
            if scenes:
                self.json("api:scenes", "GET /api/scenes/{id}", f"/api/scenes/{rng.choice(scenes)['id']}")

    def upload(self, rng: random.Random, step: int) -> None:
        """Upload a model zip (every :data:`SCENE_EVERY` th a scene) and read it back; only lists the models past the cap."""
        with self._lock:
            capped = self.uploaded.total() >= self.max_uploads
            if not capped:
                kind = "scene" if step % SCENE_EVERY == SCENE_EVERY - 1 else "model"
                self.uploaded[kind] += 1
                scan = kind == "model" and self.uploaded["model"] % 4 == 2  # the 2nd, 6th, ... model: the scan
        if capped:
            self.json("api:models", "GET /api/models", "/api/models")
            return
        if kind == "scene":
            status, data = self.call(
                "api:scene-upload", "POST /api/scenes", "/api/scenes?name=table.ply", self.scene, timeout=UPLOAD_TIMEOUT_S
            )
            if status == 201:
                self.scenes.append(json.loads(data)["id"])
            return
        name, zipped = self.files[1] if scan else self.files[0]
        status, data = self.call("api:upload", "POST /api/models", f"/api/models?name={name}", zipped, timeout=UPLOAD_TIMEOUT_S)
        if status == 201:
            model_id = json.loads(data)["id"]
            self.json("api:models", "GET /api/models/{id}", f"/api/models/{model_id}")
            self.models.append(model_id)

    # the threads

    def _user(self, number: int, role: str, deadline: float) -> None:
        rng = random.Random(self.seed * 1000 + number)
        step_of: Callable[[random.Random, int], None] = getattr(
            self, {"jobs": "job", "browse": "browse", "uploads": "upload"}[role]
        )
        step, next_at = 0, time.monotonic() + rng.uniform(0, min(5.0, PERIOD_S[role]))  # staggered starts
        while not self.stop.wait(max(0.0, min(next_at, deadline) - time.monotonic())) and time.monotonic() < deadline:
            try:
                step_of(rng, step)
            except Exception as exc:  # a bug of this client (e.g. an answer without a field) is a failure too
                self.records.append(
                    {"type": "user_error", "t": time.time(), "error_type": type(exc).__name__, "error": str(exc)[:300]}
                )
            step += 1
            next_at = max(next_at + PERIOD_S[role], time.monotonic())

    def run(self, users: int, seconds: float) -> None:
        """``users`` threads (roles :data:`ROLES` in turn) until ``seconds`` from now; returns once all have stopped."""
        deadline = time.monotonic() + seconds
        threads = [
            threading.Thread(
                target=self._user, args=(i + 1, ROLES[i % len(ROLES)], deadline), name=f"soak-user-{i + 1}", daemon=True
            )
            for i in range(users)
        ]
        for thread in threads:
            thread.start()
        try:
            for thread in threads:
                thread.join()
        finally:
            self.stop.set()
            for thread in threads:
                thread.join(JOB_TIMEOUT_S + UPLOAD_TIMEOUT_S)


# -- before the load ---------------------------------------------------------------------------------------------


def scene_file(folder: Path) -> Path:
    """Two real scans on a simulated table seen by one depth camera, as a PLY (as ``tests/test_app_scene.py``)."""
    from viewvote.scans.scan_io import ply_bytes
    from viewvote.scene import SimulationSettings, simulate_scene

    cloud, _ = simulate_scene(SCENE_OBJECTS, SimulationSettings(seed=1)).cloud("camera")
    path = folder / "table.ply"
    path.write_bytes(ply_bytes(cloud.points, cloud.colors))
    return path


def warm_up(url: str, store: Path, folder: Path, uploads: list[dict[str, str]]) -> dict[str, Any]:
    """The network table, a first job (the job worker loads torch), every route once, and a study recorded over its runs."""
    from viewvote.report import ReportSection, build_html_report
    from viewvote.store import ResultStore

    t = time.perf_counter()
    get_json(url, "/api/networks", timeout=600.0)
    out: dict[str, Any] = {"networks_s": time.perf_counter() - t}
    t = time.perf_counter()
    status, job = post_json(
        url, "/api/jobs", {"model": "sample-frying_pan", "views": {"azimuth_step": 180, "polar_step": 90}, "bootstrap": 0}
    )
    if status != 202:
        raise RuntimeError(f"the warm-up job was refused: {status} {job}")
    job = wait_for_job(url, job["id"], 600.0)
    if job["status"] != "done":
        raise RuntimeError(f"the warm-up job {job['status']}: {job.get('error')}")
    out["first_job_s"] = time.perf_counter() - t
    t = time.perf_counter()
    warm_every_route(url, job, uploads)  # what the server imports and caches on first use belongs to its idle RSS
    out["every_route_s"] = time.perf_counter() - t
    rows = [
        {
            "network": JOB_KNOBS["network"],
            "views": 0,
            "render": 0,
            "aggregation": "majority",
            "n": 1,
            "correct": 1,
            "accuracy": 1.0,
        }
    ]
    report = build_html_report([ReportSection("Accuracy", rows=rows)], folder / "soak" / "report.html", "Soak study")
    summary = {"name": "soak", "out_dir": str(report.parent), "report": str(report), "n_tasks": 1, "n_failed": 0, "summary": rows}
    with ResultStore(store) as results:
        out["study_id"] = results.add_study(summary, job["run_ids"], out["first_job_s"]).id
    return out


# -- the slopes and verdicts -------------------------------------------------------------------------------------


def fit_line(t_s: Any, y: Any) -> dict[str, Any]:
    """The least-squares line through ``(t_s / 60, y)`` (``numpy.polyfit``, degree 1).

    Parameters
    ----------
    t_s : array_like
        Times, seconds.
    y : array_like
        The values.

    Returns
    -------
    dict
        ``slope_per_min`` (units of ``y`` a minute), ``stderr_per_min`` (its standard error),
        ``intercept``, ``n``, ``first``, ``last``, ``min``, ``max`` and ``range`` of ``y``; the slope
        and its error are None with fewer than 3 points or no spread in time.
    """
    x, v = np.asarray(t_s, dtype=float) / 60.0, np.asarray(y, dtype=float)
    out: dict[str, Any] = {"n": len(v), "slope_per_min": None, "stderr_per_min": None, "intercept": None}
    if len(v):
        out |= {
            "first": float(v[0]),
            "last": float(v[-1]),
            "min": float(v.min()),
            "max": float(v.max()),
            "range": float(np.ptp(v)),
        }
    if len(v) >= 3 and np.ptp(x) > 0:
        slope, intercept = np.polyfit(x, v, 1)
        residuals = v - (slope * x + intercept)
        stderr = np.sqrt(residuals @ residuals / (len(v) - 2) / np.sum((x - x.mean()) ** 2))
        out |= {"slope_per_min": float(slope), "stderr_per_min": float(stderr), "intercept": float(intercept)}
    return out


def series(samples: list[dict[str, Any]], metric: str, role: str | None = None) -> tuple[list[float], list[float]]:
    """``(t_s, values)`` of one metric (of one role; samples without that role are skipped)."""
    pairs = [(s["t_s"], s[metric] if role is None else s[metric].get(role)) for s in samples]
    kept = [(t, v) for t, v in pairs if v is not None]
    return [t for t, _ in kept], [v for _, v in kept]


def slopes(samples: list[dict[str, Any]], start_s: float, end_s: float) -> dict[str, Any]:
    """Every series' line over ``start_s <= t_s <= end_s`` (after the warm-up, up to the end of the load)."""
    window = [s for s in samples if start_s <= s["t_s"] <= end_s]
    roles = sorted({r for s in window for r in s["rss_mb"]})
    out: dict[str, Any] = {"window_s": [start_s, end_s], "samples": len(window)}
    for metric in ("rss_mb", "fds", "threads"):
        out[metric] = {role: fit_line(*series(window, metric, role)) for role in roles}
    for metric in ("store_mb", "predictions_mb", "uploads_mb"):
        out[metric] = fit_line(*series(window, metric))
    return out


def verdicts(fits: dict[str, Any], memory: dict[str, Any], users: int) -> dict[str, dict[str, Any]]:
    """Each target (:data:`BOUNDS`), its value and whether it is met (None: not measured)."""
    out: dict[str, dict[str, Any]] = {}
    for role, fit in fits["rss_mb"].items():
        slope = fit["slope_per_min"]
        out[f"rss {role}"] = {
            "target": f"slope < {BOUNDS['rss_mb_per_min']} MB/min",
            "slope_per_min": slope,
            "conclusive": None if slope is None else 2 * fit["stderr_per_min"] < BOUNDS["rss_mb_per_min"],
            "pass": None if slope is None else slope < BOUNDS["rss_mb_per_min"],
            "issue_target": role == "server",
        }
    for metric in ("fds", "threads"):
        fit = fits[metric].get("server", {})
        slope, bound = fit.get("slope_per_min"), BOUNDS["range_base"] + BOUNDS["range_per_user"] * users
        out[f"{metric} server"] = {
            "target": f"slope < {BOUNDS['count_per_min']}/min and max - min <= {bound:g}",
            "slope_per_min": slope,
            "range": fit.get("range"),
            "conclusive": None if slope is None else 2 * fit["stderr_per_min"] < BOUNDS["count_per_min"],
            "pass": None if slope is None else slope < BOUNDS["count_per_min"] and fit["range"] <= bound,
            "issue_target": True,
        }
    ratio = memory["after_over_idle"]
    out["rss server recovery"] = {
        "target": f"RSS {memory['after_s']:g} s after the load <= {BOUNDS['recovery_ratio']:g} x idle",
        "ratio": ratio,
        "pass": None if ratio is None else ratio <= BOUNDS["recovery_ratio"],
        "issue_target": True,
    }
    return out


def memory_points(samples: list[dict[str, Any]], end_s: float, after_s: float) -> dict[str, Any]:
    """The server's RSS idle before the load (median), its peak during the load, and ``after_s`` s after it."""
    rss = [(s["t_s"], s["phase"], s["rss_mb"].get("server")) for s in samples]
    idle = [v for _, phase, v in rss if phase == "idle" and v is not None]
    during = [v for _, phase, v in rss if phase in ("warmup", "load") and v is not None]
    after = [(t, v) for t, phase, v in rss if phase == "cooldown" and t >= end_s + after_s and v is not None]
    out: dict[str, Any] = {
        "idle_mb": float(np.median(idle)) if idle else None,
        "peak_mb": max(during, default=None),
        "after_s": after_s,
    }
    out["after_mb"] = after[0][1] if after else None
    out["after_sample_s"] = after[0][0] - end_s if after else None
    out["after_over_idle"] = out["after_mb"] / out["idle_mb"] if out["after_mb"] and out["idle_mb"] else None
    return out


# -- the run -----------------------------------------------------------------------------------------------------


def run_soak(
    minutes: float,
    *,
    warmup_minutes: float = 5.0,
    interval_s: float = 5.0,
    users: int = 3,
    cooldown_s: float = 90.0,
    max_uploads: int = 120,
    recovery_after_s: float = RECOVERY_AFTER_S,
    seed: int = 0,
    workdir: Path | None = None,
    launched: Launched | None = None,
) -> dict[str, Any]:
    """A fresh server, its warm-up, ``minutes`` of load, ``cooldown_s`` of rest; the report.

    Parameters
    ----------
    minutes : float
        Minutes of load (the warm-up included).
    warmup_minutes : float
        The first minutes of load, left out of the slopes.
    interval_s : float
        Seconds between samples.
    users : int
        Client threads (roles :data:`ROLES` in turn).
    cooldown_s : float
        Seconds sampled after the load.
    max_uploads : int
        Most uploads in all (the app cannot delete one).
    recovery_after_s : float
        When after the load the server's RSS is compared with its idle RSS.
    seed : int
        Seeds the clients' choices.
    workdir : Path, optional
        The inputs, the server's store, uploads and log (default: a temporary folder, removed after).
    launched : callable, optional
        Called with the server's Popen object.

    Returns
    -------
    dict
        ``settings``, ``warmup``, ``load`` (requests, jobs, uploads, per minute), ``samples`` (``t_s``
        from the start of the load), ``slopes``, ``memory``, ``verdicts`` and ``server`` (its shutdown).
    """
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        root = workdir or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="viewvote-soak-")))
        root.mkdir(parents=True, exist_ok=True)
        uploads, scene = prepare_uploads(root), scene_file(root)
        server = Server(root / "server", launched)
        sampler = Sampler(server.pid, root / "server", interval_s)
        try:
            sampler.start()
            warm = warm_up(server.url, root / "server" / "viewvote.db", root / "studies", uploads)
            routes = {f"{m.upper()} {p}" for p, ops in get_json(server.url, "/api/openapi.json")["paths"].items() for m in ops}
            sampler.phase = "idle"
            time.sleep(max(IDLE_S, 3 * interval_s))
            load = Load(server.url, uploads, scene, max_uploads, routes, seed)
            sampler.phase, load_start = "load", time.monotonic()
            load.run(users, minutes * 60)
            sampler.phase, load_end = "cooldown", time.monotonic()
            time.sleep(cooldown_s)
            healthy = get_json(server.url, "/api/health", timeout=30.0).get("ok") is True
        finally:
            sampler.stop()
            shutdown = server.stop()
        shutdown["group_empty"] = group_members(server.pid) == []
    samples = []
    for s in sampler.samples:
        t_s = round(s.pop("t") - load_start, 2)
        phase = "warmup" if s["phase"] == "load" and t_s < warmup_minutes * 60 else s["phase"]
        samples.append({"t_s": t_s, **s, "phase": phase})
    end_s = load_end - load_start
    fits = slopes(samples, warmup_minutes * 60, end_s)
    memory = memory_points(samples, end_s, recovery_after_s)
    requests = request_stats(load.records)
    per_min = {g: v["count"] * 60 / end_s for g, v in requests["groups"].items() if v.get("count")}
    job_counts = Counter(f"{j['kind']} {j['status']}" for j in load.jobs)
    return {
        "benchmark": "soak",
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "versions": versions(),
        "settings": {
            "minutes": minutes,
            "warmup_minutes": warmup_minutes,
            "interval_s": interval_s,
            "cooldown_s": cooldown_s,
            "users": users,
            "roles": [ROLES[i % len(ROLES)] for i in range(users)],
            "period_s": PERIOD_S,
            "scene_every": SCENE_EVERY,
            "job": {k: JOB_KNOBS[k] for k in ("azimuth_steps", "polar_step", "fill", "network")},
            "scene_job": SCENE_SETTINGS,
            "uploads": [u["name"] for u in uploads] + [f"{scene.name} ({' + '.join(SCENE_OBJECTS)}, simulated)"],
            "max_uploads": max_uploads,
            "delete_routes": sorted(
                r for r in routes if r.startswith("DELETE /api/models") or r.startswith("DELETE /api/scenes")
            ),
            "request_timeout_s": REQUEST_TIMEOUT_S,
            "bounds": BOUNDS,
        },
        "warmup": warm,
        "load": {
            "seconds": end_s,
            "requests": requests,
            "ok_per_min_by_group": per_min,
            "jobs": dict(job_counts),
            "job_failures": [j for j in load.jobs if j["status"] != "done"],
            "uploads": dict(load.uploaded),
        },
        "samples": samples,
        "slopes": fits,
        "memory": memory,
        "verdicts": verdicts(fits, memory, users),
        "server": {"healthy_after_cooldown": healthy, **{k: v for k, v in shutdown.items() if k != "log_tail"}},
        "server_log_tail": shutdown["log_tail"] if shutdown["log_error_lines"] else "",
        "wall_s": time.perf_counter() - start,
    }


def _num(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def summary(report: dict[str, Any]) -> str:
    """The report as Markdown: the load, the slopes table, the verdicts, the latencies."""
    s, load, r, fits = report["settings"], report["load"], report["load"]["requests"], report["slopes"]
    lines = [
        f"Machine: {report['machine']['cpu']}; viewvote {report['versions']['viewvote']}",
        "",
        f"## Soak: {load['seconds'] / 60:.1f} min of load ({s['warmup_minutes']:g} min warm-up left out), "
        f"{s['users']} client threads ({', '.join(s['roles'])}), a sample every {s['interval_s']:g} s",
        "",
        f"{r['total']} requests ({r['total'] * 60 / load['seconds']:.0f}/min): {r['ok']} ok, {r['queue_full_429']} refused "
        f"with 429 (queue full, expected), **{r['failures']} failures**; jobs {load['jobs']}; uploads {load['uploads']} "
        f"(cap {s['max_uploads']}, delete routes: {s['delete_routes'] or 'none'})",
    ]
    lines += [f"- failure: {k['count']} x {k['kind']}" for k in r["failure_kinds"]]
    lines += [
        "",
        f"Slopes over {fits['window_s'][0] / 60:.1f}-{fits['window_s'][1] / 60:.1f} min ({fits['samples']} samples):",
        "",
    ]
    lines += ["| series | role | slope /min | ± stderr | first | last | min | max |", "|---|---|---|---|---|---|---|---|"]
    rows = [
        (f"{m} ({'MB' if m == 'rss_mb' else 'count'})", role, fit)
        for m in ("rss_mb", "fds", "threads")
        for role, fit in fits[m].items()
    ]
    rows += [("store MB (SQLite + wal + shm)", "", fits["store_mb"]), ("store predictions MB", "", fits["predictions_mb"])]
    rows += [("upload folder MB", "", fits["uploads_mb"])]
    for name, role, fit in rows:
        cells = [
            _num(fit["slope_per_min"], 3),
            _num(fit["stderr_per_min"], 3),
            *(_num(fit.get(k), 1) for k in ("first", "last", "min", "max")),
        ]
        lines.append("| " + " | ".join([name, role, *cells]) + " |")
    m = report["memory"]
    lines += [
        "",
        f"Server RSS: idle {_num(m['idle_mb'], 0)} MB, peak {_num(m['peak_mb'], 0)} MB, {m['after_s']:g} s after the load "
        f"{_num(m['after_mb'], 0)} MB ({_num(m['after_over_idle'])} x idle)",
        "",
        "| target | value | conclusive | verdict |",
        "|---|---|---|---|",
    ]
    for name, v in report["verdicts"].items():
        value = (
            _num(v.get("ratio"))
            if "ratio" in v
            else f"{_num(v['slope_per_min'], 3)}/min" + (f", range {v['range']:g}" if v.get("range") is not None else "")
        )
        verdict = {True: "pass", False: "**fail**", None: "-"}[v["pass"]]
        lines.append(
            f"| {name}{'' if v['issue_target'] else ' (info)'}: {v['target']} | {value} | {v.get('conclusive', '-')} "
            f"| {verdict} |"
        )
    lines += ["", "| group | ok | per min | p50 ms | p95 ms | max ms |", "|---|---|---|---|---|---|"]
    for name, g in r["groups"].items():
        if g.get("count"):
            cells = [
                str(g["count"]),
                f"{g['count'] * 60 / load['seconds']:.1f}",
                *(f"{g[k]:.0f}" for k in ("p50_ms", "p95_ms", "max_ms")),
            ]
            lines.append("| " + " | ".join([name, *cells]) + " |")
    sv = report["server"]
    lines += [
        "",
        f"Server: healthy after the cooldown {sv['healthy_after_cooldown']}; stopped in {sv['stop_s']:.1f} s (exit code "
        f"{sv['exit_code']}, SIGKILL needed {sv['killed']}, left over {sv['left_over']}, group empty {sv['group_empty']}, "
        f"log error lines {sv['log_error_lines']})",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="minutes of load, the warm-up included (default 30)")
    parser.add_argument(
        "--warmup-minutes", type=float, default=5.0, help="first minutes of load left out of the slopes (default 5)"
    )
    parser.add_argument("--interval-s", type=float, default=5.0, help="seconds between samples (default 5)")
    parser.add_argument("--users", type=int, default=3, help=f"client threads, roles {', '.join(ROLES)} in turn (default 3)")
    parser.add_argument("--cooldown-s", type=float, default=90.0, help="seconds sampled after the load (default 90)")
    parser.add_argument("--max-uploads", type=int, default=120, help="most uploads in all (default 120)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--workdir", type=Path, default=None, help="keep the server's store and log here (default: a temporary folder)"
    )
    parser.add_argument("--out", type=Path, default=RESULTS / "soak.json")
    args = parser.parse_args(argv)
    if not 0 <= args.warmup_minutes < args.minutes:
        parser.error("--warmup-minutes must be at least 0 and less than --minutes")
    report = run_soak(
        args.minutes,
        warmup_minutes=args.warmup_minutes,
        interval_s=args.interval_s,
        users=args.users,
        cooldown_s=args.cooldown_s,
        max_uploads=args.max_uploads,
        seed=args.seed,
        workdir=args.workdir,
    )
    write_json_atomic(args.out, report)
    print(summary(report))
    print(f"\nwritten: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
