"""Benchmark of the household3d suite: accuracy per network x aggregation and per category, the confusions,
the time per network on 2 cores, and what a smaller view sphere changes.

Run ``python benchmarks/bench_household3d.py --store DIR/viewvote.db`` (``apt-get install
sweethome3d-furniture``; ``--part studies`` renders and classifies what the store lacks,
``--part analyze`` only reads it). It writes ``benchmarks/results/household3d.json`` and prints the
README's Markdown tables.

Studies (``viewvote.run_study`` on 2 local workers, every result kept in the store):

- *suite*: the suite as shipped, one network at a time, each timed on its own (the first also
  classifies the bundled negative photos);
- *grid420*: the suite's members with Lite0 on the paper's full 420-view grid, the reference for
  the view sphere the suite ships (its views are a subset of the grid, so the suite's per-view
  probabilities are checked to equal the grid's on the same views).

Analyses, from the stored per-view probabilities (nothing is tuned: the labels are the suite's,
written before any network saw a member): accuracy of every network (and of the mean of the three,
the ensemble) x aggregation with Wilson 95 % intervals over the members with ImageNet labels; the
same per category; the confusions of the default aggregation; for Lite0 the accuracy and every
object label that changes between the 420-view grid and its 84- and 42-view subsets.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_answers import Case, _cell, _product, accuracy, cases_of, ensemble_cases, score, subset

from viewvote import ViewSphere
from viewvote._files import write_json_atomic
from viewvote.aggregate.votes import AGGREGATIONS
from viewvote.settings import DEFAULT_AGGREGATION, use_passive_openmp
from viewvote.store import ResultStore
from viewvote.study import load_study, run_study, suite_path

use_passive_openmp()

RESULTS = Path(__file__).parent / "results"
GRID = ViewSphere()
SUBSET_AZIMUTH_STEPS = (12.0, 18.0, 24.0, 30.0, 36.0, 60.0)
"""Subsets of the 420-view grid: every azimuth that is a multiple of the step, the grid's 7 rings."""


def run_studies(store: Path, out: Path, workers: int) -> dict[str, Any]:
    """Each network's suite study, then the 420-view grid of Lite0; ``study.json`` data and wall times."""
    suite = load_study(suite_path("household3d"))
    done: dict[str, Any] = {"suite": {}, "timings": {}}
    for network in suite.networks:
        start = time.perf_counter()
        result = run_study(_product(suite, networks=(network,)), out / network.name, workers=workers, store=store)
        wall = time.perf_counter() - start
        computed = sum(t["computed"] for t in result.tasks)
        done["suite"][network.name] = result.data
        done["timings"][network.name] = {
            "wall_s": wall,
            "tasks": len(result.tasks),
            "computed_tasks": computed,
            "from_an_empty_store": computed == len(result.tasks),
            **result.data["timings"],
        }
        print(f"{network.name}: {len(result.tasks)} tasks, {computed} computed, {wall:.0f} s", file=sys.stderr)
    if tuple(suite.views) != (GRID,):
        grid = _product(suite, networks=suite.networks[:1], views=(GRID,))
        start = time.perf_counter()
        result = run_study(grid, out / "grid420", workers=workers, store=store)
        done["grid420"] = result.data
        done["timings"]["grid420"] = {"wall_s": time.perf_counter() - start, **result.data["timings"]}
    return done


# ---- analyses -----------------------------------------------------------------------------------


def labelled_cases(data: Mapping[str, Any], store: ResultStore) -> list[Case]:
    """The successful tasks of the members with ImageNet labels, with their stored predictions."""
    return cases_of({**data, "tasks": [t for t in data["tasks"] if t.get("labelled", True)]}, store)


def grid_mask(p: Any, azimuth_step: float, polar_step: float) -> np.ndarray:
    """The views of the grid's subset with these steps (azimuths and polar angles that are multiples of them)."""
    return (np.isclose(np.mod(p.azimuth + 1e-6, azimuth_step), 0, atol=1e-3)) & (
        np.isclose(np.mod(p.polar + 1e-6, polar_step), 0, atol=1e-3)
    )


def accuracy_rows(cases: Sequence[Case], aggregations: Sequence[str]) -> list[dict[str, Any]]:
    rows = []
    for network in dict.fromkeys(c.network for c in cases):
        mine = [c for c in cases if c.network == network]
        for name in aggregations:
            outcomes = [score(AGGREGATIONS[name].vote(c.predictions), c.accepted) for c in mine]
            rows.append({"network": network, "aggregation": name, **accuracy(outcomes)})
    return rows


