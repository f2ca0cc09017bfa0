"""The web app refuses what it must: zip slip, links in zips, zip bombs, oversize bodies, files of
the wrong type, paths in any parameter, foreign hosts and cross-site writes. Every refusal is a
JSON error with a clear message, and nothing is written outside the upload folder.
"""

from __future__ import annotations

import io
import json
import stat
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")
from fastapi.testclient import TestClient

from viewvote.app.schemas import AppLimits
from viewvote.app.server import create_app
from viewvote.app.uploads import MiB, UploadError, UploadLimits, safe_extract, sniff_image, sniff_model

pytestmark = pytest.mark.filterwarnings("ignore::viewvote.MissingTextureWarning")  # bare OBJ uploads: reported in info

LIMITS = AppLimits(
    upload=UploadLimits(max_upload_bytes=4 * MiB, max_zip_files=20, max_unzipped_bytes=8 * MiB, max_negative_images=5)
)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("secure")


@pytest.fixture(scope="module")
def client(root: Path):
    app = create_app(root / "store" / "viewvote.db", root / "store" / "uploads", LIMITS, start_worker=False)
    with TestClient(app, base_url="http://127.0.0.1") as c:
        yield c


@pytest.fixture(scope="module")
def obj_text(frypan_path: Path) -> bytes:
    return frypan_path.read_bytes()


