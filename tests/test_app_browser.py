"""End-to-end: the page in Debian's chromium, driven by Playwright, against a real server.

Uploads the real scanned mug (a zip of OBJ + MTL + PNG), runs EfficientNet-Lite0 on 42 views
against the bundled photos, checks the paper's table and the labels, moves the threshold slider
and checks that the counts stay consistent (TP + FN = the views, TN + FP = the negatives, both
falling as the threshold rises, and equal to the server's at the best threshold), opens the view
grid and the sphere, and checks keyboard use, the empty and error states, a phone-sized layout
and that the page logs no console errors; in the scene mode, labels a sample scene and opens an
object by clicking it in the 3D view, and reads back from the page the binary points it decoded into
its 3D view (as many as a small canvas has pixels). Screenshots go to ``test-artifacts/app/``.
"""

from __future__ import annotations

import io
import re
import shutil
import threading
import time
import zipfile
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    pytest.skip("Debian chromium is not installed (apt-get install chromium); the browser tests need it", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="the Python package playwright is not installed")
pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")

from viewvote.app.server import _bind, create_app  # noqa: E402

ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts" / "app"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    # WebGL on the CPU (SwiftShader), for the three.js views
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
N_VIEWS = 42


def mug_zip(mug_path: Path) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name in ("red_coffee_mug.obj", "red_coffee_mug.mtl", "red_coffee_mug_texture.png"):
            z.write(mug_path.parent / name, f"red_coffee_mug/{name}")
    return buffer.getvalue()


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The server's folder: its store is ``viewvote.db`` there."""
    return tmp_path_factory.mktemp("browser")


@pytest.fixture(scope="module")
def server(root: Path):
    import uvicorn

    sock = _bind("127.0.0.1", 0)
    port = sock.getsockname()[1]
    app = create_app(root / "viewvote.db")
    instance = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    thread = threading.Thread(target=instance.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    for _ in range(200):
        if instance.started:
            break
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    instance.should_exit = True
    thread.join(10)
    sock.close()


@pytest.fixture(scope="module")
def context(tmp_path_factory: pytest.TempPathFactory):
    profile = tmp_path_factory.mktemp("chromium-profile")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS, viewport={"width": 1400, "height": 1000}
        )
        yield ctx
        ctx.close()


class Console:
    """Collects console errors and uncaught exceptions of a page."""

    def __init__(self, page) -> None:
        self.errors: list[str] = []
        page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: self.errors.append(f"uncaught: {e}"))


def open_page(context, server: str):
    page = context.new_page()
    console = Console(page)
    page.goto(server + "/")
    page.wait_for_selector("body[data-ready=true]", timeout=120_000)
    return page, console


