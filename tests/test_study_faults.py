"""Faults of a study on a real Dask cluster: workers killed again and again, the scheduler killed mid-study.

A scheduler and workers on 127.0.0.1, each its own process (no nanny: a killed worker stays dead
until the test starts another); the default network on OpenVINO; 42 views per object. After every
fault the study completes or exits with a clear error, and a rerun resumes from the result store
-- finished tasks are not computed again, as the store's counters show -- to the predictions of an
uninterrupted run. Every process is killed with its process group in a finalizer.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from processes import kill_group

from viewvote.classify.scores import Predictions
from viewvote.store import ResultStore
from viewvote.study import run_study

BIN = Path(sys.executable).parent
ENV = {
    **os.environ,
    "VIEWVOTE_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "LP_NUM_THREADS": "1",
    "OMP_WAIT_POLICY": "PASSIVE",
    "DASK_DISTRIBUTED__WORKER__DAEMON": "False",
}
"""As a local cluster's workers run: one thread each (the reference runs so too, and gives the same bits)."""
ONE_NETWORK = """
networks = [{name = "efficientnet_lite0", runtime = "openvino"}]
aggregations = ["majority", "soft"]
[views]
azimuth_step = 60
polar_step = 30
"""


class Cluster:
    """A Dask scheduler and workers, each a process in its own session, started and killed by the test."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.log = (folder / "dask.log").open("a")
        self.processes: list[subprocess.Popen[bytes]] = []
        self.scheduler: subprocess.Popen[bytes] | None = None
        self.address = ""

    def _start(self, command: list[Any]) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(
            [os.fspath(c) for c in command], env=ENV, stdout=self.log, stderr=self.log, start_new_session=True
        )
        self.processes.append(proc)
        return proc

    def start_scheduler(self) -> str:
        scheduler_file = self.folder / f"scheduler-{len(self.processes)}.json"
        self.scheduler = self._start(
            [
                BIN / "dask",
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                scheduler_file,
            ]
        )
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(scheduler_file.read_text())["address"]
        return self.address

    def start_worker(self, name: str) -> subprocess.Popen[bytes]:
        return self._start(
            [
                BIN / "dask",
                "worker",
                self.address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
                *("--name", name),
            ]
        )

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(n, timeout=60)

    def close(self) -> None:
        for proc in self.processes:
            kill_group(proc)
        self.log.close()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.close()


def _study(folder: Path, objects: list[dict[str, object]]) -> Path:
    """The study file of ``objects`` under one network, 42 views each, in ``folder/study``."""
    lines = [ONE_NETWORK.strip(), ""]
    for obj in objects:
        lines += ["[[objects]]", *(f"{key} = {json.dumps(value)}" for key, value in obj.items()), ""]
    path = folder / "study" / "study.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def _predictions(store: Path) -> dict[str, Predictions]:
    with ResultStore(store) as s:
        return {r.cache_key: s.load_predictions(r) for r in s.list_runs("views") if r.cache_key}


def _views_rows(store: Path) -> dict[str, str]:
    """cache key -> run id of every views run (read with sqlite3, as another process sees them)."""
    try:
        with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=0.2) as db:
            return dict(db.execute("SELECT cache_key, id FROM runs WHERE kind = 'views'").fetchall())
    except sqlite3.Error:
        return {}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, study_objects) -> dict[str, Predictions]:
    """The predictions of an uninterrupted run, in process with one thread (as on the workers)."""
    folder = tmp_path_factory.mktemp("reference")
    path = _study(folder, study_objects)
    proc = subprocess.run(
        [BIN / "viewvote", "study", path, "--out", folder / "out", "--workers", "0", "--store", folder / "v.db", "-q"],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    predictions = _predictions(folder / "v.db")
    assert len(predictions) == 3
    return predictions


def _assert_same(got: dict[str, Predictions], expected: dict[str, Predictions]) -> None:
    assert set(got) == set(expected)
    for key, predictions in expected.items():
        assert got[key].top1_labels() == predictions.top1_labels()
        np.testing.assert_array_equal(got[key].probabilities, predictions.probabilities)


def _busy_workers(address: str) -> list[str]:
    """Names of the scheduler's workers that are processing a task."""
    from distributed import Client

    with Client(address, timeout="10s") as client:
        info = client.scheduler_info()["workers"]
        processing = client.processing()
    return [info[w]["name"] for w, tasks in processing.items() if tasks and w in info]


def test_a_study_survives_each_new_worker_killed_three_times_in_a_row(tmp_path, cluster, study_objects, reference):
    address = cluster.start_scheduler()
    workers = {"w0": cluster.start_worker("w0")}
    cluster.wait_for_workers(1)
    killed: list[str] = []
    stop = threading.Event()

    def kill_each_new_worker(times: int) -> None:
        """Kill the busy worker half a second into its task, start another, ``times`` times."""
        while len(killed) < times and not stop.is_set():
            busy = [w for w in _busy_workers(address) if w in workers and w not in killed]
            if not busy:
                time.sleep(0.05)
                continue
            time.sleep(0.5)
            name = busy[0]
            os.killpg(workers[name].pid, signal.SIGKILL)
            workers[name].wait(timeout=30)
            killed.append(name)
            new = f"w{len(killed)}"
            workers[new] = cluster.start_worker(new)

    killer = threading.Thread(target=kill_each_new_worker, args=(3,), daemon=True)
    killer.start()
    store = tmp_path / "v.db"
    try:
        result = run_study(_study(tmp_path, study_objects), tmp_path / "out", scheduler=address, store=store)
    finally:
        stop.set()
        killer.join(timeout=60)
    assert killed == ["w0", "w1", "w2"]
    assert result.failures == [], result.failures
    assert {t["worker"].rsplit(":", 1)[1] for t in result.tasks} == {str(workers["w3"].pid)}  # computed by the survivor
    _assert_same(_predictions(store), reference)
    with ResultStore(store) as s:
        assert s.counters()["renders"] == 3  # each task stored once, whatever was lost with the workers


