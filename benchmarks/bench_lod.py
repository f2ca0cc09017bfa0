"""Benchmark of the level of detail for dense meshes (:mod:`viewvote.render.lod`).

Run ``python benchmarks/bench_lod.py``; it writes ``benchmarks/results/lod.json`` and prints
Markdown tables. For every mesh of the realscan and household3d suites (objects and negative
models) with more triangles than the budget of a 224 px view (``TRIANGLES_PER_PIXEL x 224^2``),
side by side in one run:

- the triangles before and after, and the time to simplify (no cache) and to load from the cache;
- the render time of the suite's views (realscan: the 420-view default sphere; household3d: its
  ``[views]``, 210 views) of the full and the simplified model, in alternating batches of two
  renderers so that the load of a shared machine falls on both alike (compare the ratios);
- per view, between the two renders: the mean absolute pixel difference (0-255, over all pixels
  and channels), the fraction of pixels whose largest channel differs by more than 32, and the
  fraction of the object's inside (its mask eroded by 2 px) that became background (tears);
- with EfficientNet-Lite0: the views whose top-1 class changed and the majority label of each.

A sweep over the ratio (``--sweep``, on a 42-view sphere) measures the same for other values of
``TRIANGLES_PER_PIXEL`` on a few members: what chose the constant. Objects kept for independent
checks are never loaded (``HOLDOUT``).
"""

from __future__ import annotations

import argparse
import platform
import re
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import binary_erosion

from viewvote import Renderer, RenderSettings, ViewSphere, get_network, load_model
from viewvote._files import write_json_atomic
from viewvote.aggregate.votes import majority_vote
from viewvote.model.model3d import Model3D, is_closed_surface
from viewvote.networks.runtimes import machine_id
from viewvote.render import lod
from viewvote.settings import use_passive_openmp
from viewvote.study.spec import load_study, suite_path
from viewvote.views import View

use_passive_openmp()

RESULTS = Path(__file__).parent / "results"
HOLDOUT = re.compile(
    r"milk|ketchup|bbq|barbecue|moka|white_yellow_mug|panda|teapot|soccer|mailbox|umbrella|barrel|basketball", re.I
)
"""Objects kept out for independent checks: a member whose name or file matches is skipped unloaded."""

SWEEP_RATIOS = (1.0, 0.5, 0.25, 0.125)
SWEEP_MEMBERS = (
    "basket",
    "akita_black_bowl",
    "tv_wall_unit",
    "gas_cooktop",
    "ccby_white_lily",
    "cc0_peterbilt",
    "ccby_tulip",
    "ccby_bunkbed",
)
DIFFERENT = 32
"""A pixel counts as different when a channel differs by more than this (0-255)."""
REFERENCE_ZOOM = 0.99
"""The reference render: the full model with ``fill`` 1 % smaller (the object 1 % smaller, about 1 px at
its edges): the top-1 changes such a harmless change makes are the noise floor of the LOD's."""


@dataclass
class Member:
    suite: str
    name: str
    files: tuple[str, ...]
    up: str
    views: list[View]


def members(suites: list[str]) -> list[Member]:
    """The suites' objects and negative models, holdouts left out (never loaded)."""
    found = []
    for suite in suites:
        study = load_study(suite_path(suite))
        views = study.views[0].views()
        negatives = study.negatives.models if study.negatives is not None else ()
        for m in [*study.objects, *negatives]:
            if HOLDOUT.search(m.name) or any(HOLDOUT.search(f) for f in m.files):
                continue
            found.append(Member(suite, m.name, tuple(m.files), m.up, views))
    return found


def load(member: Member) -> Model3D:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_model(list(member.files), up=member.up)


