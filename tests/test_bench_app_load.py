"""Smoke test of the app's load benchmark (``benchmarks/bench_app_load.py``): its own code, a real server, locust.

Three locust users (one browsing, one submitting and following jobs, one uploading) for 10 s
against a real ``viewvote app`` subprocess on 127.0.0.1 with a fresh store: no request fails, every
accepted job finishes, none is lost or stuck, and the jobs ran one at a time in submission order.
Nothing about speed is asserted. Locust (gevent, which monkey-patches) runs in its own process and
is never imported here; every process the benchmark starts is killed with its process group in a
finalizer, whatever happens.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import time
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_app_load.py"

if importlib.util.find_spec("locust") is None:  # find_spec only: importing locust would monkey-patch this process
    pytest.skip("locust is not installed (the [test] or [load] extra)", allow_module_level=True)
pytest.importorskip("fastapi", reason="the app extra (fastapi, uvicorn) is not installed")


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_app_load", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_three_users_for_ten_seconds(tmp_path: Path, started: list[subprocess.Popen[bytes]]) -> None:
    bench = _bench()
    start = time.monotonic()
    report = bench.run_benchmark(
        [3],
        10,
        large_upload_mb=0,
        workdir=tmp_path,
        stop_timeout=5,
        drain_timeout=25,
        warmup_timeout=40,
        settle_s=15,
        launched=started.append,
    )
    elapsed = time.monotonic() - start
    assert len(started) == 2  # the server and locust, nothing else
    for process in started:  # each stopped by the benchmark itself, its group empty
        assert process.poll() is not None
        assert bench.group_members(process.pid) == []

    (run,) = report["runs"]
    requests, jobs = run["requests"], run["jobs"]
    assert requests["failures"] == 0, requests["failure_kinds"]
    assert requests["total"] == requests["ok"] + requests["queue_full_429"]
    assert run["locust"]["totals"] == {"requests": requests["total"], "failures": 0}
    for group in ("page", "static", "api:models", "api:networks", "api:runs", "api:job-submit", "api:upload"):
        assert requests["groups"].get(group, {}).get("count", 0) > 0, f"no successful {group} request"
    assert requests["groups"]["api:run-images"]["count"] > 0 or requests["groups"]["api:job-result"]["count"] > 0

    assert jobs["accepted"] >= 1
    assert jobs["lost"] == [] and jobs["stuck"] == [] and jobs["unacknowledged"] == [], jobs
    assert jobs["status_counts"] == {"done": jobs["accepted"]}
    assert jobs["server_jobs"] == jobs["accepted"] + jobs["warmup_jobs"]
    fifo = jobs["fifo"]
    assert fifo["in_order"] and fifo["start_order_inversions"] == 0 and fifo["finish_order_inversions"] == 0, fifo
    assert fifo["overlapping_runs"] == 0, fifo  # one job at a time
    assert sum(u["accepted"] for u in jobs["per_user"].values()) == jobs["accepted"]
    assert sum(u["done"] for u in jobs["per_user"].values()) == jobs["accepted"]
    assert jobs["wait_s"]["min"] >= 0

    memory = run["memory"]["whole_run"]
    assert memory["samples"] > 10 and memory["by_role"]["server"]["peak_rss_mib"] > 0
    assert "job worker" in memory["by_role"] and "model helper" in memory["by_role"]
    # The server holds metadata only: uploads are read, previews built and zoos imported in the helpers.
    assert memory["by_role"]["server"]["peak_rss_mib"] < bench.SERVER_RSS_BOUND_MIB, memory["by_role"]
    assert memory["by_role"]["model helper"]["peak_rss_mib"] > memory["by_role"]["server"]["peak_rss_mib"]
    settled = run["memory"]
    assert settled["server_settled_rss_mib"] <= (1 + bench.SETTLED_WITHIN) * settled["server_idle_rss_mib"], settled
    server = run["server"]
    assert server["healthy_after_load"] and not server["killed"] and server["left_over"] == 0, server

    out = tmp_path / "app_load.json"
    bench.write_json_atomic(out, report)
    assert json.loads(out.read_text())["runs"][0]["users"] == 3
    assert "3 users, 10 s" in bench.summary(report)
    assert elapsed < 150, f"the smoke test took {elapsed:.0f} s"


def test_job_checks_catch_disorder_and_loss() -> None:
    """The checks themselves: a job that started before an earlier one, a lost one, a stuck one, a 429."""
    bench = _bench()

    def job(job_id: str, created: float, started: float | None, finished: float | None, status: str = "done") -> dict:
        return {"id": job_id, "created": created, "started": started, "finished": finished, "status": status}

    server = [job("w", 0, 0, 1), job("a", 1, 3, 4), job("b", 2, 1, 2.5), job("c", 3, 4, None, "running")]
    records = [
        {"type": "job", "id": i, "user": u, "t": t, "t_accepted": t}
        for i, u, t in (("a", 1, 1), ("b", 2, 2), ("c", 1, 3), ("z", 2, 4))
    ]
    records.append({"type": "job_refused", "user": 2, "t": 5})
    stats = bench.job_stats(records, server, {"w"}, set())
    assert stats["fifo"]["start_order_inversions"] == 1 and not stats["fifo"]["in_order"]
    assert stats["lost"] == ["z"] and stats["stuck"] == ["c"] and stats["unacknowledged"] == []
    assert stats["per_user"]["2"] == {
        "accepted": 2,
        "refused_429": 1,
        "done": 1,
        "failed": 0,
        "submitted": 3,
        "wait_s_mean": -1.0,
        "wait_s_max": -1.0,
    }
    in_order = [job("a", 1, 1, 2), job("b", 2, 2, 3)]
    assert bench.job_stats([], in_order, set(), set())["fifo"] == {
        "start_order_inversions": 0,
        "finish_order_inversions": 0,
        "overlapping_runs": 0,
        "client_accept_order_inversions": 0,
        "in_order": True,
    }
