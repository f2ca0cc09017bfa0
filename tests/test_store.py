"""The result store: round trips, cache keys, counters, errors, atomicity and crash safety."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from processes import communicate_all

from viewvote._files import files_sha256, is_temporary
from viewvote.classify.scores import Predictions
from viewvote.errors import ViewvoteError
from viewvote.networks import imagenet_1k_labels
from viewvote.store import ResultStore, RunRecord, StoreError, UnknownRunError, cache_key, package_versions

SETTINGS = {"views": {"n_azimuth": 60, "polar": [0, 30, 60, 90, 120, 150, 180]}, "render": {"size": 224, "fov": 30.0}}
SHA = "ab" * 32


def make_predictions(n: int = 420, seed: int = 0) -> Predictions:
    """Real-shaped predictions: (n, 1000) float32 rows that sum to 1, ImageNet labels, view angles."""
    rng = np.random.default_rng(seed)
    logits = rng.normal(size=(n, 1000)).astype(np.float32)
    p = np.exp(logits)
    p /= p.sum(axis=1, keepdims=True)
    az_i, po_i = np.meshgrid(np.arange(60), np.arange(7), indexing="xy")
    az_i, po_i = az_i.ravel()[:n], po_i.ravel()[:n]
    return Predictions(
        p.astype(np.float32),
        imagenet_1k_labels(),
        "efficientnet_lite0",
        "lite0-imagenet-v1",
        az_i * 6.0,
        po_i * 30.0,
        az_i.astype(np.int64),
        po_i.astype(np.int64),
    )


def views_key(settings: dict | None = None) -> str:
    return cache_key("views", SHA, settings or SETTINGS, "efficientnet_lite0", "lite0-imagenet-v1")


def put(store: ResultStore, key: str, predictions: Predictions | None = None, **kw) -> RunRecord:
    args = dict(
        kind="views",
        model_path="mug.obj",
        model_sha256=SHA,
        settings=SETTINGS,
        network="efficientnet_lite0",
        weights_id="lite0-imagenet-v1",
        duration_s=1.5,
        result={"majority": "coffee mug"},
    )
    args.update(kw)
    return store.put_predictions(key, predictions if predictions is not None else make_predictions(), **args)


def assert_same(a: Predictions, b: Predictions) -> None:
    assert a.probabilities.dtype == b.probabilities.dtype == np.float32
    np.testing.assert_array_equal(a.probabilities, b.probabilities)
    assert a.labels == b.labels and a.network == b.network and a.weights_id == b.weights_id
    for name in ("azimuth", "polar", "azimuth_index", "polar_index"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.fixture()
def store(tmp_path: Path):
    with ResultStore(tmp_path / "db" / "viewvote.db") as s:
        yield s


def npz_files(store: ResultStore) -> list[Path]:
    return sorted(store.predictions_dir.glob("*")) if store.predictions_dir.exists() else []


def test_schema_and_layout(store: ResultStore) -> None:
    assert store.path.is_file()
    assert store.predictions_dir == store.path.parent / "viewvote.predictions"
    with sqlite3.connect(store.path) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == 1
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"runs", "counters", "evaluation_inputs"} <= tables
    assert store.counters() == {"renders": 0, "classifications": 0, "descriptors": 0, "cache_hits": 0}


def test_round_trip_and_cache_hit(store: ResultStore) -> None:
    predictions = make_predictions()
    key = views_key()
    assert store.get_predictions(key) is None
    record = put(store, key, predictions)
    assert len(record.id) == 12 and int(record.id, 16) >= 0
    assert record.kind == "views" and record.cache_key == key and record.n_images == 420
    assert record.settings == SETTINGS and record.result == {"majority": "coffee mug"}
    assert record.predictions_path == f"viewvote.predictions/{record.id}.npz"
    assert (store.path.parent / record.predictions_path).is_file()
    assert record.versions["python"] and record.versions["numpy"] == np.__version__
    assert store.counters() == {"renders": 1, "classifications": 1, "descriptors": 0, "cache_hits": 0}

    hit = store.get_predictions(key)
    assert hit is not None
    got_record, got = hit
    assert got_record == record
    assert_same(got, predictions)
    np.testing.assert_allclose(got.probabilities.sum(axis=1), 1.0, rtol=1e-5)
    assert store.counters()["cache_hits"] == 1
    store.get_predictions(key)
    assert store.counters() == {"renders": 1, "classifications": 1, "descriptors": 0, "cache_hits": 2}
    assert_same(store.load_predictions(record), predictions)
    assert_same(store.load_predictions(record.id), predictions)


def test_cache_key_is_canonical_and_sensitive() -> None:
    reordered = {"render": {"fov": 30.0, "size": 224}, "views": dict(reversed(list(SETTINGS["views"].items())))}
    assert views_key(reordered) == views_key()
    assert len(views_key()) == 64
    other = [
        views_key({**SETTINGS, "render": {"size": 256, "fov": 30.0}}),
        cache_key("negatives", SHA, SETTINGS, "efficientnet_lite0", "lite0-imagenet-v1"),
        cache_key("views", "cd" * 32, SETTINGS, "efficientnet_lite0", "lite0-imagenet-v1"),
        cache_key("views", SHA, SETTINGS, "efficientnet_lite1", "lite0-imagenet-v1"),
        cache_key("views", SHA, SETTINGS, "efficientnet_lite0", "other-weights"),
    ]
    assert len({views_key(), *other}) == 6


def test_different_settings_miss(store: ResultStore) -> None:
    put(store, views_key())
    changed = {**SETTINGS, "render": {"size": 256, "fov": 30.0}}
    assert store.get_predictions(views_key(changed)) is None
    assert store.counters()["cache_hits"] == 0


def test_negatives_count_classifications_only(store: ResultStore, tmp_path: Path) -> None:
    files = []
    for i in range(3):
        files.append(tmp_path / f"neg{i}.jpg")
        files[-1].write_bytes(bytes([i]) * 100)
    digest = files_sha256(files)
    assert digest != files_sha256(list(reversed(files)))
    key = cache_key("negatives", digest, {"files": digest}, "efficientnet_lite0", "lite0-imagenet-v1")
    record = put(
        store,
        key,
        make_predictions(3),
        kind="negatives",
        model_path=None,
        model_sha256=None,
        settings={"files": digest},
        result=None,
    )
    assert record.kind == "negatives" and record.n_images == 3 and record.result is None
    assert store.counters() == {"renders": 0, "classifications": 1, "descriptors": 0, "cache_hits": 0}
    with pytest.raises(ValueError, match="unknown prediction run kind 'evaluation'"):
        put(store, "k", kind="evaluation")


def test_list_get_and_evaluations(store: ResultStore) -> None:
    first = put(store, views_key())
    second = put(store, views_key({"other": 1}), make_predictions(seed=1))
    summary = {"accuracy": np.float64(0.75), "n_models": np.int64(2), "per_class": {"mug": [1, 0]}}
    evaluation = store.add_evaluation(summary, [first.id, second], duration_s=3.0)
    assert evaluation.kind == "evaluation" and evaluation.cache_key is None and evaluation.predictions_path is None
    assert evaluation.result == {"accuracy": 0.75, "n_models": 2, "per_class": {"mug": [1, 0]}}
    assert evaluation.inputs == (first.id, second.id)
    assert [r.id for r in store.list_runs()] == [evaluation.id, second.id, first.id]
    assert [r.id for r in store.list_runs("views")] == [second.id, first.id]
    assert [r.id for r in store.list_runs("evaluation")] == [evaluation.id]
    assert store.list_runs("negatives") == []
    assert store.get_run(first.id) == first
    assert store.get_run(evaluation.id) == evaluation
    assert len(store) == 3
    as_dict = evaluation.to_dict()
    assert json.loads(json.dumps(as_dict))["inputs"] == [first.id, second.id]
    with pytest.raises(StoreError, match="has no predictions"):
        store.load_predictions(evaluation)
    with pytest.raises(UnknownRunError):
        store.add_evaluation({}, ["nope"])
    assert len(store) == 3


def test_unknown_run_id_message(store: ResultStore) -> None:
    records = [put(store, views_key({"i": i}), make_predictions(10, seed=i)) for i in range(4)]
    target = records[1].id
    typo = target[:-1] + ("0" if target[-1] != "0" else "1")
    with pytest.raises(UnknownRunError) as info:
        store.get_run(typo)
    message = str(info.value)
    assert isinstance(info.value, ViewvoteError) and isinstance(info.value, KeyError)
    assert "\n" not in message
    assert message.startswith(f"unknown run id '{typo}'; the store {store.path} has 4 runs (newest: ")
    newest = [r.id for r in reversed(records)][:3]
    assert f"(newest: {', '.join(newest)})" in message
    assert f"did you mean '{target}'" in message
    with pytest.raises(UnknownRunError, match=r"unknown run id 'a b'; .* has 4 runs"):
        store.get_run("a\nb")


def test_unknown_run_id_empty_store(store: ResultStore) -> None:
    with pytest.raises(UnknownRunError, match=r"^unknown run id 'abc'; the store .* has 0 runs$"):
        store.get_run("abc")


def test_failed_insert_leaves_no_row_and_no_file(store: ResultStore, monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(self, conn, values):
        assert (store.path.parent / values["predictions_path"]).is_file()  # the npz was written first
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(ResultStore, "_insert_run", boom)
    with pytest.raises(StoreError, match=rf"^cannot write the store {store.path}: disk I/O error$"):
        put(store, views_key())
    monkeypatch.undo()
    assert store.list_runs() == []
    assert npz_files(store) == []
    assert store.counters() == {"renders": 0, "classifications": 0, "descriptors": 0, "cache_hits": 0}
    assert store.get_predictions(views_key()) is None


def test_failed_npz_write_leaves_nothing(store: ResultStore, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_save(self, path):
        raise OSError("no space left on device")

    monkeypatch.setattr(Predictions, "save", broken_save)
    with pytest.raises(OSError):
        put(store, views_key())
    assert store.list_runs() == [] and npz_files(store) == []


def test_stale_row_is_a_miss_and_removed(store: ResultStore) -> None:
    record = put(store, views_key())
    (store.path.parent / record.predictions_path).unlink()
    assert store.get_predictions(views_key()) is None
    assert store.list_runs() == []
    assert store.counters()["cache_hits"] == 0
    with pytest.raises(UnknownRunError):
        store.get_run(record.id)
    again = put(store, views_key())
    assert again.id != record.id and store.get_predictions(views_key()) is not None


def test_put_replaces_a_stale_row(store: ResultStore) -> None:
    stale = put(store, views_key())
    (store.path.parent / stale.predictions_path).unlink()
    fresh = put(store, views_key(), make_predictions(seed=3))
    assert fresh.id != stale.id and [r.id for r in store.list_runs()] == [fresh.id]
    assert_same(store.get_predictions(views_key())[1], make_predictions(seed=3))


def test_corrupt_npz_is_a_miss(store: ResultStore) -> None:
    record = put(store, views_key())
    (store.path.parent / record.predictions_path).write_bytes(b"PK\x03\x04 truncated")
    assert store.get_predictions(views_key()) is None
    assert store.list_runs() == [] and npz_files(store) == []


def test_same_key_twice_keeps_one_row(store: ResultStore) -> None:
    first = put(store, views_key())
    second = put(store, views_key(), make_predictions(seed=5))
    assert second == first
    assert len(store.list_runs()) == 1
    assert npz_files(store) == [store.path.parent / first.predictions_path]
    assert_same(store.get_predictions(views_key())[1], make_predictions())


def test_two_stores_on_one_file(tmp_path: Path) -> None:
    path = tmp_path / "shared.db"
    with ResultStore(path) as a, ResultStore(path) as b:
        record = put(a, views_key())
        hit = b.get_predictions(views_key())
        assert hit is not None and hit[0] == record
        same = put(b, views_key(), make_predictions(seed=9))
        assert same == record
        evaluation = b.add_evaluation({"accuracy": 1.0}, [record.id])
        assert a.get_run(evaluation.id) == evaluation
        assert [r.id for r in a.list_runs()] == [evaluation.id, record.id]
        assert a.counters() == b.counters() == {"renders": 2, "classifications": 2, "descriptors": 0, "cache_hits": 1}


def test_reopen_keeps_everything(tmp_path: Path) -> None:
    path = tmp_path / "viewvote.db"
    with ResultStore(path) as s:
        record = put(s, views_key())
    with ResultStore(path) as s:
        assert s.get_run(record.id) == record
        assert_same(s.get_predictions(views_key())[1], make_predictions())


def test_newer_schema_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "viewvote.db"
    ResultStore(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA user_version = 2")
    with pytest.raises(StoreError, match="schema version 2"):
        ResultStore(path)


def test_closed_store_raises(tmp_path: Path) -> None:
    s = ResultStore(tmp_path / "viewvote.db")
    s.close()
    s.close()
    with pytest.raises(StoreError, match="closed"):
        s.list_runs()


CRASH_SCRIPT = textwrap.dedent("""
    import os, sys
    import numpy as np
    from viewvote.classify.scores import Predictions
    from viewvote.store import ResultStore

    original = ResultStore._insert_run

    def insert_then_die(self, conn, values):
        original(self, conn, values)  # the row is inserted but the transaction is not committed
        print(values["predictions_path"], flush=True)
        os._exit(17)

    ResultStore._insert_run = insert_then_die
    store = ResultStore(sys.argv[1])
    p = np.full((5, 1000), 1e-3, np.float32)
    store.put_predictions("crash-key", Predictions(p, tuple(str(i) for i in range(1000)), "net"), kind="views")