def render_pair(
    full: Model3D, simple: Model3D, views: list[View], settings: RenderSettings, batch: int, reference: bool = False
) -> dict[str, Any]:
    """Render ``views`` of both models in alternating batches: images, masks, upload and render seconds.

    ``reference``: also the full model with the camera :data:`REFERENCE_ZOOM` closer (images
    and masks under ``"reference"``, untimed), a change nobody would call a different view.
    """
    out: dict[str, Any] = {"images": {}, "masks": {}, "upload_s": {}, "render_s": {}}
    with Renderer() as gl_full, Renderer() as gl_simple:
        pairs = {"full": (gl_full, full), "lod": (gl_simple, simple)}
        for key, (gl, model) in pairs.items():  # the upload (and the renderer's closed-surface check)
            start = time.perf_counter()
            list(gl.iter_batches(model, views[:1], settings, batch_size=1))
            out["upload_s"][key] = time.perf_counter() - start
            out["render_s"][key] = 0.0
            out["images"][key], out["masks"][key] = [], []
        for first in range(0, len(views), batch):
            chunk = views[first : first + batch]
            for key, (gl, model) in pairs.items():
                start = time.perf_counter()
                (rendered,) = gl.iter_batches(model, chunk, settings, batch_size=len(chunk), mask=True)
                out["render_s"][key] += time.perf_counter() - start
                out["images"][key].append(rendered.images)
                out["masks"][key].append(rendered.masks)
            if reference:
                zoomed = replace(settings, fill=settings.fill * REFERENCE_ZOOM)
                (rendered,) = gl_full.iter_batches(full, chunk, zoomed, batch_size=len(chunk), mask=True)
                out["images"].setdefault("reference", []).append(rendered.images)
                out["masks"].setdefault("reference", []).append(rendered.masks)
    for key in ("images", "masks"):
        out[key] = {k: np.concatenate(v) for k, v in out[key].items()}
    return out


def differences(rendered: dict[str, Any], other: str = "lod") -> dict[str, Any]:
    """Per-view pixel differences between the full and the ``other`` renders (mean and max over views)."""
    full, simple = (rendered["images"][k].astype(np.int16) for k in ("full", other))
    diff = np.abs(full - simple)
    mad = diff.mean(axis=(1, 2, 3))
    frac = (diff.max(axis=3) > DIFFERENT).mean(axis=(1, 2))
    inside = np.stack([binary_erosion(m, iterations=2) for m in rendered["masks"]["full"]])
    tears = (inside & ~rendered["masks"][other]).sum(axis=(1, 2)) / np.maximum(inside.sum(axis=(1, 2)), 1)
    return {
        "mean_abs_diff": {"mean": float(mad.mean()), "max": float(mad.max())},
        f"frac_over_{DIFFERENT}": {"mean": float(frac.mean()), "max": float(frac.max())},
        "tears": {"mean": float(tears.mean()), "max": float(tears.max())},
    }


def labels(net: Any, rendered: dict[str, Any]) -> dict[str, Any]:
    """Top-1 changes per view and the majority label of each render (EfficientNet-Lite0)."""
    probs = {k: net.predict_proba(v) for k, v in rendered["images"].items()}
    top = {k: p.argmax(axis=1) for k, p in probs.items()}
    vote = {k: majority_vote(p, net.labels) for k, p in probs.items()}
    extra = {}
    if "reference" in probs:
        extra = {
            "reference_top1_changed": int((top["full"] != top["reference"]).sum()),
            "reference_majority": vote["reference"].label,
            "reference_majority_changed": vote["full"].label != vote["reference"].label,
        }
    return {
        **extra,
        "views": len(top["full"]),
        "top1_changed": int((top["full"] != top["lod"]).sum()),
        "majority_full": vote["full"].label,
        "majority_lod": vote["lod"].label,
        "majority_share_full": vote["full"].score,
        "majority_share_lod": vote["lod"].score,
        "majority_changed": vote["full"].label != vote["lod"].label,
    }


def closed_parts(model: Model3D) -> int:
    return sum(is_closed_surface(p.vertices, p.faces) for p in model.parts)


