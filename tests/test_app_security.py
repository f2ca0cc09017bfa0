"""The web app refuses what it must: zip slip, links in zips, zip bombs, oversize bodies, files of
the wrong type, paths in any parameter, foreign hosts and cross-site writes. Every refusal is a
JSON error with a clear message, and nothing is written outside the upload folder.
"""

from __future__ import annotations

import io
import json
import re
import secrets
import socket
import stat
import struct
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")
from fastapi.testclient import TestClient

from viewvote.app.schemas import AppLimits
from viewvote.app.server import create_app, serve_in_thread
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


def test_configuring_the_server_leaves_other_log_handlers_open() -> None:
    """uvicorn's own dictConfig closed every installed handler; absl's (network libraries install it) closes its stream.

    Under pytest that stream was the capture file, and closing it killed the test run.
    """
    import logging

    from absl import logging as absl_logging

    from viewvote.app.server import uvicorn_config

    absl_logging.use_absl_handler()
    handler = absl_logging.get_absl_handler()
    stream, handler.python_handler.stream = handler.python_handler.stream, io.StringIO()
    try:
        uvicorn_config(object(), AppLimits())
        assert not handler.python_handler.stream.closed
    finally:
        handler.python_handler.stream = stream
        logging.getLogger().removeHandler(handler)


# -- limits on a real server: headers, bodies, time, concurrency -------------------------------------

SLOW_LIMITS = AppLimits(
    upload=UploadLimits(max_upload_bytes=4 * MiB),
    max_json_bytes=64 * 1024,
    body_read_timeout_s=1.0,
    header_timeout_s=1.5,
    max_concurrent_uploads=2,
)
ABSOLUTE_PATH = re.compile(r"(?<![\w:/.])/(?!api/|static/)[\w.~-]+/")


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory):
    """A real uvicorn (the app's own configuration) on 127.0.0.1, a free port; (host, port, app state)."""
    root = tmp_path_factory.mktemp("live")
    app = create_app(root / "viewvote.db", root / "uploads", SLOW_LIMITS, start_worker=False)
    with serve_in_thread(app, SLOW_LIMITS) as url:
        host, port = url.removeprefix("http://").rsplit(":", 1)
        yield host, int(port), app.fastapi.state.viewvote


def connect(live: tuple, timeout: float = 10.0) -> socket.socket:
    sock = socket.create_connection(live[:2], timeout=timeout)
    sock.settimeout(timeout)
    return sock


def head(method: str, path: str, headers: dict[str, str] | None = None) -> bytes:
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", *(f"{k}: {v}" for k, v in (headers or {}).items())]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")


