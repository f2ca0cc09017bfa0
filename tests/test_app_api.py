"""The web app's JSON API, driven through the ASGI test client with real models and real weights.

Uploads a zip of the real scanned coffee mug (OBJ + MTL + PNG), runs EfficientNet-Lite0 on a
small view sphere (azimuth step 60: 42 views) as a classification and as an evaluation against
the bundled photos, follows the job over server-sent events, reads the results, the view
thumbnails and every download, and checks the errors.
"""

from __future__ import annotations

import csv
import io
import json
import os
import threading
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

fastapi = pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")
from app_client import app_client, wait_done, zip_bytes  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from viewvote.aggregate.votes import AGGREGATIONS  # noqa: E402
from viewvote.app.jobs import CANCELLED, DONE, FAILED, JobCancelled, JobQueue, QueueFullError  # noqa: E402
from viewvote.app.schemas import AppLimits  # noqa: E402
from viewvote.app.server import create_app  # noqa: E402
from viewvote.settings import DEFAULT_AGGREGATION  # noqa: E402

SMALL = {"azimuth_step": 60}  # 6 azimuths x 7 polar rings = 42 views
N_VIEWS = 42


def mug_zip(mug_path: Path) -> bytes:
    """The real TurboSquid mug as a user would zip it: OBJ + MTL + texture PNG in a folder."""
    folder = mug_path.parent
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name in ("red_coffee_mug.obj", "red_coffee_mug.mtl", "red_coffee_mug_texture.png"):
            z.write(folder / name, f"red_coffee_mug/{name}")
    return buffer.getvalue()


@pytest.fixture(scope="module")
def app_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("app")


@pytest.fixture(scope="module")
def client(app_dir: Path) -> Iterator[TestClient]:
    yield from app_client(app_dir)


@pytest.fixture(scope="module")
def mug_id(client: TestClient, mug_path: Path) -> str:
    response = client.post("/api/models?name=red_coffee_mug.zip", content=mug_zip(mug_path))
    assert response.status_code == 201, response.text
    return response.json()["id"]


# -- basics -----------------------------------------------------------------------------------------


def test_page_health_and_config(client: TestClient) -> None:
    page = client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert '<script type="module" src="/static/app.js">' in page.text
    assert client.get("/static/vendor/three/three.module.js").status_code == 200
    assert "MIT" in client.get("/static/vendor/three/LICENSE").text
    assert client.get("/api/health").json()["ok"] is True
    config = client.get("/api/config").json()
    assert config["up_axes"] == ["x", "y", "z", "-x", "-y", "-z"]
    assert config["views"]["n_views"] == 420 and config["render"]["projection"] == "perspective"
    assert config["limits"]["max_upload_bytes"] > 0


def test_samples_are_listed_by_id(client: TestClient) -> None:
    models = client.get("/api/models").json()["models"]
    pan = next(m for m in models if m["id"] == "sample-frying_pan")
    assert pan["kind"] == "sample" and pan["suggested_target"] == "frying pan" and pan["up"] == "z"
    assert pan["files"] == ["chefmate_8_frypan.obj"]  # names only, no server paths
    assert "/" not in json.dumps(pan["files"])


def test_upload_real_mug_zip(client: TestClient, mug_id: str) -> None:
    entry = client.get(f"/api/models/{mug_id}").json()
    assert entry["name"] == "red_coffee_mug" and entry["kind"] == "upload"
    assert entry["files"] == ["red_coffee_mug/red_coffee_mug.obj"]
    assert entry["info"]["textured"] is True and entry["info"]["n_faces"] > 10_000
    assert entry["info"]["missing_textures"] == []
    assert len(mug_id) >= 16
    assert mug_id in {m["id"] for m in client.get("/api/models").json()["models"]}
    glb = client.get(f"/api/models/{mug_id}/preview.glb")
    assert glb.status_code == 200 and glb.content[:4] == b"glTF"
    assert glb.headers["content-type"] == "model/gltf-binary"


