"""Benchmark of the whole pipeline: 420 views of a real scan, the default command, the runtimes, 10,000 views.

Run ``python benchmarks/bench_pipeline.py``; it writes ``benchmarks/results/pipeline.json`` and
prints a Markdown table. Everything is measured side by side in one run on the bundled scanned
frying pan with EfficientNet-Lite0, so compare the ratios (absolute times on shared machines are
noisy):

- the naive per-view loop (render one view, save it as PNG, load it, predict it alone with torch eager);
- ``viewvote classify`` with its defaults, as a command (wall time, and the in-process time it reports),
  after its first use in a fresh artifact cache (which is timed too);
- the time from the command's start to its first rendered view (start-up);
- every runtime in process, and rendering overlapped with inference vs one after the other;
- thread settings of the renderer (``LP_NUM_THREADS``) and the runtimes (``VIEWVOTE_THREADS``);
- ``classify --layout fibonacci --n-views 10000 --out DIR``: throughput of the first and the last
  1,000 views (from the checkpoint shards' times) and peak RSS;
- ``--runtime openvino-int8`` as a command, and the in-process time with int8;
- a second render context: the 420 views split between two processes (each rendering and
  classifying its half, started together) against one process doing all of them;
- start-up: ``import viewvote``, ``viewvote --help`` and the command's own start-to-first-view,
  with a cold and a warm parsed-mesh cache.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from timing import best_of  # benchmarks/timing.py: the scripts run from this folder

from viewvote import Renderer, RenderSettings, ViewSphere, classify_model, get_network, load_model
from viewvote._files import write_json_atomic
from viewvote.model.examples import get_example
from viewvote.networks.runtimes import cpu_supports_bf16, machine_id
from viewvote.pipeline.classifier import render_and_classify
from viewvote.settings import DEFAULT_BATCH_SIZE, RUNTIMES, use_passive_openmp

use_passive_openmp()

RESULTS = Path(__file__).parent / "results"
EXAMPLE = get_example()
COMMAND = [sys.executable, "-m", "viewvote", "classify", str(EXAMPLE.path), "--up", EXAMPLE.up, "-q"]


def naive_loop(n_views: int) -> dict[str, Any]:
    """Render one view, write it as PNG, read it back, predict it alone (torch eager): the per-view tool."""
    from PIL import Image

    from viewvote.render import write_png

    start = time.perf_counter()
    model = load_model(EXAMPLE.path, up=EXAMPLE.up)
    net = get_network("efficientnet_lite0", runtime="torch")
    votes: dict[str, int] = {}
    with Renderer() as gl, tempfile.TemporaryDirectory() as folder:
        for view in ViewSphere().views()[:n_views]:
            (batch,) = gl.iter_batches(model, [view], RenderSettings(size=224), batch_size=1)
            path = Path(folder) / f"{view.index:04d}.png"
            write_png(path, batch.images[0])
            image = np.asarray(Image.open(path).convert("RGB"))
            label = net.labels[int(net.predict_proba(image[None], batch_size=1)[0].argmax())]
            votes[label] = votes.get(label, 0) + 1
    seconds = time.perf_counter() - start
    return {"views": n_views, "seconds": seconds, "label": max(votes, key=votes.__getitem__)}


GNU_TIME = Path("/usr/bin/time")


def run_measured(args: list[str], env: dict[str, str], on_poll: Any = None) -> tuple[float, float, str]:
    """Run ``args``: (wall seconds, peak RSS in MB, stderr); ``on_poll()`` is called every 0.1 s meanwhile.

    The peak RSS comes from GNU time's ``%M`` (a child forked from this large process would
    count this process's pages in its own ``ru_maxrss`` until it execs); without GNU time, from
    the child's ``VmHWM`` read at every poll.
    """
    with tempfile.TemporaryDirectory() as folder:
        rss_file, err_file = Path(folder) / "rss", Path(folder) / "stderr"
        wrapped = [str(GNU_TIME), "-f", "%M", "-o", str(rss_file), *args] if GNU_TIME.exists() else args
        high_water = 0.0
        with open(err_file, "wb") as err:
            start = time.perf_counter()
            proc = subprocess.Popen(wrapped, env=env, stdout=subprocess.DEVNULL, stderr=err)
            while proc.poll() is None:
                high_water = max(high_water, _vm_hwm_mb(proc.pid))
                if on_poll is not None:
                    on_poll()
                time.sleep(0.1)
            wall = time.perf_counter() - start
        if on_poll is not None:
            on_poll()
        stderr = err_file.read_text(errors="replace")
        if proc.returncode:
            raise RuntimeError(f"{' '.join(args)} failed:\n{stderr}")
        rss = int(rss_file.read_text().split()[-1]) / 1024 if rss_file.exists() else high_water
    return wall, rss, stderr


def _vm_hwm_mb(pid: int) -> float:
    """The peak resident set of process ``pid`` so far (``VmHWM``), MB; 0 when it cannot be read."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def command(extra: list[str], env: dict[str, str], out: Path) -> dict[str, Any]:
    """``viewvote classify`` as a subprocess: wall seconds, the timings of its result.json, peak RSS."""
    wall, rss, stderr = run_measured([*COMMAND, *extra, "--out", str(out)], env)
    result = json.loads((out / "result.json").read_text())
    return {
        "wall_s": wall,
        "in_process_s": result["timings"]["total_s"],
        "first_view_s": result["timings"].get("first_view_s"),
        "timings": result["timings"],
        "peak_rss_mb": rss,
        "label": result["labels"]["majority"],
        "notices": [line for line in stderr.splitlines() if "(once)" in line],
    }


