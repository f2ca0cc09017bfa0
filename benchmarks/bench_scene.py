"""How well are the objects of a scanned table top or bin found and labelled? (issue 14, part 3)

Run ``python benchmarks/bench_scene.py`` (needs the reconstruct and bench extras); it writes
``benchmarks/results/scene.json`` and prints a Markdown table.

For 3, 5 and 8 objects, on a table and in a bin, apart (footprints at least 3 cm apart) and
touching (each pushed against another to 1 mm), ``--seeds`` scenes each are simulated
(:func:`viewvote.scene.simulate_scene`: objects drawn at random from the realscan suite's tabletop
objects, the held-out objects never; a turntable of the whole scene, 6 scans of 320 px, 0.5 mm
depth noise) and labelled by :func:`viewvote.scene.label_scene` with its defaults
(EfficientNet-Lite0, the 12 x 4 views of the hemisphere above the support, the area vote).

* **Segmentation**: objects found vs placed, and per placed object the IoU of its points with the
  segment matched to it (Hungarian matching on the point IoU; 0 for an object left without one,
  or wholly hidden from the scanner).
* **Labels**: the share of placed objects whose segment's label is one of the object's accepted
  labels, in the scene and *alone*: the same object scanned alone on the same support (of the
  scene's size) by the same scanner (the same camera distance), so that the difference is what the scene adds
  (occlusion, segmentation). The goal: within 5 points for objects that are apart.
* **Time**: seconds per scene (labelling, simulation not included) and per object.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from viewvote import Renderer
from viewvote._files import write_json_atomic
from viewvote.evaluate.intervals import wilson_interval
from viewvote.networks import resolve_target
from viewvote.scene import SceneSettings, SimulationSettings, label_scene, simulate_scene
from viewvote.scene.segment import match_segments
from viewvote.settings import use_passive_openmp

RESULTS = Path(__file__).resolve().parent / "results" / "scene.json"


def _accepted(label: str, index_labels: tuple[str, ...], accepted: tuple[str, ...]) -> bool:
    return label in [index_labels[i] for i in resolve_target(list(accepted), index_labels)]


def _alone_label(name: str, sim: SimulationSettings, gl: Renderer, settings: SceneSettings, cache: dict[Any, str]) -> str:
    """The label of ``name`` scanned alone with the scene's scanner and support (cached)."""
    key = (name, sim.support, sim.support_size)
    if key not in cache:
        alone = label_scene(simulate_scene([name], sim, renderer=gl).cloud("scene")[0], settings, renderer=gl)
        cache[key] = alone.objects[0].label if alone.objects else ""
    return cache[key]


def one_scene(sim: SimulationSettings, n: int, gl: Renderer, settings: SceneSettings, cache: dict[Any, str]) -> dict[str, Any]:
    """Simulate and label one scene; its segmentation, labels (in the scene and alone) and time."""
    scene = simulate_scene(n, sim, renderer=gl)
    cloud, truth = scene.cloud("scene")
    start = time.perf_counter()
    result = label_scene(cloud, settings, renderer=gl)
    seconds = time.perf_counter() - start
    size = (round(float(scene.support_size[0]), 3), round(float(scene.support_size[1]), 3))
    alone_sim = dataclasses.replace(sim, support_size=size)
    classes = _labels_of_network()
    objects = []
    matched = {t: (p, iou) for t, p, iou in match_segments(result.segmentation.labels, truth)}
    for t in range(n):  # an object the scans never saw has no points: IoU 0, not found
        p, iou = matched.get(t, (-1, 0.0))
        placed = scene.objects[t]
        label = result.objects[p].label if p >= 0 else ""
        alone = _alone_label(placed.name, alone_sim, gl, settings, cache)
        objects.append(
            {
                "name": placed.name,
                "iou": iou,
                "label": label,
                "correct": bool(label) and _accepted(label, classes, placed.labels),
                "alone_label": alone,
                "alone_correct": bool(alone) and _accepted(alone, classes, placed.labels),
            }
        )
    return {
        "objects_placed": n,
        "support": sim.support,
        "arrangement": sim.arrangement,
        "seed": sim.seed,
        "found": len(result.objects),
        "support_found": result.support.kind,
        "seconds": seconds,
        "seconds_per_object": seconds / max(1, len(result.objects)),
        "timings": result.timings,
        "objects": objects,
    }