def measure(member: Member, model: Model3D, net: Any, size: int, batch: int) -> dict[str, Any]:
    start = time.perf_counter()
    simple = lod.level_of_detail(model, size, cache=False)
    simplify_s = time.perf_counter() - start
    lod.level_of_detail(load(member), size)  # a new model object (the same one is remembered): writes the entry
    again = load(member)
    start = time.perf_counter()
    lod.level_of_detail(again, size)
    cached_s = time.perf_counter() - start
    rendered = render_pair(model, simple, member.views, RenderSettings(size=size), batch, reference=True)
    row = {
        "suite": member.suite,
        "name": member.name,
        "parts": len(model.parts),
        "textured": model.is_textured,
        "triangles_full": model.n_faces,
        "triangles_lod": simple.n_faces,
        "vertices_full": model.n_vertices,
        "vertices_lod": simple.n_vertices,
        "closed_parts_full": closed_parts(model),
        "closed_parts_lod": closed_parts(simple),
        "simplify_s": simplify_s,
        "cache_load_s": cached_s,
        "views": len(member.views),
        "upload_s": rendered["upload_s"],
        "render_s": rendered["render_s"],
        "render_ratio": rendered["render_s"]["lod"] / rendered["render_s"]["full"],
        **differences(rendered),
        "reference": differences(rendered, "reference"),
        **labels(net, rendered),
    }
    print(
        f"{member.suite}/{member.name}: {row['triangles_full']} -> {row['triangles_lod']} triangles, render "
        f"{rendered['render_s']['full']:.1f} -> {rendered['render_s']['lod']:.1f} s, mad {row['mean_abs_diff']['mean']:.2f}, "
        f"top-1 changed {row['top1_changed']}/{row['views']} (reference {row['reference_top1_changed']})",
        flush=True,
    )
    return row


def sweep(found: list[Member], net: Any, size: int, batch: int) -> list[dict[str, Any]]:
    """Other values of ``TRIANGLES_PER_PIXEL`` on a few members, 42 views each (no cache)."""
    views = ViewSphere(azimuth_step=60).views()
    rows = []
    chosen = lod.TRIANGLES_PER_PIXEL
    try:
        for member in [m for m in found if m.name in SWEEP_MEMBERS]:
            model = load(member)
            for ratio in SWEEP_RATIOS:
                lod.TRIANGLES_PER_PIXEL = ratio
                if not lod.needs_lod(model, size):
                    continue
                simple = lod.level_of_detail(model, size, cache=False)
                rendered = render_pair(model, simple, views, RenderSettings(size=size), batch)
                rows.append(
                    {
                        "name": member.name,
                        "ratio": ratio,
                        "triangles_full": model.n_faces,
                        "triangles_lod": simple.n_faces,
                        "render_ratio": rendered["render_s"]["lod"] / rendered["render_s"]["full"],
                        **differences(rendered),
                        **labels(net, rendered),
                    }
                )
                r = rows[-1]
                print(f"sweep {member.name} K={ratio}: {r['render_ratio']:.2f}x, mad {r['mean_abs_diff']['mean']:.2f}")
    finally:
        lod.TRIANGLES_PER_PIXEL = chosen
    return rows


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out = {}
    for suite in sorted({r["suite"] for r in rows}):
        mine = [r for r in rows if r["suite"] == suite]
        full = sum(r["render_s"]["full"] for r in mine)
        simple = sum(r["render_s"]["lod"] for r in mine)
        out[suite] = {
            "members_over_budget": len(mine),
            "render_s_full": full,
            "render_s_lod": simple,
            "render_ratio": simple / full,
            "triangles_full": sum(r["triangles_full"] for r in mine),
            "triangles_lod": sum(r["triangles_lod"] for r in mine),
            "mean_abs_diff_mean": float(np.mean([r["mean_abs_diff"]["mean"] for r in mine])),
            "mean_abs_diff_max": max(r["mean_abs_diff"]["max"] for r in mine),
            f"frac_over_{DIFFERENT}_max": max(r[f"frac_over_{DIFFERENT}"]["max"] for r in mine),
            "tears_max": max(r["tears"]["max"] for r in mine),
            "top1_changed": sum(r["top1_changed"] for r in mine),
            "reference_top1_changed": sum(r["reference_top1_changed"] for r in mine),
            "reference_majority_changed": [r["name"] for r in mine if r["reference_majority_changed"]],
            "views": sum(r["views"] for r in mine),
            "majority_changed": [r["name"] for r in mine if r["majority_changed"]],
        }
    return out