def make_zip(entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for info, data in entries:
            z.writestr(info, data)
    return buffer.getvalue()


def png_bytes(size: int = 32) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.full((size, size, 3), 200, np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def assert_json_error(response, status: int, *words: str) -> None:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/json"
    message = response.json()["error"]
    assert isinstance(message, str) and message
    for word in words:
        assert word.lower() in message.lower(), message


def files_outside(root: Path) -> list[Path]:
    """Everything under ``root`` that is not in the store's own folder (where uploads live)."""
    return [p for p in root.rglob("*") if p.is_file() and "store" not in p.relative_to(root).parts]


# -- zips -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["../evil.obj", "pan/../../evil.obj", "/tmp/evil.obj", "..\\evil.obj", "C:/evil.obj", "pan/./x.obj"]
)
def test_zip_slip_is_refused(client: TestClient, root: Path, obj_text: bytes, name: str) -> None:
    response = client.post("/api/models?name=slip.zip", content=make_zip([("model.obj", obj_text), (name, b"v 0 0 0\n")]))
    assert_json_error(response, 422, "zip member")
    assert files_outside(root) == []
    assert not Path("/tmp/evil.obj").exists()


def test_symlink_in_zip_is_refused(client: TestClient, obj_text: bytes) -> None:
    link = zipfile.ZipInfo("texture.png")
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    response = client.post("/api/models?name=link.zip", content=make_zip([("model.obj", obj_text), (link, b"/etc/passwd")]))
    assert_json_error(response, 422, "symbolic link")


def test_zip_bomb_is_refused(client: TestClient, obj_text: bytes) -> None:
    bomb = make_zip([("model.obj", obj_text), ("texture.png", b"\0" * (64 * MiB))])  # 64 MiB of zeros, ~64 KiB zipped
    assert len(bomb) < LIMITS.upload.max_upload_bytes
    assert_json_error(client.post("/api/models?name=bomb.zip", content=bomb), 413, "zip bomb")


def test_zip_total_size_and_count_limits(client: TestClient, root: Path, obj_text: bytes) -> None:
    rng = np.random.default_rng(0)
    big = [(f"noise{i}.bin", rng.bytes(MiB)) for i in range(3)]  # incompressible: passes the ratio check
    too_big = make_zip([("model.obj", obj_text), *big])
    limited = create_app(
        root / "store" / "other.db",
        root / "store" / "other-uploads",
        AppLimits(upload=UploadLimits(max_unzipped_bytes=2 * MiB)),
        start_worker=False,
    )
    with TestClient(limited, base_url="http://127.0.0.1") as c:
        assert_json_error(c.post("/api/models?name=big.zip", content=too_big), 413, "inflates to more than")
    many = make_zip([("model.obj", obj_text), *[(f"f{i}.txt", b"x") for i in range(30)]])
    assert_json_error(client.post("/api/models?name=many.zip", content=many), 413, "entries")


def _lying_zip(real: bytes, claimed: int) -> bytes:
    """A zip whose headers claim ``claimed`` bytes for a member that inflates to ``len(real)``."""
    data = bytearray(make_zip([("big.bin", real)]))
    for signature, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        at = data.find(signature)
        data[at + offset : at + offset + 4] = struct.pack("<I", claimed)
    return bytes(data)


def test_zip_that_lies_about_its_sizes_is_refused(tmp_path: Path) -> None:
    archive = tmp_path / "lie.zip"
    archive.write_bytes(_lying_zip(b"\0" * (4 * MiB), 100))
    with pytest.raises(UploadError):
        safe_extract(archive, tmp_path / "out", UploadLimits())
    assert not (tmp_path / "out").exists()


def test_encrypted_and_broken_zips(client: TestClient, obj_text: bytes) -> None:
    encrypted = bytearray(make_zip([("model.obj", obj_text)]))
    for signature, offset in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        at = encrypted.find(signature)
        encrypted[at + offset] |= 0x1
    assert_json_error(client.post("/api/models?name=enc.zip", content=bytes(encrypted)), 422, "encrypted")
    assert_json_error(client.post("/api/models?name=broken.zip", content=b"PK\x03\x04" + b"\x00" * 100), 415, "zip")


# -- sizes and types --------------------------------------------------------------------------------


def test_oversize_upload_is_refused_with_and_without_a_length(client: TestClient, root: Path) -> None:
    body = b"ply\n" + b"\0" * (5 * MiB)
    assert_json_error(client.post("/api/models", content=body), 413, "too large")

    def chunks():
        for _ in range(6):
            yield b"\0" * MiB

    assert_json_error(client.post("/api/models", content=chunks()), 413, "too large")
    assert_json_error(client.post("/api/negatives", content=chunks()), 413, "too large")
    tmp = root / "store" / "uploads" / "tmp"
    assert [p for p in tmp.iterdir() if p.is_file()] == []  # partial bodies are removed


def test_empty_upload(client: TestClient) -> None:
    assert_json_error(client.post("/api/models", content=b""), 400, "empty")


@pytest.mark.parametrize(
    "content, words",
    [
        (png_bytes(), "unsupported file type"),  # an image sent as a model (name says .obj)
        (b"<html><script>alert(1)</script></html>", "unsupported file type"),
        (b"\x7fELF\x02\x01\x01" + b"\0" * 200, "unsupported file type"),
        (b"just some words\nnothing of a model\n", "unsupported file type"),
    ],
)
def test_wrong_model_type_is_refused_by_content(client: TestClient, content: bytes, words: str) -> None:
    assert_json_error(client.post("/api/models?name=model.obj", content=content), 415, words)


def test_model_with_a_signature_but_no_model_is_refused(client: TestClient) -> None:
    fake_ply = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\nnot numbers\n"
    response = client.post("/api/models?name=fake.ply", content=fake_ply)
    assert response.status_code in (415, 422), response.text
    assert response.json()["error"]


def test_zip_members_must_match_their_suffix(client: TestClient) -> None:
    junk = bytes(range(256)) * 40
    assert_json_error(client.post("/api/models?name=a.zip", content=make_zip([("model.obj", junk)])), 415, "not a obj")
    assert_json_error(client.post("/api/models?name=a.zip", content=make_zip([("readme.md", b"hi")])), 415, "no 3d model")
    glb = make_zip([("a.glb", b"glTF\x02\0\0\0" + b"\0" * 20), ("b.glb", b"glTF\x02\0\0\0" + b"\0" * 20)])
    assert_json_error(client.post("/api/models?name=two.zip", content=glb), 422, "several models")


def test_negatives_must_be_images(client: TestClient, obj_text: bytes) -> None:
    assert_json_error(client.post("/api/negatives?name=photo.png", content=obj_text), 415, "not an image")
    truncated_png = b"\x89PNG\r\n\x1a\n" + b"\0" * 64
    assert_json_error(client.post("/api/negatives?name=photo.png", content=truncated_png), 422, "does not decode")
    only_text = make_zip([("a.txt", b"hello")])
    assert_json_error(client.post("/api/negatives?name=set.zip", content=only_text), 415, "no png")
    mixed = client.post("/api/negatives?name=set.zip", content=make_zip([("a.png", png_bytes()), ("notes.txt", b"x")]))
    assert mixed.status_code == 201 and mixed.json()["n_images"] == 1 and mixed.json()["skipped"] == ["notes.txt"]
    too_many = make_zip([(f"{i}.png", png_bytes()) for i in range(6)])
    assert_json_error(client.post("/api/negatives?name=set.zip", content=too_many), 413, "at most 5")
    assert_json_error(client.post("/api/negatives/bundled?name=x.png", content=png_bytes()), 403, "bundled")


def test_image_type_is_read_from_magic_bytes(tmp_path: Path) -> None:
    for data, expected in (
        (png_bytes(), ".png"),
        (b"\xff\xd8\xff\xe0" + b"\0" * 20, ".jpg"),
        (b"GIF89a", None),
        (b"RIFF\0\0\0\0WEBPVP8 ", ".webp"),
        (b"BM" + b"\0" * 30, ".bmp"),
    ):
        path = tmp_path / "x.png"
        path.write_bytes(data)
        assert sniff_image(path) == expected
    path = tmp_path / "x.stl"
    path.write_bytes(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nendloop\nendfacet\nendsolid x\n")
    assert sniff_model(path) == ".stl"


# -- paths in parameters ----------------------------------------------------------------------------

TRAVERSALS = [
    "..",
    "../../etc/passwd",
    "%2e%2e%2f%2e%2e%2fetc%2fpasswd",
    "sample-../../etc",
    "..%5c..%5cwindows",
    "%00",
    "/etc/passwd",
    "a" * 200,
]


@pytest.mark.parametrize("evil", TRAVERSALS)
def test_path_injection_in_url_parameters(client: TestClient, evil: str) -> None:
    urls = [
        f"/api/models/{evil}",
        f"/api/models/{evil}/preview.glb",
        f"/api/runs/{evil}",
        f"/api/runs/{evil}/images/0",
        f"/api/runs/{evil}/download/result.json",
        f"/api/jobs/{evil}",
        f"/api/jobs/{evil}/result",
        f"/api/jobs/{evil}/download/report.html",
        f"/api/networks/{evil}/labels",
        f"/static/{evil}",
        f"/static/../{evil}",
    ]
    page = client.get("/").content
    for url in urls:
        response = client.get(url)
        assert b"root:" not in response.content
        if response.status_code == 200:  # the client itself resolved '..' (e.g. '/static/..' is '/'): only the page
            assert response.content == page, url
            continue
        assert response.status_code in (400, 404, 405, 422), (url, response.status_code)
        if url.startswith("/api/"):
            assert response.headers["content-type"] == "application/json", url
            assert response.json()["error"]
    assert_json_error(client.post(f"/api/negatives/{evil}?name=x.png", content=png_bytes()), 404)


def test_path_injection_in_query_and_body(client: TestClient, root: Path, obj_text: bytes) -> None:
    pan = "sample-frying_pan"
    assert_json_error(client.get(f"/api/models/{pan}/preview.glb", params={"up": "../../../etc/passwd"}), 422, "up")
    assert_json_error(client.get("/api/targets", params={"network": "../../etc/passwd", "target": "x"}), 404)
    response = client.get("/api/targets", params={"network": "efficientnet_lite0", "target": "../../etc/passwd"})
    assert response.json()["ok"] is False
    assert_json_error(client.get("/api/runs/0123456789ab/download/..%2f..%2fviewvote.db"), 404)
    bodies = [
        {"model": "../../etc/passwd"},
        {"model": "/etc/passwd"},
        {"model": pan, "negatives": ["../../etc"]},
        {"model": pan, "negatives": ["/tmp"], "target": "frying pan"},
        {"model": pan, "negative_models": [{"model": "../models/x"}], "target": "frying pan"},
        {"model": pan, "networks": ["../../etc/passwd"]},
        {"model": pan, "target": "../../etc/passwd"},
        {"model": pan, "path": "/etc/passwd"},
        {"model": pan, "views": {"azimuth_step": 30, "file": "/etc/passwd"}},
        {"model": pan, "render": {"size": 64, "out_dir": "/tmp"}},
        {"model": pan, "store": "/tmp/other.db"},
    ]
    previews = [b for b in bodies if set(b) <= {"model", "views", "render", "path", "store"} and b != {"model": pan}]
    for url, cases in (("/api/jobs", bodies), ("/api/preview", previews)):
        for body in cases:
            response = client.post(url, json=body)
            assert response.status_code in (404, 422), (url, body, response.text)
            assert response.json()["error"]
    # a name with a path in it is only a label: the file lands in the model's own folder
    upload = client.post("/api/models", params={"name": "../../../evil.obj"}, content=obj_text)
    assert upload.status_code == 201, upload.text
    assert upload.json()["files"] == ["evil.obj"] and upload.json()["name"] == "evil.obj"
    assert files_outside(root) == []
    stored = list((root / "store" / "uploads" / "models" / upload.json()["id"] / "files").iterdir())
    assert [p.name for p in stored] == ["evil.obj"]


# -- hosts, origins, headers, ids ----------------------------------------------------------------------


def test_foreign_host_and_cross_origin_writes_are_refused(client: TestClient, obj_text: bytes) -> None:
    assert_json_error(client.get("/api/health", headers={"host": "evil.example"}), 400, "host")
    rebinding = client.get("/api/models", headers={"host": "attacker.test:8000"})
    assert rebinding.status_code == 400
    cross = client.post("/api/models?name=x.obj", content=obj_text, headers={"origin": "http://evil.example"})
    assert_json_error(cross, 403, "cross-origin")
    assert_json_error(client.post("/api/jobs", json={"model": "sample-frying_pan"}, headers={"origin": "null"}), 403)
    same = client.post("/api/views", json={}, headers={"origin": "http://127.0.0.1"})
    assert same.status_code == 200


def test_security_headers(client: TestClient) -> None:
    for url in ("/", "/api/health", "/static/app.js"):
        headers = client.get(url).headers
        assert "default-src 'self'" in headers["content-security-policy"]
        assert headers["x-content-type-options"] == "nosniff" and headers["x-frame-options"] == "DENY"


def test_ids_are_unguessable(client: TestClient, obj_text: bytes) -> None:
    jobs = [client.post("/api/jobs", json={"model": "sample-frying_pan"}).json()["id"] for _ in range(3)]
    assert len(set(jobs)) == 3 and all(len(j) >= 22 for j in jobs)  # 128 random bits
    for job_id in jobs:
        client.delete(f"/api/jobs/{job_id}")
    model = client.post("/api/models?name=a.obj", content=obj_text).json()["id"]
    assert len(model) >= 16  # 96 random bits


def test_errors_are_json_with_a_message(client: TestClient) -> None:
    for method, url in (("GET", "/api/nothing"), ("DELETE", "/api/models"), ("GET", "/api/runs/abc/images/x")):
        response = client.request(method, url)
        assert response.status_code in (404, 405, 422)
        assert set(response.json()) == {"error", "status"} and response.json()["status"] == response.status_code
    bad_json = client.post("/api/jobs", content=b"[1, 2", headers={"content-type": "application/json"})
    assert_json_error(bad_json, 422, "invalid request")
    assert json.loads(bad_json.text)["error"]


def test_loopback_by_default_and_a_warning_elsewhere(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import uvicorn

    from viewvote.app.security import is_loopback
    from viewvote.app.server import serve

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.0.0.2")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.10") and not is_loopback("example.org")
    bound = []
    monkeypatch.setattr(uvicorn.Server, "run", lambda self, sockets=None: bound.extend(s.getsockname() for s in sockets))
    serve(port=0, store=tmp_path / "a.db")
    out = capsys.readouterr()
    assert bound[0][0] == "127.0.0.1" and f"http://127.0.0.1:{bound[0][1]}/" in out.out and "warning" not in out.err
    serve("0.0.0.0", 0, store=tmp_path / "b.db")
    out = capsys.readouterr()
    assert bound[1][0] == "0.0.0.0" and "warning" in out.err and "not on loopback" in out.err
