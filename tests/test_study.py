"""Studies: the study file, a real multi-process Dask cluster, resume, failures, the result store shared with evaluate."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from viewvote.aggregate.votes import AGGREGATIONS
from viewvote.evaluate import evaluate_model
from viewvote.store import ResultStore
from viewvote.study import StudyFileError, load_study, run_study, suite_path
from viewvote.views import ViewSphere

BIN = Path(sys.executable).parent
ONE_NETWORK = """
networks = [{name = "efficientnet_lite0", runtime = "openvino"}]
aggregations = ["majority", "soft", "log"]
[views]
azimuth_step = 60
polar_step = 30
"""


def _predictions(store_path: Path, keys: list[str]) -> dict[str, np.ndarray]:
    with ResultStore(store_path) as store:
        return {key: hit[1].probabilities for key in keys if (hit := store.get_predictions(key)) is not None}


def _views_runs(store_path: Path) -> dict[str, tuple[str, str]]:
    """cache key -> (run id, created) of every views run, read with sqlite3 itself (none while the store is being made)."""
    if not store_path.exists():
        return {}
    try:
        with sqlite3.connect(f"file:{store_path}?mode=ro", uri=True) as db:
            return {k: (i, c) for i, k, c in db.execute("SELECT id, cache_key, created FROM runs WHERE kind = 'views'")}
    except sqlite3.OperationalError as exc:  # created by the study, its tables not yet committed
        if "no such table" not in str(exc):
            raise
        return {}


# -- the study file -------------------------------------------------------------------------------


def test_a_study_file_gives_the_product_of_its_settings(tmp_path, study_objects, write_study):
    head = """
networks = ["efficientnet_lite0", {name = "efficientnet_lite1", runtime = "torch"}]
[[views]]
azimuth_step = 60
[[views]]
azimuth_step = 90
max_polar = 90
[negatives]
photos = ["bundled"]
models = ["pkg:pybullet_data/duck.obj@y"]
"""
    study = load_study(write_study(tmp_path, study_objects, head))
    assert [n.name for n in study.networks] == ["efficientnet_lite0", "efficientnet_lite1"]
    assert [n.runtime for n in study.networks] == ["auto", "torch"]
    assert [len(v) for v in study.views] == [42, 4 * 4]
    assert len(study.combinations) == 2 * 2 * 1
    assert study.aggregations == tuple(AGGREGATIONS)  # none listed: every aggregation, the paper's majority first
    assert study.negatives is not None and study.negatives.models[0].up == "y"
    assert Path(study.negatives.models[0].files[0]).name == "duck.obj"
    assert len(study.negatives.photos) >= 10 and all(Path(p).is_file() for p in study.negatives.photos)
    assert [o.name for o in study.objects] == ["frypan", "mug", "bottle"] and len(study.objects[2].files) == 3


def test_a_bad_study_file_is_rejected_with_one_line_per_problem(tmp_path, study_objects, write_study, capsys):
    objects = [
        {**study_objects[0], "labels": ["frying pna"]},
        {**study_objects[1], "files": ["no/such/mug.obj"]},
        {**study_objects[1], "name": "frypan"},
    ]
    head = """