def wait_until(page, script: str, timeout: float = 30.0) -> None:
    """Poll ``script`` with page.evaluate (the page's CSP forbids the eval that wait_for_function uses)."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(script):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {script}")
        time.sleep(0.1)


def count(page, key: str) -> int:
    return int(page.locator(f"#count-{key} .v").inner_text())


def test_empty_states_and_keyboard(context, server: str) -> None:
    page, console = open_page(context, server)
    assert "No result shown yet" in page.locator("#results-empty").inner_text()
    assert "No runs in the store yet" in page.locator("#runs").inner_text()
    assert "No jobs yet" in page.locator("#jobs").inner_text()
    assert "No studies in the store yet" in page.locator("#studies").inner_text()
    assert page.locator("#model-select").input_value() == "sample-frying_pan"
    assert page.locator("#target").input_value() == "frying pan"  # the sample's class, suggested
    # every form control has a label people and screen readers can read
    unlabeled = page.evaluate("""() => [...document.querySelectorAll('input, select, textarea')]
        .filter(e => e.type !== 'hidden' && !(e.labels && e.labels.length) && !e.getAttribute('aria-label'))
        .map(e => e.id || e.name || e.outerHTML.slice(0, 60))""")
    assert unlabeled == []
    # keyboard: the first Tab reaches the skip link, shown on focus; focused controls get a visible ring
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.className") == "skip-link"
    assert page.locator(".skip-link").bounding_box()["x"] >= 0
    page.keyboard.press("Tab")
    ring = page.evaluate("getComputedStyle(document.activeElement).boxShadow")
    assert ring and ring != "none"
    page.locator("#preview-strip figure").first.wait_for(timeout=60_000)
    assert page.locator("#preview-strip figure").count() == 6
    page.screenshot(path=str(ARTIFACTS / "01-start.png"), full_page=True)
    assert console.errors == []
    page.close()


def test_upload_classify_threshold_and_views(context, server: str, mug_path: Path) -> None:
    page, console = open_page(context, server)
    page.set_input_files(
        "#model-file", files=[{"name": "red_coffee_mug.zip", "mimeType": "application/zip", "buffer": mug_zip(mug_path)}]
    )
    page.wait_for_selector("#upload-status.ok", timeout=60_000)
    assert "Uploaded red_coffee_mug" in page.locator("#upload-status").inner_text()
    sync_api.expect(page.locator("#model-select option:checked")).to_have_text("red_coffee_mug")
    sync_api.expect(page.locator("#model-info")).to_contain_text("textured")

    page.fill("#azimuth-step", "60")
    sync_api.expect(page.locator("#views-count")).to_have_text(re.compile(r"^42 views"))
    assert page.locator("#target").input_value() == ""  # the sample's class is not kept for another model
    page.fill("#target", "coffee mug, cup")
    sync_api.expect(page.locator("#target-status")).to_have_text(re.compile(r"2 classes: coffee mug, cup"))
    assert page.locator("#neg-bundled").is_checked()
    assert page.locator("#run-button").inner_text() == "Run evaluation"
    page.click("#run-button")
    page.wait_for_selector(".job[data-status=running], .job[data-status=done]", timeout=60_000)
    page.wait_for_selector("#result-table", timeout=300_000)
    meta = page.locator("#results-meta").inner_text()
    run_id = re.search(r"Evaluation (\w+)", meta).group(1)
    result = page.request.get(f"{server}/api/runs/{run_id}").json()
    block, row = result["networks"][0], result["table"][0]
    n_neg = block["evaluation"]["n_negatives"]
    assert n_neg == 14 and "42 views, 14 negatives" in meta

    # the paper's table and the labels by aggregation
    cells = page.locator("#result-table tbody tr").first.locator("td").all_inner_texts()
    assert cells[0] == "efficientnet_lite0" and cells[4] == row["labeling"]
    assert cells[1].startswith(f"{row['overall_success_pct']:.1f} %")
    majority = page.locator(".agg[data-aggregation=majority] .value").inner_text()
    assert majority == block["labels"]["majority"]["label"] == row["labeling"]
    assert page.locator(".agg[data-aggregation=soft] .value").inner_text() == block["labels"]["soft"]["label"]
    cards = page.locator(".agg").evaluate_all("cards => cards.map(c => c.dataset.aggregation)")
    assert cards == list(block["labels"]) and "hierarchy" in cards and "area" in cards  # every aggregation, in order
    assert page.locator(".agg[data-aggregation=hierarchy] .value").inner_text() == block["labels"]["hierarchy"]["label"]
    assert page.locator(".agg.default").get_attribute("data-aggregation") == block["aggregation"]
    page.locator("#results-section").screenshot(path=str(ARTIFACTS / "02-summary.png"))

    # the threshold slider: counts from the per-image scores, consistent everywhere
    page.click("#tab-threshold")
    best = block["evaluation"]["summary"]["best"]["counts"]
    assert {k: count(page, k) for k in ("tp", "fn", "tn", "fp")} == best
    previous = None
    for position in (0, 200, 400, 600, 800, 1000):
        page.locator("#threshold-slider").fill(str(position))
        tp, fn, tn, fp = (count(page, k) for k in ("tp", "fn", "tn", "fp"))
        assert tp + fn == N_VIEWS and tn + fp == n_neg
        if previous is not None:
            assert tp <= previous[0] and fp <= previous[1]  # a higher threshold accepts less
        previous = (tp, fp)
        accuracy = page.locator("#count-accuracy .v").inner_text()
        assert accuracy == f"{100 * (tp + tn) / (N_VIEWS + n_neg):.1f} %"
    assert count(page, "fp") == 0  # at threshold 1 nothing is accepted but certainty
    page.locator("#threshold-slider").fill("0")
    assert count(page, "tp") == N_VIEWS and count(page, "fn") == 0
    page.locator("#threshold-slider").focus()
    page.keyboard.press("End")
    page.keyboard.press("ArrowLeft")
    assert count(page, "tp") + count(page, "fn") == N_VIEWS
    page.click("#threshold-best")
    assert {k: count(page, k) for k in ("tp", "fn", "tn", "fp")} == best
    assert page.locator("#chart-accuracy svg path").count() == 1 and page.locator("#chart-rates svg path").count() == 4
    page.locator("#results-section").screenshot(path=str(ARTIFACTS / "03-threshold.png"))

    # the grid of views, and its filter to failures
    page.click("#tab-views")
    assert page.locator("#view-grid figure").count() == N_VIEWS
    page.locator("#view-grid figure img").first.wait_for()
    labels = page.locator("#view-grid figure .label").all_inner_texts()
    assert labels == block["views"]["top1"]
    page.select_option("#view-filter", "fail")
    failures = sum(not hit for hit in block["views"]["hit"])
    assert page.locator("#view-grid figure").count() == failures
    assert page.locator("#view-count").inner_text() == f"Showing {failures} of {N_VIEWS} views"
    page.select_option("#view-filter", "all")
    wait_until(
        page, "() => [...document.querySelectorAll('#view-grid img')].slice(0, 12).every(i => i.complete && i.naturalWidth > 0)"
    )
    page.locator("#results-section").screenshot(path=str(ARTIFACTS / "04-views.png"))

    # the view sphere, and the past run listed from the store
    page.click("#tab-sphere")
    page.wait_for_selector("#sphere-viewer canvas, #sphere-viewer .viewer-message")
    page.wait_for_timeout(1500)  # the model's GLB
    page.locator("#results-section").screenshot(path=str(ARTIFACTS / "05-sphere.png"))
    page.wait_for_selector(f"#runs-table tr[data-run='{run_id}']")
    page.screenshot(path=str(ARTIFACTS / "06-page.png"), full_page=True)
    assert console.errors == []
    page.close()


def test_past_run_opens_and_tabs_work_by_keyboard(context, server: str) -> None:
    page, console = open_page(context, server)
    page.locator("#runs-table button").first.click()
    page.wait_for_selector("#result-table")
    page.focus("#tab-summary")
    page.keyboard.press("ArrowRight")
    assert page.locator("#tab-threshold").get_attribute("aria-selected") == "true"
    assert page.locator("#panel-threshold").is_visible() and not page.locator("#panel-summary").is_visible()
    page.keyboard.press("End")
    assert page.locator("#tab-sphere").get_attribute("aria-selected") == "true"
    page.keyboard.press("Home")
    assert page.locator("#tab-summary").get_attribute("aria-selected") == "true"
    assert console.errors == []
    page.close()


def test_studies_list_opens_the_report(context, server: str, root: Path) -> None:
    """A study recorded over a real views run is listed, and its link opens the report in a new tab under its own CSP."""
    from viewvote.report import ReportSection, build_html_report
    from viewvote.store import ResultStore

    job = context.request.post(
        f"{server}/api/jobs", data={"model": "sample-frying_pan", "views": {"azimuth_step": 90, "max_polar": 90}}
    ).json()
    deadline = time.monotonic() + 300
    while (done := context.request.get(f"{server}/api/jobs/{job['id']}").json())["status"] not in ("done", "failed"):
        assert time.monotonic() < deadline, "the job did not finish"
        time.sleep(0.2)
    assert done["status"] == "done", done["error"]
    thumbnail = context.request.get(f"{server}/api/runs/{done['run_ids'][0]}/images/0").body()
    rows = [{"network": "efficientnet_lite0", "views": 0, "render": 0, "aggregation": "majority", "n": 4, "correct": 3,
             "accuracy": 0.75, "interval": {"low": 0.3, "high": 0.95}}]  # fmt: skip
    out_dir = root / "studies" / "pans"
    report = build_html_report(
        [ReportSection("Accuracy", rows=rows, images=[("A view", thumbnail)])], out_dir / "report.html", "Pan study"
    )
    with ResultStore(root / "viewvote.db") as store:
        summary = {"name": "pans", "out_dir": str(out_dir), "report": str(report), "n_tasks": 4, "n_failed": 0, "summary": rows}
        study = store.add_study(summary, done["run_ids"], 9.0)

    page, console = open_page(context, server)
    row = page.locator(f"#studies-table tr[data-study='{study.id}']")
    sync_api.expect(row).to_contain_text("pans")
    sync_api.expect(row).to_contain_text("efficientnet_lite0 75.0 %")
    with context.expect_page() as opened:
        row.get_by_role("link", name="Open the report of study pans in a new tab").click()
    opened.value.wait_for_load_state("load")
    assert opened.value.url == f"{server}/api/studies/{study.id}/report"  # the link opened the report in a new tab
    opened.value.close()
    tab = context.new_page()  # the same address again, with the console watched from the start:
    tab_console = Console(tab)  # the report's own CSP must not block its inline CSS or images
    tab.goto(f"{server}/api/studies/{study.id}/report")
    sync_api.expect(tab.locator("h1")).to_have_text("Pan study")
    assert tab.locator("figure img").evaluate("i => i.complete && i.naturalWidth > 0")
    assert tab.locator("body").evaluate("b => getComputedStyle(b).backgroundColor") == "rgb(246, 247, 249)"  # inline CSS applied
    tab.bring_to_front()  # headless Chromium can refuse to capture a page that is not in front
    tab.screenshot(path=str(ARTIFACTS / "10-study-report.png"))
    page.bring_to_front()
    page.locator("#studies-section").screenshot(path=str(ARTIFACTS / "09-studies.png"))
    assert tab_console.errors == [] and console.errors == []
    tab.close()
    page.close()


def test_phone_layout(context, server: str) -> None:
    page = context.new_page()
    console = Console(page)
    page.set_viewport_size({"width": 390, "height": 844})
    page.goto(server + "/")
    page.wait_for_selector("body[data-ready=true]", timeout=120_000)
    overflow = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 0
    page.screenshot(path=str(ARTIFACTS / "07-phone.png"), full_page=True)
    assert console.errors == []
    page.close()


def test_error_states(context, server: str) -> None:
    page, console = open_page(context, server)
    png = b"\x89PNG\r\n\x1a\n" + b"\0" * 64
    page.set_input_files("#model-file", files=[{"name": "model.obj", "mimeType": "text/plain", "buffer": png}])
    page.wait_for_selector("#upload-status.error")
    assert "unsupported file type" in page.locator("#upload-status").inner_text()
    page.fill("#target", "coffe mugg")
    # the check runs in a model helper, which may have to start first (a busy machine took over 5 s)
    sync_api.expect(page.locator("#target-status")).to_have_text(re.compile("did you mean"), timeout=60_000)
    assert page.locator("#target").get_attribute("aria-invalid") == "true"
    page.fill("#azimuth-step", "-3")
    page.wait_for_selector("#views-count.error")
    assert page.locator("#azimuth-step").get_attribute("aria-invalid") == "true"
    page.fill("#azimuth-step", "60")
    page.click("#run-button")
    page.wait_for_selector(".alert")
    assert "coffe mugg" in page.locator(".alert").first.inner_text()
    assert page.locator(".alert").first.is_visible()  # a toast, in view wherever the page is scrolled
    assert "Not started" in page.locator("#run-status").inner_text()
    page.screenshot(path=str(ARTIFACTS / "08-errors.png"), full_page=False)
    # the refused upload and job answer 4xx, which the browser itself logs; nothing else may be logged
    assert all("status of 4" in e for e in console.errors), console.errors
    page.close()


def test_scene_mode_runs_a_scene_and_opens_an_object(context, server: str, root: Path) -> None:
    """Scene mode: pick the sample scene of two frying pans, label it on 9 views per object, click one in the 3D view,
    then upload a scene and a file that is none."""
    page, console = open_page(context, server)
    page.click("#mode-scene")
    assert page.locator("#scene-section").is_visible() and not page.locator("#setup").is_visible()
    page.select_option("#scene-select", "sample-frying_pans")
    page.fill("#scene-azimuth-step", "120")
    page.fill("#scene-polar-step", "45")
    page.click("#scene-run")
    page.wait_for_selector("#scene-objects button[data-x]", timeout=240_000)
    buttons = page.locator("#scene-objects button[data-object]")
    assert buttons.count() == 2
    assert page.locator("#scene-legend").inner_text().count("support") == 1
    assert {a.inner_text() for a in page.locator("#scene-downloads a").all()} >= {"scene.json", "Labelled PLY"}
    # a click on the object in the 3D view (raycast on its points, else its box) opens its panel
    target = buttons.nth(1)
    object_id = target.get_attribute("data-object")
    label = target.inner_text().split(": ", 1)[1].rsplit(" (", 1)[0]
    canvas = page.locator("#scene-viewer canvas")
    canvas.scroll_into_view_if_needed()
    time.sleep(0.8)  # the smooth scroll
    box = canvas.bounding_box()
    page.mouse.click(box["x"] + float(target.get_attribute("data-x")), box["y"] + float(target.get_attribute("data-y")))
    sync_api.expect(page.locator("#scene-object h2")).to_have_text(f"Object {object_id}")
    assert page.locator("#scene-object-label").inner_text().strip() == label
    assert target.get_attribute("aria-pressed") == "true"
    assert page.locator("#scene-object-views figure").count() == 9
    assert page.locator("#scene-object-votes tbody tr").count() >= 7  # every aggregation's vote
    assert page.locator("#scene-object-topk tbody tr").count() == 5
    wait_until(page, "[...document.querySelectorAll('#scene-object-views img')].every(i => i.complete && i.naturalWidth > 0)")
    captions = page.locator("#scene-object-views figcaption .label").all_inner_texts()
    assert len(captions) == 9 and all(captions)
    page.screenshot(path=str(ARTIFACTS / "09-scene.png"), full_page=True)
    # uploads: the sample's own cached scan is a scene; bytes of no scene are refused with the server's reason
    ply = (root / "viewvote.uploads" / "scene-samples" / "frying_pans" / "scene.ply").read_bytes()
    page.set_input_files("#scene-file", files=[{"name": "pans.ply", "mimeType": "application/octet-stream", "buffer": ply}])
    page.wait_for_selector("#scene-upload-status.ok", timeout=60_000)
    sync_api.expect(page.locator("#scene-select option:checked")).to_have_text("pans.ply")
    junk = b"\x89PNG\r\n\x1a\n" + b"\0" * 64
    page.set_input_files("#scene-file", files=[{"name": "scene.ply", "mimeType": "application/octet-stream", "buffer": junk}])
    page.wait_for_selector("#scene-upload-status.error")
    assert "unsupported file type" in page.locator("#scene-upload-status").inner_text()
    page.set_viewport_size({"width": 390, "height": 844})  # the scene mode fits a phone too
    assert page.evaluate("document.documentElement.scrollWidth - window.innerWidth") <= 0
    page.set_viewport_size({"width": 1400, "height": 1000})
    page.click("#mode-object")
    assert page.locator("#setup").is_visible()
    assert all("status of 415" in e for e in console.errors), console.errors  # the browser logs the refused upload
    page.close()


def decode_points(data: bytes, header: dict) -> dict:
    """``points.bin`` decoded with numpy from the scene result's field list (offsets recomputed for its length)."""
    import numpy as np

    count = len(data) // header["bytes_per_point"]
    out, offset = {}, 0
    for field in header["fields"]:
        values = np.frombuffer(data, np.dtype(field["dtype"]).newbyteorder("<"), count * field["components"], offset)
        out[field["name"]] = values.reshape(count, -1)
        offset += values.nbytes
    return out


