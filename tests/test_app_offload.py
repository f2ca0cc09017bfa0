"""The app's helper processes (:mod:`viewvote.app.offload`): errors, deaths, recycling and idling, on real calls."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from viewvote.app import offload
from viewvote.app.offload import Offload
from viewvote.app.uploads import UploadError
from viewvote.errors import ModelLoadError, UnknownNameError
from viewvote.model.examples import EXAMPLES


def own_pid() -> int:
    return os.getpid()


def die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's out-of-memory killer would


def refuse(status: int) -> None:
    raise UploadError("refused here", status)


class Unpicklable(Exception):
    def __init__(self, a: str, b: str) -> None:  # pickling calls Unpicklable(message) and fails
        super().__init__(f"{a} {b}")


def raise_unpicklable() -> None:
    raise Unpicklable("cannot", "travel")


@pytest.fixture
def pool() -> Offload:
    helpers = Offload(workers=1, idle_s=2.0, tasks_per_worker=3)
    yield helpers
    helpers.close()


def test_calls_run_in_a_helper_process_named_for_tools(pool: Offload) -> None:
    pid = pool.call(own_pid)
    assert pid != os.getpid() and pool.pids() == [pid]
    assert Path(f"/proc/{pid}/comm").read_text().strip() == offload.HELPER_PROCESS_NAME


def test_errors_keep_their_type_message_and_status(pool: Offload, tmp_path: Path) -> None:
    with pytest.raises(UploadError, match="refused here") as refused:
        pool.call(refuse, 415)
    assert refused.value.status == 415
    with pytest.raises(UnknownNameError, match="no_such_network"):
        pool.call(offload.network_labels, "no_such_network")
    broken = tmp_path / "broken.obj"
    broken.write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(ModelLoadError, match=r"broken\.obj"):
        pool.call(offload.check_model, [str(broken)], "z")
    with pytest.raises(UploadError, match="Unpicklable: cannot travel") as odd:
        pool.call(raise_unpicklable)
    assert odd.value.status == 500


def test_a_helper_that_dies_fails_only_its_call(pool: Offload) -> None:
    with pytest.raises(UploadError, match="helper process stopped while it ran die") as died:
        pool.call(die)
    assert died.value.status == 500
    assert pool.call(own_pid) != os.getpid()  # a new pool serves the next call


def test_helpers_are_replaced_after_their_calls_and_stop_when_idle(pool: Offload) -> None:
    pids = [pool.call(own_pid) for _ in range(6)]
    assert len(set(pids)) == 2 and pids[:3] == [pids[0]] * 3  # tasks_per_worker=3
    deadline = time.monotonic() + 15
    while pool.pids() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert pool.pids() == []  # idle for idle_s: stopped, its memory back to the system
    assert pool.call(own_pid) not in pids  # and started again on demand


def test_the_sample_model_is_checked_and_previewed_in_a_helper(pool: Offload, tmp_path: Path) -> None:
    example = EXAMPLES["frying_pan"]
    info = pool.call(offload.check_model, [str(example.path)], example.up)
    assert info["n_faces"] > 1000 and info["textured"] is True
    target = tmp_path / "preview.glb"
    pool.call(offload.write_preview_glb, [str(example.path)], example.up, str(target))
    assert target.read_bytes()[:4] == b"glTF"


def test_in_process_calls_when_not_isolated() -> None:
    assert Offload(isolate=False).call(own_pid) == os.getpid()


def test_a_texture_bomb_upload_is_refused_and_no_process_of_the_app_grows(texture_bomb: Path, tmp_path: Path) -> None:
    """A 400 MP PNG (about 400 KB) in an uploaded zip: a one-line 422 naming the texture; every process stays small."""
    import io
    import zipfile

    from test_app_faults import AppProcess

    body = io.BytesIO()
    with zipfile.ZipFile(body, "w", zipfile.ZIP_DEFLATED) as z:
        for f in texture_bomb.parent.iterdir():
            z.write(f, f"bomb/{f.name}")
    assert len(body.getvalue()) < 2 * 1024 * 1024
    app = AppProcess(tmp_path / "viewvote.db", tmp_path / "server.log")
    try:
        response = app.client.post("/api/models?name=bomb.zip", content=body.getvalue())
        assert response.status_code == 422, response.text
        message = response.json()["error"]
        assert "bomb.png" in message and "20000 x 20000" in message and "\n" not in message, message
        peaks = {p.pid: _peak_mib(p.pid) for p in app.group()}
        assert len(peaks) >= 3, peaks  # the server, its model helper(s), the job worker (and the resource tracker)
        assert max(peaks.values()) < 1536, peaks
        listed = app.client.get("/api/models").json()["models"]
        assert all(m["kind"] == "sample" for m in listed)  # nothing of the refused upload kept
    finally:
        app.stop()


def _peak_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return 0.0


_SERVER_IMPORTS = """
import io, json, sys, zipfile
from pathlib import Path
from fastapi.testclient import TestClient
from viewvote.app.server import create_app
from viewvote.model.examples import EXAMPLES

folder = Path(sys.argv[1])
body = io.BytesIO()
with zipfile.ZipFile(body, "w") as z:
    for f in EXAMPLES["frying_pan"].path.parent.iterdir():
        z.write(f, f"pan/{f.name}")
with TestClient(create_app(folder / "viewvote.db", folder / "uploads"), base_url="http://127.0.0.1") as client:
    answers = [
        client.get("/api/networks"),
        client.get("/api/networks/resnet50/labels"),  # a torchvision network: its zoo imports torchvision
        client.get("/api/targets?network=resnet50&target=dog"),
        client.post("/api/models?name=pan.zip", content=body.getvalue()),
    ]
    model = answers[-1].json()["id"]
    answers.append(client.get(f"/api/models/{model}/preview.glb?up=z"))
    answers.append(client.post("/api/preview", json={"model": model, "count": 2}))
    heavy = ("torch", "torchvision", "timm", "trimesh", "moderngl", "open3d", "openvino", "onnxruntime", "scipy")
    print(json.dumps({"status": [a.status_code for a in answers], "imported": [m for m in heavy if m in sys.modules]}))
"""


def test_the_server_process_imports_no_network_zoo_mesh_library_or_renderer(tmp_path: Path) -> None:
    """The server's share of uploads, previews and network questions runs in the helpers: it never imports their libraries."""
    import json
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _SERVER_IMPORTS, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["status"] == [200, 200, 200, 201, 200, 200], report
    assert report["imported"] == [], report