@pytest.mark.parametrize("fmt", ["ply", "glb", "stl", "off", "xyz", "dae", "3mf"])
def test_upload_single_files_typed_by_content(client: TestClient, frypan_path: Path, fmt: str) -> None:
    """One real scan exported to each single-file format; the server tells the type from the bytes."""
    import trimesh

    mesh = trimesh.load(frypan_path, force="mesh")
    if fmt == "xyz":
        points = mesh.vertices[::4]  # the scan's own vertices as a point cloud
        data = "\n".join(" ".join(f"{v:.6f}" for v in p) for p in points).encode()
    else:
        data = mesh.export(file_type=fmt)
        data = data.encode() if isinstance(data, str) else data
    response = client.post("/api/models?name=scan.bin", content=data)  # a misleading name: the content decides
    assert response.status_code == 201, response.text
    entry = response.json()
    assert entry["files"] == [f"scan.{fmt}"]
    assert entry["up"] == ("y" if fmt in ("glb", "dae") else "z")  # trimesh writes COLLADA as Y_UP
    info = entry["info"]
    assert (info["n_points"] > 0) if fmt == "xyz" else (info["n_faces"] > 1000)
    assert client.get(f"/api/models/{entry['id']}/preview.glb?up=z").content[:4] == b"glTF"


def test_upload_a_urdf_with_its_meshes_and_refuse_one_that_reads_outside(client: TestClient, frypan_path: Path) -> None:
    """pybullet's duck as a user zips it (URDF, OBJ, MTL, texture): the URDF is the model; a URDF naming a mesh
    outside its upload (an absolute path to a real mesh on the server) is refused before it is loaded."""
    import pybullet_data

    data = Path(pybullet_data.getDataPath())
    members = {f"duck/{n}": (data / n).read_bytes() for n in ("duck_vhacd.urdf", "duck.obj", "duck.mtl", "duckCM.png")}
    response = client.post("/api/models?name=duck.zip", content=zip_bytes(members))
    assert response.status_code == 201, response.text
    entry = response.json()
    assert entry["files"] == ["duck/duck_vhacd.urdf"] and entry["info"]["textured"] is True
    sneaky = members["duck/duck_vhacd.urdf"].replace(b'filename="duck.obj"', f'filename="{frypan_path}"'.encode())
    refused = client.post("/api/models?name=sneaky.zip", content=zip_bytes({"duck/duck_vhacd.urdf": sneaky}))
    assert refused.status_code == 422, refused.text
    assert f"'{frypan_path.name}' from outside its upload" in refused.json()["error"]
    assert str(frypan_path.parent) not in refused.text  # no server paths


def test_views_and_preview(client: TestClient, mug_id: str) -> None:
    from PIL import Image

    views = client.post("/api/views", json={"views": SMALL}).json()
    assert views["n_views"] == N_VIEWS
    directions = np.array([c[:3] for c in views["cameras"]])
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-4)
    assert views["cameras"][0][3:] == [0.0, 0.0]  # azimuth, polar of the first view: the top
    preview = client.post(
        "/api/preview", json={"model": mug_id, "views": SMALL, "render": {"size": 96, "light": "above"}, "count": 4}
    ).json()
    assert preview["n_views"] == N_VIEWS and len(preview["images"]) == 4
    for item in preview["images"]:
        assert item["src"].startswith("data:image/png;base64,")
        import base64

        image = np.asarray(Image.open(io.BytesIO(base64.b64decode(item["src"].split(",", 1)[1]))))
        assert image.shape == (96, 96, 3)
        assert (image < 200).any(axis=2).mean() > 0.02  # the red mug covers part of the white frame
    fib = client.post("/api/views", json={"views": {"layout": "fibonacci", "n_views": 50}}).json()
    assert fib["n_views"] == 50


def test_networks_labels_and_targets(client: TestClient) -> None:
    networks = {n["name"]: n for n in client.get("/api/networks").json()["networks"]}
    assert networks["efficientnet_lite0"]["availability"] == "present"
    assert networks["efficientnet_lite0"]["display_name"] == "EfficientNet-Lite0"
    labels = client.get("/api/networks/efficientnet_lite0/labels").json()
    assert len(labels["labels"]) == 1000 and "coffee mug" in labels["labels"]
    ok = client.get("/api/targets", params={"network": "efficientnet_lite0", "target": "coffee mug, cup"}).json()
    assert ok["ok"] is True and set(ok["classes"]) == {"coffee mug", "cup"}
    bad = client.get("/api/targets", params={"network": "efficientnet_lite0", "target": "frying pn"}).json()
    assert bad["ok"] is False and "frying pan" in bad["error"]
    assert client.get("/api/networks/nope_net/labels").status_code == 404


# -- jobs -------------------------------------------------------------------------------------------