""")


def test_killed_between_write_and_commit(tmp_path: Path) -> None:
    path = tmp_path / "viewvote.db"
    proc = subprocess.run([sys.executable, "-c", CRASH_SCRIPT, str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 17, proc.stderr
    relative = proc.stdout.strip()
    assert (tmp_path / relative).is_file()  # the npz was complete before the row was inserted
    with ResultStore(path) as s:
        assert s.list_runs() == []
        assert s.get_predictions("crash-key") is None
        assert s.counters() == {"renders": 0, "classifications": 0, "descriptors": 0, "cache_hits": 0}
        with sqlite3.connect(path) as conn:
            assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert s.orphan_files() == []  # too young to be sure it is an orphan
        assert s.orphan_files(min_age_s=0) == [tmp_path / relative]
        assert s.remove_orphans(min_age_s=0) == [tmp_path / relative]
        assert npz_files(s) == []
        record = put(s, "crash-key")  # the store still works
        assert s.get_run(record.id) == record
        assert s.orphan_files(min_age_s=0) == []


def test_package_versions_tolerates_missing() -> None:
    versions = package_versions()
    assert set(versions) >= {"python", "numpy", "torch", "torchvision", "moderngl", "trimesh", "viewvote"}
    assert all(v is None or isinstance(v, str) for v in versions.values())


RACE_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from viewvote.classify.scores import Predictions
    from viewvote.store import ResultStore

    with ResultStore(sys.argv[1]) as store:
        ids = set()
        for seed in range(5):
            p = np.random.default_rng(seed).random((20, 1000)).astype(np.float32)
            ids.add(store.put_predictions("race-key", Predictions(p, tuple(map(str, range(1000))), "net"),
                                          kind="negatives").id)
    print(*ids)
""")


