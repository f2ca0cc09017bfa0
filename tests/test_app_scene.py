"""The app's scene mode through its JSON API: real scanned objects on a simulated table, real weights, the job worker.

A simulated table with two real scans (the suite's red mug and the bundled frying pan) is uploaded
as a PLY; a scene job labels it on a small view sphere in the job worker process, and its result
(objects, per-object views and votes, and the binary points of its 3D view decoded against the
full labelled cloud) must agree with :func:`viewvote.scene.label_scene`
run here on the same file. Bad scene uploads and requests get one-line JSON 4xx errors; a sample
scene (simulated by the job that picks it) can be picked and labelled.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")
from app_client import app_client, wait_done
from fastapi.testclient import TestClient

from viewvote.app.jobs import DONE
from viewvote.scans.scan_io import ply_bytes
from viewvote.scene import SceneResult, SceneSettings, SimulationSettings, label_scene, simulate_scene
from viewvote.scene.simulate import is_excluded

SMALL = {"azimuth_step": 120.0, "polar_step": 45.0}
"""3 azimuths x 3 polar rings (0, 45, 90) = 9 views per object."""
N_VIEWS = 9
OBJECTS = ["red_coffee_mug", "chefmate_8_frypan"]


@pytest.fixture(scope="module")
def app_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("scene-app")


@pytest.fixture(scope="module")
def client(app_dir: Path) -> Iterator[TestClient]:
    yield from app_client(app_dir)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two real scans on a simulated table, one fixed depth camera, as a PLY point cloud (camera frame, metres)."""
    cloud, _ = simulate_scene(OBJECTS, SimulationSettings(seed=1)).cloud("camera")
    path = tmp_path_factory.mktemp("scene-file") / "table.ply"
    path.write_bytes(ply_bytes(cloud.points, cloud.colors))
    return path


@pytest.fixture(scope="module")
def direct(scene_file: Path) -> SceneResult:
    """label_scene run here, on the same file and settings as the job."""
    return label_scene(scene_file, SceneSettings(**SMALL))


@pytest.fixture(scope="module")
def scene_job(client: TestClient, scene_file: Path) -> dict:
    upload = client.post("/api/scenes?name=table.ply", content=scene_file.read_bytes())
    assert upload.status_code == 201, upload.text
    entry = upload.json()
    assert entry["kind"] == "upload" and entry["name"] == "table.ply" and entry["info"]["n_points"] > 10_000
    job = client.post("/api/scene-jobs", json={"scene": entry["id"], "settings": SMALL})
    assert job.status_code == 202, job.text
    done = wait_done(client, job.json()["id"])
    assert done["status"] == DONE, done
    return done


def test_scene_job_agrees_with_label_scene(client: TestClient, scene_job: dict, direct: SceneResult, app_dir: Path) -> None:
    result = client.get(scene_job["result_url"]).json()
    assert result["kind"] == "scene" and result["scene"] == "table.ply"
    assert len(direct.objects) == len(OBJECTS) == result["n_objects"] == len(result["objects"])
    assert result["support"]["kind"] == direct.support.kind == "table"
    for got, want in zip(result["objects"], direct.objects, strict=True):
        assert got["id"] == want.id and got["label"] == want.label and got["n_points"] == want.n_points
        assert got["labels"] == want.labels
        assert got["confidence"] == pytest.approx(want.score, abs=1e-4)
        assert got["segmentation_confidence"] == pytest.approx(want.segmentation_confidence, abs=1e-6)
        assert [t["label"] for t in got["top_k"]] == [t["label"] for t in want.top_k]
        np.testing.assert_allclose(got["box"]["size"], want.box.size, atol=1e-6)
        assert got["approach"]["grasp_width"] == pytest.approx(want.approach["grasp_width"], abs=1e-6)
        # its views: each view's top-1 and the votes per aggregation, as the direct predictions give them
        assert want.predictions is not None
        assert len(got["views"]) == N_VIEWS == len(want.predictions) == got["n_thumbnails"]
        assert [v["top1"] for v in got["views"]] == want.predictions.top1_labels()
        assert {name: a["label"] for name, a in got["aggregations"].items()} == want.labels
        assert got["aggregations"][result["aggregation"]]["label"] == got["label"]
        assert sum(c for _, c in got["vote_counts"]) <= N_VIEWS
        assert len(got["box_corners"]) == 24
        png = client.get(f"/api/jobs/{scene_job['id']}/objects/{got['id']}/views/{N_VIEWS - 1}")
        assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    # the points for the 3D view: described here, sent as a binary file (test_points_file_decodes_to_the_cloud)
    points = result["points"]
    n = len(direct.cloud)
    assert points["n_points"] == points["n_shown"] == n  # this small scene: every point
    assert points["label_names"] == list(dict.fromkeys(o.label for o in direct.objects))
    assert not any(isinstance(v, list) and len(v) > 16 for v in points.values())  # no point arrays in the JSON
    assert len(client.get(scene_job["result_url"]).content) < 64_000
    decoded = decode_points(client.get(f"/api/jobs/{scene_job['id']}/points.bin").content, points)
    np.testing.assert_array_equal(np.sort(decoded["object"]), np.sort(direct.segmentation.labels))
    radius = np.linalg.norm(decoded["position"] / points["position_steps"], axis=1).max()
    assert abs(radius - 1.0) < 1e-4  # scaled into the unit sphere