def test_classification_job(client: TestClient, mug_id: str) -> None:
    """No negatives: a classification; the labels, the per-view data, thumbnails and downloads."""
    job = client.post("/api/jobs", json={"model": mug_id, "views": SMALL, "target": "coffee mug, cup"})
    assert job.status_code == 202, job.text
    assert job.json()["status"] in ("queued", "running") and len(job.json()["id"]) >= 22
    done = wait_done(client, job.json()["id"])
    assert done["status"] == DONE, done["error"]
    result = client.get(done["result_url"]).json()
    assert result["kind"] == "classification" and result["table"] is None and result["model"] == "red_coffee_mug"
    block = result["networks"][0]
    assert block["network"] == "efficientnet_lite0" and block["n_views"] == N_VIEWS
    assert list(block["labels"]) == list(AGGREGATIONS) and block["aggregation"] == DEFAULT_AGGREGATION
    assert block["label"] == block["labels"][DEFAULT_AGGREGATION]["label"]
    assert block["labels"]["hierarchy"]["title"] == AGGREGATIONS["hierarchy"].title
    assert block["labels"]["majority"]["label"] in block["views"]["top1"]
    assert sum(count for _, count in block["votes"]) <= N_VIEWS
    assert block["target"]["classes"] == ["coffee mug", "cup"]
    views = block["views"]
    assert len(views["top1"]) == len(views["score"]) == len(views["direction"]) == N_VIEWS
    assert block["target"]["top1_share"] == pytest.approx(np.mean(views["hit"]))
    assert block["thumbnails"] is True
    png = client.get(f"/api/runs/{block['views_run']}/images/0")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert client.get(f"/api/runs/{block['views_run']}/images/{N_VIEWS}").status_code == 404
    downloads = done["downloads"]
    assert set(downloads) == {"result.json", "views.csv", "report.html"}
    assert client.get(f"/api/jobs/{done['id']}/download/table.csv").status_code == 404
    as_json = client.get(downloads["result.json"])
    assert "attachment" in as_json.headers["content-disposition"]
    assert json.loads(as_json.content)["networks"][0]["views"]["top1"] == views["top1"]
    rows = list(csv.DictReader(io.StringIO(client.get(downloads["views.csv"]).text)))
    assert len(rows) == N_VIEWS and rows[0]["top1"] == views["top1"][0]
    report = client.get(downloads["report.html"]).text
    assert report.startswith("<!DOCTYPE html>") and "data:image/png;base64," in report


def test_evaluation_job_over_server_sent_events(client: TestClient) -> None:
    """The bundled frying pan against the bundled photos: the paper's table, curves and per-image scores."""
    job = client.post(
        "/api/jobs",
        json={"model": "sample-frying_pan", "views": SMALL, "target": "frying pan", "negatives": ["bundled"], "bootstrap": 100},
    ).json()
    events = []
    with client.stream("GET", f"/api/jobs/{job['id']}/events") as stream:
        assert stream.headers["content-type"].startswith("text/event-stream")
        for line in stream.iter_lines():
            if line.startswith("data:"):
                events.append(json.loads(line[5:]))
    assert events[-1]["status"] == DONE, events[-1]["error"]
    assert [e["version"] for e in events] == sorted(e["version"] for e in events)
    stages = {e["stage"] for e in events}
    assert any("chefmate_8_frypan.obj" in s for s in stages)  # progress over the views
    result = client.get(events[-1]["result_url"]).json()
    assert result["kind"] == "evaluation" and result["target"] == "frying pan" and result["model_id"] == "sample-frying_pan"
    (row,) = result["table"]
    assert row["network"] == "efficientnet_lite0" and row["labeling"] == "frying pan"
    assert 50 <= row["overall_success_pct"] <= 100 and row["overall_success_ci_pct"] is not None
    e = result["networks"][0]["evaluation"]
    scores, negatives = result["networks"][0]["views"]["score"], e["negative_scores"]
    assert len(scores) == N_VIEWS and len(negatives) == e["n_negatives"] == 14
    assert len(e["negative_items"]) == 14 and {i["name"] for i in e["negative_items"]} >= {"chelsea", "coffee"}
    best = e["summary"]["best"]
    # what the page's slider computes from the per-image scores matches the server's best counts
    t = best["threshold"]
    tp = sum(s >= t for s in scores)
    fp = sum(s >= t for s in negatives)
    assert best["counts"] == {"tp": tp, "fn": N_VIEWS - tp, "tn": 14 - fp, "fp": fp}
    sweep = e["sweep"]
    assert len(sweep["thresholds"]) == len(sweep["accuracy"]) == len(sweep["tpr"]) == len(sweep["fpr"])
    assert max(sweep["accuracy"]) == pytest.approx(row["overall_success_pct"] / 100)
    negative_run = e["negative_items"][0]["run"]
    assert client.get(f"/api/runs/{negative_run}/images/0").content[:4] == b"\x89PNG"
    # the downloads, and the same result read back from the store as a past run
    table = list(csv.DictReader(io.StringIO(client.get(events[-1]["downloads"]["table.csv"]).text)))
    assert table[0]["network"] == "efficientnet_lite0"
    runs = client.get("/api/runs").json()["runs"]
    stored = next(r for r in runs if r["id"] == result["id"])
    assert stored["kind"] == "evaluation" and stored["model"] == "frying pan" and stored["label"] == "frying pan"
    again = client.get(f"/api/runs/{result['id']}").json()
    assert again["table"] == result["table"]
    assert again["networks"][0]["evaluation"]["negative_scores"] == negatives
    assert set(again["downloads"]) == {"result.json", "table.csv", "views.csv", "report.html"}
    report = client.get(again["downloads"]["report.html"]).text
    assert "Evaluation" in report and "frying pan" in report and "/models/" not in report


