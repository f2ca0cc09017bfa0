"""The app's reference libraries: the bundled one, uploads through the upload checks, jobs matched to them."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from app_client import app_client, wait_done, zip_bytes
from fastapi.testclient import TestClient

from viewvote.app.jobs import DONE

SMALL = {"azimuth_step": 90, "polar_step": 60}


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(image).save(out, format="PNG")
    return out.getvalue()


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    yield from app_client(tmp_path_factory.mktemp("app"))


@pytest.fixture(scope="module")
def library_zip(mug_path: Path, photos: dict[str, np.ndarray]) -> bytes:
    folder = mug_path.parent
    toml = (
        'network = "efficientnet_lite0"\n[views]\nazimuth_step = 90\npolar_step = 60\n'
        '[[references]]\nlabel = "my red mug"\nfiles = ["mug/red_coffee_mug.obj"]\n'
        '[[references]]\nlabel = "espresso"\nphotos = ["photos/coffee.png"]\n'
        '[[references]]\nlabel = "cat"\nphotos = ["photos/chelsea.png"]\n'
    )
    files = {"lib.toml": toml.encode()}
    for name in ("red_coffee_mug.obj", "red_coffee_mug.mtl", "red_coffee_mug_texture.png"):
        files[f"mug/{name}"] = (folder / name).read_bytes()
    files["photos/coffee.png"] = _png(photos["coffee"])
    files["photos/chelsea.png"] = _png(photos["chelsea"])
    return zip_bytes(files)


def test_the_bundled_library_is_listed(client: TestClient) -> None:
    listed = client.get("/api/references").json()["references"]
    bundled = listed[0]
    assert bundled["id"] == "bundled" and bundled["n_references"] >= 150 and "refrigerator" in bundled["labels"]


def test_an_uploaded_library_is_checked_and_jobs_are_matched_to_it(client: TestClient, library_zip: bytes) -> None:
    response = client.post("/api/references?name=kitchen", content=library_zip)
    assert response.status_code == 201, response.text
    entry = response.json()
    assert entry["name"] == "kitchen" and entry["n_references"] == 3 and entry["labels"] == ["cat", "espresso", "my red mug"]
    assert entry["id"] in {r["id"] for r in client.get("/api/references").json()["references"]}
    job = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": SMALL, "references": entry["id"]})
    assert job.status_code == 202, job.text
    done = wait_done(client, job.json()["id"])
    assert done["status"] == DONE, done["error"]
    result = client.get(done["result_url"]).json()
    block = result["references"]["efficientnet_lite0"]
    assert block["label"] in entry["labels"] and isinstance(block["unknown"], bool)
    assert block["similarity"] >= max(n["similarity"] for n in block["next"])
    assert "/" not in block["library"]  # no server path


def test_bad_libraries_are_refused_and_nothing_is_kept(client: TestClient) -> None:
    before = client.get("/api/references").json()["references"]
    gone = zip_bytes({"lib.toml": b'[[references]]\nlabel = "x"\nfiles = ["gone.obj"]\n'})
    missing = client.post("/api/references", content=gone)
    assert missing.status_code == 422 and "lib.toml: references[0].files: missing file gone.obj" in missing.json()["error"]
    outside = client.post(
        "/api/references", content=zip_bytes({"lib.toml": b'[[references]]\nlabel = "x"\nfiles = ["../../etc/passwd"]\n'})
    )
    assert outside.status_code == 422 and "outside the upload" in outside.json()["error"]
    assert client.post("/api/references", content=b"not a zip").status_code == 415
    two = client.post("/api/references", content=zip_bytes({"a.toml": b"", "b.toml": b""}))
    assert two.status_code == 422 and "one library .toml" in two.json()["error"]
    bad_job = client.post("/api/jobs", json={"model": "sample-frying_pan", "references": "no-such-library"})
    assert bad_job.status_code == 404
    assert client.get("/api/references").json()["references"] == before