def read_response(sock: socket.socket) -> tuple[int, dict[str, str], bytes]:
    """Status, headers and body of one HTTP/1.1 response (the body by its Content-Length, or to the close)."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError(f"closed before a response: {data[:200]!r}")
        data += chunk
    top, body = data.split(b"\r\n\r\n", 1)
    status_line, *header_lines = top.decode("latin-1").split("\r\n")
    headers = {k.strip().lower(): v.strip() for k, v in (line.split(":", 1) for line in header_lines)}
    length = int(headers.get("content-length", "-1"))
    while length < 0 or len(body) < length:
        chunk = sock.recv(65536)
        if not chunk:
            break
        body += chunk
    return int(status_line.split()[1]), headers, body


def closed_within(sock: socket.socket, seconds: float) -> bool:
    """Whether the server closes ``sock`` within ``seconds`` (whatever it sends before)."""
    sock.settimeout(seconds)
    try:
        while sock.recv(65536):
            pass
    except TimeoutError:
        return False
    except ConnectionResetError:
        pass
    return True


def assert_healthy(live: tuple) -> None:
    with connect(live) as sock:
        sock.sendall(head("GET", "/api/health"))
        status, _, body = read_response(sock)
    assert status == 200 and json.loads(body)["ok"] is True


def test_oversize_and_too_many_headers_get_4xx(live: tuple) -> None:
    cases = {
        "one 100 KiB header": {"X-Big": "a" * 100 * 1024},
        "500 headers of 200 bytes": {f"X-H{i}": "b" * 200 for i in range(500)},
        "300 small headers": {f"X-S{i}": "c" for i in range(300)},
    }
    for what, headers in cases.items():
        with connect(live) as sock:
            sock.sendall(head("GET", "/api/health", headers))
            status, _, _ = read_response(sock)
        assert status in (400, 431), what
    assert_healthy(live)


@pytest.mark.parametrize(
    "path", ["/api/jobs", "/api/views", "/api/preview", "/api/models?name=a.obj", "/api/negatives", "/api/negatives/bundled"]
)
def test_every_body_over_its_limit_is_refused_before_it_is_read(live: tuple, path: str) -> None:
    """A declared 50 MiB body gets 413 at once: the server answers after 1 KiB, and keeps no file."""
    with connect(live, timeout=5) as sock:
        sock.sendall(head("POST", path, {"Content-Type": "application/json", "Content-Length": str(50 * MiB)}) + b"{" * 1024)
        start = time.monotonic()
        status, _, body = read_response(sock)
    assert status == 413 and time.monotonic() - start < 2, body
    assert json.loads(body)["status"] == 413 and "too large" in json.loads(body)["error"]
    assert not list((live[2].library.tmp_dir).iterdir())
    assert_healthy(live)


def test_chunked_json_body_over_the_limit_is_cut_off(live: tuple) -> None:
    with connect(live) as sock:
        sock.sendall(head("POST", "/api/jobs", {"Content-Type": "application/json", "Transfer-Encoding": "chunked"}))
        chunk = b" " * 16384
        for _ in range(5):  # 80 KiB > the 64 KiB limit, with no length declared
            sock.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
        status, _, body = read_response(sock)
    assert status == 413 and "too large" in json.loads(body)["error"]


def test_50_mb_json_job_request_is_refused_with_413(client: TestClient) -> None:
    big = b'{"model": "sample-frying_pan", "target": "' + b"x" * (50 * MiB) + b'"}'
    assert_json_error(client.post("/api/jobs", content=big, headers={"content-type": "application/json"}), 413, "too large")


def test_a_stalled_upload_gets_408_and_leaves_no_file(live: tuple) -> None:
    tmp_dir = live[2].library.tmp_dir
    with connect(live) as sock:
        sock.sendall(head("POST", "/api/models?name=slow.obj", {"Content-Length": "100000"}) + b"v 0 0 0\n" * 100)
        start = time.monotonic()
        status, _, body = read_response(sock)
        waited = time.monotonic() - start
    assert status == 408 and 0.9 < waited < 5, (status, waited)
    assert "stalled" in json.loads(body)["error"]
    assert not list(tmp_dir.iterdir())  # the partial upload is removed
    with connect(live) as sock:  # a JSON body that stalls too
        sock.sendall(head("POST", "/api/views", {"Content-Type": "application/json", "Content-Length": "100"}) + b'{"views"')
        status, _, _ = read_response(sock)
    assert status == 408
    assert_healthy(live)


def test_a_trickling_upload_is_cut_off_by_the_read_timeout(live: tuple) -> None:
    """Slow loris: a byte every 0.3 s keeps each read under the timeout, so the limit is per read; stalling ends it."""
    with connect(live) as sock:
        sock.sendall(head("POST", "/api/models?name=drip.obj", {"Content-Length": "1000"}))
        for _ in range(5):
            sock.sendall(b"v")
            time.sleep(0.3)
        status, _, _ = read_response(sock)  # then nothing: 408 after the timeout
    assert status == 408


def test_slow_headers_are_cut_off(live: tuple) -> None:
    with connect(live) as sock:
        sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # and never the blank line
        start = time.monotonic()
        assert closed_within(sock, 5.0)
        assert 1.0 < time.monotonic() - start < 5.0
    with connect(live) as sock:  # an idle connection without any request is closed too
        assert closed_within(sock, 5.0)
    assert_healthy(live)


def test_a_kept_alive_connection_idle_past_the_header_timeout_serves_its_next_request(live: tuple) -> None:
    """The race of issue 26: idle kept-alive connections were closed after the header timeout, under the client's feet."""
    assert SLOW_LIMITS.keep_alive_s > SLOW_LIMITS.header_timeout_s + 2.0
    with connect(live) as sock:
        for _ in range(2):
            sock.sendall(head("GET", "/api/health"))
            assert read_response(sock)[0] == 200
            assert not closed_within(sock, SLOW_LIMITS.header_timeout_s + 1.5)  # idle, and kept open
        sock.sendall(b"GET /api/health HTTP/1.1\r\n")  # a request begun and never finished is still cut off
        start = time.monotonic()
        assert closed_within(sock, 5.0)
        assert time.monotonic() - start > 1.0