def test_evaluation_with_uploaded_negatives_and_a_negative_model(client: TestClient, mug_id: str) -> None:
    """Negatives from two sources: a set of uploaded photos and the rendered views of another model."""
    import skimage.data
    from PIL import Image

    def encoded(image: np.ndarray, fmt: str) -> bytes:
        buffer = io.BytesIO()
        Image.fromarray(image).save(buffer, format=fmt)
        return buffer.getvalue()

    first = client.post("/api/negatives?name=cat.jpg", content=encoded(skimage.data.chelsea(), "JPEG"))
    assert first.status_code == 201, first.text
    set_id = first.json()["id"]
    second = client.post(f"/api/negatives/{set_id}?name=rocket.png", content=encoded(skimage.data.rocket(), "PNG")).json()
    assert second["n_images"] == 2 and second["names"] == ["cat.jpg", "rocket.png"]
    job = client.post(
        "/api/jobs",
        json={
            "model": mug_id,
            "views": SMALL,
            "target": "coffee mug, cup",
            "negatives": [set_id],
            "negative_models": [{"model": "sample-frying_pan", "up": "z"}],
            "bootstrap": 0,
        },
    ).json()
    done = wait_done(client, job["id"])
    assert done["status"] == DONE, done["error"]
    e = client.get(done["result_url"]).json()["networks"][0]["evaluation"]
    assert e["n_negatives"] == N_VIEWS + 2
    names = [i["name"] for i in e["negative_items"]]
    assert "cat.jpg" in names and "rocket.png" in names and any(n.startswith("frying pan view") for n in names)
    assert {s["kind"] for s in e["negative_sources"]} == {"views", "negatives"}
    assert e["bootstrap"] is None


def test_job_request_errors_are_json(client: TestClient, mug_id: str) -> None:
    cases = [
        ({"model": "nope"}, 404, "unknown model"),
        ({"model": mug_id, "networks": ["efficientnet_lite9"]}, 422, "efficientnet_lite0"),
        ({"model": mug_id, "target": "coffe mugg"}, 422, "coffee mug"),
        ({"model": mug_id, "negatives": ["bundled"]}, 422, "needs a target"),
        ({"model": mug_id, "views": {"azimuth_step": 0.01}}, 422, "too many"),
        ({"model": mug_id, "views": {"azimuth_step": -5}}, 422, "azimuth_step"),
        ({"model": mug_id, "views": {"min_polar": 120, "max_polar": 60}}, 422, "polar range"),
        ({"model": mug_id, "render": {"size": 2048}}, 422, "above the limit"),
        ({"model": mug_id, "up": "w"}, 422, "up"),
        ({"model": mug_id, "bootstrap": 10**6}, 422, "bootstrap"),
        ({"model": mug_id, "unknown_field": 1}, 422, "unknown_field"),
    ]
    for body, status, words in cases:
        response = client.post("/api/jobs", json=body)
        assert response.status_code == status, (body, response.text)
        assert response.headers["content-type"] == "application/json"
        assert words in response.json()["error"], (body, response.json())
    assert client.post("/api/jobs", content=b"{not json", headers={"content-type": "application/json"}).status_code == 422
    assert client.get("/api/jobs/nope").status_code == 404
    assert client.get("/api/runs/0123456789ab").json()["error"].startswith("unknown run id")


