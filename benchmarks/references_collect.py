"""Compute the descriptors that ``bench_references.py`` measures: references and queries of every suite member.

Run ``python benchmarks/references_collect.py --store /tmp/refs/store.db`` (hours of CPU on 2 cores the
first time; a rerun reads everything back from the store). Every member of the household3d and
realscan suites (the kept-out objects are in neither) is described

* as a **reference**: its model, on the household3d sphere (``azimuth_step = 12``, 210 views);
* as **queries** (on ``azimuth_step = 24``, 105 views, a sub-grid of the references' views):
  ``points``: the points of 15 simulated turntable scans fused with their true poses (a complete
  point cloud of what a scanner sees); ``partial``: the points of the first scan alone (one side);
  ``reconstruction`` (realscan, and the first member of every household3d category): the 15 scans
  reconstructed with known table angles (:func:`viewvote.reconstruct.reconstruct_scans`).
  The point clouds are cleaned of outliers per scan as the reconstruction's first stage is
  (:meth:`~viewvote.scans.simulate.ScanSet.true_cloud`).

The features of both layers are stored; ``queries.json`` beside the store lists every query's
model hash and the seconds each step took.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from viewvote import Renderer, ViewSphere, load_model
from viewvote._files import write_json_atomic
from viewvote.errors import ViewvoteError
from viewvote.pipeline.classifier import ModelSource, ViewClassifier
from viewvote.pipeline.describe import describe
from viewvote.reconstruct import ReconstructSettings, ScanSettings, mesh_to_model, reconstruct_scans, simulate_scans
from viewvote.settings import use_passive_openmp
from viewvote.study import load_study, suite_path

use_passive_openmp()

NETWORK = "efficientnet_lite0"
REFERENCE_SPHERE = ViewSphere(azimuth_step=12)
QUERY_SPHERE = ViewSphere(azimuth_step=24)
OBJECT_RADIUS_M = 0.1
SCAN = ScanSettings(n_scans=15, size=160, noise=0.0005, outliers=0.01, table_offset=(0.01, 0.0))


def members() -> list[dict[str, Any]]:
    """Every member of both suites: name, suite, files, up, labels, category."""
    out = []
    for suite in ("household3d", "realscan"):
        for o in load_study(suite_path(suite)).objects:
            out.append(
                {
                    "name": o.name,
                    "suite": suite,
                    "files": list(o.files),
                    "up": o.up,
                    "labels": list(o.labels),
                    "category": o.category,
                }
            )
    return out


def query_models(member: dict[str, Any], renderer: Renderer, reconstruct: bool) -> tuple[dict[str, Any], dict[str, float]]:
    """The query models of one member (see the module docstring) and the seconds each took."""
    model = load_model(member["files"], up=member["up"])
    t = time.perf_counter()
    scan = replace(SCAN, unit=OBJECT_RADIUS_M * model.scale, up=member["up"])
    simulated = simulate_scans(model, scan, renderer=renderer)
    scans = list(simulated)
    seconds = {"simulate_s": time.perf_counter() - t}
    queries: dict[str, Any] = {
        "points": simulated.true_cloud(name=f"{member['name']} (points)"),
        "partial": simulated.true_cloud(1, name=f"{member['name']} (partial)"),
    }
    if reconstruct:
        t = time.perf_counter()
        try:
            result = reconstruct_scans(scans, ReconstructSettings(turntable_step_deg=scan.step))
            queries["reconstruction"] = mesh_to_model(result.mesh, f"{member['name']} (reconstruction)")
        except ViewvoteError as exc:
            queries["reconstruction"] = f"{type(exc).__name__}: {exc}"
        seconds["reconstruct_s"] = time.perf_counter() - t
    return queries, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--store", type=Path, default=Path("/tmp/refs/store.db"))
    parser.add_argument("--stage", choices=("references", "queries", "all"), default="all")
    args = parser.parse_args()
    listing = args.store.with_name("queries.json")
    done: dict[str, Any] = json.loads(listing.read_text()) if listing.exists() else {"references": {}, "queries": {}}
    everyone = members()
    first_of_category: set[str] = set()
    seen: set[str] = set()
    for m in everyone:
        if m["suite"] == "household3d" and m["category"] not in seen:
            seen.add(m["category"])
            first_of_category.add(m["name"])
    with Renderer() as renderer, ViewClassifier(args.store, renderer=renderer) as classifier:
        if args.stage in ("references", "all"):
            for i, m in enumerate(everyone):
                t = time.perf_counter()
                source = ModelSource(m["files"], up=m["up"])
                features = describe(classifier, source, NETWORK, REFERENCE_SPHERE)
                done["references"][m["name"]] = {
                    **m,
                    "sha256": source.sha256,
                    "views": len(features),
                    "seconds": time.perf_counter() - t,
                }
                print(f"[{i + 1}/{len(everyone)}] reference {m['name']}: {time.perf_counter() - t:.1f} s", flush=True)
                write_json_atomic(listing, done)
        if args.stage in ("queries", "all"):
            for i, m in enumerate(everyone):
                if m["name"] in done["queries"]:
                    continue
                earlier = done.get("queries_reconstruction", {}).get(m["name"])  # kept from a run before the outlier filter
                reconstruct = (m["suite"] == "realscan" or m["name"] in first_of_category) and earlier is None
                models, seconds = query_models(m, renderer, reconstruct)
                row: dict[str, Any] = {
                    "seconds": {**(earlier or {}).get("seconds", {}), **seconds},
                    "kinds": dict((earlier or {}).get("kinds", {})),
                }
                for kind, model in models.items():
                    if isinstance(model, str):
                        row["kinds"][kind] = {"error": model}
                        continue
                    t = time.perf_counter()
                    describe(classifier, ModelSource(model), NETWORK, QUERY_SPHERE)
                    row["kinds"][kind] = {
                        "sha256": model.sha256,
                        "describe_s": time.perf_counter() - t,
                        "points": int(model.n_vertices) + sum(len(c.points) for c in model.clouds),
                    }
                done["queries"][m["name"]] = row
                print(f"[{i + 1}/{len(everyone)}] queries {m['name']}: {sorted(row['kinds'])} {seconds}", flush=True)
                write_json_atomic(listing, done)


if __name__ == "__main__":
    main()