def test_an_idle_connection_closes_after_the_keep_alive_time(tmp_path: Path) -> None:
    limits = AppLimits(keep_alive_s=1, header_timeout_s=30.0)
    app = create_app(tmp_path / "viewvote.db", tmp_path / "uploads", limits, start_worker=False)
    with serve_in_thread(app, limits) as url:
        host, port = url.removeprefix("http://").rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=10) as sock:
            sock.sendall(head("GET", "/api/health"))
            assert read_response(sock)[0] == 200
            start = time.monotonic()
            assert closed_within(sock, 5.0)
            assert 0.5 < time.monotonic() - start < 5.0


def test_a_long_response_outlives_the_header_timeout(live: tuple) -> None:
    """The header timeout ends connections that send no request, not a response in progress (``Connection: close`` too)."""
    job = live[2].jobs.submit("idle", {}, None)  # no worker: it stays queued, and its event stream stays open
    try:
        with connect(live) as sock:
            sock.sendall(head("GET", f"/api/jobs/{job.id}/events", {"Connection": "close"}))
            assert not closed_within(sock, SLOW_LIMITS.header_timeout_s + 1.5)
    finally:
        live[2].jobs.cancel(job.id)


def test_uploads_beyond_the_concurrency_cap_get_503_at_once(live: tuple, obj_text: bytes) -> None:
    state = live[2]
    cap = SLOW_LIMITS.max_concurrent_uploads
    stalled = [connect(live) for _ in range(cap)]
    try:
        for sock in stalled:
            sock.sendall(head("POST", "/api/models?name=hold.obj", {"Content-Length": "100000"}) + b"v 0 0 0\n")
        deadline = time.monotonic() + 5
        while state.uploads_active < cap and time.monotonic() < deadline:
            time.sleep(0.02)
        assert state.uploads_active == cap
        extra = [connect(live) for _ in range(3)]
        for sock in extra:
            sock.sendall(head("POST", "/api/models?name=more.obj", {"Content-Length": str(len(obj_text))}) + obj_text)
        for sock in extra:
            start = time.monotonic()
            status, _, body = read_response(sock)
            assert status == 503 and time.monotonic() - start < 0.9, body
            assert "uploads are in progress" in json.loads(body)["error"]
            sock.close()
        assert [read_response(sock)[0] for sock in stalled] == [408] * cap
    finally:
        for sock in stalled:
            sock.close()
    assert state.uploads_active == 0
    with connect(live) as sock:  # the places are free again
        sock.sendall(head("POST", "/api/models?name=after.obj", {"Content-Length": str(len(obj_text))}) + obj_text)
        assert read_response(sock)[0] == 201


# -- ids, listings and paths in messages ------------------------------------------------------------


JOB_ROUTES = (("GET", ""), ("DELETE", ""), ("GET", "/result"), ("GET", "/events"), ("GET", "/download/result.json"))


