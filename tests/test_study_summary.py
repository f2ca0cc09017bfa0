"""Tests of viewvote.study.summary: a study's summaries from hand-built task entries."""

from __future__ import annotations

import ast
import copy
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest
from sklearn.metrics import accuracy_score

import viewvote.study.summary as summary_module
from viewvote.errors import SettingsError
from viewvote.study.summary import (
    OBJECT_COLUMNS,
    SUMMARY_COLUMNS,
    aggregations_of,
    confusions,
    failures,
    object_rows,
    ring_success,
    summarize_tasks,
    summary_table,
    to_csv,
    to_markdown,
)

AGGREGATIONS = ["majority", "soft", "log"]
POLARS = (0, 30, 60, 90, 120, 150, 180)
N_AZIMUTH = 12  # azimuth_step = 30: 12 views per ring, 84 in all
# object -> its accepted labels and a label it is confused with
OBJECTS = {
    "mug": (["coffee mug", "cup"], "pitcher"),
    "duck": (["drake"], "goose"),
    "teapot": (["teapot"], "coffeepot"),
    "banana": (["banana"], "slug"),
    "chair": (["folding chair", "rocking chair"], "park bench"),
}
NETWORKS = ["resnet50", "efficientnet_lite0", "convnext_tiny"]  # not alphabetical: order of first appearance counts


def make_task(
    obj: str,
    network: str,
    accepted_views: dict[int, int],
    right: dict[str, bool],
    *,
    views: int = 0,
    render: int = 0,
    views_per_ring: int = N_AZIMUTH,
    score: float = 0.5,
    paper: dict | None = None,
    error: str | None = None,
) -> dict:
    """One task entry as run_study writes it: ``accepted_views[polar]`` of the ring's views have an accepted top-1."""
    accepted, wrong = OBJECTS[obj]
    if error is not None:
        return {
            "object": obj,
            "network": network,
            "runtime": "torch",
            "views": views,
            "render": render,
            "key": f"{obj}-{network}",
            "run": None,
            "accepted": accepted,
            "n_views": 0,
            "labels": {},
            "correct": {},
            "target_top1_share": None,
            "mean_target_score": None,
            "top1_share_by_polar": {},
            "n_views_by_polar": {},
            "votes_top5": {},
            "paper": None,
            "error": error,
            "computed": True,
            "duration_s": 0.4,
            "worker": "local",
        }
    n_views = views_per_ring * len(accepted_views)
    hits = sum(accepted_views.values())
    return {
        "object": obj,
        "network": network,
        "runtime": "openvino",
        "views": views,
        "render": render,
        "key": f"{obj}-{network}-{views}-{render}",
        "run": f"run-{obj}-{network}",
        "accepted": accepted,
        "n_views": n_views,
        "labels": {a: accepted[0] if ok else wrong for a, ok in right.items()},
        "correct": dict(right),
        "target_top1_share": hits / n_views,
        "mean_target_score": score,
        "top1_share_by_polar": {f"{p:g}": k / views_per_ring for p, k in accepted_views.items()},
        "n_views_by_polar": {f"{p:g}": views_per_ring for p in accepted_views},
        "votes_top5": {accepted[0]: hits, wrong: n_views - hits},
        "paper": paper,
        "error": None,
        "computed": True,
        "duration_s": 3.2,
        "worker": "local",
    }


def build_tasks(seed: int = 3) -> list[dict]:
    """5 objects x 3 networks, objects outer; (chair, convnext_tiny) failed."""
    rng = np.random.default_rng(seed)
    tasks = []
    for obj in OBJECTS:
        for network in NETWORKS:
            if (obj, network) == ("chair", "convnext_tiny"):
                tasks.append(make_task(obj, network, {}, {}, error="RenderError: cannot create an OpenGL context"))
                continue
            hits = {p: int(rng.integers(0, N_AZIMUTH + 1)) for p in POLARS}
            right = {a: bool(rng.random() < 0.7) for a in AGGREGATIONS}
            tasks.append(make_task(obj, network, hits, right, score=float(rng.uniform(0.05, 0.95))))
    return tasks


@pytest.fixture
def tasks() -> list[dict]:
    return build_tasks()


# ---------------------------------------------------------------------------------------------
# summary