def decode_points(data: bytes, header: dict) -> dict[str, np.ndarray]:
    """``points.bin`` decoded with numpy from the header's field list alone (offsets recomputed for its length)."""
    assert header["byte_order"] == "little"
    count, rest = divmod(len(data), header["bytes_per_point"])
    assert rest == 0
    out, offset = {}, 0
    for field in header["fields"]:
        dtype = np.dtype(field["dtype"]).newbyteorder("<")
        values = np.frombuffer(data, dtype, count * field["components"], offset)
        out[field["name"]] = values.reshape(count, field["components"]) if field["components"] > 1 else values
        offset += values.nbytes
    assert offset == len(data)
    return out


def read_ply(data: bytes) -> np.ndarray:
    """A binary little-endian PLY's vertices as a structured array (float, uchar and int properties)."""
    head, _, body = data.partition(b"end_header\n")
    lines = head.decode("ascii").splitlines()
    assert "format binary_little_endian 1.0" in lines
    count = next(int(line.split()[2]) for line in lines if line.startswith("element vertex"))
    kinds = {"float": "<f4", "uchar": "u1", "int": "<i4"}
    fields = [(line.split()[2], kinds[line.split()[1]]) for line in lines if line.startswith("property")]
    return np.frombuffer(body, np.dtype(fields), count)


def test_points_file_decodes_to_the_cloud(client: TestClient, scene_job: dict, scene_file: Path) -> None:
    """``points.bin``, decoded with numpy, against the full labelled cloud and the uploaded scan, read here from their files."""
    from scipy.spatial import cKDTree

    job = scene_job["id"]
    header = client.get(scene_job["result_url"]).json()["points"]
    answer = client.get(f"/api/jobs/{job}/points.bin")
    assert answer.status_code == 200 and answer.headers["content-type"] == "application/octet-stream"
    assert int(answer.headers["x-points"]) == header["n_shown"]
    assert [(f["name"], f["dtype"], f["components"]) for f in header["fields"]] == [
        ("position", "int16", 3), ("object", "int16", 1), ("label", "int16", 1), ("color", "uint8", 3)
    ]  # fmt: skip
    assert len(answer.content) == 13 * header["n_shown"] == header["fields"][-1]["offset"] + header["fields"][-1]["bytes"]
    decoded = decode_points(answer.content, header)
    # the full cloud (every point, input frame) and the scan as uploaded, moved into the view's frame by to_view
    full = read_ply(client.get(scene_job["downloads"]["scene_labels.ply"]).content)
    assert len(full) == header["n_points"]
    to_view = np.array(header["to_view"])
    xyz = np.stack([full["x"], full["y"], full["z"]], axis=1).astype(np.float64)
    view = xyz @ to_view[:3, :3].T + to_view[:3, 3]
    shown = decoded["position"] / header["position_steps"]
    distance, nearest = cKDTree(view).query(shown)
    assert distance.max() <= np.sqrt(3) * 0.5 / header["position_steps"] + 1e-6  # the quantisation, no more
    np.testing.assert_array_equal(decoded["object"], full["object"][nearest])
    np.testing.assert_array_equal(decoded["label"], full["label"][nearest])
    assert len(np.unique(nearest)) == len(nearest)  # distinct points, none sent twice
    scan = read_ply(scene_file.read_bytes())
    scan_view = np.stack([scan["x"], scan["y"], scan["z"]], axis=1).astype(np.float64) @ to_view[:3, :3].T + to_view[:3, 3]
    _, in_scan = cKDTree(scan_view).query(shown)
    np.testing.assert_array_equal(decoded["color"], np.stack([scan["red"], scan["green"], scan["blue"]], axis=1)[in_scan])