def test_unknown_sequential_and_near_miss_ids_are_all_the_same_404(client: TestClient) -> None:
    real = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": 120}}).json()["id"]
    flip = "A" if real[-1] != "A" else "B"
    near = [real[:-1] + flip, real[:-1], real + "A", real.upper() if real.upper() != real else real.lower(), real[1:] + real[0]]
    sequential = ["0", "1", "2", "42", "00000000000000000000001"]
    unknown = [secrets.token_urlsafe(16) for _ in range(3)]
    for job_id in near + sequential + unknown:
        for method, suffix in JOB_ROUTES:
            response = client.request(method, f"/api/jobs/{job_id}{suffix}")
            assert response.status_code == 404, (job_id, suffix)
            assert response.json() == {"error": f"unknown job id {job_id!r}", "status": 404}
    for run_id in ["1", "2", real[:12], secrets.token_hex(6)]:
        assert client.get(f"/api/runs/{run_id}").status_code == 404
    client.delete(f"/api/jobs/{real}")


def test_the_job_listing_holds_public_state_only(client: TestClient) -> None:
    """No accounts: every client of a loopback server is its one user, so /api/jobs lists every remembered
    job, but only what the client sent and the job's progress: no payload, no server path, no traceback."""
    job = client.post("/api/jobs", json={"model": "sample-frying_pan", "views": {"azimuth_step": 120}}).json()
    listed = client.get("/api/jobs").json()["jobs"]
    assert job["id"] in {j["id"] for j in listed}
    allowed = {"id", "title", "params", "status", "stage", "done", "total", "stages_done", "error", "created", "started"}
    allowed |= {"finished", "version", "cancel_requested", "result_url", "downloads", "run_ids"}
    for entry in listed:
        assert set(entry) <= allowed and "payload" not in json.dumps(entry)
        assert not ABSOLUTE_PATH.search(json.dumps(entry)), entry
    client.delete(f"/api/jobs/{job['id']}")


def test_no_server_path_in_any_error_message(client: TestClient, root: Path, obj_text: bytes) -> None:
    """Bad uploads, unknown ids, a model that fails to load, an internal error: no absolute path in any answer."""
    store = root / "store" / "uploads"
    answers = [
        client.post("/api/models?name=/etc/passwd", content=b"solid x\nendsolid x\n"),
        client.post("/api/models?name=bad.obj", content=b"v 0 0 0\nv nan 1 1\nf 1 2 3\n"),
        client.post("/api/models?name=x.zip", content=b"PK\x03\x04" + b"\0" * 100),
        client.post("/api/negatives", content=b"not an image"),
        client.get("/api/models/does-not-exist"),
        client.get(f"/api/models/{'a' * 24}/preview.glb"),
        client.get("/api/runs/0123456789ab/download/result.json"),
        client.get("/api/studies/0123456789ab/report"),
        client.post("/api/jobs", json={"model": "../../etc/passwd"}),
        client.get("/api/targets?network=nope&target=cup"),
    ]
    model = client.post("/api/models?name=gone.obj", content=obj_text).json()["id"]
    files = store / "models" / model / "files"
    obj = next(files.glob("*.obj"))
    obj.unlink()
    answers.append(client.get(f"/api/models/{model}/preview.glb?up=x"))  # the file is gone: a loader error
    answers.append(client.post("/api/preview", json={"model": model, "count": 1, "up": "y"}))
    intact = client.post("/api/models?name=intact.obj", content=obj_text).json()["id"]
    (store / "models" / intact / "preview-x.glb").mkdir()  # a folder where the cached preview goes: a write error
    unwritable = client.get(f"/api/models/{intact}/preview.glb?up=x")
    assert unwritable.status_code in (422, 500) and "preview-x.glb" in unwritable.json()["error"], unwritable.text
    meta = store / "models" / intact / "meta.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "files": 5}))  # a broken record: an internal error
    internal = TestClient(client.app, base_url="http://127.0.0.1", raise_server_exceptions=False).get(f"/api/models/{intact}")
    assert internal.status_code == 500 and "internal error (TypeError)" in internal.json()["error"], internal.text
    answers += [unwritable, internal]
    assert client.get("/api/models").status_code == 200  # the broken record is left out of the list
    home, temp = str(Path.home()), tempfile.gettempdir()
    for answer in answers:
        assert answer.status_code >= 400 and set(answer.json()) == {"error", "status"}, answer.text
        text = answer.json()["error"]
        for secret in (str(root), home, temp, sys.prefix, "site-packages"):
            assert secret not in text, text
        assert not ABSOLUTE_PATH.search(text), text
    assert answers[-3].json()["error"] == "gone.obj: no such file"