def test_summary_counts_accuracy_and_wilson_intervals(tasks):
    summary = summarize_tasks(tasks, AGGREGATIONS)
    assert [(s["network"], s["aggregation"]) for s in summary] == [(n, a) for n in NETWORKS for a in AGGREGATIONS]
    for s in summary:
        ok = [t for t in tasks if t["network"] == s["network"] and t["error"] is None]
        flags = [t["correct"][s["aggregation"]] for t in ok]
        assert s["views"] == 0 and s["render"] == 0
        assert s["n"] == len(ok) and s["correct"] == sum(flags)
        assert s["accuracy"] == pytest.approx(accuracy_score(np.ones(len(flags), bool), flags), abs=1e-15)
        ci = binomtest(s["correct"], s["n"]).proportion_ci(confidence_level=0.95, method="wilson")
        assert (s["interval"]["low"], s["interval"]["high"]) == pytest.approx((ci.low, ci.high), abs=1e-12)
        assert s["interval"]["confidence"] == 0.95 and s["interval"]["method"] == "wilson"
    by_network = {s["network"]: s for s in summary}
    assert by_network["convnext_tiny"]["n"] == 4 and by_network["convnext_tiny"]["n_failed"] == 1
    assert by_network["resnet50"]["n"] == 5 and by_network["resnet50"]["n_failed"] == 0
    json.dumps(summary)  # plain JSON


def test_failed_tasks_are_left_out_of_n_even_with_results_present(tasks):
    # a failed task whose stale 'correct' says True must not count
    broken = copy.deepcopy(tasks)
    broken[0]["error"] = "OSError: disk full"
    broken[0]["correct"] = {a: True for a in AGGREGATIONS}
    row = next(s for s in summarize_tasks(broken, ["soft"]) if s["network"] == broken[0]["network"])
    ok = [t for t in broken if t["network"] == broken[0]["network"] and t["error"] is None]
    assert row["n"] == 4 and row["n_failed"] == 1 and row["correct"] == sum(t["correct"]["soft"] for t in ok)


def test_summary_order_networks_first_seen_then_views_render_then_given_aggregations():
    right = {"majority": True, "soft": False}
    tasks = [
        make_task("mug", "resnet50", {90: 6}, right, views=1, render=0),
        make_task("mug", "efficientnet_lite0", {90: 6}, right, views=0, render=1),
        make_task("mug", "resnet50", {90: 6}, right, views=0, render=1),
        make_task("mug", "resnet50", {90: 6}, right, views=0, render=0),
        make_task("duck", "efficientnet_lite0", {90: 6}, right, views=0, render=0),
    ]
    keys = [(s["network"], s["views"], s["render"], s["aggregation"]) for s in summarize_tasks(tasks, ["soft", "majority"])]
    assert keys == [
        ("resnet50", 0, 0, "soft"),
        ("resnet50", 0, 0, "majority"),
        ("resnet50", 0, 1, "soft"),
        ("resnet50", 0, 1, "majority"),
        ("resnet50", 1, 0, "soft"),
        ("resnet50", 1, 0, "majority"),
        ("efficientnet_lite0", 0, 0, "soft"),
        ("efficientnet_lite0", 0, 0, "majority"),
        ("efficientnet_lite0", 0, 1, "soft"),
        ("efficientnet_lite0", 0, 1, "majority"),
    ]


def test_a_network_whose_every_task_failed_has_no_accuracy():
    tasks = [make_task(o, "resnet50", {}, {}, error="boom") for o in ("mug", "duck")]
    tasks.append(make_task("mug", "efficientnet_lite0", {90: 12}, {"soft": True}))
    summary = summarize_tasks(tasks, ["soft"])
    assert summary[0] == {
        "network": "resnet50",
        "views": 0,
        "render": 0,
        "aggregation": "soft",
        "n": 0,
        "correct": 0,
        "accuracy": None,
        "interval": None,
        "general": 0,
        "n_failed": 2,
        "n_unlabelled": 0,
    }
    assert summary[1]["accuracy"] == 1.0 and summary[1]["interval"]["high"] == 1.0
    assert summarize_tasks([], AGGREGATIONS) == []


def test_a_missing_aggregation_is_an_error(tasks):
    with pytest.raises(SettingsError, match="aggregation 'mean'"):
        summarize_tasks(tasks, ["soft", "mean"])


