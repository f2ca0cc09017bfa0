"""The tidy step (issue 24) changes no behaviour and costs no time: this tree against a revision before it, side by side.

Both trees run with this environment's Python; the earlier one is checked out with ``git worktree`` into a
temporary folder and put first on ``PYTHONPATH``. Each round runs every command once in each tree, in turn,
so that a busy machine slows both alike; the summary gives the medians and the ratio this / before. The
answers must be the same: the label and the seven aggregations of the bundled frying pan, and the views an
early-stopping run uses.

Run::

    python benchmarks/bench_tidy.py --before 15f5870 --rounds 5   # -> benchmarks/results/tidy.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "tidy.json"

IN_PROCESS = """
import json, time
from viewvote import classify_model
from viewvote.model.examples import get_example
path = get_example("frying_pan").path
classify_model(path)  # warm: the network, the runtime choice and the OpenGL context
start = time.perf_counter()
result = classify_model(path)
print(json.dumps({"seconds": time.perf_counter() - start, "label": result.label,
                  "aggregations": {k: v.label for k, v in result.aggregations.items()},
                  "render_classify_s": result.timings["render_classify_s"]}))
"""

EARLY_STOP = """
import json
from viewvote import classify_until_confident
from viewvote.model.examples import get_example
result = classify_until_confident(get_example("frying_pan").path)
print(json.dumps({"label": result.label, "stopped_after": result.views["stopped_after"]}))
"""


def _frypan() -> str:
    from viewvote.model.examples import get_example

    return os.fspath(get_example("frying_pan").path)


def _commands() -> dict[str, list[str]]:
    python = sys.executable
    return {
        "import viewvote": [python, "-c", "import viewvote"],
        "viewvote --help": [python, "-m", "viewvote", "--help"],
        "viewvote classify (420 views, command)": [python, "-m", "viewvote", "classify", _frypan(), "-q"],
        "classify_model (420 views, in process)": [python, "-c", IN_PROCESS],
        "classify_until_confident": [python, "-c", EARLY_STOP],
    }


def _run(command: list[str], tree: Path, cwd: Path) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": os.fspath(tree)}
    start = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if done.returncode:
        raise SystemExit(f"{' '.join(command[:4])} failed in {tree}: {done.stderr.strip().splitlines()[-1:]}")
    return seconds, done.stdout


def _answer(name: str, stdout: str) -> object:
    """What must not change between the trees (None for commands that only take time)."""
    if name.startswith("classify_"):
        data = json.loads(stdout.strip().splitlines()[-1])
        return {k: v for k, v in data.items() if k not in ("seconds", "render_classify_s")}
    if name.startswith("viewvote classify"):
        return stdout.strip().splitlines()[0]  # the summary line: label and votes
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default="15f5870", help="the revision before the tidy step")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    commands = _commands()
    with tempfile.TemporaryDirectory(prefix="viewvote-before-") as tmp:
        before = Path(tmp) / "tree"
        subprocess.run(["git", "-C", os.fspath(ROOT), "worktree", "add", "--detach", os.fspath(before), args.before], check=True)
        try:
            trees = {"before": before, "this": ROOT}
            seconds: dict[str, dict[str, list[float]]] = {name: {t: [] for t in trees} for name in commands}
            in_process: dict[str, list[float]] = {t: [] for t in trees}
            answers: dict[str, dict[str, object]] = {name: {} for name in commands}
            work = Path(tmp) / "cwd"
            work.mkdir()
            for round_ in range(args.rounds):
                for name, command in commands.items():
                    order = list(trees.items()) if round_ % 2 == 0 else list(reversed(trees.items()))
                    for label, tree in order:
                        took, stdout = _run(command, tree, work)
                        seconds[name][label].append(took)
                        answers[name][label] = _answer(name, stdout)
                        if name.startswith("classify_model"):
                            in_process[label].append(json.loads(stdout.strip().splitlines()[-1])["seconds"])
                print(f"round {round_ + 1}/{args.rounds} done", flush=True)
        finally:
            subprocess.run(["git", "-C", os.fspath(ROOT), "worktree", "remove", "--force", os.fspath(before)], check=False)
    rows = []
    for name in commands:
        med = {t: statistics.median(v) for t, v in seconds[name].items()}
        rows.append({"command": name, "before_s": med["before"], "this_s": med["this"], "ratio": med["this"] / med["before"]})
    rows.append(
        {
            "command": "classify_model, the second call (in process, timed inside)",
            "before_s": statistics.median(in_process["before"]),
            "this_s": statistics.median(in_process["this"]),
            "ratio": statistics.median(in_process["this"]) / statistics.median(in_process["before"]),
        }
    )
    same = {name: a["before"] == a["this"] for name, a in answers.items() if a.get("this") is not None}
    result = {
        "before": args.before,
        "rounds": args.rounds,
        "machine": f"{os.cpu_count()} cores",
        "rows": rows,
        "same_answers": same,
        "answers": {name: a["this"] for name, a in answers.items() if a.get("this") is not None},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(result, indent=2) + "\n")
    tmp_out.replace(args.out)
    for row in rows:
        print(f"{row['command']:60s} before {row['before_s']:6.2f} s  this {row['this_s']:6.2f} s  ratio {row['ratio']:.2f}")
    print("same answers:", same)
    if not all(same.values()):
        raise SystemExit("the answers differ between the trees")


if __name__ == "__main__":
    main()
