"""Do reconstructed scans keep the original mesh's label? (issue 12, part 5)

Run ``python benchmarks/bench_reconstruct_labels.py`` (needs the reconstruct and bench extras); it
writes ``benchmarks/results/reconstruct_labels.json`` and prints a Markdown table.

For every member object of the realscan suite (``viewvote/data/suites/realscan/suite.toml``; the
negative models it lists are not members and are never used), scaled so that its bounding sphere
has a radius of :data:`OBJECT_RADIUS_M` (a tabletop object on a turntable scanner, so that the
depth noise and the table cut are the same share of every object), turntable scans are simulated
(15 scans of 160 px by default, 0.5 mm noise, 1 % outliers, the object 1 cm off the axis) and
reconstructed

* (a) with the known table angles, and (b) with unknown ones (the true angles jittered by 2 deg,
  global registration);
* each without and with the fixes, alone and together: ``close_bottom`` (the footprint on the table
  plane closes the unseen bottom, :mod:`viewvote.reconstruct.bottom`) and the seen-directions
  record (the view sphere restricted to the views the scans support,
  :func:`viewvote.reconstruct.seen_sphere`, the default 30 deg margin). The mesh with the closed
  bottom reuses the registration of the open one, so the two differ by the fix alone.

The original mesh and every reconstruction are classified with EfficientNet-Lite0 (OpenVINO) on
``ViewSphere(azimuth_step=30)`` (12 x 7 = 84 views; the restricted spheres keep its rings in the
supported range); for every aggregation in ``result.to_dict()["labels"]`` the label is recorded and
whether it equals the original mesh's label of that aggregation, and whether the label is one of
the object's accepted labels (the suite's, resolved to ImageNet classes as the study does). A
reconstruction that fails counts as not kept and not correct (its error is recorded). The summary
gives the share kept (and the share correct, the original's too) per case and aggregation with
Wilson 95 % intervals, and the seconds per object.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from trimesh.grouping import group_rows

from viewvote import Renderer, ViewSphere, classify_model, get_network, load_model
from viewvote._files import write_json_atomic
from viewvote.errors import ViewvoteError
from viewvote.evaluate.intervals import wilson_interval
from viewvote.model.model3d import Model3D
from viewvote.networks import Network, resolve_target
from viewvote.reconstruct import (
    Reconstruction,
    ReconstructSettings,
    ScanSettings,
    mesh_to_model,
    reconstruct_scans,
    seen_sphere,
    simulate_scans,
)
from viewvote.reconstruct.seen import DEFAULT_SEEN_MARGIN
from viewvote.settings import use_passive_openmp
from viewvote.study import load_study, suite_path

use_passive_openmp()  # before torch is imported

RESULTS = Path(__file__).parent / "results"
NETWORK = "efficientnet_lite0"
RUNTIME = "openvino"
OBJECT_RADIUS_M = 0.1
"""Every object is scanned with its bounding sphere this large (metres)."""
JITTER_DEG = 2.0
"""Error of the true table angles about the nominal ones in the unknown-angle case."""
BOTTOM_BAND = 0.05
"""Boundary edges of a mesh below this share of its height count as an open bottom."""

CASES = ("baseline", "bottom", "seen", "bottom+seen")
"""Per angle mode: open bottom, all views / closed bottom, all views / open, seen views / closed, seen views."""


def bottom_boundary_edges(mesh: Any, band: float = BOTTOM_BAND) -> int:
    """Boundary edges (used by one face) of a reconstruction lower than ``band`` of its height above the table plane (z = 0)."""
    edges = mesh.edges_sorted
    boundary = edges[group_rows(edges, require_count=1)]
    if len(boundary) == 0:
        return 0
    height = float(mesh.vertices[:, 2].max())
    return int((mesh.vertices[boundary, 2].max(axis=1) <= band * height).sum())


def _mesh_facts(result: Reconstruction, seconds: float) -> dict[str, Any]:
    mesh = result.mesh
    return {
        "seconds": seconds,
        "vertices": len(mesh.vertices),
        "faces": len(mesh.faces),
        "watertight": bool(mesh.is_watertight),
        "bottom_boundary_edges": bottom_boundary_edges(mesh),
        "bottom": result.report.bottom,
        "seen_polar_deg": result.report.seen["polar_deg"],
        "mode": result.report.mode,
    }


def _labels(model: Model3D, network: Network, sphere: ViewSphere, renderer: Renderer) -> tuple[dict[str, str], int, float]:
    t = time.perf_counter()
    result = classify_model(model, network, sphere, renderer=renderer)
    return dict(result.to_dict()["labels"]), len(sphere), time.perf_counter() - t  # type: ignore[arg-type]


def _reconstructions(
    scans: list[Any], settings: ReconstructSettings
) -> tuple[dict[str, Reconstruction], dict[str, dict[str, Any]], str | None]:
    """The open and the closed-bottom reconstruction of the same registration, their facts, and an error."""
    out: dict[str, Reconstruction] = {}
    facts: dict[str, dict[str, Any]] = {}
    try:
        t = time.perf_counter()
        out["open"] = reconstruct_scans(scans, settings.with_changes(close_bottom=False))
        facts["open"] = _mesh_facts(out["open"], time.perf_counter() - t)
        t = time.perf_counter()
        out["closed"] = reconstruct_scans(scans, settings.with_changes(close_bottom=True), registration=out["open"].registration)
        facts["closed"] = _mesh_facts(out["closed"], time.perf_counter() - t)
    except ViewvoteError as exc:
        return out, facts, f"{type(exc).__name__}: {exc}"
    return out, facts, None


def bench_object(
    name: str,
    files: Sequence[str],
    up: str,
    accepted: Sequence[str],
    network: Network,
    renderer: Renderer,
    sphere: ViewSphere,
    scan: ScanSettings,
) -> dict[str, Any]:
    """Every case of one object (see the module docstring)."""
    start = time.perf_counter()
    classes = {network.labels[i] for i in resolve_target(list(accepted), network.labels)}
    model = load_model(files, up=up)
    original, n_views, seconds = _labels(model, network, sphere, renderer)
    correct = {agg: label in classes for agg, label in original.items()}
    row: dict[str, Any] = {
        "name": name,
        "accepted_labels": list(accepted),
        "original": {"labels": original, "correct": correct, "views": n_views, "seconds": seconds},
    }
    row["cases"], row["reconstruction"], row["errors"] = {}, {}, {}
    scan = replace(scan, unit=OBJECT_RADIUS_M * model.scale, up=up)
    for mode, jitter, step in (("known", 0.0, scan.step), ("unknown", JITTER_DEG, None)):
        scans = list(simulate_scans(model, replace(scan, angle_jitter=jitter), renderer=renderer))
        meshes, facts, error = _reconstructions(scans, ReconstructSettings(turntable_step_deg=step))
        row["reconstruction"][mode] = facts
        if error:
            row["errors"][mode] = error
            print(f"    {mode}: {error}", flush=True)
        models = {key: mesh_to_model(r.mesh, f"{name} ({mode}, {key})") for key, r in meshes.items()}
        for case in CASES:
            key = "closed" if case.startswith("bottom") else "open"
            if key not in meshes:
                none = {agg: False for agg in original}
                row["cases"][f"{mode}/{case}"] = {"error": error, "kept": none, "correct": none}
                continue
            seen = meshes[key].seen
            views = seen_sphere(seen, sphere, DEFAULT_SEEN_MARGIN) if "seen" in case and seen is not None else sphere
            labels, n_views, seconds = _labels(models[key], network, views, renderer)
            kept = {agg: labels.get(agg) == label for agg, label in original.items()}
            right = {agg: labels.get(agg) in classes for agg in original}
            row["cases"][f"{mode}/{case}"] = {
                "labels": labels,
                "kept": kept,
                "correct": right,
                "views": n_views,
                "seconds": seconds,
            }
    row["seconds"] = time.perf_counter() - start
    return row


def _share(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson_interval(k, n)
    return {"k": k, "n": n, "share": k / n if n else float("nan"), "interval": [lo, hi]}


def summarise(rows: Sequence[dict[str, Any]], what: str = "kept") -> dict[str, dict[str, dict[str, Any]]]:
    """Per case and aggregation: objects ``what`` (``'kept'`` or ``'correct'``), share and Wilson 95 % interval."""
    cases = [f"{mode}/{case}" for mode in ("known", "unknown") for case in CASES]
    aggregations = sorted({agg for row in rows for agg in row["original"]["labels"]})
    out: dict[str, dict[str, dict[str, Any]]] = {}
    if what == "correct":
        out["original"] = {
            agg: _share(sum(bool(r["original"]["correct"].get(agg)) for r in rows), len(rows)) for agg in aggregations
        }
    for case in cases:
        out[case] = {
            agg: _share(sum(bool(r["cases"].get(case, {}).get(what, {}).get(agg, False)) for r in rows), len(rows))
            for agg in aggregations
        }
    return out


def markdown(summary: dict[str, dict[str, dict[str, Any]]]) -> str:
    aggregations = sorted({agg for case in summary.values() for agg in case})
    lines = ["| case | " + " | ".join(aggregations) + " |", "|---|" + "---|" * len(aggregations)]
    for case, row in summary.items():
        cells = [
            f"{row[a]['k']}/{row[a]['n']} = {row[a]['share']:.0%} ({row[a]['interval'][0]:.0%}-{row[a]['interval'][1]:.0%})"
            for a in aggregations
        ]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=160, help="depth image side of the simulated scans, px")
    parser.add_argument("--scans", type=int, default=15, help="scans per turn of the table")
    parser.add_argument("--objects", nargs="*", default=None, help="only these suite members (default: all)")
    parser.add_argument("--out", type=Path, default=RESULTS / "reconstruct_labels.json")
    args = parser.parse_args()
    study = load_study(suite_path("realscan"))
    members = [m for m in study.objects if args.objects is None or m.name in args.objects]
    unknown = set(args.objects or ()) - {m.name for m in study.objects}
    if unknown:
        raise SystemExit(f"not members of the realscan suite: {', '.join(sorted(unknown))}")
    sphere = ViewSphere(azimuth_step=30)
    scan = ScanSettings(n_scans=args.scans, size=args.size, noise=0.0005, outliers=0.01, table_offset=(0.01, -0.005), seed=1)
    network = get_network(NETWORK, runtime=RUNTIME)
    start = time.perf_counter()
    rows = []
    with Renderer() as renderer:
        gl = renderer.info
        for i, member in enumerate(members):
            print(f"[{i + 1}/{len(members)}] {member.name}", flush=True)
            row = bench_object(member.name, member.files, member.up, member.labels, network, renderer, sphere, scan)
            rows.append(row)
            kept = {case: "".join("+" if v else "-" for v in c["kept"].values()) for case, c in row["cases"].items()}
            print(f"    original {row['original']['labels']}; kept {kept}; {row['seconds']:.0f} s", flush=True)
    total = time.perf_counter() - start
    summary, correct = summarise(rows), summarise(rows, "correct")
    out = {
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(), "gl": gl},
        "settings": {
            "suite": "realscan",
            "network": NETWORK,
            "runtime": RUNTIME,
            "views": sphere.to_dict(),
            "scan": scan.to_dict(),
            "object_radius_m": OBJECT_RADIUS_M,
            "unknown_angle_jitter_deg": JITTER_DEG,
            "seen_margin_deg": DEFAULT_SEEN_MARGIN,
            "cases": {
                "baseline": "close_bottom off, all views",
                "bottom": "close_bottom on, all views",
                "seen": "close_bottom off, the views the scans support (seen_sphere)",
                "bottom+seen": "close_bottom on, the views the scans support",
            },
        },
        "summary": summary,
        "correct": correct,
        "time": {"total_s": total, "per_object_s": total / max(1, len(rows)), "objects": len(rows)},
        "objects": rows,
    }
    write_json_atomic(args.out, out)
    print("\nlabel kept (equal to the original mesh's):\n" + markdown(summary))
    print("\nlabel correct (one of the accepted labels):\n" + markdown(correct))
    print(f"\n{len(rows)} objects in {total:.0f} s ({total / max(1, len(rows)):.0f} s per object); wrote {args.out}")


if __name__ == "__main__":
    main()