def runtimes_in_process(model: Any, renderer: Renderer, repeats: int) -> list[dict[str, Any]]:
    """420 views classified in process with each runtime (the network built beforehand)."""
    rows = []
    for runtime in RUNTIMES:
        net = get_network("efficientnet_lite0", runtime=runtime)
        classify_model(model, net, ViewSphere(azimuth_step=90), renderer=renderer)  # warm-up: compile, upload
        best = min((classify_model(model, net, renderer=renderer) for _ in range(repeats)), key=lambda r: r.timings["total_s"])
        note = "bf16 unsupported on this CPU: runs fp32" if runtime == "openvino-bf16" and not cpu_supports_bf16() else ""
        rows.append(
            {
                "runtime": runtime,
                "runs": net.runtime,
                "seconds": best.timings["total_s"],
                "label": best.majority.label,
                "note": note,
            }
        )
    return rows


def overlap(model: Any, renderer: Renderer, repeats: int) -> list[dict[str, Any]]:
    """Rendering overlapped with inference (prefetch 2) vs one after the other (0), and the parts alone."""
    net = get_network("efficientnet_lite0")
    views, settings = ViewSphere().views(), RenderSettings(size=net.input_size)
    render_and_classify(model, net, views[:32], settings, renderer=renderer)  # warm-up
    rows = []
    for prefetch in (0, 2):
        for batch in (16, DEFAULT_BATCH_SIZE):
            seconds = best_of(
                lambda p=prefetch, b=batch: render_and_classify(
                    model, net, views, settings, renderer=renderer, batch_size=b, prefetch=p
                ),
                repeats,
            )
            rows.append({"prefetch": prefetch, "batch": batch, "seconds": seconds})
    render_s = best_of(lambda: list(renderer.iter_batches(model, views, settings, batch_size=DEFAULT_BATCH_SIZE)), repeats)
    images = np.concatenate([b.images for b in renderer.iter_batches(model, views, settings, batch_size=DEFAULT_BATCH_SIZE)])
    infer_s = best_of(lambda: net.predict_proba(images, DEFAULT_BATCH_SIZE), repeats)
    rows.append({"part": "render only", "seconds": render_s})
    rows.append({"part": f"inference only ({net.runtime})", "seconds": infer_s})
    return rows


def _half(conn: Any, runtime: str, start: int, barrier: Any) -> None:
    """A second process: render and classify every second view from ``start``, timed after ``barrier``."""
    model = load_model(EXAMPLE.path, up=EXAMPLE.up)
    net = get_network("efficientnet_lite0", runtime=runtime)
    views, settings = ViewSphere().views(), RenderSettings(size=net.input_size)
    with Renderer() as gl:
        render_and_classify(model, net, views[start::2][:32], settings, renderer=gl)  # warm-up
        barrier.wait()
        begin = time.perf_counter()
        render_and_classify(model, net, views[start::2], settings, renderer=gl)
        conn.send(time.perf_counter() - begin)