def test_failing_job_does_not_affect_the_next(client: TestClient, frypan_path: Path, app_dir: Path) -> None:
    """A model whose file vanished fails its own job only; the server and the next job are fine."""
    upload = client.post("/api/models?name=doomed.ply", content=_ply_of(frypan_path)).json()
    for path in (app_dir / "uploads" / "models" / upload["id"] / "files").iterdir():
        path.unlink()
    doomed = client.post("/api/jobs", json={"model": upload["id"], "views": {"azimuth_step": 90, "max_polar": 90}}).json()
    fine = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": 90, "max_polar": 90}}).json()
    failed = wait_done(client, doomed["id"])
    assert failed["status"] == FAILED and "no such file" in failed["error"].lower()
    assert client.get(f"/api/jobs/{doomed['id']}/result").status_code == 409
    assert wait_done(client, fine["id"])["status"] == DONE
    assert client.get("/api/health").json()["ok"]


def _ply_of(path: Path) -> bytes:
    import trimesh

    return trimesh.load(path, force="mesh").export(file_type="ply")


def test_queued_job_can_be_cancelled(tmp_path: Path) -> None:
    app = create_app(tmp_path / "viewvote.db", start_worker=False)
    with TestClient(app, base_url="http://127.0.0.1") as c:
        job = c.post("/api/jobs", json={"model": "sample-frying_pan", "views": SMALL}).json()
        assert job["status"] == "queued"
        cancelled = c.delete(f"/api/jobs/{job['id']}").json()
        assert cancelled["status"] == CANCELLED
        assert [j["id"] for j in c.get("/api/jobs").json()["jobs"]] == [job["id"]]


def test_queue_is_bounded(tmp_path: Path) -> None:
    app = create_app(tmp_path / "viewvote.db", limits=AppLimits(max_pending_jobs=2), start_worker=False)
    with TestClient(app, base_url="http://127.0.0.1") as c:
        for _ in range(2):
            assert c.post("/api/jobs", json={"model": "sample-frying_pan"}).status_code == 202
        full = c.post("/api/jobs", json={"model": "sample-frying_pan"})
        assert full.status_code == 429 and "waiting" in full.json()["error"]


# -- the job queue on its own ------------------------------------------------------------------------


def _queue(runner, isolate: bool = False) -> JobQueue:
    q = JobQueue(runner, isolate=isolate)
    q.start()
    return q