def test_scene_points_are_decoded_from_binary(context, server: str) -> None:
    """The page fetches a scene result's points as binary (as many as its canvas has pixels) and decodes them into
    the 3D view: the geometry's count and values read back from the page equal what the server sent."""
    import numpy as np

    job = context.request.post(
        f"{server}/api/scene-jobs", data={"scene": "sample-frying_pans", "settings": {"azimuth_step": 120, "polar_step": 45}}
    ).json()
    deadline = time.monotonic() + 300
    while (done := context.request.get(f"{server}/api/jobs/{job['id']}").json())["status"] not in ("done", "failed"):
        assert time.monotonic() < deadline, "the scene job did not finish"
        time.sleep(0.2)
    assert done["status"] == "done", done["error"]
    result = context.request.get(f"{server}{done['result_url']}").json()
    header = result["points"]
    page, console = open_page(context, server)
    page.click("#mode-scene")
    # a small view (about 160 x 120 CSS pixels) has fewer pixels than the scene has points: the page asks for fewer
    page.evaluate("() => { document.getElementById('scene-viewer').style.width = '160px'; }")
    wait_until(page, "() => document.querySelector('#scene-viewer canvas').width <= 160")  # inside its border
    pixels = page.evaluate("() => { const c = document.querySelector('#scene-viewer canvas'); return c.width * c.height; }")
    assert 0 < pixels < header["n_shown"]
    page.click("#mode-object")  # the job list, whose button opens the result in the scene mode
    page.locator(f"li.job[data-job='{job['id']}'] button", has_text="Show result").click()
    wait_until(page, "() => document.getElementById('scene-viewer').dataset.pointsShown !== undefined", timeout=60)
    shown = int(page.locator("#scene-viewer").get_attribute("data-points-shown"))
    assert shown == min(pixels, header["n_shown"])
    # what the server sends for that many, decoded here with numpy, against the page's geometry
    sent = decode_points(context.request.get(f"{server}/api/jobs/{job['id']}/points.bin?n={shown}").body(), header)
    picks = [0, 1, shown // 2, shown - 1]
    page_values = page.evaluate(
        """(picks) => { const v = document.getElementById('scene-viewer').viewer;
            const a = v.cloud.geometry.getAttribute('position');
            return { count: a.count, normalized: a.normalized, type: a.array.constructor.name,
                     raw: picks.map(i => [a.array[3 * i], a.array[3 * i + 1], a.array[3 * i + 2]]),
                     xyz: picks.map(i => [a.getX(i), a.getY(i), a.getZ(i)]),
                     object: picks.map(i => v.objectOf[i]) }; }""",
        picks,
    )
    assert page_values["count"] == shown and page_values["normalized"] and page_values["type"] == "Int16Array"
    np.testing.assert_array_equal(page_values["raw"], sent["position"][picks])
    np.testing.assert_allclose(page_values["xyz"], sent["position"][picks] / header["position_steps"], atol=1e-7)
    np.testing.assert_array_equal(page_values["object"], sent["object"][picks, 0])
    assert set(np.unique(sent["object"])) >= {0, 1}  # both pans among the points shown
    # next to the view: how many of how many, and the full cloud's link
    note = page.locator("#scene-points").inner_text()
    assert f"Showing {shown:,} of {result['n_points']:,} points" in note
    link = page.locator("#scene-full-cloud")
    assert link.get_attribute("href") == result["downloads"]["scene_labels.ply"]
    ply = context.request.get(f"{server}{link.get_attribute('href')}").body()
    assert f"element vertex {result['n_points']}\n".encode() in ply[:200]
    # the scan's own colours, from the same binary
    page.check("#scene-scan-colors")
    first = page.evaluate(
        "() => [...document.getElementById('scene-viewer').viewer.cloud.geometry.getAttribute('color').array.slice(0, 3)]"
    )
    srgb = sent["color"][0] / 255
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(first, linear, atol=1e-5)
    page.locator("#scene-section").screenshot(path=str(ARTIFACTS / "11-scene-binary-points.png"))
    assert console.errors == []
    page.close()