def test_summary_table_flattens_the_interval(tasks):
    summary = summarize_tasks(tasks, AGGREGATIONS)
    table = summary_table(summary)
    assert [list(r) for r in table] == [list(SUMMARY_COLUMNS)] * len(summary)
    for s, r in zip(summary, table, strict=True):
        assert (r["ci_low"], r["ci_high"], r["confidence"]) == (s["interval"]["low"], s["interval"]["high"], 0.95)
        assert r["accuracy"] == s["accuracy"] and r["n_failed"] == s["n_failed"]
    empty = summary_table([{**summary[0], "n": 0, "correct": 0, "accuracy": None, "interval": None}])
    assert empty[0]["ci_low"] is None and empty[0]["accuracy"] is None


# ---------------------------------------------------------------------------------------------
# rings


def test_rings_pool_views_over_objects(tasks):
    rings = ring_success(tasks)
    assert [(r["network"], r["polar"]) for r in rings] == [(n, float(p)) for n in NETWORKS for p in POLARS]
    for r in rings:
        ok = [t for t in tasks if t["network"] == r["network"] and t["error"] is None]
        key = f"{r['polar']:g}"
        # accepted views counted independently: round(share * n) is the integer count make_task used
        hits = sum(round(t["top1_share_by_polar"][key] * t["n_views_by_polar"][key]) for t in ok)
        assert r["view_success"] == pytest.approx(hits / (N_AZIMUTH * len(ok)), abs=1e-12)
        assert r["n_views"] == N_AZIMUTH * len(ok) and r["n_objects"] == len(ok)
    assert {r["n_objects"] for r in rings if r["network"] == "convnext_tiny"} == {4}


def test_rings_weight_by_views_and_sort_polar_numerically():
    tasks = [
        make_task("mug", "resnet50", {30: 6, 120: 0, 67.5: 12}, {"soft": True}, views_per_ring=12),
        make_task("duck", "resnet50", {30: 4, 120: 1}, {"soft": False}, views_per_ring=4),
        make_task("teapot", "resnet50", {30: 12}, {"soft": True}, error="boom"),
    ]
    rings = ring_success(tasks)
    assert [r["polar"] for r in rings] == [30.0, 67.5, 120.0]  # "120" < "30" as strings
    assert rings[0]["view_success"] == pytest.approx((6 + 4) / (12 + 4))  # not the mean of shares, 0.75
    assert (rings[0]["n_views"], rings[0]["n_objects"]) == (16, 2)
    assert rings[1] == {
        "network": "resnet50",
        "views": 0,
        "render": 0,
        "polar": 67.5,
        "view_success": 1.0,
        "n_views": 12,
        "n_objects": 1,
    }
    assert rings[2]["view_success"] == pytest.approx(1 / 16)


def test_rings_skip_empty_rings_and_reject_a_missing_share():
    task = make_task("mug", "resnet50", {30: 6, 60: 3}, {"soft": True})
    task["n_views_by_polar"]["90"] = 0
    assert [r["polar"] for r in ring_success([task])] == [30.0, 60.0]
    del task["top1_share_by_polar"]["60"]
    with pytest.raises(SettingsError, match="polar 60"):
        ring_success([task])
    assert ring_success([]) == []


# ---------------------------------------------------------------------------------------------
# confusions, failures, object rows


def test_confusions_list_every_wrong_label(tasks):
    found = confusions(tasks)
    expected = [
        (t["object"], t["network"], a, t["labels"][a])
        for t in tasks
        if t["error"] is None
        for a in AGGREGATIONS
        if not t["correct"][a]
    ]
    assert [(c["object"], c["network"], c["aggregation"], c["label"]) for c in found] == expected
    assert found, "the fixture should hold confusions"
    for c in found:
        accepted, wrong = OBJECTS[c["object"]]
        assert c["label"] == wrong and c["accepted"] == accepted and c["label"] not in c["accepted"]
        assert (c["views"], c["render"]) == (0, 0)
    only_log = confusions(tasks, ["log"])
    assert only_log == [c for c in found if c["aggregation"] == "log"]


def test_failures_in_task_order(tasks):
    assert failures(tasks) == [
        {
            "object": "chair",
            "network": "convnext_tiny",
            "views": 0,
            "render": 0,
            "error": "RenderError: cannot create an OpenGL context",
        }
    ]
    assert failures([t for t in tasks if t["error"] is None]) == []


