"""The app's scene mode through its JSON API: real scanned objects on a simulated table, real weights, the job worker.

A simulated table with two real scans (the suite's red mug and the bundled frying pan) is uploaded
as a PLY; a scene job labels it on a small view sphere in the job worker process, and its result
(objects, points, per-object views and votes) must agree with :func:`viewvote.scene.label_scene`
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
    # the points for the 3D view: every point of this small scene, with the segmentation's object ids
    points = result["points"]
    n = len(direct.cloud)
    assert points["n_points"] == points["n_shown"] == n
    assert len(points["xyz"]) == 3 * n and len(points["rgb"]) == 3 * n
    assert len(points["object"]) == len(points["label"]) == n
    np.testing.assert_array_equal(np.array(points["object"]), direct.segmentation.labels)
    xyz = np.array(points["xyz"]).reshape(-1, 3)
    assert np.abs(np.linalg.norm(xyz, axis=1).max() - 1.0) < 1e-3  # scaled into the unit sphere
    assert points["label_names"] == list(dict.fromkeys(o.label for o in direct.objects))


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
    from viewvote.app.scenes import VIEWER_FILE, write_viewer_files

    write_viewer_files(direct, tmp_path, 5000)
    viewer = json.loads((tmp_path / VIEWER_FILE).read_text())
    assert viewer["n_points"] == len(direct.cloud) > 5000 and viewer["n_shown"] == 5000
    assert len(viewer["xyz"]) == 3 * 5000 and len(viewer["object"]) == len(viewer["label"]) == 5000
    shown = np.array(viewer["object"])
    assert set(shown.tolist()) <= set(direct.segmentation.labels.tolist())
    for o in direct.objects:  # every object keeps about its share of the points
        share = float((direct.segmentation.labels == o.id).mean())
        assert abs(float((shown == o.id).mean()) - share) < 0.03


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
