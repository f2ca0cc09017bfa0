"""Benchmark of point-cloud rendering: the old splat path against the level-of-detail one.

Run ``python benchmarks/bench_pointclouds.py``; it samples 100k and 1M coloured points (with
normals) from the bundled frying-pan scan, renders 120 views at 224 px with the default
settings (perspective, fill 0.9, headlight, 4x MSAA) through both paths side by side, writes
``benchmarks/results/pointclouds.json`` and prints a Markdown table. Compare the ratios: the
absolute numbers on a shared machine are noisy.

The old path (``Renderer._legacy_splats``) draws every point in file order, lit per fragment,
into the MSAA framebuffer; the new one draws a Morton-ordered level of detail of at most one
point per pixel-sized cube into a 2x supersampled framebuffer (see ``viewvote.render.splats``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from timing import best_of  # benchmarks/timing.py: the scripts run from this folder

from viewvote import Renderer, RenderSettings, ViewSphere, load_model
from viewvote.model.examples import get_example
from viewvote.render import camera_distance, projection_matrix

RESULTS = Path(__file__).parent / "results"
SIZES = (100_000, 1_000_000)


def sampled_cloud(n: int, folder: Path, seed: int = 0):
    """``n`` points of the example scan's textured surface, with colours and normals, loaded as a model."""
    scan = trimesh.load(get_example().path, process=False, force="mesh")
    points, faces, colors = trimesh.sample.sample_surface(scan, n, sample_color=True, seed=seed)
    path = folder / f"frypan_{n}.npy"
    np.save(path, np.hstack([points, np.asarray(colors)[:, :3] / 255.0, scan.face_normals[faces]]))
    return load_model(path)


def bench_path(model, legacy: bool, views, settings: RenderSettings, repeats: int) -> tuple[dict, np.ndarray, np.ndarray]:
    """Views/s of one path; also the first call's seconds (upload, spacing, first level) and its first images."""
    with Renderer() as renderer:
        renderer._legacy_splats = legacy
        t = time.perf_counter()
        first = next(renderer.iter_batches(model, views[:24], settings, batch_size=24, mask=True))
        first_s = time.perf_counter() - t
        seconds = best_of(lambda: list(renderer.iter_batches(model, views, settings, batch_size=64)), repeats)
        d = camera_distance(settings)
        pixel = d / (projection_matrix(settings, d)[1, 1] * settings.image_size / 2)
        drawn = renderer._clouds[0].level(pixel)[1]
    row = {"views": len(views), "seconds": seconds, "views_per_s": len(views) / seconds, "first_call_s": first_s}
    return {**row, "points_drawn_per_view": drawn}, first.images, first.masks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--views", type=int, default=120)
    args = parser.parse_args()
    import moderngl

    settings = RenderSettings(size=224)
    views = ViewSphere().views()[: args.views]
    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in SIZES:
            model = sampled_cloud(n, Path(folder))
            old, old_images, old_masks = bench_path(model, True, views, settings, args.repeats)
            new, new_images, new_masks = bench_path(model, False, views, settings, args.repeats)
            union = old_masks | new_masks
            rows.append(
                {
                    "points": n,
                    "old": old,
                    "new": new,
                    "speedup": new["views_per_s"] / old["views_per_s"],
                    "silhouette_iou_new_vs_old": float((old_masks & new_masks).sum() / union.sum()),
                    "mean_abs_diff_new_vs_old": float(np.abs(new_images.astype(int) - old_images).mean(axis=-1)[union].mean()),
                }
            )
    with Renderer() as renderer:
        gl = renderer.info
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_before": load_before,
            "gl_renderer": gl["GL_RENDERER"],
            "gl_version": gl["GL_VERSION"],
            "moderngl": moderngl.__version__,
            "numpy": np.__version__,
        },
        "model": {"path": str(get_example().path), "sampling": "trimesh.sample.sample_surface, colours and face normals"},
        "settings": settings.to_dict(),
        "clouds": rows,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "pointclouds.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"{args.views} views at 224 px, default settings (4x MSAA), {gl['GL_RENDERER']}, {os.cpu_count()} CPUs\n")
    print("| points | old views/s | new views/s | speedup | points drawn/view (new) | first call old / new | IoU | MAD |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        old, new = r["old"], r["new"]
        print(
            f"| {r['points']:,} | {old['views_per_s']:.1f} | {new['views_per_s']:.1f} | {r['speedup']:.1f}x "
            f"| {new['points_drawn_per_view']:,} | {old['first_call_s']:.2f} s / {new['first_call_s']:.2f} s "
            f"| {r['silhouette_iou_new_vs_old']:.3f} | {r['mean_abs_diff_new_vs_old']:.1f} |"
        )
    print(f"\nwrote {RESULTS / 'pointclouds.json'}")


if __name__ == "__main__":
    main()