def test_points_route_sends_what_the_view_asks_for(client: TestClient, scene_job: dict) -> None:
    """``?n=k``: the first k points of the stored order, the same layout for k; every object in every prefix."""
    job = scene_job["id"]
    header = client.get(scene_job["result_url"]).json()["points"]
    everything = decode_points(client.get(f"/api/jobs/{job}/points.bin").content, header)
    ids, sizes = np.unique(everything["object"][everything["object"] >= 0], return_counts=True)
    assert len(ids) == len(OBJECTS)
    for k in (1, 200, 5000, header["n_shown"], 10**9):
        answer = client.get(f"/api/jobs/{job}/points.bin?n={k}")
        count = min(k, header["n_shown"])
        assert answer.status_code == 200 and int(answer.headers["x-points"]) == count
        assert len(answer.content) == 13 * count
        part = decode_points(answer.content, header)
        for name, values in part.items():
            np.testing.assert_array_equal(values, everything[name][:count])  # a prefix of the stored order
        if count >= len(ids) * header["min_object_points"]:
            got = np.array([(part["object"] == i).sum() for i in ids])
            assert (got >= np.minimum(sizes, header["min_object_points"])).all()  # no object dropped
    assert client.get(f"/api/jobs/{job}/points.bin").content == client.get(f"/api/jobs/{job}/points.bin").content


def test_points_route_refuses_bad_requests(client: TestClient, scene_job: dict, app_dir: Path) -> None:
    job = scene_job["id"]
    for path, status in [
        ("/api/jobs/nope/points.bin", 404),
        ("/api/jobs/..%2F..%2Fetc/points.bin", 404),
        (f"/api/jobs/{job}%2F..%2F..%2Fscene.json/points.bin", 404),
        (f"/api/jobs/{job}/points.bin?n=0", 422),
        (f"/api/jobs/{job}/points.bin?n=-5", 422),
        (f"/api/jobs/{job}/points.bin?n=many", 422),
    ]:
        answer = client.get(path)
        assert answer.status_code == status, (path, answer.text)
        assert answer.headers["content-type"].startswith("application/json") and str(app_dir) not in answer.text


def test_scene_downloads(client: TestClient, scene_job: dict, app_dir: Path) -> None:
    links = scene_job["downloads"]
    assert set(links) == {"scene.json", "scene_labels.ply", "scene.png", "objects.png"}
    scene_json = client.get(links["scene.json"])
    assert scene_json.status_code == 200 and "attachment" in scene_json.headers["content-disposition"]
    assert str(app_dir) not in scene_json.text and "/uploads/" not in scene_json.text  # no server path
    assert json.loads(scene_json.text)["n_objects"] == len(OBJECTS)
    ply = client.get(links["scene_labels.ply"]).content
    assert ply.startswith(b"ply\n") and b"property int object" in ply[:400]
    for what in ("scene.png", "objects.png"):
        image = client.get(links[what])
        assert image.headers["content-type"] == "image/png" and image.content[:4] == b"\x89PNG"
    missing = client.get(f"/api/jobs/{scene_job['id']}/download/result.json")
    assert missing.status_code == 404 and set(missing.json()) == {"error", "status"}
    beyond = client.get(f"/api/jobs/{scene_job['id']}/objects/0/views/{N_VIEWS}")
    assert beyond.status_code == 404 and "out of range" in beyond.json()["error"]


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buffer.getvalue()


def test_bad_scene_uploads_and_requests_are_json_4xx(client: TestClient, scene_file: Path, app_dir: Path) -> None:
    before = {p.name for p in (app_dir / "uploads" / "scenes").iterdir()}
    cases = [
        (b"", 400),
        (b"\x00\x01 this is no scene" * 10, 415),
        (_zip({"readme.md": b"no scan here"}), 415),
        (_zip({"../evil.ply": scene_file.read_bytes()}), 422),
        (_zip({"a.ply": scene_file.read_bytes(), "b.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"}), 422),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n", 422),  # a broken PLY
    ]
    for body, status in cases:
        response = client.post("/api/scenes?name=bad.ply", content=body)
        assert response.status_code == status, (body[:40], response.text)
        error = response.json()
        assert set(error) == {"error", "status"} and error["status"] == status and "\n" not in error["error"]
        assert str(app_dir) not in error["error"]
    assert {p.name for p in (app_dir / "uploads" / "scenes").iterdir()} == before  # nothing kept
    assert client.post("/api/scene-jobs", json={"scene": "nope"}).status_code == 404
    scene_id = "sample-frying_pans"
    refused = [
        ({"max_points": 10**9}, "max_points"),
        ({"azimuth_step": 1e-9}, "too many"),
        ({"networks": ["no_such_network"]}, "no_such_network"),
        ({"vocabulary": ["no such class at all"]}, "no such class"),
    ]
    for settings, words in refused:
        response = client.post("/api/scene-jobs", json={"scene": scene_id, "settings": settings})
        assert 400 <= response.status_code < 500 and words in response.json()["error"], response.text
    unknown = client.post("/api/scene-jobs", json={"scene": scene_id, "settings": {"colour": "red"}})
    assert unknown.status_code == 422