def category_rows(cases: Sequence[Case], categories: Mapping[str, str], members: Counter[str]) -> list[dict[str, Any]]:
    """Per network x category: the default aggregation's accuracy over the labelled members, and what the wrong were called."""
    rows = []
    for network in dict.fromkeys(c.network for c in cases):
        for category in dict.fromkeys(categories.values()):
            mine = [c for c in cases if c.network == network and categories[c.object] == category]
            votes = [AGGREGATIONS[DEFAULT_AGGREGATION].vote(c.predictions) for c in mine]
            outcomes = [score(v, c.accepted) for v, c in zip(votes, mine, strict=True)]
            called = Counter(v.label for v, o in zip(votes, outcomes, strict=True) if o != "correct")
            rows.append(
                {
                    "network": network,
                    "category": category,
                    "members": members[category],
                    **accuracy(outcomes),
                    "called": dict(called.most_common()),
                }
            )
    return rows


def confusion_rows(
    cases: Sequence[Case], categories: Mapping[str, str], accepted: Mapping[str, list[str]]
) -> list[dict[str, Any]]:
    rows = []
    for case in cases:
        vote = AGGREGATIONS[DEFAULT_AGGREGATION].vote(case.predictions)
        if score(vote, case.accepted) != "correct":
            rows.append(
                {
                    "object": case.object,
                    "network": case.network,
                    "category": categories[case.object],
                    "accepted": accepted[case.object],
                    "called": vote.label,
                }
            )
    return rows


def paired_change(full: Sequence[str], small: Sequence[str]) -> dict[str, Any]:
    """Members right on the full grid and wrong on the subset (``lost``), the other way (``gained``), and the
    exact McNemar test of the two being equally likely (two-sided binomial p-value)."""
    from scipy.stats import binomtest

    lost = sum(a == "correct" and b != "correct" for a, b in zip(full, small, strict=True))
    gained = sum(a != "correct" and b == "correct" for a, b in zip(full, small, strict=True))
    p = binomtest(lost, lost + gained).pvalue if lost + gained else 1.0
    return {"lost": lost, "gained": gained, "mcnemar_p": float(p)}


def view_subsets(grid: Sequence[Case], suite: Sequence[Case], aggregations: Sequence[str]) -> dict[str, Any]:
    """Accuracy on the 420-view grid and its subsets; the object labels that change; the suite's views against the grid's."""
    out: dict[str, Any] = {"grid420": accuracy_rows(grid, aggregations), "subsets": {}}
    full_votes = {c.object: {a: AGGREGATIONS[a].vote(c.predictions) for a in aggregations} for c in grid}
    for step in SUBSET_AZIMUTH_STEPS:
        small = [dataclasses.replace(c, predictions=subset(c.predictions, grid_mask(c.predictions, step, 30.0))) for c in grid]
        votes = {c.object: {a: AGGREGATIONS[a].vote(c.predictions) for a in aggregations} for c in small}
        changed, paired = {}, {}
        for a in aggregations:
            changed[a] = [
                {"object": c.object, "420": full_votes[c.object][a].label, "subset": votes[c.object][a].label}
                for c in small
                if votes[c.object][a].label != full_votes[c.object][a].label
            ]
            paired[a] = paired_change(
                [score(full_votes[c.object][a], c.accepted) for c in small],
                [score(votes[c.object][a], c.accepted) for c in small],
            )
        n_views = int(grid_mask(grid[0].predictions, step, 30.0).sum()) if grid else 0
        out["subsets"][f"{n_views} views ({step:g} deg azimuths)"] = {
            "azimuth_step": step,
            "n_views": n_views,
            "accuracy": accuracy_rows(small, aggregations),
            "changed_labels": changed,
            "paired": paired,
        }
    by_object = {c.object: c for c in grid}
    deviations = []
    for case in suite:
        reference = by_object.get(case.object)
        if reference is None:
            continue
        p = case.predictions
        keys = set(zip(np.round(p.azimuth, 3), np.round(p.polar, 3), strict=True))
        grid_keys = zip(np.round(reference.predictions.azimuth, 3), np.round(reference.predictions.polar, 3), strict=True)
        mask = np.array([k in keys for k in grid_keys])
        if mask.sum() == len(p):
            order = np.lexsort((reference.predictions.polar[mask], reference.predictions.azimuth[mask]))
            mine = np.lexsort((p.polar, p.azimuth))
            deviations.append(float(np.abs(reference.predictions.probabilities[mask][order] - p.probabilities[mine]).max()))
    out["suite_views_vs_grid_max_abs_difference"] = max(deviations) if deviations else None
    out["suite_views_compared"] = len(deviations)
    return out


