"""Faults around the result store: SIGKILL mid-write, a full or read-only disk, a damaged database or ``.npz``.

Real processes (the ``viewvote`` command), the bundled and test-extra scans, the default network on
OpenVINO, real file systems: a small tmpfs that fills up and a read-only mount (we run as root).
Where mounting is refused, ``RLIMIT_FSIZE`` stands in for the full disk and a ``0555`` folder, with
the child's CAP_DAC_OVERRIDE dropped, for the read-only one (``VIEWVOTE_TEST_NO_MOUNT=1`` forces
these). Every process a test starts is killed by its process group in a finalizer, every mount
unmounted in one.
"""

from __future__ import annotations

import ctypes
import json
import os
import random
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from processes import kill_group

from viewvote._files import FileWriteError, file_sha256, is_temporary
from viewvote.classify.scores import Predictions
from viewvote.pipeline import classify_model
from viewvote.store import ResultStore, StoreError, StoreWriteError
from viewvote.views import ViewSphere

BIN = Path(sys.executable).parent
SPHERE = ["--azimuth-step", "60", "--polar-step", "30"]
"""42 views: 6 azimuths x 7 rings."""
NETWORK = ["--network", "efficientnet_lite0", "--runtime", "openvino"]
ENV = {**os.environ, "VIEWVOTE_THREADS": "1", "OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}
"""One thread per process: the killed runs, their reruns and the reference compute the same bits."""
FORCE_FALLBACK = os.environ.get("VIEWVOTE_TEST_NO_MOUNT") == "1"
"""Set to exercise the stand-ins for a full and a read-only file system where mounting works."""


# -- processes, mounts, the store's invariants -------------------------------------------------------------


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[str]]]:
    """Processes started by a test (each in its own session); killed with their process group at the end."""
    started: list[subprocess.Popen[str]] = []
    yield started
    for proc in started:
        kill_group(proc)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def _start(processes: list[subprocess.Popen[str]], command: list[Any], **kwargs: Any) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [os.fspath(c) for c in command],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=kwargs.pop("env", ENV),
        **kwargs,
    )
    processes.append(proc)
    return proc


def _run(processes: list[subprocess.Popen[str]], command: list[Any], timeout: float = 300, **kwargs: Any) -> tuple[int, str, str]:
    proc = _start(processes, command, **kwargs)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