def render_contexts(runtime: str, repeats: int) -> dict[str, Any]:
    """420 views in one process against two processes (two render contexts) with 210 each, side by side."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    one, two = [], []
    for _ in range(repeats):
        for n in (1, 2):
            barrier = ctx.Barrier(n)
            pipes = [ctx.Pipe() for _ in range(n)]
            procs = [
                ctx.Process(target=_single if n == 1 else _half, args=(w, runtime, i, barrier)) for i, (_, w) in enumerate(pipes)
            ]
            for p in procs:
                p.start()
            times = [r.recv() for r, _ in pipes]
            for p in procs:
                p.join()
            (one if n == 1 else two).append(max(times))
    return {"runtime": runtime, "one_process_s": min(one), "two_processes_s": min(two), "ratio": min(one) / min(two)}


def _single(conn: Any, runtime: str, _start: int, barrier: Any) -> None:
    """The reference process: all 420 views in one render context, timed like :func:`_half`."""
    model = load_model(EXAMPLE.path, up=EXAMPLE.up)
    net = get_network("efficientnet_lite0", runtime=runtime)
    views, settings = ViewSphere().views(), RenderSettings(size=net.input_size)
    with Renderer() as gl:
        render_and_classify(model, net, views[:32], settings, renderer=gl)
        barrier.wait()
        begin = time.perf_counter()
        render_and_classify(model, net, views, settings, renderer=gl)
        conn.send(time.perf_counter() - begin)


def start_up(env: dict[str, str], out: Path, repeats: int) -> dict[str, Any]:
    """Seconds of ``import viewvote``, ``viewvote --help``, and the command's start to first view (cold and warm mesh cache)."""
    import shutil

    def wall(args: list[str]) -> float:
        return best_of(lambda: subprocess.run(args, env=env, check=True, capture_output=True), repeats)

    first_view = []
    for i in range(repeats):
        shutil.rmtree(Path(env["VIEWVOTE_CACHE"]) / "meshes", ignore_errors=True)
        cold = command([], env, out / f"cold-{i}")
        warm = command([], env, out / f"warm-{i}")
        first_view.append((cold["first_view_s"], warm["first_view_s"], warm["timings"]))
    best = min(first_view, key=lambda r: r[1])
    return {
        "import_viewvote_s": wall([sys.executable, "-c", "import viewvote"]),
        "help_s": wall([sys.executable, "-m", "viewvote", "--help"]),
        "first_view_cold_mesh_cache_s": min(r[0] for r in first_view),
        "first_view_warm_s": best[1],
        "warm_timings": best[2],
    }


def ten_thousand_views(env: dict[str, str], out: Path, n_views: int) -> dict[str, Any]:
    """``classify --layout fibonacci --n-views N --out``: views/s of the first and last 1,000 from the shards' times."""
    args = [*COMMAND, "--layout", "fibonacci", "--n-views", str(n_views), "--out", str(out)]
    finished: dict[int, float] = {}  # first view of a shard -> when it was written (the checkpoint keeps every batch)

    def poll() -> None:
        for shard in out.glob(".checkpoint-*/*.npy"):
            if int(shard.stem) not in finished:
                try:
                    finished[int(shard.stem)] = shard.stat().st_mtime
                except FileNotFoundError:  # the run ended and removed its checkpoint
                    return

    wall, rss, _ = run_measured(args, env, poll)
    starts = sorted(finished)
    batch = starts[1] - starts[0]
    times = np.array([finished[s] for s in starts])
    done = np.array(starts) + batch  # views finished when each shard was written

    def rate(lo: int, hi: int) -> float:
        i, j = np.searchsorted(done, lo), np.searchsorted(done, hi)
        j = min(j, len(done) - 1)
        return float((done[j] - done[i]) / (times[j] - times[i]))

    result = json.loads((out / "result.json").read_text())
    return {
        "views": n_views,
        "wall_s": wall,
        "first_1000_views_per_s": rate(batch, 1000),
        "last_1000_views_per_s": rate(n_views - 1000, n_views),
        "last_vs_first": rate(n_views - 1000, n_views) / rate(batch, 1000),
        "peak_rss_mb": rss,
        "label": result["labels"]["majority"],
        "shards_seen": len(starts),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--n-views-large", type=int, default=10_000, help="0: keep the last run's figure")
    parser.add_argument("--naive-views", type=int, default=420)
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="viewvote-bench-"))
    env = {**os.environ, "VIEWVOTE_CACHE": str(work / "cache")}  # a fresh artifact cache: the first use is measured
    os.environ["VIEWVOTE_CACHE"] = env["VIEWVOTE_CACHE"]
    report: dict[str, Any] = {"machine": {"cpu": machine_id(), "python": platform.python_version()}, "model": str(EXAMPLE.path)}

    report["first_use"] = command([], env, work / "first")
    report["default_command"] = [command([], env, work / f"default-{i}") for i in range(args.repeats)]
    report["naive_loop"] = naive_loop(args.naive_views)
    threads = {"LP_NUM_THREADS=1": {"LP_NUM_THREADS": "1"}, "VIEWVOTE_THREADS=1": {"VIEWVOTE_THREADS": "1"}}
    report["threads"] = {name: command([], {**env, **extra}, work / name) for name, extra in threads.items()}
    model = load_model(EXAMPLE.path, up=EXAMPLE.up)
    with Renderer() as renderer:
        report["runtimes"] = runtimes_in_process(model, renderer, args.repeats)
        report["overlap"] = overlap(model, renderer, args.repeats)
    report["int8_command"] = [command(["--runtime", "openvino-int8"], env, work / f"int8-{i}") for i in range(args.repeats)]
    report["render_contexts"] = [render_contexts(rt, args.repeats) for rt in ("openvino", "openvino-int8")]
    report["start_up"] = start_up(env, work / "start", args.repeats)
    if args.n_views_large:
        report["large"] = ten_thousand_views(env, work / "large", args.n_views_large)
    elif (RESULTS / "pipeline.json").exists():  # not measured this time: the last run's figure, dated
        previous = json.loads((RESULTS / "pipeline.json").read_text())
        if "large" in previous:
            report["large"] = {**previous["large"], "measured": previous["large"].get("measured", previous.get("created"))}
    report["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")

    best = min(report["default_command"], key=lambda r: r["wall_s"])
    naive = report["naive_loop"]["seconds"] * 420 / args.naive_views
    int8 = min(report["int8_command"], key=lambda r: r["wall_s"])
    int8_in_process = next(r["seconds"] for r in report["runtimes"] if r["runtime"] == "openvino-int8")
    report["summary"] = {
        "int8_in_process_s": int8_in_process,
        "int8_command_s": int8["wall_s"],
        "speedup_int8_in_process_vs_naive": naive / int8_in_process,
        "speedup_int8_command_vs_naive": naive / int8["wall_s"],
        "first_view_warm_s": report["start_up"]["first_view_warm_s"],
        "default_in_process_s": best["in_process_s"],
        "default_command_s": best["wall_s"],
        "first_view_s": best["first_view_s"],
        "naive_loop_420_s": naive,
        "speedup_in_process_vs_naive": naive / best["in_process_s"],
        "speedup_command_vs_naive": naive / best["wall_s"],
    }
    RESULTS.mkdir(exist_ok=True)
    write_json_atomic(RESULTS / "pipeline.json", report)
    print(markdown(report))