def test_request_fields_are_derived_from_scene_settings() -> None:
    import dataclasses

    from viewvote.app.schemas import SceneParams

    fields = SceneParams.model_fields
    assert list(fields) == [f.name for f in dataclasses.fields(SceneSettings)]
    for f in dataclasses.fields(SceneSettings):
        assert fields[f.name].default == f.default, f.name


def test_a_sample_scene_can_be_picked(client: TestClient, app_dir: Path) -> None:
    scenes = {s["id"]: s for s in client.get("/api/scenes").json()["scenes"]}
    assert {"sample-frying_pans", "sample-table", "sample-bin"} <= set(scenes)
    assert all(scenes[i]["available"] for i in ("sample-frying_pans", "sample-table", "sample-bin"))  # test assets installed
    assert client.get("/api/scenes/sample-table").json()["kind"] == "sample"
    job = client.post("/api/scene-jobs", json={"scene": "sample-frying_pans", "settings": SMALL})
    assert job.status_code == 202, job.text
    done = wait_done(client, job.json()["id"])
    assert done["status"] == DONE, done
    result = client.get(done["result_url"]).json()
    assert result["n_objects"] == 2 and all(len(o["views"]) == N_VIEWS for o in result["objects"])
    truth = json.loads((app_dir / "uploads" / "scene-samples" / "frying_pans" / "truth.json").read_text())
    assert [o["name"] for o in truth["objects"]] == ["frying_pan", "frying_pan"]
    assert not any(is_excluded(o["name"]) for o in truth["objects"])


def test_a_zip_of_one_scan_and_a_readme_is_a_scene(client: TestClient, scene_file: Path) -> None:
    body = _zip({"scans/table.ply": scene_file.read_bytes(), "scans/readme.txt": b"scanned on a table\n"})
    response = client.post("/api/scenes?name=scans.zip", content=body)
    assert response.status_code == 201, response.text
    entry = response.json()
    assert entry["name"] == "scans" and entry["files"] == ["scans/table.ply"] and entry["info"]["n_files"] == 1
    assert entry["id"] in {s["id"] for s in client.get("/api/scenes").json()["scenes"]}


def test_points_sent_to_the_page_are_bounded(direct: SceneResult, tmp_path: Path) -> None:
    from viewvote.app.scenes import POINTS_FILE, VIEWER_FILE, write_viewer_files

    write_viewer_files(direct, tmp_path, 5000)
    header = json.loads((tmp_path / VIEWER_FILE).read_text())["points"]
    assert header["n_points"] == len(direct.cloud) > 5000 and header["n_shown"] == 5000
    data = (tmp_path / POINTS_FILE).read_bytes()
    assert len(data) == 13 * 5000
    shown = decode_points(data, header)["object"]
    assert len(shown) == 5000 and set(shown.tolist()) <= set(direct.segmentation.labels.tolist())
    for o in direct.objects:  # every object keeps about its share of the points
        share = float((direct.segmentation.labels == o.id).mean())
        assert abs(float((shown == o.id).mean()) - share) < 0.03
    # deterministic: the same files again
    again = tmp_path / "again"
    again.mkdir()
    write_viewer_files(direct, again, 5000)
    assert (again / POINTS_FILE).read_bytes() == data
    assert (again / VIEWER_FILE).read_text() == (tmp_path / VIEWER_FILE).read_text()