def test_failed_jobs_name_no_server_path(tmp_path: Path, obj_text: bytes) -> None:
    """A real job (in a thread of the server) whose model file vanished fails with the file's name only."""
    app = create_app(tmp_path / "viewvote.db", tmp_path / "uploads", LIMITS, isolate_jobs=False)
    with TestClient(app, base_url="http://127.0.0.1") as c:
        model = c.post("/api/models?name=vanish.obj", content=obj_text).json()["id"]
        for path in (tmp_path / "uploads" / "models" / model / "files").glob("*.obj"):
            path.unlink()
        job = c.post("/api/jobs", json={"model": model, "views": {"azimuth_step": 120, "polar_step": 90}}).json()
        deadline = time.monotonic() + 120
        while (state := c.get(f"/api/jobs/{job['id']}").json())["status"] not in ("done", "failed", "cancelled"):
            assert time.monotonic() < deadline
            time.sleep(0.1)
    assert state["status"] == "failed" and ".obj" in state["error"], state
    assert str(tmp_path) not in state["error"] and not ABSOLUTE_PATH.search(state["error"]), state["error"]


def test_scrub_paths() -> None:
    from viewvote.app.jobs import public_message

    assert public_message("cannot load '/tmp/x/uploads/abc/model.obj': bad") == "cannot load 'model.obj': bad"
    assert public_message("/root/.cache/viewvote/w.pt: no such file\n  at line 3") == "w.pt: no such file at line 3"
    assert public_message("see /api/jobs/abc and http://127.0.0.1:8000/static/app.js") == (
        "see /api/jobs/abc and http://127.0.0.1:8000/static/app.js"
    )
    assert public_message("in ~/models/x/m.ply (a/b/c.obj)") == "in m.ply (a/b/c.obj)"


# -- headers of every kind of response --------------------------------------------------------------


def test_nosniff_and_a_strict_script_policy_everywhere(client: TestClient) -> None:
    responses = {
        "page": client.get("/"),
        "script": client.get("/static/app.js"),
        "style": client.get("/static/app.css"),
        "schema": client.get("/api/openapi.json"),
        "error": client.get("/api/jobs/nope"),
        "missing static": client.get("/static/nope.js"),
        "refused host": client.get("/api/health", headers={"host": "evil.example"}),
    }
    assert responses["script"].headers["content-type"].startswith(("text/javascript", "application/javascript"))
    assert responses["style"].headers["content-type"].startswith("text/css")
    for what, response in responses.items():
        assert response.headers["x-content-type-options"] == "nosniff", what
        policy = dict(p.strip().split(" ", 1) for p in response.headers["content-security-policy"].split(";") if p.strip())
        assert policy["script-src"] == "'self'" and policy["default-src"] == "'self'", what
        assert "unsafe-inline" not in policy["script-src"] and "unsafe-eval" not in policy["script-src"], what
        assert policy["object-src"] == "'none'" and policy["frame-ancestors"] == "'none'", what
    page = responses["page"].text  # the policy holds the page's own scripts: none inline, no handler attributes
    assert not re.search(r"<script(?![^>]*\bsrc=)[^>]*>", page) and not re.search(r"\son[a-z]+\s*=", page)
