"""Smoke test of the app's soak test (``benchmarks/bench_soak.py``): its own code, a real server, a minute of load.

Three client threads (jobs, browsing, uploads) for 60 s against a real ``viewvote app`` subprocess
on 127.0.0.1 with a fresh store, sampled every second: the samples cover the idle phase, the load
and the cooldown with every role of the server's tree, every slope equals
:func:`scipy.stats.linregress` of the same samples, no request fails (a 429 of the full queue is
expected), every job finishes, and the server's process group is gone at the end. Nothing about
memory growth is asserted (a minute says nothing about it). Every process the test starts is
killed with its process group in a finalizer, whatever happens.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy import stats

BENCH = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_soak.py"

pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_soak", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # puts benchmarks/ on sys.path for its import of bench_app_load
    return module


def _check_fit(fit: dict, t_s: list[float], values: list[float]) -> None:
    """``fit`` (the benchmark's line, per minute) against scipy's least squares of the same points."""
    assert fit["n"] == len(values) and fit["range"] == pytest.approx(max(values) - min(values))
    if max(values) == min(values):  # a flat series (scipy's standard error is nan there)
        assert abs(fit["slope_per_min"]) < 1e-9 and fit["stderr_per_min"] < 1e-9 and fit["intercept"] == pytest.approx(values[0])
        return
    want = stats.linregress(np.asarray(t_s) / 60.0, values)
    assert fit["slope_per_min"] == pytest.approx(want.slope, rel=1e-6, abs=1e-9)
    assert fit["stderr_per_min"] == pytest.approx(want.stderr, rel=1e-6, abs=1e-9)
    assert fit["intercept"] == pytest.approx(want.intercept, rel=1e-6, abs=1e-9)


@pytest.mark.slow
def test_a_minute_of_soak(tmp_path: Path, started: list[subprocess.Popen[bytes]], monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _bench()
    monkeypatch.setattr(bench, "SCENE_EVERY", 2)  # a scene job and a scene upload within the minute
    monkeypatch.setitem(bench.PERIOD_S, "uploads", 15.0)  # 4 uploads: frying pan, scene, scan, scene
    start = time.monotonic()
    report = bench.run_soak(
        1.0, warmup_minutes=0.25, interval_s=1.0, cooldown_s=12.0, recovery_after_s=8.0, workdir=tmp_path, launched=started.append
    )
    elapsed = time.monotonic() - start
    (server,) = started  # the server, nothing else
    assert server.poll() is not None and bench.group_members(server.pid) == []
    shutdown = report["server"]
    assert shutdown["group_empty"] and shutdown["left_over"] == 0, shutdown  # (a slow stop is bench_app_load's test's to catch)
    assert shutdown["healthy_after_cooldown"] and shutdown["log_error_lines"] == 0, report["server_log_tail"]

    # the load: nothing failed, every kind of request was answered, every job finished
    load, requests = report["load"], report["load"]["requests"]
    assert 60 <= load["seconds"] < 60 + bench.JOB_TIMEOUT_S
    assert requests["failures"] == 0, requests["failure_kinds"]
    assert requests["total"] == requests["ok"] + requests["queue_full_429"]
    groups = ["page", "static", "api:models", "api:model-preview", "api:upload", "api:scene-upload", "api:job-submit"]
    groups += ["api:job-poll", "api:job-result", "api:run-images", "api:scene-submit", "api:scene-result", "api:studies"]
    for group in groups:
        assert requests["groups"].get(group, {}).get("count", 0) > 0, f"no successful {group} request"
    assert load["job_failures"] == [] and load["jobs"].get("classify done", 0) >= 1 and load["jobs"].get("scene done", 0) >= 1
    assert load["uploads"] == {"model": 2, "scene": 2}

    # the samples: every second, from before the load to the end of the cooldown, every role in each
    samples = report["samples"]
    t = [s["t_s"] for s in samples]
    assert t == sorted(t) and 0.9 <= float(np.median(np.diff(t))) <= 2.0
    phases = [s["phase"] for s in samples]
    assert list(dict.fromkeys(phases)) == ["start", "idle", "warmup", "load", "cooldown"]
    assert phases.count("idle") >= 8 and phases.count("cooldown") >= 9
    loaded = [s["t_s"] for s in samples if s["phase"] in ("warmup", "load")]
    assert loaded[0] <= 2.0 and loaded[-1] >= load["seconds"] - 2.0 and len(loaded) >= 0.8 * load["seconds"]
    for s in samples[phases.index("idle") :]:
        assert {"server", "job worker", "resource tracker"} <= set(s["rss_mb"]), s
        assert s["rss_mb"]["server"] > 20 and s["fds"]["server"] > 3 and s["threads"]["server"] >= 1
        assert s["processes"]["server"] == 1 and s["store_mb"] > 0
    assert samples[-1]["uploads_mb"] > samples[phases.index("idle")]["uploads_mb"] and samples[-1]["predictions_mb"] > 0

    # the slopes: the benchmark's lines equal scipy's over the same window
    fits = report["slopes"]
    assert fits["window_s"] == [15.0, load["seconds"]]
    window = [s for s in samples if 15.0 <= s["t_s"] <= load["seconds"]]
    assert fits["samples"] == len(window) >= 30
    for metric in ("rss_mb", "fds", "threads"):
        assert {"server", "job worker", "resource tracker"} <= set(fits[metric])
        for role, fit in fits[metric].items():
            kept = [s for s in window if role in s[metric]]
            _check_fit(fit, [s["t_s"] for s in kept], [s[metric][role] for s in kept])
    for metric in ("store_mb", "predictions_mb", "uploads_mb"):
        _check_fit(fits[metric], [s["t_s"] for s in window], [s[metric] for s in window])

    # the verdicts and the memory points are read from the same numbers
    verdicts, memory = report["verdicts"], report["memory"]
    assert verdicts["rss server"]["slope_per_min"] == fits["rss_mb"]["server"]["slope_per_min"]
    assert verdicts["fds server"]["range"] == fits["fds"]["server"]["range"]
    idle = [s["rss_mb"]["server"] for s in samples if s["phase"] == "idle"]
    assert memory["idle_mb"] == pytest.approx(float(np.median(idle)))
    assert memory["peak_mb"] == max(s["rss_mb"]["server"] for s in samples if s["phase"] in ("warmup", "load"))
    assert 8.0 <= memory["after_sample_s"] <= 10.5
    assert verdicts["rss server recovery"]["ratio"] == pytest.approx(memory["after_mb"] / memory["idle_mb"])
    assert all(v["pass"] in (True, False) for v in verdicts.values() if v["issue_target"])

    out = tmp_path / "soak.json"
    bench.write_json_atomic(out, report)
    assert json.loads(out.read_text())["slopes"] == json.loads(json.dumps(fits))
    text = bench.summary(report)
    assert "| rss_mb (MB) | server |" in text and "**0 failures**" in text
    assert elapsed < 240, f"the smoke test took {elapsed:.0f} s"


def test_fit_line_is_least_squares_per_minute() -> None:
    """A noisy line of 2 units a minute; too few points or no time spread give no slope."""
    bench = _bench()
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 600.0, 5.0)
    y = 100.0 + 2.0 * t / 60.0 + rng.normal(0, 0.5, len(t))
    fit = bench.fit_line(t, y)
    _check_fit(fit, list(t), list(y))
    assert abs(fit["slope_per_min"] - 2.0) < 3 * fit["stderr_per_min"]
    assert bench.fit_line([0.0, 1.0], [1.0, 2.0])["slope_per_min"] is None
    assert bench.fit_line([5.0, 5.0, 5.0], [1.0, 2.0, 3.0])["slope_per_min"] is None
    assert bench.fit_line([], [])["n"] == 0