def test_point_order_keeps_every_object_in_every_prefix() -> None:
    """A tiny object among a large one and a table: it leads the order, and later prefixes follow the shares."""
    from viewvote.app.scenes import MIN_OBJECT_POINTS, point_order

    groups = np.concatenate([np.full(100_000, 0), np.full(50, 1), np.full(30_000, 2), np.full(60_000, -1), np.full(500, -2)])
    np.random.default_rng(3).shuffle(groups)
    order = point_order(groups)
    assert np.array_equal(np.sort(order), np.arange(len(groups)))  # a permutation
    assert np.array_equal(order, point_order(groups))  # seeded
    sizes = {g: int((groups == g).sum()) for g in (0, 1, 2, -1, -2)}
    lead = 2 * MIN_OBJECT_POINTS + 50
    first = groups[order[:lead]]
    assert (first == 1).sum() == 50 and (first == 0).sum() == (first == 2).sum() == MIN_OBJECT_POINTS  # objects first
    for k in (3, 30, 90):  # round-robin over the objects while the leading points last
        assert set(groups[order[:k]].tolist()) == {0, 1, 2}
    for k in (5_000, 50_000, len(groups)):
        prefix = groups[order[:k]]
        for g, m in sizes.items():
            want = max(min(MIN_OBJECT_POINTS, m), k * m / len(groups)) if g >= 0 else k * m / len(groups)
            assert abs((prefix == g).sum() - want) <= 0.02 * k + 2, (k, g)


def test_an_older_result_with_json_points_is_upgraded(client: TestClient, scene_job: dict, app_dir: Path, tmp_path: Path) -> None:
    """A result written before ``points.bin`` (its points as JSON lists in ``viewer.json``) gets its points file when read."""
    import shutil

    from viewvote.app.scenes import POINTS_FILE, VIEWER_FILE, scene_result

    header = client.get(scene_job["result_url"]).json()["points"]
    decoded = decode_points(client.get(f"/api/jobs/{scene_job['id']}/points.bin").content, header)
    source = next(p.parent for p in (app_dir / "uploads").rglob(POINTS_FILE))
    folder = tmp_path / "old"
    shutil.copytree(source, folder)
    viewer = json.loads((folder / VIEWER_FILE).read_text())
    xyz = np.round(decoded["position"] / header["position_steps"], 5)
    old = {
        "n_points": header["n_points"],
        "n_shown": header["n_shown"],
        "xyz": xyz.ravel().tolist(),
        "rgb": decoded["color"].ravel().tolist(),
        "object": decoded["object"].tolist(),
        "label": decoded["label"].tolist(),
        "label_names": header["label_names"],
        "label_colors": header["label_colors"],
        "frame": header["frame"],
        "scale": header["scale"],
        "objects": viewer["objects"],
    }
    (folder / VIEWER_FILE).write_text(json.dumps(old))
    (folder / POINTS_FILE).unlink()
    result = scene_result(folder, {})
    assert result["points"]["n_shown"] == header["n_shown"] and "xyz" not in result["points"]
    upgraded = decode_points((folder / POINTS_FILE).read_bytes(), result["points"])
    assert np.abs(upgraded["position"].astype(int) - decoded["position"]).max() <= 1
    for name in ("object", "label", "color"):
        np.testing.assert_array_equal(upgraded[name], decoded[name])
    assert "xyz" not in json.loads((folder / VIEWER_FILE).read_text())


def test_a_scene_with_more_objects_than_the_limit_fails_and_leaves_nothing(scene_file: Path, tmp_path: Path) -> None:
    from viewvote.app.scenes import ScenePayload, TooManyObjectsError, run_scene_job

    out = tmp_path / "result"
    payload = ScenePayload((str(scene_file),), None, "", SceneSettings(**SMALL), str(out), 1, 1000, "table.ply")
    stages: list[str] = []
    with pytest.raises(TooManyObjectsError, match="2 objects"):
        run_scene_job(payload, lambda stage, done, total: stages.append(stage))
    assert not out.exists() and "loading the scene" in stages


def test_suite_sample_scenes_hold_only_catalogue_objects(tmp_path: Path) -> None:
    """The suite's sample scenes draw from the simulator's catalogue, which never holds the objects kept for checks."""
    from viewvote.app.scenes import SAMPLE_SCENES, generate_sample, suite_pool
    from viewvote.scene import load_scene

    sample = next(s for s in SAMPLE_SCENES if s.name == "table")
    path = generate_sample(sample, tmp_path / "table")
    assert generate_sample(sample, tmp_path / "table") == path  # generated once, then cached
    names = [o["name"] for o in json.loads((tmp_path / "table" / "truth.json").read_text())["objects"]]
    assert len(names) == 3 and set(names) <= set(suite_pool())
    assert not any(is_excluded(n, suite_pool()[n].files) for n in names)
    assert len(load_scene(path)) > 10_000