def analyze(done: Mapping[str, Any], store: ResultStore) -> dict[str, Any]:
    suite = load_study(suite_path("household3d"))
    aggregations = list(AGGREGATIONS)
    categories = {o.name: str(o.category) for o in suite.objects}
    accepted_names = {o.name: list(o.labels) for o in suite.objects}
    members = Counter(categories.values())
    cases: list[Case] = []
    for data in done["suite"].values():
        cases += labelled_cases(data, store)
    all_cases = cases + ensemble_cases(cases)
    results: dict[str, Any] = {
        "suite": {
            "members": len(suite.objects),
            "labelled": len(suite.labelled),
            "categories": len(members),
            "members_per_category": dict(members),
            "views": [v.to_dict() for v in suite.views],
            "n_views": len(suite.views[0]),
        },
        "accuracy": accuracy_rows(all_cases, aggregations),
        "per_category": category_rows(all_cases, categories, members),
        "confusions": confusion_rows(all_cases, categories, accepted_names),
        "timings": done["timings"],
    }
    if "grid420" in done:
        grid = labelled_cases(done["grid420"], store)
        lite0 = [c for c in cases if c.network == suite.networks[0].name]
        results["views"] = view_subsets(grid, lite0, aggregations)
    return results


# ---- the README's tables -------------------------------------------------------------------------


def markdown(results: Mapping[str, Any]) -> str:
    aggregations = list(AGGREGATIONS)
    s = results["suite"]
    lines = [
        f"household3d: {s['members']} members ({s['labelled']} with ImageNet labels) in {s['categories']} categories, "
        f"{s['n_views']} views",
        "",
        "| network | " + " | ".join(f"**{a} (default)**" if a == DEFAULT_AGGREGATION else a for a in aggregations) + " |",
        "|---|" + "---|" * len(aggregations),
    ]
    for network in dict.fromkeys(r["network"] for r in results["accuracy"]):
        rows = {r["aggregation"]: r for r in results["accuracy"] if r["network"] == network}
        cells = [f"**{_cell(rows[a])}**" if a == DEFAULT_AGGREGATION else _cell(rows[a]) for a in aggregations]
        lines.append(f"| {network} | " + " | ".join(cells) + " |")
    networks = list(dict.fromkeys(r["network"] for r in results["per_category"]))
    lines += [
        "",
        "| category | members | " + " | ".join(networks) + " | wrong ones called (Lite0) |",
        "|---|---:|" + "---|" * (len(networks) + 1),
    ]
    for category in dict.fromkeys(r["category"] for r in results["per_category"]):
        rows = {r["network"]: r for r in results["per_category"] if r["category"] == category}
        first = rows[networks[0]]
        cells = [f"{rows[n]['correct']}/{rows[n]['n']}" for n in networks]
        called = ", ".join(f"{k} ({v})" for k, v in list(first["called"].items())[:3])
        lines.append(f"| {category} | {first['members']} | " + " | ".join(cells) + f" | {called} |")
    t = results["timings"]
    lines += ["", "| run | tasks | wall | per task (worker) |", "|---|---:|---:|---:|"]
    for name, row in t.items():
        if not row.get("computed_tasks"):
            lines.append(f"| {name} | - | read from the store | |")
            continue
        busy = row.get("busy_s", 0.0) / row["computed_tasks"]
        lines.append(f"| {name} | {row['computed_tasks']} | {row['wall_s'] / 60:.1f} min | {busy:.1f} s |")
    if "views" in results:
        v = results["views"]
        head = "| Lite0 views | majority | soft | **area** | area labels changed | area lost / gained (McNemar p) |"
        lines += ["", head, "|---|---|---|---|---:|---|"]
        rows = {r["aggregation"]: r for r in v["grid420"]}
        lines.append(f"| 420 (the grid) | {_cell(rows['majority'])} | {_cell(rows['soft'])} | **{_cell(rows['area'])}** | | |")
        for name, sub in v["subsets"].items():
            rows = {r["aggregation"]: r for r in sub["accuracy"]}
            changed = len(sub["changed_labels"][DEFAULT_AGGREGATION])
            paired = sub["paired"][DEFAULT_AGGREGATION]
            lines.append(
                f"| {name} | {_cell(rows['majority'])} | {_cell(rows['soft'])} | **{_cell(rows['area'])}** | {changed} "
                f"| {paired['lost']} / {paired['gained']} ({paired['mcnemar_p']:.2f}) |"
            )
        lines.append(f"\nsuite views vs the grid's: max |dp| = {v['suite_views_vs_grid_max_abs_difference']}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, required=True, help="result store (kept between runs)")
    parser.add_argument("--part", choices=("all", "studies", "analyze"), default="all")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    out = args.store.parent / "household3d"
    raw = out / "studies.json"
    if args.part in ("all", "studies"):
        done = run_studies(args.store, out, args.workers)
        write_json_atomic(raw, done)
    if args.part in ("all", "analyze"):
        done = json.loads(raw.read_text())
        with ResultStore(args.store) as store:
            results = analyze(done, store)
        results["machine"] = {"cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}
        write_json_atomic(RESULTS / "household3d.json", results)
        print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
