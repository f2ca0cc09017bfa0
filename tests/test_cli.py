"""The ``viewvote`` command end to end, in a subprocess as a user runs it."""

import json
import subprocess
import sys

import numpy as np
import pytest


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "viewvote", *args], capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_classify_writes_result_json_and_predictions(mug_path, tmp_path):
    out = tmp_path / "out"
    proc = run("classify", str(mug_path), "--target", "coffee mug, cup", "--azimuth-step", "24", "--out", str(out))
    result = json.loads((out / "result.json").read_text())
    assert result["network"] == "efficientnet_lite0"
    assert result["n_views"] == 15 * 7
    assert result["labels"]["majority"] in {"coffee mug", "cup"}
    assert result["labels"]["soft"] in {"coffee mug", "cup"}
    assert sum(result["votes"].values()) == 105
    assert result["target"]["name"] == "coffee mug, cup"
    assert 0.3 < result["target"]["top1_share"] <= 1
    with np.load(out / "predictions.npz") as z:
        assert z["probabilities"].shape == (105, 1000)
        assert z["azimuth"].shape == z["polar"].shape == (105,)
    assert "label:" in proc.stdout and "top-5" in proc.stdout and "top-1 in" in proc.stdout
    assert "render+classify" in proc.stderr  # the progress bar


def test_render_writes_views_and_contact_sheet(frypan_path, tmp_path):
    run("render", str(frypan_path), "--out", str(tmp_path), "--azimuth-step", "60", "--size", "64", "-q")
    assert len(list((tmp_path / "views").glob("*.png"))) == 6 * 7
    from PIL import Image

    assert Image.open(tmp_path / "contact_sheet.png").size == (6 * 64, 7 * 64)


@pytest.mark.parametrize("args, message", [
    (["classify", "{bad}"], "{bad}: cannot read"),
    (["classify", "{mug}", "--network", "resnet5O"], "unknown network"),
    (["classify", "{mug}", "--target", "coffe mug"], "did you mean 'coffee mug'"),
    (["classify", "{mug}", "--max-polar", "270"], "polar range"),
])
def test_bad_input_gives_one_line_error_and_non_zero_exit(tmp_path, mug_path, args, message):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"\x00garbage" * 20)
    args = [a.format(bad=bad, mug=mug_path) for a in args]
    proc = run(*args, check=False)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("viewvote: error:")
    assert message.format(bad=bad) in lines[0]
    assert "Traceback" not in proc.stderr


def test_missing_texture_is_a_one_line_warning(mug_path, tmp_path):
    import shutil

    for name in ("red_coffee_mug.obj", "red_coffee_mug.mtl"):
        shutil.copy(mug_path.parent / name, tmp_path / name)
    proc = run("render", str(tmp_path / "red_coffee_mug.obj"), "--out", str(tmp_path / "r"), "--azimuth-step", "120",
               "--size", "32", "-q")
    warnings = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert warnings == [f"viewvote: warning: {tmp_path / 'red_coffee_mug.mtl'}: texture file 'red_coffee_mug_texture.png' "
                        "is missing; rendering untextured"]


@pytest.mark.slow
def test_demo_labels_the_bundled_frying_pan(tmp_path):
    proc = run("demo", "--out", str(tmp_path), "-q")
    assert "demo OK" in proc.stdout
    assert json.loads((tmp_path / "result.json").read_text())["labels"]["soft"] == "frying pan"


def test_networks_lists_the_registry():
    out = run("networks").stdout
    assert "efficientnet_lite0" in out and "EfficientNet-Lite2" in out