def markdown(report: dict[str, Any]) -> str:
    s = report["summary"]
    naive = s["naive_loop_420_s"]
    rows = [
        ("naive per-view loop (render, PNG, load, predict alone; torch)", naive, "1x"),
        ("`viewvote classify` defaults, in process", s["default_in_process_s"], f"{s['speedup_in_process_vs_naive']:.1f}x"),
        ("`viewvote classify` defaults, whole command", s["default_command_s"], f"{s['speedup_command_vs_naive']:.1f}x"),
        ("start-up: command start to first rendered view", s["first_view_s"], ""),
        ("first use in a fresh cache (prepares the runtimes)", report["first_use"]["wall_s"], ""),
    ]
    for row in report["runtimes"]:
        rows.append(
            (f"in process, `--runtime {row['runtime']}` (runs {row['runs']})", row["seconds"], f"{naive / row['seconds']:.1f}x")
        )
    rows.append(
        (
            "`viewvote classify --runtime openvino-int8`, in process",
            s["int8_in_process_s"],
            f"{s['speedup_int8_in_process_vs_naive']:.1f}x",
        )
    )
    rows.append(
        (
            "`viewvote classify --runtime openvino-int8`, whole command",
            s["int8_command_s"],
            f"{s['speedup_int8_command_vs_naive']:.1f}x",
        )
    )
    for row in report["render_contexts"]:
        rows.append((f"{row['runtime']}: one process, one render context (in process)", row["one_process_s"], ""))
        rows.append((f"{row['runtime']}: two processes of 210 views each ({row['ratio']:.2f}x)", row["two_processes_s"], ""))
    start = report["start_up"]
    rows.append(("`import viewvote`", start["import_viewvote_s"], ""))
    rows.append(("`viewvote --help`", start["help_s"], ""))
    rows.append(("start to first view, cold parsed-mesh cache", start["first_view_cold_mesh_cache_s"], ""))
    rows.append(("start to first view, warm", start["first_view_warm_s"], ""))
    for row in report["overlap"]:
        rows.append((row.get("part") or f"render+classify, prefetch {row['prefetch']}, batch {row['batch']}", row["seconds"], ""))
    for name, row in report["threads"].items():
        rows.append((f"command with {name} (in process {row['in_process_s']:.2f} s)", row["wall_s"], ""))
    lines = [f"Machine: {report['machine']['cpu']}", "", "| what | seconds | vs. the naive loop |", "|---|---|---|"]
    lines += [f"| {what} | {seconds:.2f} | {ratio} |" for what, seconds, ratio in rows]
    large = report.get("large")
    if large is None:
        return "\n".join(lines)
    lines += [
        "",
        f"{large['views']} views (fibonacci, --out): {large['wall_s']:.0f} s; views/s of the first 1,000 "
        f"{large['first_1000_views_per_s']:.0f}, of the last 1,000 {large['last_1000_views_per_s']:.0f} "
        f"({large['last_vs_first']:.0%}); peak RSS {large['peak_rss_mb']:.0f} MB",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