def test_object_rows_without_negatives(tasks):
    rows = object_rows(tasks, AGGREGATIONS)
    assert len(rows) == len(tasks) * len(AGGREGATIONS)
    assert all(tuple(r) == OBJECT_COLUMNS for r in rows)
    for i, t in enumerate(tasks):
        for j, a in enumerate(AGGREGATIONS):
            r = rows[i * len(AGGREGATIONS) + j]
            assert (r["object"], r["network"], r["aggregation"]) == (t["object"], t["network"], a)
            assert r["overall_success"] is None and r["view_success"] is None
            if t["error"] is None:
                assert r["label"] == t["labels"][a] and r["correct"] is t["correct"][a] and r["error"] is None
                assert r["target_top1_share"] == t["target_top1_share"] and r["mean_target_score"] == t["mean_target_score"]
            else:
                assert r["label"] is None and r["correct"] is None and r["target_top1_share"] is None
                assert r["error"] == t["error"]


def test_object_rows_with_the_papers_figures():
    paper = {"overall_success": 0.93, "view_success": 0.88, "threshold": 0.31, "n_negatives": 350}
    tasks = [
        make_task("mug", "resnet50", {90: 11}, {"soft": True, "log": False}, paper=paper),
        make_task("duck", "resnet50", {90: 11}, {"soft": True, "log": True}, error="boom"),
    ]
    rows = object_rows(tasks, ["soft", "log"])
    assert [(r["overall_success"], r["view_success"]) for r in rows] == [(0.93, 0.88)] * 2 + [(None, None)] * 2
    assert [r["correct"] for r in rows] == [True, False, None, None]
    assert rows[1]["label"] == "pitcher" and rows[0]["target_top1_share"] == pytest.approx(11 / 12)


def test_aggregations_of_successful_tasks(tasks):
    assert aggregations_of(tasks) == AGGREGATIONS
    assert aggregations_of([make_task("mug", "resnet50", {}, {}, error="x")]) == []


def test_the_summaries_do_not_change_their_input(tasks):
    before = copy.deepcopy(tasks)
    summarize_tasks(tasks, AGGREGATIONS)
    ring_success(tasks)
    confusions(tasks)
    failures(tasks)
    object_rows(tasks, AGGREGATIONS)
    assert tasks == before


# ---------------------------------------------------------------------------------------------
# writers


def test_csv_round_trips(tasks):
    rows = object_rows(tasks, AGGREGATIONS)
    text = to_csv(rows, OBJECT_COLUMNS)
    read = list(csv.DictReader(io.StringIO(text)))
    assert list(read[0]) == list(OBJECT_COLUMNS) and len(read) == len(rows)
    for r, back in zip(rows, read, strict=True):
        assert back["object"] == r["object"] and back["label"] == (r["label"] or "")
        assert back["correct"] == {True: "true", False: "false", None: ""}[r["correct"]]
        if r["target_top1_share"] is not None:
            assert float(back["target_top1_share"]) == r["target_top1_share"]  # full precision
        assert back["error"] == (r["error"] or "")
    lists = to_csv([{"object": "mug", "accepted": ["coffee mug", "cup"]}])
    assert lists == "object,accepted\nmug,coffee mug; cup\n"


def test_markdown_table():
    rows = [{"network": "resnet50", "accuracy": 0.8, "label": "a|b"}, {"network": "lite0", "accuracy": None, "label": "c"}]
    text = to_markdown(rows, ["network", "accuracy", "label"], ["Network", "Accuracy", "Label"], float_format="{:.2f}")
    assert text.splitlines() == [
        "| Network | Accuracy | Label |",
        "|---|---:|---|",
        "| resnet50 | 0.80 | a\\|b |",
        "| lite0 |  | c |",
    ]
    assert to_markdown(rows).splitlines()[0] == "| network | accuracy | label |"
    with pytest.raises(SettingsError, match="headers"):
        to_markdown(rows, ["network"], ["a", "b"])


def test_summary_does_not_import_the_report_layer():
    tree = ast.parse(Path(summary_module.__file__).read_text())
    imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if "report" in m]


def test_correct_but_general_answers_are_counted_apart_not_as_correct():
    tasks = [make_task(obj, "efficientnet_lite0", {0: 3}, {"hierarchy": False}) for obj in OBJECTS]
    for task in tasks[:2]:
        task["general"] = {"hierarchy": True}  # answered 'dog' for a beagle: right, but above the accepted class
    tasks[2]["correct"] = {"hierarchy": True}
    (row,) = summarize_tasks(tasks, ["hierarchy"])
    assert (row["n"], row["correct"], row["general"], row["accuracy"]) == (5, 1, 2, 0.2)
    assert summary_table([row])[0]["general"] == 2
