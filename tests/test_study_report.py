"""Tests of viewvote.study.report: a study's tables, figures and self-contained HTML report."""

from __future__ import annotations

import copy
import csv
import html
import io
import re
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import binomtest

from viewvote.report.html import ReportSection
from viewvote.study.report import RingSuccessDisplay, StudyAccuracyDisplay, study_parts, study_sections, write_study_report
from viewvote.study.summary import (
    OBJECT_COLUMNS,
    SUMMARY_COLUMNS,
    confusions,
    failures,
    object_rows,
    ring_success,
    summarize_tasks,
    summary_table,
)

AGGREGATIONS = ["majority", "soft", "log"]
NETWORKS = [("efficientnet_lite0", "openvino"), ("resnet50", "torch"), ("convnext_tiny", "torch")]
POLARS = (0, 30, 60, 90, 120, 150, 180)
OBJECTS = {  # name -> (accepted labels, what it is confused with)
    "mug": (["coffee mug", "cup"], "pitcher"),
    "duck": (["drake"], "goose"),
    "teapot": (["teapot"], "coffeepot"),
    "banana": (["banana"], "slug"),
}
FAILED = ("teapot", "convnext_tiny")
ERROR = "RenderError: cannot create an OpenGL context (EGL_BAD_DISPLAY)"
PAPER = {"overall_success": 0.9123, "view_success": 0.8456, "threshold": 0.31, "n_negatives": 350}


def _task(obj: str, network: str, runtime: str, rng: np.random.Generator, paper: bool, views: int = 0) -> dict:
    accepted, wrong = OBJECTS[obj]
    base = {"object": obj, "network": network, "runtime": runtime, "views": views, "render": 0, "key": f"{obj}/{network}"}
    if (obj, network) == FAILED:
        return {
            **base,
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
            "error": ERROR,
            "computed": True,
            "duration_s": 0.2,
            "worker": "local",
        }
    hits = {p: int(rng.integers(0, 13)) for p in POLARS}
    right = {a: bool(rng.random() < 0.65) for a in AGGREGATIONS}
    return {
        **base,
        "run": f"run-{obj}-{network}",
        "accepted": accepted,
        "n_views": 84,
        "labels": {a: accepted[0] if ok else wrong for a, ok in right.items()},
        "correct": right,
        "target_top1_share": sum(hits.values()) / 84,
        "mean_target_score": float(rng.uniform(0.05, 0.95)),
        "top1_share_by_polar": {f"{p}": k / 12 for p, k in hits.items()},
        "n_views_by_polar": {f"{p}": 12 for p in POLARS},
        "votes_top5": {accepted[0]: sum(hits.values()), wrong: 84 - sum(hits.values())},
        "paper": {**PAPER, "overall_success": round(float(rng.uniform(0.6, 1.0)), 4)} if paper else None,
        "error": None,
        "computed": True,
        "duration_s": 2.5,
        "worker": "local",
    }