def test_concurrent_writers_same_key(tmp_path: Path) -> None:
    path = tmp_path / "viewvote.db"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACE_SCRIPT, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    outputs = [p.communicate(timeout=60) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [err for _, err in outputs]
    ids = {out.strip() for out, _ in outputs}
    with ResultStore(path) as s:
        runs = s.list_runs()
        assert len(runs) == 1 and ids == {runs[0].id}
        assert npz_files(s) == [path.parent / runs[0].predictions_path]
        assert s.counters()["classifications"] == 15


def test_thumbnails_belong_to_the_run_of_their_key(store: ResultStore) -> None:
    key = views_key()
    thumbs = np.random.default_rng(1).integers(0, 256, (420, 8, 8, 3), dtype=np.uint8)
    assert store.get_thumbnails(key) is None
    path = store.put_thumbnails(key, thumbs)
    assert path == store.thumbnails_path(key) and path.parent == store.predictions_dir
    np.testing.assert_array_equal(store.get_thumbnails(key), thumbs)
    assert store.orphan_files(min_age_s=0) == [path]  # no run holds the key yet
    put(store, key)
    assert store.orphan_files(min_age_s=0) == []  # kept with its run, not removed as an orphan
    path.write_bytes(b"damaged")
    assert store.get_thumbnails(key) is None


# -- what lies at the store's path: a store of ours, or nothing ----------------------------------------------


def _foreign_files(folder: Path) -> dict[str, Path]:
    """Files that are not viewvote stores: empty, text, SQLite databases of other programs (rollback and WAL mode)."""
    folder.mkdir()
    files = {name: folder / f"{name}.db" for name in ("empty", "text", "photos", "photos-wal", "no-tables", "other-runs")}
    files["empty"].touch()
    files["text"].write_text("id,kind\n1,views\n")
    for name, mode in (("photos", "delete"), ("photos-wal", "wal")):
        with sqlite3.connect(files[name]) as db:
            db.execute(f"PRAGMA journal_mode={mode}")
            db.execute("CREATE TABLE photos (name TEXT, taken TEXT)")
            db.execute("INSERT INTO photos VALUES ('a.jpg', '2026-01-01')")
        db.close()
    db = sqlite3.connect(files["no-tables"])
    db.execute("VACUUM")  # a valid database file (one page) without any table
    db.close()
    with sqlite3.connect(files["other-runs"]) as db:
        db.execute("CREATE TABLE runs (id INTEGER PRIMARY KEY, started TEXT)")
    db.close()
    return files


FOREIGN_MESSAGES = {
    "empty": "is an empty file, not a viewvote store; remove it or choose another --store",
    "text": "is not a viewvote store (not an SQLite database)",
    "photos": "is not a viewvote store (an SQLite database without a runs table)",
    "photos-wal": "is not a viewvote store (an SQLite database without a runs table)",
    "no-tables": "is not a viewvote store (an SQLite database without a runs table)",
    "other-runs": "is not a viewvote store (its runs table lacks viewvote's columns)",
}


def test_an_empty_or_foreign_file_at_the_store_path_is_refused_and_left_untouched(tmp_path: Path) -> None:
    files = _foreign_files(tmp_path / "foreign")
    before = {p.name: p.read_bytes() for p in (tmp_path / "foreign").iterdir()}
    assert files["empty"].stat().st_size == 0 and files["no-tables"].stat().st_size > 0
    for name, path in files.items():
        with pytest.raises(StoreError) as caught:
            ResultStore(path)
        message = str(caught.value)
        assert FOREIGN_MESSAGES[name] in message and str(path) in message and "\n" not in message, (name, message)
    after = {p.name: p.read_bytes() for p in (tmp_path / "foreign").iterdir()}
    assert after == before  # the same bytes, and no -wal, -shm or predictions folder beside them
    with sqlite3.connect(files["photos"]) as db:  # still the other program's database, in its own journal mode
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
        assert db.execute("SELECT * FROM photos").fetchall() == [("a.jpg", "2026-01-01")]
    db.close()


def test_a_new_store_is_made_whole_under_its_name_and_leaves_no_other_file(tmp_path: Path) -> None:
    path = tmp_path / "new" / "folder" / "viewvote.db"
    with ResultStore(path) as s:
        assert len(s) == 0
        record = put(s, views_key())
    assert sorted(p.name for p in path.parent.iterdir()) == ["viewvote.db", "viewvote.predictions"]  # no temporary, -wal or -shm
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert db.execute("PRAGMA user_version").fetchone()[0] == 1
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    db.close()
    with ResultStore(path) as s:
        assert s.get_run(record.id) == record


MAKE_SCRIPT = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    import numpy as np
    from viewvote.classify.scores import Predictions
    from viewvote.store import ResultStore

    path, go, i = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
    print("ready", flush=True)
    while not go.exists():  # every process imported, then all open the store at the same moment
        time.sleep(0.001)
    with ResultStore(path) as store:
        p = np.random.default_rng(i).random((20, 1000)).astype(np.float32)
        record = store.put_predictions(f"key-{i}", Predictions(p, tuple(map(str, range(1000))), "net"), kind="negatives")
    print(record.id, os.stat(path).st_ino)
""")


def test_processes_that_make_one_new_store_at_once_all_use_the_same_store(tmp_path: Path) -> None:
    for attempt in range(3):  # three races, each on a path that does not exist yet
        path, go = tmp_path / f"race{attempt}" / "viewvote.db", tmp_path / f"go{attempt}"
        procs = [
            subprocess.Popen(
                [sys.executable, "-c", MAKE_SCRIPT, str(path), str(go), str(i)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for i in range(4)
        ]
        for proc in procs:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "ready", communicate_all(procs, 10)
        go.touch()
        outputs = communicate_all(procs, timeout=60)
        assert [proc.returncode for proc in procs] == [0] * 4, [err for _, err in outputs]
        ids, inodes = zip(*(out.split() for out, _ in outputs), strict=True)
        assert len(set(inodes)) == 1  # every process wrote the one file that is there now
        with ResultStore(path) as s:
            assert sorted(r.id for r in s.list_runs()) == sorted(ids)  # no process's rows were lost with a replaced file
            assert s.counters()["classifications"] == 4
        assert str(os.stat(path).st_ino) == inodes[0]
        assert sorted(p.name for p in path.parent.iterdir()) == ["viewvote.db", "viewvote.predictions"]


KILLED_MAKING_SCRIPT = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    import viewvote.store.sqlite as sqlite

    def die(tmp, path):  # the schema is written, the file not yet in place
        print(tmp, flush=True)
        os._exit(17)

    sqlite._link_into_place = die
    from viewvote.store import ResultStore
    ResultStore(sys.argv[1])
""")


def test_a_process_killed_while_making_a_store_leaves_nothing_at_its_path(tmp_path: Path) -> None:
    path = tmp_path / "viewvote.db"
    proc = subprocess.run([sys.executable, "-c", KILLED_MAKING_SCRIPT, str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 17, proc.stderr
    left = Path(proc.stdout.strip())
    assert not path.exists() and left.is_file() and is_temporary(left) and left.parent == tmp_path  # hidden, never the store
    with ResultStore(path) as s:  # so the path is still new: the next open makes the store
        put(s, views_key())
        assert len(s) == 1