@pytest.fixture
def mounts() -> Iterator[Callable[[Path, str], bool]]:
    """``mount(folder, options)``: a tmpfs there (``size=...``, ``ro``); False where mounting is refused. Unmounted at the end."""
    mounted: list[Path] = []

    def mount(folder: Path, options: str) -> bool:
        folder.mkdir(parents=True, exist_ok=True)
        if FORCE_FALLBACK:
            return False
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", os.fspath(folder)], capture_output=True)
        if done.returncode == 0:
            mounted.append(folder)
        return done.returncode == 0

    yield mount
    for folder in reversed(mounted):
        if subprocess.run(["umount", os.fspath(folder)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", os.fspath(folder)], capture_output=True)


def _remount_read_only(folder: Path) -> None:
    subprocess.run(["mount", "-o", "remount,ro", os.fspath(folder)], check=True, capture_output=True)


def _file_size_limit(n_bytes: int) -> Callable[[], None]:
    """A ``preexec_fn``: the child may write no file beyond ``n_bytes`` (its writes fail with EFBIG)."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, n_bytes))

    return limit


@contextmanager
def _files_up_to(n_bytes: int | None) -> Iterator[None]:
    """This process may write no file beyond ``n_bytes`` meanwhile (the stand-in for a full disk in process)."""
    if n_bytes is None:
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def _without_dac_override() -> None:
    """A ``preexec_fn``: the child runs as root without CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH, so a 0555 folder stops it."""
    libc = ctypes.CDLL(None, use_errno=True)
    for capability in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, dropped from the bounding set before the exec
        if libc.prctl(24, capability, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def stored_predictions(store_path: Path) -> dict[str, Predictions]:
    """The store's invariants after any fault, and its predictions by cache key.

    ``PRAGMA integrity_check`` passes; every row with predictions points to a complete file of the
    recorded checksum and row count (no half record); no temporary file is referenced.
    """
    if not store_path.exists():
        return {}
    with sqlite3.connect(store_path) as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = db.execute(
            "SELECT cache_key, predictions_path, predictions_sha256, n_images FROM runs WHERE predictions_path IS NOT NULL"
        ).fetchall()
    out = {}
    for key, relative, sha, n_images in rows:
        path = store_path.parent / relative
        assert path.is_file() and not is_temporary(path), relative
        assert sha is not None and file_sha256(path) == sha, relative
        predictions = Predictions.load(path)
        assert len(predictions) == n_images
        out[key] = predictions
    return out


def _temporary_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if is_temporary(p)] if folder.exists() else []


def _one_line_error(err: str, *names: object) -> str:
    """The single ``viewvote: error:`` line of ``err`` (no traceback), which names every one of ``names``."""
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("viewvote: error:")]
    assert len(lines) == 1, err
    for name in names:
        assert os.fspath(name) in lines[0], (name, lines[0])
    return lines[0]


def _prediction_rows(store_path: Path) -> int:
    try:
        with sqlite3.connect(f"file:{store_path}?mode=ro", uri=True, timeout=0.2) as db:
            return int(db.execute("SELECT COUNT(*) FROM runs WHERE predictions_path IS NOT NULL").fetchone()[0])
    except sqlite3.Error:  # not created yet
        return 0


def _kill_when(proc: subprocess.Popen[str], ready: Callable[[], bool], timeout: float = 300) -> bool:
    """SIGKILL ``proc``'s process group as soon as ``ready()`` (polled every 10 ms); False if it ended first."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        if ready():
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
            return True
        time.sleep(0.01)
    return False


def _assert_same(got: dict[str, Predictions], expected: dict[str, Predictions]) -> None:
    assert set(got) == set(expected)
    for key, predictions in expected.items():
        assert got[key].top1_labels() == predictions.top1_labels(), key
        np.testing.assert_array_equal(got[key].probabilities, predictions.probabilities, err_msg=key)


@pytest.fixture(scope="module")
def photos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from viewvote.model.photos import write_negative_folder

    return write_negative_folder(tmp_path_factory.mktemp("photos") / "photos")


# -- SIGKILL mid-write ----------------------------------------------------------------------------------


def _kill_points(processes, command, store: Path, seed: int) -> list[str]:
    """Kill ``command`` three times while it writes ``store``: at its first row, at a seeded delay, at its next row."""
    tried = []
    proc = _start(processes, command)
    assert _kill_when(proc, lambda: _prediction_rows(store) >= 1), proc.communicate()[1]
    tried.append(f"first row ({_prediction_rows(store)} rows)")
    stored_predictions(store)

    delay = random.Random(seed).uniform(1.0, 5.0)
    proc = _start(processes, command)
    started = time.monotonic()
    _kill_when(proc, lambda: time.monotonic() - started >= delay)
    tried.append(f"after {delay:.2f} s ({_prediction_rows(store)} rows)")
    stored_predictions(store)

    before = _prediction_rows(store)
    proc = _start(processes, command)
    if _kill_when(proc, lambda: _prediction_rows(store) > before):
        tried.append(f"next row ({_prediction_rows(store)} rows)")
    stored_predictions(store)
    return tried


def test_evaluate_killed_mid_write_leaves_a_whole_store_and_resumes_to_the_same_results(
    tmp_path, processes, mug_path, frypan_path, photos
):
    def command(store: Path) -> list[Any]:
        return [
            BIN / "viewvote",
            "evaluate",
            mug_path,
            "--up",
            "z",
            "--target",
            "coffee mug, cup",
            "--negatives",
            photos,
            "--negative-model",
            f"{frypan_path}@z",
            *SPHERE,
            *NETWORK,
            "--bootstrap",
            "0",
            "--store",
            store,
            "-q",
        ]

    reference_store, store = tmp_path / "reference" / "v.db", tmp_path / "killed" / "v.db"
    reference = _start(processes, command(reference_store))  # uninterrupted, meanwhile
    tried = _kill_points(processes, command(store), store, seed=13)
    print(f"evaluate killed: {tried}")
    assert len(tried) >= 2, tried
    rc, _, err = _run(processes, command(store))
    assert rc == 0, err
    _, err = reference.communicate(timeout=300)
    assert reference.returncode == 0, err
    got, expected = stored_predictions(store), stored_predictions(reference_store)
    assert len(expected) == 3  # the mug's views, the frying pan's views, the photos
    _assert_same(got, expected)
    with ResultStore(store) as s:
        assert s.counters()["classifications"] <= 3 + len(tried)  # each kill loses at most the run it was writing


def test_a_study_killed_mid_write_leaves_a_whole_store_and_resumes_to_the_same_results(
    tmp_path, processes, study_objects, write_study
):
    head = """
networks = [{name = "efficientnet_lite0", runtime = "openvino"}]
aggregations = ["majority", "soft"]
[views]
azimuth_step = 60
polar_step = 30
"""
    path = write_study(tmp_path, study_objects, head)

    def command(store: Path, out: Path) -> list[Any]:
        return [BIN / "viewvote", "study", path, "--out", out, "--workers", "0", "--store", store, "-q"]

    store, out = tmp_path / "killed" / "v.db", tmp_path / "killed" / "out"
    reference_store, reference_out = tmp_path / "reference" / "v.db", tmp_path / "reference" / "out"
    reference = _start(processes, command(reference_store, reference_out))
    tried = _kill_points(processes, command(store, out), store, seed=7)
    print(f"study killed: {tried}")
    assert len(tried) >= 2, tried
    if (out / "study.json").exists():  # written atomically: complete or absent
        json.loads((out / "study.json").read_text())
    rc, _, err = _run(processes, command(store, out))
    assert rc == 0, err
    _, err = reference.communicate(timeout=300)
    assert reference.returncode == 0, err
    got, expected = stored_predictions(store), stored_predictions(reference_store)
    assert len(expected) == 3
    _assert_same(got, expected)
    data, reference_data = (json.loads((o / "study.json").read_text()) for o in (out, reference_out))
    assert [(t["key"], t["labels"]) for t in data["tasks"]] == [(t["key"], t["labels"]) for t in reference_data["tasks"]]
    assert data["summary"] == reference_data["summary"]


# -- a full disk, a read-only one ---------------------------------------------------------------------


def _classify(model: Path, *options: object) -> list[Any]:
    return [BIN / "viewvote", "classify", model, "--up", "z", *SPHERE, *NETWORK, "-q", *options]


def test_a_store_on_a_disk_that_fills_up_fails_with_one_line_and_keeps_what_it_had(
    tmp_path, processes, mounts, mug_path, frypan_path
):
    """Sizes that run out in the thumbnails, in the predictions and in SQLite's log; a first run that fits stays whole."""
    cases = []
    for size_kb in (48, 200, 420, 700):
        folder = tmp_path / f"disk{size_kb}"
        mounted = mounts(folder, f"size={size_kb}k")
        store = folder / "v.db"
        limit = {} if mounted else {"preexec_fn": _file_size_limit(size_kb * 1024 // 2)}  # no file beyond half of it
        before: dict[str, Predictions] = {}
        outcomes = []
        for model in (mug_path, frypan_path):
            rc, _, err = _run(processes, _classify(model, "--store", store), **limit)
            if rc == 0:
                before = stored_predictions(store)
                outcomes.append("stored")
                continue
            assert rc == 1, err
            line = _one_line_error(err, folder)
            assert any(w in line for w in ("No space left on device", "disk is full", "File too large", "disk I/O error")), line
            outcomes.append(line.split(": ")[-1])
            break
        cases.append((size_kb, outcomes))
        assert outcomes[-1] != "stored" or size_kb == 700, (size_kb, outcomes)
        after = stored_predictions(store)  # whole, and holding exactly what was stored before the failure
        assert set(after) == set(before)
        assert _temporary_files(folder) == []
    print(f"disk-full cases (kB, outcomes): {cases}")
    assert any(o[-1] != "stored" for _, o in cases), cases
    if mounted:  # a disk, unlike a limit per file, fills up over runs: one run fitted, the next did not
        assert any(len(o) == 2 and o[-1] != "stored" for _, o in cases), cases


def test_a_store_whose_disk_fills_between_writes_never_keeps_a_half_record(tmp_path, mounts, classified):
    """In process, the real predictions of a classified mug written again and again into a tmpfs a filler file fills."""
    real = classified[1]["mug"]
    folder = tmp_path / "disk"
    mounted = mounts(folder, "size=1m")
    failures: dict[str, int] = {}
    with ResultStore(folder / "v.db") as store:
        for i in range(20):  # fill the disk further before each write
            if mounted:  # leave 400 kB free, then 20 kB less before each write
                stats = os.statvfs(folder)
                (folder / f"filler{i}").write_bytes(b"\0" * max(0, stats.f_bavail * stats.f_frsize - (400 - 20 * i) * 1024))
            rows_before = len(store)
            try:
                with _files_up_to(None if mounted else 200_000 - 10_000 * i):
                    store.put_predictions(f"key-{i}", real.predictions, kind="views", settings={"i": i})
            except (StoreWriteError, FileWriteError) as exc:
                assert "\n" not in str(exc) and os.fspath(folder) in str(exc), exc
                failures[type(exc).__name__] = failures.get(type(exc).__name__, 0) + 1
                assert len(store) == rows_before
            stored = stored_predictions(folder / "v.db")
            assert len(stored) == len(store)
            for predictions in stored.values():
                np.testing.assert_array_equal(predictions.probabilities, real.predictions.probabilities)
            assert _temporary_files(folder) == []
    print(f"writes failed by the filling disk: {failures}")
    assert failures, "the disk never filled up"


def test_a_read_only_store_or_output_folder_fails_with_one_line_and_is_left_unchanged(tmp_path, processes, mounts, mug_path):
    seed = tmp_path / "seed"
    rc, _, err = _run(processes, _classify(mug_path, "--store", seed / "v.db"))
    assert rc == 0, err
    folder = tmp_path / "ro"
    options: dict[str, Any] = {}
    if mounts(folder, "size=4m"):
        shutil.copytree(seed, folder, dirs_exist_ok=True)
        (folder / "out").mkdir()
        _remount_read_only(folder)
    else:  # a folder of mode 0555 and a root that honours it
        shutil.copytree(seed, folder, dirs_exist_ok=True)
        (folder / "out").mkdir()
        for p in [folder, *folder.rglob("*")]:
            p.chmod(0o555 if p.is_dir() else 0o444)
        options = {"preexec_fn": _without_dac_override}
    snapshot = {p: file_sha256(p) for p in folder.rglob("*") if p.is_file()}

    rc, _, err = _run(processes, _classify(mug_path, "--store", folder / "v.db"), **options)
    assert rc == 1, err
    _one_line_error(err, folder / "v.db")
    rc, _, err = _run(processes, _classify(mug_path, "--store", folder / "new" / "v.db"), **options)
    assert rc == 1, err
    _one_line_error(err, folder / "new")
    study = tmp_path / "study.toml"
    study.write_text(
        'networks = ["efficientnet_lite0"]\n[views]\nazimuth_step = 60\n'
        f'[[objects]]\nname = "mug"\nfiles = ["{mug_path}"]\nup = "z"\nlabels = ["coffee mug"]\n'
    )
    rc, _, err = _run(
        processes, [BIN / "viewvote", "study", study, "--out", folder / "out" / "s", "--store", seed / "v.db"], **options
    )
    assert rc == 1, err  # refused before any work
    _one_line_error(err, folder / "out" / "s")
    if not options:  # the output folder (the store is writable; its run is served from it)
        rc, _, err = _run(processes, _classify(mug_path, "--store", seed / "v.db", "--out", folder / "out"))
        assert rc == 1, err
        _one_line_error(err, folder / "out")
    assert {p: file_sha256(p) for p in folder.rglob("*") if p.is_file()} == snapshot
    if options:  # for pytest to remove it
        for p in [folder, *folder.rglob("*")]:
            p.chmod(0o755 if p.is_dir() else 0o644)


# -- a damaged database or .npz -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def classified(
    tmp_path_factory: pytest.TempPathFactory, mug_path: Path, frypan_path: Path, lite0: Any, renderer: Any
) -> tuple[Path, dict[str, Any]]:
    """A store holding the real views runs of the mug and the frying pan (42 views each), and their results."""
    store = tmp_path_factory.mktemp("classified") / "v.db"
    sphere = ViewSphere(azimuth_step=60, polar_step=30)
    results = {
        name: classify_model(path, lite0, sphere, up="z", store=store, renderer=renderer)
        for name, path in (("mug", mug_path), ("frypan", frypan_path))
    }
    return store, results


def _copy_store(store: Path, folder: Path) -> Path:
    shutil.copytree(store.parent, folder)
    return folder / store.name


def _another_database(path: Path) -> None:
    path.unlink()
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE photos (name TEXT, taken TEXT)")
    db.close()


def test_a_damaged_database_is_refused_with_one_line_naming_it(tmp_path, processes, classified):
    store, _ = classified
    cases = {
        "garbage": lambda p: p.write_bytes(random.Random(3).randbytes(p.stat().st_size)),
        "truncated to half": lambda p: os.truncate(p, p.stat().st_size // 2),
        "truncated to 100 bytes": lambda p: os.truncate(p, 100),
        "a text file": lambda p: p.write_text("id,kind\n1,views\n"),
        "another SQLite database": _another_database,
    }
    for i, (what, damage) in enumerate(cases.items()):
        copy = _copy_store(store, tmp_path / f"case{i}")
        for side in copy.parent.glob(f"{copy.name}-*"):  # -wal, -shm: the damage is to the database itself
            side.unlink()
        damage(copy)
        with pytest.raises(StoreError, match="is not a viewvote store") as caught:
            ResultStore(copy)
        assert os.fspath(copy) in str(caught.value) and "\n" not in str(caught.value), what
        if i < 2:
            rc, _, err = _run(processes, [BIN / "viewvote", "runs", "list", "--store", copy])
            assert rc == 2, (what, err)
            assert "is not a viewvote store" in _one_line_error(err, copy)


def test_an_empty_or_foreign_store_file_is_refused_by_the_commands_and_the_app_and_left_untouched(tmp_path, processes, mug_path):
    from viewvote.app import create_app

    empty, text = tmp_path / "empty.sqlite", tmp_path / "notes.db"
    empty.touch()
    text.write_text("id,kind\n1,views\n")
    foreign = tmp_path / "photos.db"
    foreign.touch()
    _another_database(foreign)  # an SQLite database of another program
    before = {p: p.read_bytes() for p in tmp_path.iterdir()}
    for path, problem in (
        (empty, "is an empty file, not a viewvote store"),
        (text, "is not a viewvote store"),
        (foreign, "is not a viewvote store"),
    ):
        for command in (
            [BIN / "viewvote", "runs", "list", "--store", path],
            _classify(mug_path, "--store", path),
            [BIN / "viewvote", "app", "--port", "0", "--store", path],
        ):
            rc, _, err = _run(processes, command, timeout=120)
            assert rc == 2, (command, err)
            assert problem in _one_line_error(err, path), err
        with pytest.raises(StoreError, match=problem) as caught:
            create_app(store_path=path, upload_dir=tmp_path / "uploads")
        assert os.fspath(path) in str(caught.value) and "\n" not in str(caught.value)
    # the refused files are unchanged and no file was added beside them (the app makes its uploads folders first)
    assert {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before


def test_a_deleted_truncated_or_swapped_npz_is_recomputed_never_served(tmp_path, classified, mug_path, lite0, renderer):
    store, results = classified
    mug, frypan = results["mug"], results["frypan"]
    sphere = ViewSphere(azimuth_step=60, polar_step=30)

    def swap(p: Path) -> None:
        shutil.copyfile(p.parent / Path(frypan.run.predictions_path).name, p)

    def flip(p: Path) -> None:
        data = bytearray(p.read_bytes())
        data[len(data) // 2] ^= 0x01
        p.write_bytes(bytes(data))

    cases = {
        "deleted": lambda p: p.unlink(),
        "truncated": lambda p: os.truncate(p, p.stat().st_size // 2),
        "replaced by the frying pan's": swap,
        "one bit flipped": flip,
    }
    for i, (what, damage) in enumerate(cases.items()):
        copy = _copy_store(store, tmp_path / f"case{i}")
        damage(copy.parent / mug.run.predictions_path)
        with ResultStore(copy) as s:
            if what != "deleted":
                with pytest.raises(StoreError, match="missing or unreadable"):
                    s.load_predictions(mug.run.id)
            renders = s.counters()["renders"]
        again = classify_model(mug_path, lite0, sphere, up="z", store=copy, renderer=renderer)
        np.testing.assert_array_equal(again.predictions.probabilities, mug.predictions.probabilities, err_msg=what)
        with ResultStore(copy) as s:
            assert s.counters()["renders"] == renders + 1, what  # computed again, not served
            assert again.run is not None and again.run.id != mug.run.id
        stored = stored_predictions(copy)
        assert len(stored) == 2
        np.testing.assert_array_equal(stored[mug.run.cache_key].probabilities, mug.predictions.probabilities)
        np.testing.assert_array_equal(stored[frypan.run.cache_key].probabilities, frypan.predictions.probabilities)