def run(seeds: int, counts: list[int], size: int, n_scans: int) -> dict[str, Any]:
    settings = SceneSettings()
    rows: list[dict[str, Any]] = []
    cache: dict[Any, str] = {}
    with Renderer() as gl:
        for n, support, arrangement, seed in itertools.product(counts, ("table", "bin"), ("apart", "touching"), range(seeds)):
            sim = SimulationSettings(support=support, arrangement=arrangement, n_scans=n_scans, size=size, seed=1000 * n + seed)
            row = one_scene(sim, n, gl, settings, cache)
            rows.append(row)
            objects = row["objects"]
            print(
                f"{n} {support:5} {arrangement:8} seed {sim.seed}: found {row['found']}/{n}, "
                f"IoU min {min(o['iou'] for o in objects):.3f}, labels {sum(o['correct'] for o in objects)}/{n} "
                f"(alone {sum(o['alone_correct'] for o in objects)}/{n}), {row['seconds']:.1f} s",
                flush=True,
            )
    return {"rows": rows, "summary": summarise(rows)}


_NETWORK_LABELS: tuple[str, ...] | None = None


def _labels_of_network() -> tuple[str, ...]:
    """The default network's class names (loaded once)."""
    global _NETWORK_LABELS
    if _NETWORK_LABELS is None:
        from viewvote import get_network

        _NETWORK_LABELS = tuple(get_network(SceneSettings().networks[0]).labels)
    return _NETWORK_LABELS


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (objects, support, arrangement): found vs placed, IoU, label accuracy in scene and alone (Wilson 95 %), time."""
    groups: dict[tuple[int, str, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["objects_placed"], row["support"], row["arrangement"]), []).append(row)
    out = []
    for (n, support, arrangement), members in sorted(groups.items()):
        objects = [o for r in members for o in r["objects"]]
        correct = sum(o["correct"] for o in objects)
        alone = sum(o["alone_correct"] for o in objects)
        ious = np.array([o["iou"] for o in objects])
        out.append(
            {
                "objects_placed": n,
                "support": support,
                "arrangement": arrangement,
                "scenes": len(members),
                "found": sum(r["found"] for r in members),
                "placed": n * len(members),
                "supports_right": sum(r["support_found"] == support for r in members),
                "iou_mean": float(ious.mean()),
                "iou_min": float(ious.min()),
                "iou_at_least_0.9": float((ious >= 0.9).mean()),
                "label_accuracy": correct / len(objects),
                "label_interval": wilson_interval(correct, len(objects)),
                "alone_accuracy": alone / len(objects),
                "alone_interval": wilson_interval(alone, len(objects)),
                "seconds_per_scene": float(np.mean([r["seconds"] for r in members])),
                "seconds_per_object": float(np.mean([r["seconds_per_object"] for r in members])),
            }
        )
    return out


def _interval(value: Any) -> str:
    if isinstance(value, dict):
        return f"{100 * value['low']:.0f}-{100 * value['high']:.0f}"
    low, high = value
    return f"{100 * low:.0f}-{100 * high:.0f}"


def table(summary: list[dict[str, Any]]) -> str:
    lines = [
        "| objects | support | arrangement | found/placed | IoU mean (min) | IoU >= 0.9 | labels in scene | labels alone "
        "| s/scene | s/object |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        lines.append(
            f"| {s['objects_placed']} | {s['support']} | {s['arrangement']} | {s['found']}/{s['placed']} | "
            f"{s['iou_mean']:.3f} ({s['iou_min']:.3f}) | {100 * s['iou_at_least_0.9']:.0f} % | "
            f"{100 * s['label_accuracy']:.0f} % ({_interval(s['label_interval'])}) | "
            f"{100 * s['alone_accuracy']:.0f} % ({_interval(s['alone_interval'])}) | "
            f"{s['seconds_per_scene']:.1f} | {s['seconds_per_object']:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    use_passive_openmp()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1, help="scenes per configuration")
    parser.add_argument("--objects", default="3,5,8", help="objects per scene, comma separated")
    parser.add_argument("--size", type=int, default=320, help="scan size, pixels")
    parser.add_argument("--scans", type=int, default=6, help="turntable scans of the whole scene")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    start = time.perf_counter()
    data = run(args.seeds, [int(n) for n in args.objects.split(",")], args.size, args.scans)
    data["settings"] = {"seeds": args.seeds, "size": args.size, "n_scans": args.scans, "scene": SceneSettings().to_dict()}
    data["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "total_s": time.perf_counter() - start}
    write_json_atomic(args.out, data)
    print(table(data["summary"]))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
