"""Run the atheris harnesses for a while each and write ``benchmarks/results/fuzz.json``.

    python fuzz/run.py --minutes 3                      # every target, 3 minutes each
    python fuzz/run.py --minutes 10 --target model3d    # one target

Each target runs in a subprocess (``fuzz/fuzz_<target>.py``) seeded from ``fuzz/corpus/<target>/``
(read only: what libFuzzer adds goes to a work folder) and ``fuzz/regressions/<target>/``, under
libFuzzer's ``-rss_limit_mb``, ``-timeout`` and ``-max_len``. When an input crashes, hangs or
runs out of memory, it is copied to ``<work>/<target>/crashes/`` and the fuzzer restarts until
its time is spent. Once fixed, keep it as a regression case in ``fuzz/regressions/<target>/``:
``tests/test_fuzz_regressions.py`` replays every file there.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

TARGETS = ("pointcloud", "model3d", "uploads", "spec", "sh3f")
MAX_LEN = {"pointcloud": 64 << 10, "model3d": 64 << 10, "uploads": 64 << 10, "spec": 16 << 10, "sh3f": 64 << 10}
RSS_LIMIT_MB = 4096
TIMEOUT_S = 20
_EXECS = re.compile(r"^#(\d+)\s", re.MULTILINE)
_FINAL_EXECS = re.compile(r"stat::number_of_executed_units:\s*(\d+)")
_ARTIFACT = re.compile(r"Test unit written to (\S+)")


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []


def fuzz_target(target: str, seconds: float, work: Path) -> dict[str, object]:
    """Fuzz one target for ``seconds``; returns its row of ``fuzz.json``."""
    corpus, crashes = work / target / "corpus", work / target / "crashes"
    corpus.mkdir(parents=True, exist_ok=True)
    crashes.mkdir(parents=True, exist_ok=True)
    seeds = [HERE / "corpus" / target, HERE / "regressions" / target]
    before = sum(len(_files(s)) for s in seeds)
    executions, runs = 0, 0
    found: list[str] = []
    slow: list[str] = []
    log_path = work / target / "fuzz.log"
    start = time.monotonic()
    with open(log_path, "w") as log:
        while (left := seconds - (time.monotonic() - start)) > 5:
            runs += 1
            command = [
                sys.executable,
                str(HERE / f"fuzz_{target}.py"),
                str(corpus),
                *(str(s) for s in seeds if s.is_dir()),
                f"-max_total_time={int(left)}",
                f"-rss_limit_mb={RSS_LIMIT_MB}",
                f"-timeout={TIMEOUT_S}",
                f"-max_len={MAX_LEN[target]}",
                f"-artifact_prefix={crashes}/",
                "-print_final_stats=1",
                "-print_pcs=0",
            ]
            result = subprocess.run(
                command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace", cwd=ROOT
            )
            log.write(result.stdout)
            final = _FINAL_EXECS.findall(result.stdout)
            progress = _EXECS.findall(result.stdout)
            executions += int(final[-1]) if final else int(progress[-1]) if progress else 0
            artifacts = [Path(p) for p in _ARTIFACT.findall(result.stdout)]
            slow += [a.name for a in artifacts if a.name.startswith("slow-unit-")]
            new = [a for a in artifacts if a.name.startswith(("crash-", "timeout-", "oom-", "leak-"))]
            found += [str(p.relative_to(work)) if p.is_relative_to(work) else str(p) for p in new]
            if result.returncode == 0 or not new:
                if result.returncode != 0 and not new:
                    print(f"{target}: the fuzzer stopped with status {result.returncode}; see {log_path}", file=sys.stderr)
                break
            print(f"{target}: found {new[-1].name}; restarting", file=sys.stderr)
    elapsed = time.monotonic() - start
    after = len(_files(corpus)) + before
    return {
        "seconds": round(elapsed, 1),
        "executions": executions,
        "exec_per_s": round(executions / elapsed, 1) if elapsed else 0.0,
        "corpus_before": before,
        "corpus_after": after,
        "crashes": len(found),
        "crash_files": found,
        "slow_units": slow,
        "fuzzer_runs": runs,
        "minutes_asked": round(seconds / 60, 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=3.0, help="minutes per target (default 3)")
    parser.add_argument("--target", action="append", choices=TARGETS, help="a target to run (repeatable; default all)")
    parser.add_argument(
        "--work", type=Path, default=None, help="folder for the grown corpora, logs and crashes (default: a temporary one)"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fuzz.json")
    args = parser.parse_args(argv)
    from viewvote._files import write_json_atomic

    work = args.work or Path(tempfile.mkdtemp(prefix="viewvote-fuzz-run-"))
    targets = args.target or list(TARGETS)
    results: dict[str, object] = {}
    if args.out.is_file() and args.target:  # a partial run keeps the other targets' rows
        results = json.loads(args.out.read_text()).get("targets", {})
    for target in targets:
        print(f"{target}: fuzzing for {args.minutes:g} min (work folder {work / target})", file=sys.stderr)
        results[target] = fuzz_target(target, args.minutes * 60, work)
        print(f"{target}: {json.dumps(results[target])}", file=sys.stderr)
    from importlib.metadata import version

    write_json_atomic(
        args.out,
        {
            "command": "python fuzz/run.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "atheris": version("atheris"),
            "python": sys.version.split()[0],
            "cpus": os.cpu_count(),
            "limits": {"rss_limit_mb": RSS_LIMIT_MB, "timeout_s": TIMEOUT_S, "max_len": MAX_LEN},
            "targets": results,
        },
    )
    if args.work is None and not any(r["crashes"] for r in results.values() if isinstance(r, dict)):  # type: ignore[index]
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