def test_a_study_whose_scheduler_is_killed_exits_with_one_line_and_resumes(tmp_path, cluster, study_objects, reference):
    address = cluster.start_scheduler()
    cluster.start_worker("w0")
    cluster.wait_for_workers(1)
    path = _study(tmp_path, study_objects)
    store, out = tmp_path / "v.db", tmp_path / "out"
    command = [BIN / "viewvote", "study", path, "--out", out, "--scheduler", address, "--store", store, "-q"]
    client = subprocess.Popen(
        [os.fspath(c) for c in command],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not _views_rows(store) and client.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert cluster.scheduler is not None
        os.killpg(cluster.scheduler.pid, signal.SIGKILL)
        killed_at = time.monotonic()
        _, err = client.communicate(timeout=180)
        waited = time.monotonic() - killed_at
    finally:
        if client.poll() is None:
            os.killpg(client.pid, signal.SIGKILL)
            client.wait(timeout=30)
    before = _views_rows(store)
    assert 1 <= len(before) < 3, "the study finished before its scheduler was killed"
    assert client.returncode == 1, err
    print(err)
    assert "Traceback" not in err and err.count("viewvote: error:") == 1, err
    line = next(line for line in err.splitlines() if line.startswith("viewvote: error:"))
    assert address in line and "rerun" in line, line
    assert waited < 120, waited
    assert not (out / "study.json").exists()
    with ResultStore(store) as s:
        renders = s.counters()["renders"]

    cluster.start_scheduler()  # a new scheduler and worker; the rerun resumes from the store
    cluster.start_worker("w1")
    cluster.wait_for_workers(1)
    command[command.index(address)] = cluster.address
    rerun = subprocess.run([os.fspath(c) for c in command], env=ENV, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    after = _views_rows(store)
    assert len(after) == 3 and all(after[key] == run for key, run in before.items())  # finished tasks kept, not recomputed
    with ResultStore(store) as s:
        assert s.counters()["renders"] == renders + 3 - len(before)
    data = json.loads((out / "study.json").read_text())
    assert {t["key"] for t in data["tasks"] if not t["computed"]} == set(before)
    _assert_same(_predictions(store), reference)


def test_a_study_over_a_texture_bomb_fails_that_task_in_one_line_in_bounded_memory(
    tmp_path, texture_bomb, frypan_path, run_measured
):
    """Issue 26: the bomb's task fails with one line naming the texture; the other object is classified; RSS < 1.5 GB."""
    objects = [
        {"name": "bomb", "files": [str(texture_bomb)], "up": "z", "labels": ["frying pan"]},
        {"name": "frypan", "files": [str(frypan_path)], "up": "z", "labels": ["frying pan"]},
    ]
    path = _study(tmp_path, objects)
    path.write_text(path.read_text() + '\n[textures]\nmax_texture_mp = 16.8\noversize = "downscale"\n')
    env = {**ENV, "VIEWVOTE_CACHE": str(tmp_path / "cache")}
    command = [BIN / "viewvote", "study", path, "--out", tmp_path / "out", "--workers", "0", "--store", tmp_path / "v.db", "-q"]
    returncode, stdout, stderr, peak_mb = run_measured(command, env=env, timeout=300)
    assert peak_mb < 1536, (peak_mb, stderr)
    assert "1 failed" in stdout, (returncode, stdout, stderr)
    (line,) = [line for line in stderr.splitlines() if "bomb" in line]
    assert "bomb.png" in line and "20000 x 20000" in line and "too large to decode" in line
    assert "DecompressionBomb" not in stderr and "Traceback" not in stderr
    print(f"peak RSS of viewvote study over the 20,000 x 20,000 bomb: {peak_mb:.0f} MiB")


def test_a_study_file_takes_a_textures_table(tmp_path, study_objects):
    from viewvote.study import load_study
    from viewvote.study.spec import StudyFileError

    path = _study(tmp_path, study_objects[:1])
    base = path.read_text()
    path.write_text(base + '\n[textures]\nmax_texture_mp = 4\noversize = "refuse"\n')
    study = load_study(path)
    assert (study.textures.max_texture_mp, study.textures.oversize) == (4.0, "refuse")
    assert study.to_dict()["textures"] == {"max_texture_mp": 4.0, "oversize": "refuse"}
    path.write_text(base + "\n[textures]\nmax_texture_mp = 0\nsize = 3\n")
    with pytest.raises(StudyFileError) as err:
        load_study(path)
    assert any("max_texture_mp" in p for p in err.value.problems) and any("size" in p for p in err.value.problems)