def _wait(q: JobQueue, job_id: str, timeout: float = 120.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if q.get(job_id).status in (DONE, FAILED, CANCELLED):
            return q.get(job_id).status
        time.sleep(0.01)
    raise AssertionError("job did not finish")


def test_queue_isolates_failures_and_cancels_running_jobs() -> None:
    release = threading.Event()

    def runner(payload, progress):
        if payload == "boom":
            raise RuntimeError("a bug in one job")
        if payload == "slow":
            for i in range(1000):
                progress("work", i, 1000)
                release.wait(0.01)
        return payload * 2

    q = _queue(runner)
    try:
        boom = q.submit("boom", {}, "boom")
        ok = q.submit("ok", {}, "ok")
        assert _wait(q, boom.id) == FAILED and q.get(boom.id).error == "RuntimeError: a bug in one job"
        assert _wait(q, ok.id) == DONE and q.get(ok.id).result == "okok"
        slow = q.submit("slow", {}, "slow")
        while q.get(slow.id).done < 3:
            time.sleep(0.01)
        q.cancel(slow.id)
        assert _wait(q, slow.id) == CANCELLED
        assert q.submit("after", {}, "x") and _wait(q, q.list()[0].id) == DONE
        assert len({j.id for j in q.list()}) == 4
    finally:
        q.stop()


def test_queue_limit_and_cancel_exception() -> None:
    q = JobQueue(lambda payload, progress: payload, max_pending=1, isolate=False)  # not started: jobs stay queued
    q.submit("a", {}, 1)
    with pytest.raises(QueueFullError):
        q.submit("b", {}, 2)
    assert issubclass(JobCancelled, Exception)


def test_jobs_submitted_at_once_run_in_the_order_they_were_created() -> None:
    order: list[int] = []
    q = JobQueue(lambda payload, progress: order.append(payload), isolate=False, max_pending=64)
    threads = [threading.Thread(target=q.submit, args=(f"job {i}", {}, i)) for i in range(32)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    created = [int(j.title.split()[1]) for j in reversed(q.list())]  # list() is newest first
    q.start()
    try:
        deadline = time.monotonic() + 30
        while len(order) < 32 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert order == created
    finally:
        q.stop()


def test_concurrent_first_previews_build_the_glb_once_in_a_helper_process(tmp_path: Path) -> None:
    """Previews of one model requested at once share one build (each used to load a 4096 px scan anew), never in the server."""
    from concurrent.futures import ThreadPoolExecutor

    from viewvote.app.catalogue import Catalogue

    library = Catalogue(tmp_path)
    sample = library.samples()[0]
    calls: list[str] = []
    call = library.offload.call

    def counted(function: Any, *args: Any) -> Any:
        calls.append(function.__name__)
        return call(function, *args)

    library.offload.call = counted  # type: ignore[method-assign]
    try:
        with ThreadPoolExecutor(4) as pool:
            glbs = list(pool.map(lambda _: library.preview_glb(sample, "z"), range(4)))
        assert calls == ["write_preview_glb"]
        assert library.offload.pids() and os.getpid() not in library.offload.pids()
    finally:
        library.offload.close()
    assert len(set(glbs)) == 1 and glbs[0].read_bytes()[:4] == b"glTF"
    assert sorted(p.name for p in glbs[0].parent.iterdir() if p.name.startswith("preview")) == ["preview-z.glb"]


def test_evaluation_of_two_networks_is_ranked(client: TestClient) -> None:
    """Two networks in one job: one ranked table, one block per network, each with its own input size."""
    tiny = {"azimuth_step": 120, "polar_step": 60, "max_polar": 120}  # 3 x 3 = 9 views
    job = client.post(
        "/api/jobs",
        json={
            "model": "sample-frying_pan",
            "views": tiny,
            "target": "frying pan",
            "networks": ["efficientnet_lite1", "efficientnet_lite0"],
            "negatives": ["bundled"],
            "bootstrap": 0,
        },
    ).json()
    done = wait_done(client, job["id"])
    assert done["status"] == DONE, done["error"]
    result = client.get(done["result_url"]).json()
    assert {r["network"] for r in result["table"]} == {"efficientnet_lite0", "efficientnet_lite1"}
    success = [r["overall_success_pct"] for r in result["table"]]
    assert success == sorted(success, reverse=True) and result["best_network"] == result["table"][0]["network"]
    blocks = {b["network"]: b for b in result["networks"]}
    assert blocks["efficientnet_lite0"]["n_views"] == blocks["efficientnet_lite1"]["n_views"] == 9
    assert blocks["efficientnet_lite1"]["display_name"] == "EfficientNet-Lite1"
    assert blocks["efficientnet_lite0"]["views_run"] != blocks["efficientnet_lite1"]["views_run"]


def crash_or_double(payload, progress):
    """A job runner for the worker process: ``'crash'`` kills the process, anything else is doubled."""
    import os

    if payload == "crash":
        os._exit(7)
    progress("doubling", 0, 1)
    return payload * 2


def test_a_crashing_job_kills_only_its_worker_process() -> None:
    """Even a job that takes down its interpreter fails alone; the next job gets a fresh worker."""
    q = _queue(crash_or_double, isolate=True)
    try:
        crash = q.submit("crash", {}, "crash")
        after = q.submit("after", {}, "ok")
        assert _wait(q, crash.id) == FAILED and "exit code 7" in q.get(crash.id).error
        assert _wait(q, after.id) == DONE and q.get(after.id).result == "okok" and q.get(after.id).stage == "doubling"
    finally:
        q.stop()


def test_running_job_can_be_cancelled(client: TestClient) -> None:
    """A running job stops at its next progress report; the worker then runs the next job."""
    big = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": 4}}).json()  # 630 views
    deadline = time.monotonic() + 120
    while client.get(f"/api/jobs/{big['id']}").json()["done"] < 32:
        assert time.monotonic() < deadline, "the job did not start"
        time.sleep(0.1)
    assert client.delete(f"/api/jobs/{big['id']}").json()["cancel_requested"] is True
    stopped = wait_done(client, big["id"], timeout=60)
    assert stopped["status"] == CANCELLED and stopped["done"] < 630
    nxt = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": 120, "max_polar": 60}}).json()
    assert wait_done(client, nxt["id"])["status"] == DONE


def test_request_models_are_derived_from_the_settings_dataclasses() -> None:
    import pydantic

    from viewvote.app.schemas import RenderParams, ViewParams
    from viewvote.render import RenderSettings
    from viewvote.settings import settings_fields
    from viewvote.views import ViewSphere

    assert list(ViewParams.model_fields) == [f.name for f in settings_fields(ViewSphere, surface="app")]
    assert list(RenderParams.model_fields) == [f.name for f in settings_fields(RenderSettings, surface="app")]
    assert ViewParams().sphere(max_views=10_000) == ViewSphere() and RenderParams().settings(max_size=4096) == RenderSettings()
    views = ViewParams.model_validate({"layout": "fibonacci", "n_views": 30})
    assert views.sphere(100) == ViewSphere(layout="fibonacci", n_views=30)
    render = RenderParams.model_validate({"size": 64, "light": "above", "crop": True})
    assert render.settings(1024) == RenderSettings(size=64, light="above", crop=True)
    for model, values in (
        (ViewParams, {"azimuth_step": 0}),
        (ViewParams, {"layout": "cube"}),
        (ViewParams, {"radius": 3}),
        (RenderParams, {"msaa": 17}),
        (RenderParams, {"fov": 180}),
        (RenderParams, {"background": [0, 0, 0]}),
    ):
        with pytest.raises(pydantic.ValidationError):
            model.model_validate(values)


# -- past studies ----------------------------------------------------------------------------------

STUDY_ROWS = [  # a study's summary: one row per network x view sphere x render setting x aggregation
    {"network": "efficientnet_lite0", "views": 0, "render": 0, "aggregation": "majority", "n": 4, "correct": 2,
     "accuracy": 0.5, "interval": {"low": 0.15, "high": 0.85, "confidence": 0.95, "method": "wilson"}, "n_failed": 0},
    {"network": "efficientnet_lite0", "views": 1, "render": 0, "aggregation": "majority", "n": 4, "correct": 3,
     "accuracy": 0.75, "interval": {"low": 0.3, "high": 0.95, "confidence": 0.95, "method": "wilson"}, "n_failed": 0},
    {"network": "efficientnet_lite0", "views": 1, "render": 0, "aggregation": "soft", "n": 4, "correct": 4,
     "accuracy": 1.0, "interval": {"low": 0.51, "high": 1.0, "confidence": 0.95, "method": "wilson"}, "n_failed": 0},
    {"network": "efficientnet_lite1", "views": 0, "render": 1, "aggregation": "majority", "n": 4, "correct": 4,
     "accuracy": 1.0, "interval": {"low": 0.51, "high": 1.0, "confidence": 0.95, "method": "wilson"}, "n_failed": 0},
]  # fmt: skip


@pytest.fixture(scope="module")
def studies(client: TestClient, app_dir: Path) -> dict:
    """Studies recorded in the app's store over a real views run: one with its report, and three without a usable one."""
    from viewvote.report import ReportSection, build_html_report
    from viewvote.store import ResultStore

    job = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": 90, "max_polar": 90}}).json()
    done = wait_done(client, job["id"])
    assert done["status"] == DONE, done["error"]
    (views_run,) = done["run_ids"]
    thumbnail = client.get(f"/api/runs/{views_run}/images/0").content
    root = app_dir / "studies"
    report = build_html_report(
        [ReportSection("Accuracy", text="Four objects.", rows=STUDY_ROWS, images=[("A view of the pan", thumbnail)])],
        root / "pans" / "report.html",
        title="viewvote study pans",
    )
    elsewhere = build_html_report([ReportSection("Not this study's")], root / "other" / "report.html")
    (root / "gone").mkdir()

    def summary(name: str, out_dir: Path, report: Path) -> dict:
        return {"name": name, "out_dir": str(out_dir), "report": str(report), "n_tasks": 8, "n_failed": 1, "summary": STUDY_ROWS}

    with ResultStore(app_dir / "viewvote.db") as store:
        records = {
            "gone": store.add_study(summary("gone", root / "gone", root / "gone" / "report.html"), [views_run], 3.0),
            "outside": store.add_study(summary("outside", root / "gone", elsewhere), [views_run], 2.0),
            "not_html": store.add_study(summary("not html", app_dir, app_dir / "viewvote.db"), [views_run], 1.0),
            "pans": store.add_study(summary("pans", root / "pans", report), [views_run], 12.5),
        }
    return {"views_run": views_run, "report": report, **{k: r.id for k, r in records.items()}}


def test_studies_are_listed_newest_first(client: TestClient, studies: dict) -> None:
    listed = client.get("/api/studies").json()["studies"]
    assert [s["id"] for s in listed] == [studies[k] for k in ("pans", "not_html", "outside", "gone")]
    pans = listed[0]
    assert set(pans) == {"id", "name", "created", "duration_s", "n_tasks", "n_failed", "best", "report_exists", "report_url"}
    assert pans["name"] == "pans" and pans["duration_s"] == 12.5 and pans["n_tasks"] == 8 and pans["n_failed"] == 1
    assert pans["created"] > listed[1]["created"]
    assert pans["report_exists"] is True and pans["report_url"] == f"/api/studies/{studies['pans']}/report"
    # the best majority-vote row of each network (the soft vote's 100 % of lite0 does not count), best first
    assert pans["best"] == [
        {"network": "efficientnet_lite1", "accuracy": 1.0, "interval": {"low": 0.51, "high": 1.0}, "correct": 4, "n": 4,
         "views": 0, "render": 1},
        {"network": "efficientnet_lite0", "accuracy": 0.75, "interval": {"low": 0.3, "high": 0.95}, "correct": 3, "n": 4,
         "views": 1, "render": 0},
    ]  # fmt: skip
    assert [s["report_exists"] for s in listed[1:]] == [False, False, False]
    assert "/" not in json.dumps([s["name"] for s in listed])  # no server paths in the list
    assert str(studies["report"]) not in client.get("/api/studies").text
    # a study is no past run of its own, and its views runs are reached through it
    run_ids = {r["id"] for r in client.get("/api/runs").json()["runs"]}
    assert studies["pans"] not in run_ids and studies["views_run"] not in run_ids
    as_run = client.get(f"/api/runs/{studies['pans']}")
    assert as_run.status_code == 404 and "is a study" in as_run.json()["error"]


def test_study_report_is_served_by_id_under_its_own_policy(client: TestClient, studies: dict) -> None:
    from viewvote.app.security import REPORT_CSP

    response = client.get(f"/api/studies/{studies['pans']}/report")
    assert response.status_code == 200, response.text
    assert response.content == studies["report"].read_bytes()
    assert response.text.startswith("<!DOCTYPE html>") and "viewvote study pans" in response.text
    assert "<style>" in response.text and 'src="data:image/png;base64,' in response.text
    assert response.headers["content-type"] == "text/html; charset=utf-8"
    assert "attachment" not in response.headers.get("content-disposition", "")  # shown in its tab, not downloaded
    # one policy, the report's own: inline CSS and data-URI images, nothing else, no script, an opaque origin
    assert response.headers.get_list("content-security-policy") == [REPORT_CSP]
    policy = {d.split()[0]: d.split()[1:] for d in (p.strip() for p in REPORT_CSP.split(";"))}
    assert policy["default-src"] == ["'none'"] and policy["style-src"] == ["'unsafe-inline'"] and policy["img-src"] == ["data:"]
    assert "script-src" not in policy and "sandbox" in policy and policy["frame-ancestors"] == ["'none'"]
    assert response.headers["x-content-type-options"] == "nosniff" and response.headers["x-frame-options"] == "DENY"
    assert response.headers["referrer-policy"] == "no-referrer"
    # the rest of the app keeps the app's policy
    assert client.get("/api/studies").headers.get_list("content-security-policy") == [
        client.get("/").headers["content-security-policy"]
    ]
    assert "script-src 'self'" in client.get("/").headers["content-security-policy"]


def test_study_report_errors_are_json_404s(client: TestClient, studies: dict) -> None:
    cases = [
        ("0123456789ab", "unknown study id"),
        (studies["views_run"], "not a study"),
        (studies["gone"], "missing"),  # its report.html was never written (or was deleted)
        (studies["outside"], "missing"),  # a report outside the study's folder is not served
        (studies["not_html"], "missing"),  # nor a file that is no HTML report
    ]
    for study_id, words in cases:
        response = client.get(f"/api/studies/{study_id}/report")
        assert response.status_code == 404, (study_id, response.text)
        assert response.headers["content-type"] == "application/json"
        assert words in response.json()["error"], response.json()
        assert str(Path(studies["report"]).parent.parent) not in response.text


def test_study_report_path_cannot_be_injected(client: TestClient, studies: dict) -> None:
    evil = ["..", "../../etc/passwd", "..%2f..%2fetc%2fpasswd", "%2e%2e", "%00", "/etc/passwd", "a" * 200, "x.html"]
    evil += [f"{studies['pans']}/../{studies['gone']}", f"..%2f{studies['pans']}"]
    for value in evil:
        response = client.get(f"/api/studies/{value}/report")
        assert response.status_code in (404, 422), (value, response.status_code)
        assert b"root:" not in response.content and b"<!DOCTYPE html>" not in response.content, value
        assert response.json()["error"]
    # a path given beside the id is ignored: the report always comes from the study's record
    for params in ({"path": "/etc/passwd"}, {"report": str(studies["report"])}, {"out_dir": "/etc"}):
        assert client.get(f"/api/studies/{studies['gone']}/report", params=params).status_code == 404
        ok = client.get(f"/api/studies/{studies['pans']}/report", params=params)
        assert ok.status_code == 200 and ok.content == studies["report"].read_bytes()
    assert client.post(f"/api/studies/{studies['pans']}/report", json={"report": "/etc/passwd"}).status_code == 405
