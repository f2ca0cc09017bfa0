"""Benchmark of the pipeline: rendering views/s and end-to-end seconds for 420 views.

Run ``python benchmarks/bench_pipeline.py``; it writes ``benchmarks/results/pipeline.json``
and prints a Markdown table. Everything is measured side by side in one run, so compare the
ratios: absolute times on shared machines are noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

from viewvote import Renderer, RenderSettings, ViewSphere, classify_model, get_network, load_model
from viewvote.model.examples import get_example
from viewvote.settings import use_passive_openmp

use_passive_openmp()  # before torch is imported (the networks import it when first loaded)

RESULTS = Path(__file__).parent / "results"


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def bench_render(renderer: Renderer, model, n_views: int, repeats: int) -> list[dict]:
    views = ViewSphere().views()[:n_views]
    rows = []
    for size in (224, 640):
        for msaa in (0, 4):
            settings = RenderSettings(size=size, msaa=msaa)
            list(renderer.iter_batches(model, views[:8], settings))  # warm-up: upload, shader compile
            seconds = best_of(lambda s=settings: list(renderer.iter_batches(model, views, s, batch_size=64)), repeats)
            rows.append(
                {"size": size, "msaa": msaa, "views": len(views), "seconds": seconds, "views_per_s": len(views) / seconds}
            )
    return rows


def bench_end_to_end(renderer: Renderer, path: Path, repeats: int) -> dict:
    net = get_network("efficientnet_lite0")
    classify_model(path, net, ViewSphere(azimuth_step=90), renderer=renderer)  # warm-up
    timings = []
    for _ in range(repeats):
        result = classify_model(path, net, renderer=renderer)
        timings.append(result.timings)
    best = min(timings, key=lambda t: t["total_s"])
    # the way a per-view tool calls the network: one image per forward pass
    batch = next(renderer.iter_batches(load_model(path), ViewSphere().views()[:32], RenderSettings(size=224), batch_size=32))
    t = time.perf_counter()
    for image in batch.images:
        net.predict_proba(image[None], batch_size=1)
    per_image_s = (time.perf_counter() - t) / 32
    t = time.perf_counter()
    net.predict_proba(batch.images, batch_size=32)
    batched_s = (time.perf_counter() - t) / 32
    return {
        "model": str(path),
        "n_views": result.n_views,
        "label": result.majority.label,
        **best,
        "inference_per_image_batch1_s": per_image_s,
        "inference_per_image_batch32_s": batched_s,
        "batch32_speedup": per_image_s / batched_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--render-views", type=int, default=120)
    args = parser.parse_args()
    import moderngl
    import torch

    example = get_example()
    model = load_model(example.path)
    with Renderer() as renderer:
        render_rows = bench_render(renderer, model, args.render_views, args.repeats)
        e2e = bench_end_to_end(renderer, example.path, args.repeats)
        gl = renderer.info
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "gl_renderer": gl["GL_RENDERER"],
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
            "moderngl": moderngl.__version__,
        },
        "model": {"path": str(example.path), "faces": model.n_faces},
        "render": render_rows,
        "end_to_end_420_views_lite0": e2e,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "pipeline.json").write_text(json.dumps(report, indent=2) + "\n")
    base = {r["size"]: r["views_per_s"] for r in render_rows if r["msaa"] == 0}
    print("| image | MSAA | views/s | vs. no MSAA |\n|---|---|---|---|")
    for r in render_rows:
        print(f"| {r['size']} px | {r['msaa'] or 'off'} | {r['views_per_s']:.0f} | {r['views_per_s'] / base[r['size']]:.2f}x |")
    print(
        f"\nend to end, 420 views, EfficientNet-Lite0: {e2e['total_s']:.1f} s "
        f"(render+classify {e2e['render_classify_s']:.1f} s, load {e2e['load_s']:.2f} s, network {e2e['network_s']:.2f} s); "
        f"label {e2e['label']!r}"
    )
    print(
        f"inference per image: batch 1 {1000 * e2e['inference_per_image_batch1_s']:.1f} ms, "
        f"batch 32 {1000 * e2e['inference_per_image_batch32_s']:.1f} ms ({e2e['batch32_speedup']:.2f}x)"
    )
    print(f"wrote {RESULTS / 'pipeline.json'}")


if __name__ == "__main__":
    main()