def markdown(report: dict[str, Any]) -> str:
    frac = f"frac_over_{DIFFERENT}"
    lines = [
        f"Machine: {report['machine']['cpu']}; view {report['size']} px, K = {report['triangles_per_pixel']} "
        f"(budget {report['budget']} triangles)",
        "",
        "| suite | member | triangles full -> LOD | simplify s | render s full / LOD (ratio) | mean abs diff mean / max "
        f"| px > {DIFFERENT} mean / max | tears max | top-1 changed (1 % zoom) | majority full -> LOD |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["members"]:
        majority = r["majority_full"] if not r["majority_changed"] else f"{r['majority_full']} -> **{r['majority_lod']}**"
        lines.append(
            f"| {r['suite']} | {r['name']} | {r['triangles_full']} -> {r['triangles_lod']} | {r['simplify_s']:.2f} "
            f"| {r['render_s']['full']:.1f} / {r['render_s']['lod']:.1f} ({r['render_ratio']:.2f}) "
            f"| {r['mean_abs_diff']['mean']:.2f} / {r['mean_abs_diff']['max']:.2f} "
            f"| {r[frac]['mean']:.3f} / {r[frac]['max']:.3f} | {r['tears']['max']:.4f} "
            f"| {r['top1_changed']}/{r['views']} ({r['reference_top1_changed']}) | {majority} |"
        )
    lines += [
        "",
        "| suite | members | render s full / LOD (ratio) | top-1 changed (1 % zoom) | majority changed (1 % zoom) |",
        "|---|---|---|---|---|",
    ]
    for suite, s in report["summary"].items():
        lines.append(
            f"| {suite} | {s['members_over_budget']} | {s['render_s_full']:.0f} / {s['render_s_lod']:.0f} "
            f"({s['render_ratio']:.2f}) | {s['top1_changed']}/{s['views']} ({s['reference_top1_changed']}) "
            f"| {', '.join(s['majority_changed']) or 'none'} ({', '.join(s['reference_majority_changed']) or 'none'}) |"
        )
    if report["sweep"]:
        lines += [
            "",
            f"| ratio sweep (42 views) | K | triangles | render ratio | mean abs diff | px > {DIFFERENT} | tears max "
            "| top-1 changed |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in report["sweep"]:
            lines.append(
                f"| {r['name']} | {r['ratio']} | {r['triangles_lod']} | {r['render_ratio']:.2f} "
                f"| {r['mean_abs_diff']['mean']:.2f} | {r[frac]['mean']:.3f} | {r['tears']['max']:.4f} "
                f"| {r['top1_changed']}/{r['views']} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=224, help="view side, px")
    parser.add_argument("--suites", nargs="+", default=["realscan", "household3d"])
    parser.add_argument("--only", nargs="+", help="measure only these members")
    parser.add_argument("--batch", type=int, default=30, help="views per alternating batch")
    parser.add_argument("--sweep", action=argparse.BooleanOptionalAction, default=True, help="also sweep the ratio")
    args = parser.parse_args()

    net = get_network("efficientnet_lite0")
    found = members(args.suites)
    rows = []
    for member in found:
        if args.only and member.name not in args.only:
            continue
        model = load(member)
        if lod.needs_lod(model, args.size):
            rows.append(measure(member, model, net, args.size, args.batch))
    report: dict[str, Any] = {
        "machine": {"cpu": machine_id(), "python": platform.python_version()},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "size": args.size,
        "triangles_per_pixel": lod.TRIANGLES_PER_PIXEL,
        "budget": lod.triangle_budget(args.size),
        "network": "efficientnet_lite0",
        "runtime": net.runtime,
        "members": rows,
        "summary": summary(rows),
        "sweep": sweep(found, net, args.size, args.batch) if args.sweep else [],
    }
    RESULTS.mkdir(exist_ok=True)
    write_json_atomic(RESULTS / "lod.json", report)
    print(markdown(report))


if __name__ == "__main__":
    main()