def test_evaluate_runs_and_report(mug_path, tmp_path):
    from viewvote.evaluate.negatives import write_negative_folder

    negatives = write_negative_folder(tmp_path / "negatives")
    (negatives / "broken.jpg").write_bytes(b"\xff\xd8\xff truncated")
    store, out = tmp_path / "runs.db", tmp_path / "eval"
    proc = run("evaluate", str(mug_path), "--target", "coffee mug", "--negatives", str(negatives), "--azimuth-step", "60",
               "--network", "efficientnet_lite0", "--store", str(store), "--out", str(out), "--bootstrap", "100", "-q")
    assert "| efficientnet_lite0 |" in proc.stdout and "most successful network: efficientnet_lite0" in proc.stdout
    assert "broken.jpg" in proc.stderr and "1 negative file(s) skipped" in proc.stderr
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["networks"][0]["n_views"] == 42
    assert (out / "table.md").read_text().count("\n") >= 3
    assert (out / "figures" / "efficientnet_lite0" / "rates.svg").read_text().lstrip().startswith("<?xml")

    listing = run("runs", "list", "--store", str(store)).stdout
    assert evaluation["id"] in listing and "renders 1, classifications 2" in listing
    shown = json.loads(run("runs", "show", evaluation["id"], "--store", str(store)).stdout)
    assert shown["kind"] == "evaluation"
    html = tmp_path / "report.html"
    run("report", evaluation["id"], "--html", str(html), "--store", str(store))
    text = html.read_text()
    assert "data:image/png;base64," in text and "efficientnet_lite0" in text and "http://" not in text
    assert "renders 1, classifications 2" in run("runs", "list", "--store", str(store)).stdout  # the report re-ran nothing

    proc = run("runs", "show", "nosuchrun", "--store", str(store), check=False)
    assert proc.returncode == 2 and proc.stderr.startswith("viewvote: error: unknown run id 'nosuchrun'")
    assert len(proc.stderr.strip().splitlines()) == 1


def test_offline_missing_weights_is_one_clear_line(mug_path, tmp_path, monkeypatch):
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    proc = run("classify", str(mug_path), "--network", "resnet50", "--azimuth-step", "120", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    (line,) = [x for x in proc.stderr.splitlines() if x.strip()]
    assert line.startswith("viewvote: error: resnet50: weights file resnet50-11ad3fa6.pth is not in ")
    assert str(tmp_path / "torch") in line and "--weights PATH" in line


def test_networks_list_shows_weight_status():
    out = run("networks", "list").stdout
    lines = {line.split()[0]: line for line in out.splitlines()[1:-1]}
    assert lines["efficientnet_lite0"].rstrip().endswith("present")
    assert "keras_nasnetlarge" in lines and "maskrcnn_resnet50_fpn" in lines and "clip_vit_b32" in lines
    assert "resnetv2_50x1_bit.goog_in21k" in lines and " 21843 " in lines["resnetv2_50x1_bit.goog_in21k"]


def test_simulate_scans_then_reconstruct(mug_path, tmp_path):
    scans = tmp_path / "scans"
    out = run("simulate-scans", str(mug_path), "-o", str(scans), "--size", "128", "--n-scans", "12").stdout
    assert "wrote 12 scans" in out and len(list(scans.glob("*.ply"))) == 12
    report = run("reconstruct", str(scans), "-o", str(tmp_path / "mug.ply"), "--turntable-step", "30",
                 "--report", str(tmp_path / "report.json")).stdout
    assert "mesh (poisson)" in report and (tmp_path / "mug.ply").stat().st_size > 10_000
    assert json.loads((tmp_path / "report.json").read_text())["scans"]
    bad = run("reconstruct", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.ply"), check=False)
    assert bad.returncode == 2 and bad.stderr.startswith("viewvote: error:") and not (tmp_path / "x.ply").exists()


def test_classify_with_the_onnx_runtime_agrees_with_torch(frypan_path, tmp_path, monkeypatch):
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))
    results = {}
    for runtime in ("torch", "onnx"):
        out = tmp_path / runtime
        run("classify", str(frypan_path), "--runtime", runtime, "--azimuth-step", "60", "--out", str(out), "-q")
        results[runtime] = json.loads((out / "result.json").read_text())
        with np.load(out / "predictions.npz") as z:
            results[runtime]["p"] = z["probabilities"]
    assert results["onnx"]["labels"] == results["torch"]["labels"]
    np.testing.assert_allclose(results["onnx"]["p"], results["torch"]["p"], atol=1e-4)
    proc = run("classify", str(frypan_path), "--runtime", "tensorrt", check=False)
    assert proc.returncode == 2 and "unknown runtime 'tensorrt'" in proc.stderr