networks = ["efficientnet_lite0", "efficientnet_lite9"]
aggregations = ["majority", "median"]
colour = "red"
[views]
azimuth_step = -5
"""
    path = write_study(tmp_path, objects, head)
    with pytest.raises(StudyFileError) as caught:
        load_study(path)
    lines = str(caught.value).splitlines()
    assert all(line.startswith(f"{path.resolve()}: ") for line in lines)
    text = str(caught.value)
    for expected in (
        "unknown network 'efficientnet_lite9'",
        "unknown aggregation 'median'",
        "unknown key 'colour'",
        "azimuth_step must be > 0",
        "frying pna",
        "missing file no/such/mug.obj",
        "objects 'frypan': duplicate name",
    ):
        assert sum(expected in line for line in lines) == 1, (expected, text)
    from viewvote.cli.main import main

    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--workers", "0", "--store", str(tmp_path / "v.db")]) == 2
    err = capsys.readouterr().err
    assert err.count("viewvote: error:") == 1 and "duplicate name" in err
    assert not out.exists() and not (tmp_path / "v.db").exists()  # rejected before any work


def test_the_realscan_suite_ships_as_a_checked_study_file(capsys):
    study = load_study(suite_path("realscan"))
    assert study.name == "realscan" and len(study.objects) >= 25
    assert [n.name for n in study.networks] == ["efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2"]
    assert [len(v) for v in study.views] == [420]
    assert study.negatives is not None and study.negatives.other_objects and len(study.negatives.photos) >= 10
    assert all(Path(f).is_file() for m in [*study.objects, *study.negatives.models] for f in m.files)
    from viewvote.cli.main import main

    assert main(["study", "--suite", "realscna", "--out", "x"]) == 2
    assert "unknown benchmark suite 'realscna'; known suites: household3d, realscan" in capsys.readouterr().err


CATEGORIES = """
[categories]
pan = "pan.n.01"
cup = "cup.n.01"
"""


def test_categories_let_an_object_go_without_labels(tmp_path, study_objects, write_study):
    objects = [
        {**study_objects[0], "category": "pan"},
        {"name": "pan_again", "files": study_objects[0]["files"], "up": "z", "category": "pan"},
        {**study_objects[1], "category": "cup"},
    ]
    study = load_study(write_study(tmp_path, objects, ONE_NETWORK + CATEGORIES))
    assert study.categories == {"pan": "pan.n.01", "cup": "cup.n.01"}
    assert [(o.name, o.category, o.labels) for o in study.objects] == [
        ("frypan", "pan", ("frying pan",)),
        ("pan_again", "pan", ()),
        ("mug", "cup", ("coffee mug", "cup")),
    ]
    assert [o.name for o in study.labelled] == ["frypan", "mug"]
    assert study.to_dict()["objects"][1]["category"] == "pan" and study.to_dict()["categories"] == study.categories


def test_bad_categories_are_listed_problems(tmp_path, study_objects, write_study):
    objects = [
        {**study_objects[0], "category": "pna"},
        {"name": "nothing", "files": study_objects[0]["files"]},
        {**study_objects[1], "category": 3},
    ]
    head = ONE_NETWORK + '[categories]\npan = "pan.n.01"\nbowl = "bowl.n.99"\nthing = "not a synset"\n'
    with pytest.raises(StudyFileError) as caught:
        load_study(write_study(tmp_path, objects, head))
    text = str(caught.value)
    for expected in (
        "categories.bowl: WordNet has no noun synset 'bowl.n.99'; its senses: bowl.n.01",
        "categories.thing: 'not a synset' is not a WordNet noun synset name",
        "objects 'frypan': category 'pna' is not one of [categories] (did you mean 'pan'?)",
        "objects 'nothing': no accepted labels (and no category)",
        "objects 'mug'.category: expected a string, got 3",
    ):
        assert expected in text, (expected, text)
    with pytest.raises(StudyFileError, match="the file has no \\[categories\\] table"):
        load_study(write_study(tmp_path, [{**study_objects[0], "category": "pan"}], ONE_NETWORK))


def test_members_of_archives_and_catalogs_are_study_files(tmp_path, study_objects, write_study, frypan_path):
    import zipfile

    from viewvote.model.model3d import source_files

    with zipfile.ZipFile(tmp_path / "pan.zip", "w") as archive:
        for file in source_files([frypan_path]):
            archive.write(file, f"pan/{file.name}")
    objects = [
        {"name": "zipped", "files": [f"pan.zip!/pan/{frypan_path.name}"], "up": "z", "labels": ["frying pan"]},
        {"name": "cup", "files": ["sh3f:Scopia/scopia/cup/cup.obj"], "up": "y", "labels": ["cup"]},
    ]
    study = load_study(write_study(tmp_path, objects, ONE_NETWORK))
    assert [Path(o.files[0]).name for o in study.objects] == [frypan_path.name, "cup.obj"]
    assert all(Path(o.files[0]).is_file() for o in study.objects)
    bad = [
        {"name": "a", "files": ["pan.zip!/pan/none.obj"], "labels": ["frying pan"]},
        {"name": "b", "files": ["sh3f:NoCatalog/x/x.obj"], "labels": ["cup"]},
        {"name": "c", "files": ["missing.zip!/x.obj"], "labels": ["cup"]},
    ]
    with pytest.raises(StudyFileError) as caught:
        load_study(write_study(tmp_path, bad, ONE_NETWORK))
    lines = str(caught.value).splitlines()
    assert len(lines) == 3
    for expected in ("holds no file 'pan/none.obj'", "no furniture catalog NoCatalog.sh3f", "missing.zip: no such file"):
        assert sum(expected in line for line in lines) == 1, (expected, lines)
    many = [{"name": f"m{i}", "files": [f"sh3f:NoCatalog/x/{i}.obj"], "labels": ["cup"]} for i in range(5)]
    with pytest.raises(StudyFileError) as caught:
        load_study(write_study(tmp_path, many, ONE_NETWORK))
    (line,) = str(caught.value).splitlines()  # a catalog that is not installed is one problem, not one per object
    assert "objects[0]: no furniture catalog NoCatalog.sh3f" in line and line.endswith("(and 4 more objects of this catalog)")


@pytest.mark.slow
def test_a_three_member_household3d_sub_suite_runs_end_to_end(tmp_path):
    """Two labelled members of two categories and one without an ImageNet class, their real models and Lite0."""
    import tomllib

    suite = tomllib.loads(suite_path("household3d").read_text("utf-8"))
    picked = [
        next(o for o in suite["objects"] if o["category"] == c and bool(o["labels"]) == lab)
        for c, lab in (("bottle", True), ("chair", True), ("stool", False))
    ]
    lines = [ONE_NETWORK.strip(), "[negatives]", 'photos = ["bundled"]', "other_objects = true", "[categories]"]
    lines += [f'"{o["category"]}" = "{suite["categories"][o["category"]]}"' for o in picked]
    for o in picked:
        lines += ["[[objects]]", *(f"{k} = {json.dumps(o[k])}" for k in ("name", "files", "up", "labels", "category"))]
    path = tmp_path / "sub.toml"
    path.write_text("\n".join(lines) + "\n")
    result = run_study(path, tmp_path / "out", workers=0, store=tmp_path / "v.db")
    data = json.loads((tmp_path / "out" / "study.json").read_text())
    tasks = {t["object"]: t for t in data["tasks"]}
    assert len(tasks) == 3 and not result.failures
    stool = tasks[picked[2]["name"]]
    assert stool["labelled"] is False and stool["accepted"] == [] and stool["target_top1_share"] is None
    assert set(stool["labels"]) == set(result.study.aggregations) and stool["paper"] is None
    for row in data["summary"]:
        assert row["n"] == 2 and row["n_unlabelled"] == 1
        assert row["correct"] == sum(tasks[o["name"]]["correct"][row["aggregation"]] for o in picked[:2])
    assert {c["category"] for c in data["categories"]} == {"bottle", "chair", "stool"}
    for row in data["categories"]:
        (member,) = [o for o in picked if o["category"] == row["category"]]
        assert row["members"] == 1 and row["n"] == (1 if member["labels"] else 0)
        if member["labels"]:
            right = tasks[member["name"]]["correct"][row["aggregation"]]
            assert row["correct"] == int(right) and row["called"] == (
                {} if right else {tasks[member["name"]]["labels"][row["aggregation"]]: 1}
            )
            assert tasks[member["name"]]["paper"]["n_negatives"] > 42  # the photos and both other members' views
    assert all(c["object"] != stool["object"] for c in data["confusions"])
    report = (tmp_path / "out" / "report.html").read_text()
    assert "Accuracy per category" in report and (tmp_path / "out" / "categories.csv").is_file()


# -- failures, reuse of evaluate's predictions, the paper's row ------------------------------------------


@pytest.mark.slow
def test_failed_tasks_are_recorded_and_the_rest_of_the_study_runs(tmp_path, study_objects, write_study, monkeypatch, capsys):
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")  # densenet121's weights are not on this machine
    broken = tmp_path / "broken.obj"
    broken.write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\nthis is not an OBJ file\n")
    objects = [study_objects[1], {"name": "broken", "files": [str(broken)], "up": "z", "labels": ["cup"]}]
    head = ONE_NETWORK.replace('runtime = "openvino"}]', 'runtime = "openvino"}, {name = "densenet121", runtime = "torch"}]')
    from viewvote.cli.main import main

    store = tmp_path / "v.db"
    assert (
        main(
            [
                "study",
                str(write_study(tmp_path, objects, head)),
                "--out",
                str(tmp_path / "out"),
                "--workers",
                "0",
                "--store",
                str(store),
                "-q",
            ]
        )
        == 0
    )
    data = json.loads((tmp_path / "out" / "study.json").read_text())
    by_task = {(t["object"], t["network"]): t for t in data["tasks"]}
    assert len(by_task) == 4
    good = by_task[("mug", "efficientnet_lite0")]
    assert good["error"] is None and good["labels"]["majority"] in ("coffee mug", "cup") and good["run"]
    assert "broken.obj" in by_task[("broken", "efficientnet_lite0")]["error"]
    assert "densenet121" in by_task[("mug", "densenet121")]["error"] and by_task[("mug", "densenet121")]["labels"] == {}
    assert {(f["object"], f["network"]) for f in data["failures"]} == {k for k, t in by_task.items() if t["error"]}
    lite0 = next(s for s in data["summary"] if s["network"] == "efficientnet_lite0" and s["aggregation"] == "majority")
    assert (lite0["n"], lite0["n_failed"]) == (1, 1)
    assert "densenet121" in capsys.readouterr().err
    assert len(_views_runs(store)) == 1  # only what succeeded is stored
    with ResultStore(store) as s:
        assert s.counters()["cache_hits"] == 0  # what the study computed is not counted as served from the store


@pytest.mark.slow
def test_a_study_reuses_what_evaluate_stored_and_reports_its_row(tmp_path, study_objects, write_study):
    store = tmp_path / "v.db"
    photos = tmp_path / "photos"
    from viewvote.model.photos import write_negative_folder

    write_negative_folder(photos)
    mug = study_objects[1]
    evaluation = evaluate_model(
        mug["files"],
        "coffee mug, cup",
        negatives=photos,
        networks=["efficientnet_lite0"],
        views=ViewSphere(azimuth_step=60),
        up="z",
        store=store,
        n_boot=0,
        runtime="openvino",
    )
    with ResultStore(store) as s:
        before = s.counters()
    path = write_study(tmp_path, [mug], ONE_NETWORK, tail='[negatives]\nphotos = ["photos"]\n')
    result = run_study(path, tmp_path / "out", workers=0, store=store)
    with ResultStore(store) as s:
        after = s.counters()
        assert after["renders"] == before["renders"]  # the views came from the store
        assert after["cache_hits"] == before["cache_hits"] + 2  # the views and the photos, each read once
        assert s.list_runs("study")[0].id == result.run_id
    (task,) = result.tasks
    assert task["computed"] is False and task["run"] == evaluation.get("efficientnet_lite0").views.run.id
    row = evaluation.get("efficientnet_lite0").row
    assert task["paper"]["overall_success"] == pytest.approx(row.overall_success)
    assert task["paper"]["view_success"] == pytest.approx(row.view_success)
    assert task["paper"]["threshold"] == pytest.approx(row.threshold)
    assert task["labels"]["majority"] == evaluation.get("efficientnet_lite0").labeling
    assert (tmp_path / "out" / "report.html").is_file()


# -- a real cluster, a worker killed mid-study ------------------------------------------------------------


def _stop(processes: list[subprocess.Popen]) -> None:
    for p in processes:
        if p.poll() is None:
            p.terminate()
    for p in processes:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and two single-threaded workers on 127.0.0.1, each its own process; stopped by their pids."""
    from distributed import Client

    env = {**os.environ, "VIEWVOTE_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE", "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    log = (tmp_path / "dask.log").open("w")
    scheduler_file = tmp_path / "scheduler.json"
    processes = [
        subprocess.Popen(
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
            ],
            env=env,
            stdout=log,
            stderr=log,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        workers = [
            subprocess.Popen(
                [
                    BIN / "dask",
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                    "--name",
                    f"w{i}",
                ],
                env=env,
                stdout=log,
                stderr=log,
            )
            for i in range(2)
        ]
        processes += workers
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        _stop(processes)
        log.close()


@pytest.mark.slow
def test_a_study_on_a_cluster_survives_a_killed_worker_with_identical_predictions(
    tmp_path, study_objects, write_study, dask_cluster, monkeypatch
):
    address, workers = dask_cluster
    path = write_study(tmp_path, study_objects)
    victim = workers[0]
    killed: list[int] = []

    def kill_one_worker(state):
        if state.done >= 1 and not killed:
            os.kill(victim.pid, signal.SIGKILL)
            killed.append(state.done)

    result = run_study(path, tmp_path / "cluster", scheduler=address, store=tmp_path / "cluster.db", progress=kill_one_worker)
    assert killed == [1] and victim.wait(timeout=10) == -signal.SIGKILL
    assert result.failures == [] and len(result.tasks) == 3 * 2
    computed_by = [int(t["worker"].rsplit(":", 1)[1]) for t in result.tasks]
    assert computed_by.count(victim.pid) <= 1 and computed_by.count(workers[1].pid) >= 5
    survivor = [t for t in result.tasks if t["worker"].endswith(f":{workers[1].pid}")]
    for network in ("efficientnet_lite0", "efficientnet_lite1"):  # each network built once per worker, not once per task
        assert sum(t["built_network"] for t in survivor if t["network"] == network) == 1

    monkeypatch.setenv("VIEWVOTE_THREADS", "1")  # as on the workers
    reference = run_study(path, tmp_path / "local", workers=0, store=tmp_path / "local.db")
    keys = [t["key"] for t in result.tasks]
    assert keys == [t["key"] for t in reference.tasks]
    on_cluster, in_process = _predictions(tmp_path / "cluster.db", keys), _predictions(tmp_path / "local.db", keys)
    assert len(on_cluster) == len(in_process) == 6
    for key in keys:
        assert np.array_equal(on_cluster[key], in_process[key])
    assert [t["labels"] for t in result.tasks] == [t["labels"] for t in reference.tasks]
    assert result.summary == reference.summary


# -- resume -----------------------------------------------------------------------------------------------


def _as_in_a_terminal() -> None:
    """The child's Ctrl-C as in a terminal's foreground job, though pytest may run with SIGINT ignored.

    A shell without job control starts a background job (``pytest ... &``, as CI scripts do) with
    SIGINT ignored; its children inherit that, Python then installs no KeyboardInterrupt handler,
    and the study ignores the test's SIGINT and finishes all its tasks.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
def test_an_interrupted_study_resumes_without_computing_a_finished_task_again(tmp_path, study_objects, write_study):
    path = write_study(tmp_path, study_objects, ONE_NETWORK)
    store, out = tmp_path / "v.db", tmp_path / "out"
    command = [BIN / "viewvote", "study", path, "--out", out, "--workers", "1", "--store", store, "-q"]
    first = subprocess.Popen(
        command,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_as_in_a_terminal,
    )
    deadline = time.monotonic() + 300
    while not _views_runs(store) and time.monotonic() < deadline and first.poll() is None:
        time.sleep(0.02)
    os.killpg(first.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole process group
    _, err = first.communicate(timeout=120)
    assert first.returncode == 130, (len(_views_runs(store)), err)
    assert "interrupted" in err and not (out / "study.json").exists()
    before = _views_runs(store)
    assert 1 <= len(before) < 3
    with ResultStore(store) as s:
        renders = s.counters()["renders"]

    second = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    after = _views_runs(store)
    assert len(after) == 3 and all(after[key] == run for key, run in before.items())  # same rows, not written again
    with ResultStore(store) as s:
        assert s.counters()["renders"] == renders + 3 - len(before)
    data = json.loads((out / "study.json").read_text())
    assert {t["key"] for t in data["tasks"] if not t["computed"]} == set(before)
    assert all(t["error"] is None for t in data["tasks"])


# -- the Dask dashboard: a link only where the scheduler serves one -----------------------------------------


@pytest.fixture
def local_scheduler():
    """``start(dashboard)``: a Dask scheduler on 127.0.0.1 in a thread here, with its dashboard or not; closed at the end."""
    import asyncio
    import threading

    from distributed import Scheduler

    running: list[tuple[threading.Thread, threading.Event]] = []

    def start(dashboard: bool) -> str:
        ready: list[Scheduler | BaseException] = []
        stop = threading.Event()

        async def serve() -> None:
            try:
                scheduler = await Scheduler(host="127.0.0.1", port=0, dashboard=dashboard, dashboard_address="127.0.0.1:0")
            except BaseException as exc:
                ready.append(exc)
                raise
            ready.append(scheduler)
            while not stop.is_set():
                await asyncio.sleep(0.05)
            await scheduler.close()

        thread = threading.Thread(target=asyncio.run, args=(serve(),), daemon=True)
        thread.start()
        running.append((thread, stop))
        deadline = time.monotonic() + 30
        while not ready and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ready and not isinstance(ready[0], BaseException), ready
        return ready[0].address

    yield start
    for thread, stop in running:
        stop.set()
        thread.join(timeout=30)
        assert not thread.is_alive()


def _http_status(url: str) -> int:
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return int(response.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


def test_a_scheduler_without_a_dashboard_gives_no_link(local_scheduler):
    from distributed import Client

    from viewvote.study.cluster import DaskCluster, served_dashboard

    address = local_scheduler(False)
    with Client(address, timeout="20s") as client:  # what Dask itself says: a link to a page that is not there
        assert client.dashboard_link.startswith("http://127.0.0.1:")
        assert _http_status(client.dashboard_link) == 404
        assert served_dashboard(client) is None
    with DaskCluster(scheduler=address) as cluster:
        assert cluster.description == f"scheduler {address}" and cluster.dashboard_link is None


def test_a_scheduler_with_a_dashboard_gives_its_link_and_the_link_answers(local_scheduler):
    pytest.importorskip("bokeh", reason="the study extra (bokeh) serves the dashboard")
    from viewvote.study.cluster import DaskCluster

    with DaskCluster(scheduler=local_scheduler(True)) as cluster:
        link = cluster.dashboard_link
        assert link is not None and link.startswith("http://127.0.0.1:") and link.endswith("/status")
        assert _http_status(link) == 200
    assert cluster.dashboard_link is None  # closed


def test_the_study_bar_prints_the_dashboard_line_only_with_a_link(capsys):
    from viewvote.cli.study_command import StudyBar
    from viewvote.study.run import StudyProgress

    for link in (None, "http://127.0.0.1:8787/status"):
        bar = StudyBar(quiet=True)
        bar(StudyProgress(0, 4, where="scheduler tcp://127.0.0.1:8786", dashboard=link))
        bar.close()
        err = capsys.readouterr().err
        assert err.startswith("4 tasks, 0 already in the store on scheduler tcp://127.0.0.1:8786\n")
        assert ("Dask dashboard:" in err) == (link is not None) and (link is None or f"Dask dashboard: {link}\n" in err)


@pytest.mark.slow
def test_a_study_on_a_scheduler_without_a_dashboard_prints_no_link(tmp_path, study_objects, write_study, dask_cluster):
    address, _ = dask_cluster  # `dask scheduler --no-dashboard`
    path = write_study(tmp_path, study_objects[:1], ONE_NETWORK)
    done = subprocess.run(
        [BIN / "viewvote", "study", path, "--out", tmp_path / "out", "--scheduler", address, "--store", tmp_path / "v.db", "-q"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert f"on scheduler {address}" in done.stderr and "Dask dashboard" not in done.stderr, done.stderr
