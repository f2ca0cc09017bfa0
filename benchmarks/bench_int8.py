"""Benchmark of int8 inference on both suites: views whose top-1 changes, object labels that change.

Run ``python benchmarks/bench_int8.py`` (``--suite realscan`` for one); it writes
``benchmarks/results/int8.json`` and prints a Markdown table. Every object and negative model of
each suite is rendered once with the suite's views and render settings, and classified by
EfficientNet-Lite0 (and ``--networks``) in OpenVINO fp32 and in ``openvino-int8``; per suite:

- the share of views whose top-1 class changes, and the largest probability difference;
- every object whose label changes under any aggregation of the suite (named, with both labels);
- the inference time of all views in each runtime, side by side (ratio).

This is the check the ``auto`` rule asks for: int8 would be what ``auto`` picks only if no suite
label changes and at least 99 % of views keep their top-1 (:data:`AUTO_MIN_AGREEMENT`).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from viewvote import Renderer, get_network, load_model
from viewvote._files import write_json_atomic
from viewvote.aggregate.votes import VOTES
from viewvote.classify.scores import Predictions
from viewvote.model.archive import materialize
from viewvote.networks.runtimes import machine_id
from viewvote.settings import DEFAULT_BATCH_SIZE, RuntimeName, use_passive_openmp
from viewvote.study.spec import load_study, suite_path

use_passive_openmp()

RESULTS = Path(__file__).parent / "results"
SUITES = ("realscan", "household3d")
AUTO_MIN_AGREEMENT = 0.99
"""The issue's rule for ``auto``: at least this share of views keeps its top-1, and no suite label changes."""


def predict(net: Any, images: np.ndarray) -> tuple[np.ndarray, float]:
    start = time.perf_counter()
    probabilities = np.concatenate(
        [net.predict_proba(images[i : i + DEFAULT_BATCH_SIZE]) for i in range(0, len(images), DEFAULT_BATCH_SIZE)]
    )
    return probabilities, time.perf_counter() - start


def suite_rows(suite: str, networks: list[str]) -> list[dict[str, Any]]:
    study = load_study(suite_path(suite))
    views, render = study.views[0].views(), study.renders[0]
    models = [*study.objects, *(study.negatives.models if study.negatives else ())]
    nets = {(n, rt): get_network(n, runtime=rt) for n in networks for rt in (RuntimeName.OPENVINO, RuntimeName.OPENVINO_INT8)}
    totals: dict[str, dict[str, Any]] = {
        n: {"views": 0, "top1_changed": 0, "max_abs_prob_diff": 0.0, "fp32_s": 0.0, "int8_s": 0.0, "label_changes": []}
        for n in networks
    }
    with Renderer() as gl:
        for i, member in enumerate(models):
            model = load_model([materialize(f) for f in member.files], up=member.up)
            for network in networks:
                size = nets[network, RuntimeName.OPENVINO].input_size
                settings = replace(render, size=size)
                images = np.concatenate(
                    [b.images for b in gl.iter_batches(model, views, settings, batch_size=DEFAULT_BATCH_SIZE)]
                )
                fp32, fp32_s = predict(nets[network, RuntimeName.OPENVINO], images)
                int8, int8_s = predict(nets[network, RuntimeName.OPENVINO_INT8], images)
                total = totals[network]
                total["views"] += len(images)
                total["top1_changed"] += int((fp32.argmax(1) != int8.argmax(1)).sum())
                total["max_abs_prob_diff"] = max(total["max_abs_prob_diff"], float(np.abs(fp32 - int8).max()))
                total["fp32_s"] += fp32_s
                total["int8_s"] += int8_s
                net = nets[network, RuntimeName.OPENVINO]
                for aggregation in study.aggregations:
                    a = VOTES[aggregation](Predictions.from_views(fp32, net, views)).label
                    b = VOTES[aggregation](Predictions.from_views(int8, net, views)).label
                    if a != b:
                        total["label_changes"].append({"object": member.name, "aggregation": aggregation, "fp32": a, "int8": b})
            print(f"{suite} {i + 1}/{len(models)} {member.name}", flush=True)
    rows = []
    for network, total in totals.items():
        agreement = 1 - total["top1_changed"] / total["views"]
        rows.append(
            {
                "suite": suite,
                "network": network,
                "models": len(models),
                **total,
                "top1_agreement": agreement,
                "objects_with_label_change": sorted({c["object"] for c in total["label_changes"]}),
                "int8_speedup": total["fp32_s"] / total["int8_s"],
                "meets_auto_rule": agreement >= AUTO_MIN_AGREEMENT and not total["label_changes"],
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", choices=SUITES, action="append")
    parser.add_argument("--networks", nargs="+", default=["efficientnet_lite0"])
    args = parser.parse_args()
    rows = [row for suite in args.suite or SUITES for row in suite_rows(suite, args.networks)]
    write_json_atomic(
        RESULTS / "int8.json",
        {
            "machine": {"cpu": machine_id(), "python": platform.python_version()},
            "rows": rows,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    print("| Suite | Network | Views | Top-1 kept | Max prob. diff | Label changes (object: aggregation) | int8 speed-up |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        changes = ", ".join(f"{c['object']}: {c['aggregation']}" for c in r["label_changes"]) or "none"
        print(
            f"| {r['suite']} | {r['network']} | {r['views']} | {100 * r['top1_agreement']:.2f} % | "
            f"{r['max_abs_prob_diff']:.3f} | {changes} | {r['int8_speedup']:.2f}x |"
        )
    print(json.dumps([{k: r[k] for k in ("suite", "network", "meets_auto_rule")} for r in rows]))


if __name__ == "__main__":
    main()
