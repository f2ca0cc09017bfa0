"""Networks you bring: the real EfficientNet-Lite0 in every model-card format against the built-in entry.

Exports Lite0 to ONNX, TorchScript, OpenVINO IR, a timm folder, TFLite and Keras (the exporters of
``tests/card_files.py``, ``tests/export_tflite.py``, ``tests/export_keras.py``), writes a card beside
each, and measures on the bundled scan (420 views):

- the label and every view's top-1 against the built-in entry (``--runtime torch``), and the
  largest probability difference;
- the runtime ``auto`` picks for the file and the in-process classify time;
- start-up: a fresh process building the network on a warm cache (built-in vs card);
- whole commands, ``viewvote classify SCAN --network CARD`` against ``--network efficientnet_lite0``,
  run in turn (A B A B ...), medians and the median of the pairwise differences.

Writes ``benchmarks/results/cards.json``::

    python benchmarks/bench_cards.py [--runs 5]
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the exporters the tests use

from card_files import export_all, lite0_module  # noqa: E402

from viewvote import classify_model  # noqa: E402
from viewvote._files import write_json_atomic  # noqa: E402
from viewvote.model.examples import get_example  # noqa: E402
from viewvote.networks import get_network  # noqa: E402
from viewvote.settings import use_passive_openmp  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "cards.json"
VIEWVOTE = Path(sys.executable).parent / "viewvote"


def start_up(network: str) -> float:
    """Seconds a fresh process takes to import viewvote and build ``network`` (warm caches)."""
    code = (
        "import time; t = time.perf_counter(); from viewvote.networks import get_network; "
        f"get_network({network!r}); print(time.perf_counter() - t)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=os.environ)
    return float(out.stdout.strip().splitlines()[-1])


def command_seconds(scan: Path, network: str) -> float:
    start = time.perf_counter()
    subprocess.run([str(VIEWVOTE), "classify", str(scan), "--network", network, "-q"], check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="runs of each command and of each start-up (default 5)")
    args = parser.parse_args()
    use_passive_openmp()
    example = get_example()
    scan = example.path
    with tempfile.TemporaryDirectory(prefix="viewvote-cards-") as tmp:
        folder = Path(tmp)
        started = time.perf_counter()
        cards = export_all(lite0_module(), folder)
        export_s = time.perf_counter() - started
        built_in = classify_model(scan, network="efficientnet_lite0", up=example.up, runtime="torch")
        reference = built_in.predictions.probabilities.astype("float64")
        top1 = reference.argmax(axis=1)
        formats: dict[str, dict[str, object]] = {}
        for fmt, card in cards.items():
            classify_model(scan, network=str(card), up=example.up)  # first use: auto measures, exports are made
            start = time.perf_counter()
            result = classify_model(scan, network=str(card), up=example.up)
            seconds = time.perf_counter() - start
            probabilities = result.predictions.probabilities.astype("float64")
            formats[fmt] = {
                "card": card.name,
                "label": result.label,
                "built_in_label": built_in.label,
                "same_label": result.label == built_in.label,
                "view_top1_agreement": float((probabilities.argmax(axis=1) == top1).mean()),
                "max_abs_prob_diff": float(abs(probabilities - reference).max()),
                "runtime": get_network(str(card)).runtime,
                "classify_in_process_s": round(seconds, 3),
                "start_up_s": [round(start_up(str(card)), 3) for _ in range(args.runs)],
            }
            print(fmt, json.dumps(formats[fmt]))
        built_in_start = [round(start_up("efficientnet_lite0"), 3) for _ in range(args.runs)]
        pairs = []
        for _ in range(args.runs):  # in turn, so a drift of the machine's speed hits both
            card_s = command_seconds(scan, str(cards["onnx"]))
            zoo_s = command_seconds(scan, "efficientnet_lite0")
            pairs.append((card_s, zoo_s))
        record = {
            "machine": os.uname().nodename,
            "cores": os.cpu_count(),
            "scan": str(scan),
            "views": len(top1),
            "export_all_s": round(export_s, 1),
            "formats": formats,
            "start_up_s": {
                "efficientnet_lite0": statistics.median(built_in_start),
                **{fmt: statistics.median(row["start_up_s"]) for fmt, row in formats.items()},  # type: ignore[arg-type]
            },
            "command_s": {
                "card_onnx_median": round(statistics.median(p[0] for p in pairs), 3),
                "efficientnet_lite0_median": round(statistics.median(p[1] for p in pairs), 3),
                "median_difference": round(statistics.median(p[0] - p[1] for p in pairs), 3),
                "pairs": pairs,
            },
        }
    write_json_atomic(RESULTS, record)
    print(json.dumps({k: record[k] for k in ("start_up_s", "command_s")}, indent=2))
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
