"""The ``viewvote`` command end to end, in a subprocess as a user runs it."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from viewvote import cli
from viewvote.cli import options
from viewvote.render import RenderSettings
from viewvote.scans.simulate import ScanSettings
from viewvote.settings import DEFAULT_NETWORK, DEFAULT_RUNTIME, DEFAULT_STORE, RUNTIMES, UP_AXES
from viewvote.store import ResultStore
from viewvote.views import ViewSphere


def run(*args: str, check: bool = True, cwd: str | os.PathLike[str] | None = None) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "viewvote", *args], capture_output=True, text=True, timeout=600, cwd=cwd)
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


@pytest.mark.parametrize(
    "args, message",
    [
        (["classify", "{bad}"], "{bad}: not a binary glTF file"),
        (["classify", "{mug}", "--network", "resnet5O"], "unknown network"),
        (["classify", "{mug}", "--target", "coffe mug"], "did you mean 'coffee mug'"),
        (["classify", "{mug}", "--max-polar", "270"], "polar range"),
        (["classify", "{mug}", "--background", "1,2"], "--background '1,2': expected three integers 0..255 such as 255,255,255"),
        (["simulate-scans", "{mug}", "-o", "{bad}.d", "--table-offset", "x,1"], "--table-offset 'x,1': expected two numbers"),
    ],
)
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
    proc = run(
        "render",
        str(tmp_path / "red_coffee_mug.obj"),
        "--out",
        str(tmp_path / "r"),
        "--azimuth-step",
        "120",
        "--size",
        "32",
        "-q",
    )
    warnings = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert warnings == [
        f"viewvote: warning: {tmp_path / 'red_coffee_mug.mtl'}: texture file 'red_coffee_mug_texture.png' "
        "is missing; rendering untextured"
    ]


@pytest.mark.slow
def test_demo_labels_the_bundled_frying_pan(tmp_path):
    proc = run("demo", "--out", str(tmp_path), "-q")
    assert "demo OK" in proc.stdout
    assert json.loads((tmp_path / "result.json").read_text())["labels"]["soft"] == "frying pan"


def test_networks_lists_the_registry():
    out = run("networks").stdout
    assert "efficientnet_lite0" in out and "EfficientNet-Lite2" in out


def test_evaluate_runs_and_report(mug_path, tmp_path):
    from viewvote.model.photos import write_negative_folder

    negatives = write_negative_folder(tmp_path / "negatives")
    (negatives / "broken.jpg").write_bytes(b"\xff\xd8\xff truncated")
    store, out = tmp_path / "runs.db", tmp_path / "eval"
    proc = run(
        "evaluate",
        str(mug_path),
        "--target",
        "coffee mug",
        "--negatives",
        str(negatives),
        "--azimuth-step",
        "60",
        "--network",
        "efficientnet_lite0",
        "--store",
        str(store),
        "--out",
        str(out),
        "--bootstrap",
        "100",
        "-q",
    )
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
    assert str(tmp_path / "torch") in line and "give a weights file of your own" in line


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
    report = run(
        "reconstruct",
        str(scans),
        "-o",
        str(tmp_path / "mug.ply"),
        "--turntable-step",
        "30",
        "--report",
        str(tmp_path / "report.json"),
    ).stdout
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
    assert proc.returncode == 2 and "--runtime: invalid choice: 'tensorrt'" in proc.stderr


def test_classify_store_caches_the_predictions(frypan_path, tmp_path):
    store, sphere = tmp_path / "runs.db", ["--azimuth-step", "90", "--polar-step", "90"]
    run("classify", str(frypan_path), *sphere, "--out", str(tmp_path / "none"), "-q", cwd=tmp_path)
    assert not list(tmp_path.glob("*.db"))  # without --store nothing is stored
    results, counters = [], []
    for i in range(2):
        run("classify", str(frypan_path), *sphere, "--store", str(store), "--out", str(tmp_path / str(i)), "-q")
        results.append(json.loads((tmp_path / str(i) / "result.json").read_text()))
        with ResultStore(store) as s:
            counters.append(s.counters())
    assert results[0]["labels"] == results[1]["labels"] and results[0]["n_views"] == 4 * 3
    assert counters[0]["cache_hits"] == 0 and counters[0]["classifications"] == 1
    assert counters[1]["cache_hits"] == 1 and counters[1]["classifications"] == 1 and counters[1]["renders"] == 1


def test_options_are_derived_from_the_settings_dataclasses(capsys):
    parser = cli.build_parser()
    args = parser.parse_args(["classify", "m.obj"])
    assert options.sphere_from_args(args) == ViewSphere() and options.render_settings_from_args(args) == RenderSettings()
    assert (args.network, args.runtime, args.store, args.up) == (DEFAULT_NETWORK, DEFAULT_RUNTIME, None, "z")
    args = parser.parse_args(
        [
            "classify",
            "m.obj",
            "--layout",
            "fibonacci",
            "--n-views",
            "50",
            "--size",
            "64",
            "--crop",
            "--background",
            "0,128,255",
            "--point-size",
            "3",
        ]
    )
    assert options.sphere_from_args(args) == ViewSphere(layout="fibonacci", n_views=50)
    assert options.render_settings_from_args(args) == RenderSettings(size=64, crop=True, background=(0, 128, 255), point_size=3.0)
    assert parser.parse_args(["evaluate", "m.obj", "--target", "cup"]).store == DEFAULT_STORE
    assert options.settings_from_args(ScanSettings, parser.parse_args(["simulate-scans", "m.obj", "-o", "d"])) == ScanSettings()
    bad = (["classify", "m", "--runtime", "tpu"], ["render", "m", "--out", "d", "--up", "w"], ["classify", "m", "--layout", "x"])
    for argv in bad:
        with pytest.raises(SystemExit):
            parser.parse_args(argv)
    capsys.readouterr()
    with pytest.raises(SystemExit):
        parser.parse_args(["classify", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "(default 6)" in help_text and "(default 0.9)" in help_text and "(default 255,255,255)" in help_text
    assert "{" + ",".join(RUNTIMES) + "}" in help_text and "{" + ",".join(UP_AXES) + "}" in help_text


def _python(code: str, **env: str) -> str:
    environ = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"} | env
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=environ, check=True
    ).stdout.strip()


def test_importing_viewvote_leaves_omp_wait_policy_alone():
    code = "import os, sys, viewvote, viewvote.cli; print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)"
    assert _python(code) == "None False"  # the CLI module sets it only when it runs, before torch is imported


def test_the_cli_entry_point_sets_a_passive_omp_wait_policy():
    code = (
        "import os\nfrom viewvote import cli\ntry:\n    cli.main(['--version'])\nexcept SystemExit:\n    pass\n"
        "print(os.environ.get('OMP_WAIT_POLICY'))"
    )
    assert _python(code).splitlines()[-1] == "PASSIVE"
    assert _python(code, OMP_WAIT_POLICY="ACTIVE").splitlines()[-1] == "ACTIVE"  # the user's own setting wins


def test_a_run_killed_with_sigkill_resumes_to_the_same_bits(frypan_path, tmp_path):
    """Kill ``classify --out`` mid-run (SIGKILL: no clean-up), run it again: the predictions equal an uninterrupted run's."""
    args = ["classify", str(frypan_path), "--azimuth-step", "10", "--batch-size", "8", "-q"]  # 36 x 7 = 252 views
    run(*args, "--out", str(tmp_path / "whole"))
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "viewvote", *args, "--out", str(out)], stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while proc.poll() is None and len(list(out.glob(".checkpoint-*/*.npy"))) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    shards = list(out.glob(".checkpoint-*/*.npy"))
    assert proc.returncode == -signal.SIGKILL and not (out / "result.json").exists()
    assert 3 <= len(shards) < 252 // 8  # killed part way, with whole shards written
    run(*args, "--out", str(out))
    with np.load(tmp_path / "whole" / "predictions.npz") as whole, np.load(out / "predictions.npz") as resumed:
        assert set(whole.files) == set(resumed.files)
        for name in whole.files:
            np.testing.assert_array_equal(resumed[name], whole[name])
    assert not list(out.glob(".checkpoint-*"))  # removed once the results are written