def make_study(paper: bool = False, seed: int = 11, settings: int = 1, with_parts: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    tasks = [_task(o, n, r, rng, paper, v) for v in range(settings) for o in OBJECTS for n, r in NETWORKS]
    info = {
        "name": "kitchen-objects",
        "file": "/data/studies/kitchen.toml",
        "networks": [{"name": n, "runtime": r} for n, r in NETWORKS],
        "aggregations": AGGREGATIONS,
        "views": [
            {"layout": "grid", "azimuth_step": 30.0 + 15 * v, "polar_step": 30.0, "min_polar": 0.0, "max_polar": 180.0}
            for v in range(settings)
        ],
        "renders": [{"size": None, "projection": "perspective", "fov": 30.0, "fill": 0.9, "light": "headlight"}],
        "objects": [{"name": o, "files": [f"{o}/{o}.obj"], "up": "z", "labels": a} for o, (a, _) in OBJECTS.items()],
        "negatives": {"photos": ["bundled"], "models": [], "other_objects": True} if paper else None,
    }
    study = {"study": info, "tasks": tasks, "timings": {"total_s": 31.0}, "created": "2025-05-04T10:00:00+00:00"}
    if with_parts:
        study.update(
            summary=summarize_tasks(tasks, AGGREGATIONS),
            rings=ring_success(tasks),
            confusions=confusions(tasks, AGGREGATIONS),
            failures=failures(tasks),
        )
    return study


EXPECTED_FILES = {
    "summary.md",
    "summary.csv",
    "objects.csv",
    "confusions.csv",
    "figures/accuracy.png",
    "figures/accuracy.svg",
    "figures/rings.png",
    "figures/rings.svg",
    "report.html",
}


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[dict, object, list]:
    study = make_study(paper=False)
    out = tmp_path_factory.mktemp("study")
    return study, out, write_study_report(study, out)


def _text(page: str) -> str:
    """The page's visible text, tags dropped and entities unescaped."""
    return html.unescape(re.sub(r"<[^>]+>", " ", re.sub(r'src="[^"]*"', "", page)))


# ---------------------------------------------------------------------------------------------
# files


def test_the_report_files_are_written(written):
    _, out, paths = written
    assert {p.relative_to(out).as_posix() for p in paths} == EXPECTED_FILES
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    assert not list(out.rglob(".*.tmp")), "no temporary files left behind"
    assert (out / "figures/accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (out / "figures/rings.svg").read_bytes()[:2000]


def test_csv_tables_hold_the_summaries(written):
    study, out, _ = written
    summary = list(csv.DictReader(io.StringIO((out / "summary.csv").read_text())))
    assert list(summary[0]) == list(SUMMARY_COLUMNS)
    for row, s in zip(summary, summary_table(study["summary"]), strict=True):
        assert row["network"] == s["network"] and row["aggregation"] == s["aggregation"]
        assert int(row["n"]) == s["n"] and int(row["correct"]) == s["correct"] and int(row["n_failed"]) == s["n_failed"]
        assert float(row["accuracy"]) == s["accuracy"] and float(row["ci_low"]) == s["ci_low"]
    objects = list(csv.DictReader(io.StringIO((out / "objects.csv").read_text())))
    assert list(objects[0]) == list(OBJECT_COLUMNS) and len(objects) == len(study["tasks"]) * len(AGGREGATIONS)
    failed = [r for r in objects if r["error"]]
    assert {(r["object"], r["network"]) for r in failed} == {FAILED} and failed[0]["error"] == ERROR
    confused = list(csv.DictReader(io.StringIO((out / "confusions.csv").read_text())))
    assert [(r["object"], r["network"], r["aggregation"], r["label"]) for r in confused] == [
        (c["object"], c["network"], c["aggregation"], c["label"]) for c in study["confusions"]
    ]


def test_summary_markdown(written):
    study, out, _ = written
    text = (out / "summary.md").read_text()
    assert text.startswith("# Study kitchen-objects\n")
    assert "| Network | Views | Render | Aggregation | Objects | Correct | Accuracy (%)" in text
    for s in study["summary"]:
        low, high = s["interval"]["low"], s["interval"]["high"]
        cells = (
            f"| {s['aggregation']} | {s['n']} | {s['correct']} | {100 * s['accuracy']:.1f} | {100 * low:.1f} | {100 * high:.1f} |"
        )
        assert cells in text
    assert "## Failures" in text and ERROR in text


# ---------------------------------------------------------------------------------------------
# the HTML report


def test_html_shows_name_settings_and_the_accuracy_table(written):
    study, out, _ = written
    page = (out / "report.html").read_text()
    text = _text(page)
    assert "<title>viewvote study kitchen-objects</title>" in page
    assert "File: /data/studies/kitchen.toml" in text and "Aggregations: majority, soft, log" in text
    assert "azimuth_step 30.0" in text and "projection perspective" in text
    assert "efficientnet_lite0 (openvino)" in text and "Negatives: none" in text
    rows = re.findall(r"<tr>(.*?)</tr>", page, flags=re.S)
    for s in study["summary"]:
        ci = f"[{100 * s['interval']['low']:.1f}, {100 * s['interval']['high']:.1f}]"
        cells = [s["network"], s["aggregation"], str(s["n"]), str(s["correct"]), f"{100 * s['accuracy']:.4g}", ci]
        cells.append(str(s["n_failed"]))
        wanted = "".join(rf"<td[^>]*>{re.escape(c)}</td>" for c in cells)
        assert any(re.fullmatch(wanted, r) for r in rows), f"no summary row {cells}"


def test_html_shows_each_object_confusions_and_failures(written):
    study, out, _ = written
    text = _text((out / "report.html").read_text())
    for t in study["tasks"]:
        if t["error"] is None:
            for a in AGGREGATIONS:
                mark = "\N{CHECK MARK}" if t["correct"][a] else "\N{BALLOT X}"
                assert f"{mark} {t['labels'][a]}" in text
            assert f"{100 * t['target_top1_share']:.4g}" in text and f"{t['mean_target_score']:.4g}" in text
    assert "overall success (%)" not in text  # no negatives, no paper columns
    assert f"{len(study['confusions'])} wrong label(s)" in text
    for wrong in {c["label"] for c in study["confusions"]}:
        assert wrong in text
    assert "1 task(s) failed." in text and ERROR in text


def test_html_is_self_contained_with_embedded_figures(written):
    _, out, _ = written
    page = (out / "report.html").read_text()
    images = re.findall(r'<img src="(data:image/png;base64,[A-Za-z0-9+/=]+)"', page)
    assert len(images) == 2
    links = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', page)
    assert links and all(link.startswith(("data:", "#")) for link in links)
    assert "http://" not in page and "https://" not in page and "<script" not in page and "<link" not in page


def test_the_papers_figures_appear_with_negatives(tmp_path):
    study = make_study(paper=True)
    # run_study adds the failed negatives' tasks to the failures (they have no task entry)
    negative = {"object": "negative photos", "network": "resnet50", "views": 0, "render": 0, "error": "ImageDecodeError: x.jpg"}
    study["failures"].append(negative)
    write_study_report(study, tmp_path)
    text = _text((tmp_path / "report.html").read_text())
    assert "Tasks: 12, of which 1 failed (left out of every count). 1 other task(s) failed too" in text
    assert "2 task(s) failed." in text and "ImageDecodeError: x.jpg" in text
    assert "12 tasks, 1 failed (left out of the counts). 1 other task(s) failed too" in (tmp_path / "summary.md").read_text()
    assert "overall success (%)" in text and "view success (%)" in text
    assert "Negatives: photos bundled; models none; other objects yes" in text
    for t in study["tasks"]:
        if t["error"] is None:
            assert f"{100 * t['paper']['overall_success']:.4g}" in text
    objects = list(csv.DictReader(io.StringIO((tmp_path / "objects.csv").read_text())))
    ok = [r for r in objects if not r["error"]]
    assert all(float(r["view_success"]) == PAPER["view_success"] for r in ok)


def test_sections_and_study_without_stored_summaries():
    study = make_study(paper=True)
    sections = study_sections(study)
    assert all(isinstance(s, ReportSection) for s in sections)
    assert [s.title for s in sections] == [
        "Study kitchen-objects",
        "Accuracy",
        "View success per polar ring",
        "Results per object",
        "Confusions",
        "Failures",
    ]
    assert len(sections[1].images) == 1 and len(sections[2].images) == 1
    bare = make_study(paper=True, with_parts=False)
    assert study_parts(bare) == study_parts(study)
    assert [s.rows for s in study_sections(bare)] == [s.rows for s in sections]


def test_several_settings_get_one_accuracy_figure_each(tmp_path):
    study = make_study(settings=2)
    paths = write_study_report(study, tmp_path)
    names = {p.relative_to(tmp_path).as_posix() for p in paths}
    assert names == EXPECTED_FILES | {"figures/accuracy_views1_render0.png", "figures/accuracy_views1_render0.svg"}
    page = (tmp_path / "report.html").read_text()
    assert len(re.findall(r'<img src="data:image/png;base64,', page)) == 3
    assert "<th>views #</th>" in page and "<th>render #</th>" in page  # the setting columns appear when there are several
    # the ring table: network, views #, render #, polar, view success (%), views classified, objects
    ring = next(r for r in study["rings"] if (r["network"], r["views"], r["polar"]) == ("resnet50", 1, 90.0))
    cells = ["resnet50", "1", "0", "90", f"{100 * ring['view_success']:.4g}", str(ring["n_views"]), str(ring["n_objects"])]
    assert ring["n_views"] == 4 * 12 and ring["n_objects"] == 4
    wanted = "".join(rf"<td[^>]*>{re.escape(c)}</td>" for c in cells)
    assert any(re.fullmatch(wanted, r) for r in re.findall(r"<tr>(.*?)</tr>", page))


# ---------------------------------------------------------------------------------------------
# figures


def _errorbar_segments(display: StudyAccuracyDisplay, aggregation: str) -> np.ndarray:
    """(k, 2, 2) segments of one aggregation's error bars: [[x, low], [x, high]] each."""
    _, _, (bars,) = display.errorbars_[aggregation].lines
    return np.asarray(bars.get_segments())


def test_accuracy_error_bars_are_the_wilson_intervals():
    study = make_study()
    display = StudyAccuracyDisplay.from_study(study)
    assert [t.get_text().split("\n")[0] for t in display.ax_.get_xticklabels()] == [n for n, _ in NETWORKS]
    assert list(display.bars_) == AGGREGATIONS
    for a in AGGREGATIONS:
        rows = [s for s in study["summary"] if s["aggregation"] == a]
        bars = display.bars_[a].patches
        heights = [b.get_height() for b in bars]
        centres = [b.get_x() + b.get_width() / 2 for b in bars]
        segments = _errorbar_segments(display, a)
        assert segments.shape == (len(NETWORKS), 2, 2)
        for bar_h, x, seg, s in zip(heights, centres, segments, rows, strict=True):
            tasks = [t for t in study["tasks"] if t["network"] == s["network"] and t["error"] is None]
            k = sum(t["correct"][a] for t in tasks)
            ci = binomtest(k, len(tasks)).proportion_ci(confidence_level=0.95, method="wilson")
            assert bar_h == pytest.approx(k / len(tasks))
            np.testing.assert_allclose(seg[:, 0], [x, x])
            np.testing.assert_allclose(sorted(seg[:, 1]), [ci.low, ci.high], atol=1e-12)
    assert display.ax_.get_title().startswith("kitchen-objects")
    assert "n = 3" in display.ax_.get_xticklabels()[2].get_text()  # convnext_tiny: one failed task


def test_ring_lines_are_the_pooled_view_success():
    study = make_study()
    display = RingSuccessDisplay.from_study(study)
    assert list(display.lines_) == [n for n, _ in NETWORKS]
    for network, line in display.lines_.items():
        rings = [r for r in study["rings"] if r["network"] == network]
        np.testing.assert_array_equal(line.get_xdata(), [r["polar"] for r in rings])
        np.testing.assert_allclose(line.get_ydata(), [r["view_success"] for r in rings])
        np.testing.assert_array_equal(line.get_xdata(), POLARS)


def test_a_bar_per_network_with_data_only():
    study = make_study()
    for t in study["tasks"]:
        if t["network"] == "resnet50":
            t.update(error="boom", labels={}, correct={})
    study = {k: v for k, v in study.items() if k not in ("summary", "rings", "confusions", "failures")}
    display = StudyAccuracyDisplay.from_study(study)
    for a in AGGREGATIONS:
        assert len(display.bars_[a].patches) == 2 and _errorbar_segments(display, a).shape == (2, 2, 2)
    ring_labels = list(RingSuccessDisplay.from_study(study).lines_)
    assert ring_labels == ["efficientnet_lite0", "convnext_tiny"]


# ---------------------------------------------------------------------------------------------
# empty and failed studies


@pytest.mark.parametrize("kind", ["empty", "all failed"])
def test_a_study_without_results_still_writes_a_report(tmp_path, kind):
    study = make_study(with_parts=False)
    if kind == "empty":
        study["tasks"] = []
    else:
        for t in study["tasks"]:
            t.update(error=ERROR, labels={}, correct={}, target_top1_share=None, mean_target_score=None)
            t.update(top1_share_by_polar={}, n_views_by_polar={}, paper=None)
    before = copy.deepcopy(study)
    paths = write_study_report(study, tmp_path)
    assert study == before
    assert {p.relative_to(tmp_path).as_posix() for p in paths} == EXPECTED_FILES
    text = _text((tmp_path / "report.html").read_text())
    if kind == "empty":
        assert "The study has no tasks: there are no results." in text
        assert "No task failed." in text
    else:
        n = len(OBJECTS) * len(NETWORKS)
        assert f"All {n} tasks failed: there are no results" in text and f"{n} task(s) failed." in text
        assert "No task succeeded: there is no accuracy to show." in text
    assert "No task succeeded: there are no labels." in text
    assert "No task succeeded" in (tmp_path / "summary.md").read_text()
    display = StudyAccuracyDisplay.from_study(study)
    assert display.bars_ == {} and any("no successful tasks" in t.get_text() for t in display.ax_.texts)
    assert RingSuccessDisplay.from_study(study).lines_ == {}
    assert object_rows(study["tasks"], AGGREGATIONS) == study_parts(study)["objects"]


@pytest.mark.parametrize("module", ["viewvote.study.report", "viewvote.study.summary", "viewvote.study"])
def test_each_module_imports_first_in_a_fresh_interpreter(module):
    # importing the report before the study package must not run into an import cycle
    done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