def test_the_first_use_of_a_runtime_says_so_and_later_commands_reuse_it(frypan_path, tmp_path, monkeypatch):
    """A fresh cache: the export is announced (even with -q) once; the next process finds it prepared, without torch."""
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))
    sphere = ["--azimuth-step", "120", "--polar-step", "90"]
    first = run("classify", str(frypan_path), "--runtime", "openvino", *sphere, "-q")
    assert "preparing efficientnet_lite0 for OpenVINO (once) ..." in first.stderr
    assert re.search(r"preparing efficientnet_lite0 for OpenVINO \(once\): done in [0-9.]+ s", first.stderr)
    code = (
        "import sys; from viewvote.cli import main; code = main(sys.argv[1:]); "
        "print('torch imported' if 'torch' in sys.modules else 'no torch'); sys.exit(code)"
    )
    again = subprocess.run(
        [sys.executable, "-c", code, "classify", str(frypan_path), "--runtime", "openvino", *sphere, "-q"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert again.returncode == 0, again.stderr
    assert "preparing" not in again.stderr and "no torch" in again.stdout
    assert again.stdout.splitlines()[0] == first.stdout.splitlines()[0]  # the same label line


PEAK_RSS_MB = 1536
"""The issue's bound on a process that meets a decompression bomb: 1.5 GB (issue 26)."""


def test_classify_a_texture_bomb_is_one_line_in_bounded_memory(texture_bomb, tmp_path, run_measured):
    env = {**os.environ, "VIEWVOTE_CACHE": str(tmp_path / "cache")}
    args = [sys.executable, "-m", "viewvote", "classify", texture_bomb, "--azimuth-step", "120", "--polar-step", "90", "-q"]
    returncode, _, stderr, peak_mb = run_measured(args, env=env)
    assert returncode != 0 and peak_mb < PEAK_RSS_MB, (peak_mb, stderr)
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "bomb.png" in lines[0] and "20000 x 20000" in lines[0] and "too large to decode" in lines[0]
    assert "DecompressionBomb" not in stderr and "Traceback" not in stderr
    print(f"peak RSS of viewvote classify on the 20,000 x 20,000 bomb: {peak_mb:.0f} MiB")


def test_classify_downscales_a_texture_over_max_texture_mp_with_a_warning(frypan_path, tmp_path):
    views = ["--azimuth-step", "120", "--polar-step", "90", "-q"]
    proc = subprocess.run(
        [sys.executable, "-m", "viewvote", "classify", frypan_path, "--max-texture-mp", "0.5", *views],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "VIEWVOTE_CACHE": str(tmp_path / "cache")},
    )
    assert proc.returncode == 0, proc.stderr
    assert "texture.png: texture of" in proc.stderr and "downscaled to" in proc.stderr and "max_texture_mp=0.5" in proc.stderr
    assert "label:" in proc.stdout
    refused = run("classify", str(frypan_path), "--max-texture-mp", "0.5", "--oversize-textures", "refuse", check=False)
    assert refused.returncode != 0 and len(refused.stderr.strip().splitlines()) == 1 and "0.5 MP" in refused.stderr
