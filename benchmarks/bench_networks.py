"""Benchmark of the inference runtimes: images/s per network, runtime and batch size.

Run ``python benchmarks/bench_networks.py`` (``--quick`` for a short check). For each of
EfficientNet-Lite0 (real weights), ResNet50, MobileNetV2, InceptionV3 and DenseNet121
(torchvision architectures with seeded random weights: speed does not depend on the values)
it measures, in one run and side by side:

* the naive loop: one image per forward pass, torch eager, no channels-last, only
  ``torch.no_grad`` (the way a per-view tool calls a Keras model), in every round;
* ``torch``, ``onnx``, ``openvino`` (fp32) and ``openvino-bf16`` at batch 1, 8 and 32;
* what ``auto`` picks (its own timing at batch 8, :func:`viewvote.networks.runtimes.pick_runtime`);
  its row repeats the measured numbers of the runtime it picked;
* this machine's fp32 GEMM peak (a 4096 x 4096 torch matmul, best of 3; bf16 too) and each
  network's achieved GFLOP/s from its FLOP count (``torch.utils.flop_counter``: convolutions
  and matrix products, 2 FLOPs per multiply-add).

For each network and batch size all runners are timed in turns (one warm-up each, then rounds
of one run per runner; fewer rounds for slow configurations), so that a change of load hits
them alike; the table shows the best of the rounds, the JSON the median too. ``x naive`` is a
ratio within the same rounds: a runtime's rate over the naive loop's. The GEMM peak is the
highest of samples taken before and after every network (all are in the JSON). Shared
machines are noisy: compare the ratios within one run. It writes
``benchmarks/results/networks.json`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from viewvote import settings
from viewvote.networks import (
    IMAGENET_1K,
    NetworkSpec,
    Preprocessing,
    Weights,
    get_network_spec,
    runtimes,
)

settings.use_passive_openmp()  # before torch is imported (viewvote.networks does not import it)

import torch  # noqa: E402  (after the OpenMP wait policy is set)

RESULTS = Path(__file__).parent / "results"
RUNTIMES = tuple(r for r in settings.RUNTIMES if r != "auto")
BATCHES = (1, 8, 32)


@dataclass(frozen=True)
class Budget:
    """How long to time one configuration: ``min_runs`` after a warm-up, more while under ``seconds``."""

    min_runs: int = 3
    seconds: float = 1.5
    max_runs: int = 10


# --------------------------------------------------------------------------------------- networks


def torchvision_spec(name: str, size: int, crop_pct: float = 0.875) -> NetworkSpec:
    """A spec for a torchvision architecture with seeded random weights (speed only)."""
    import torchvision

    def build(weights_path: str | None = None, **options: Any) -> torch.nn.Module:
        torch.manual_seed(0)
        kwargs = {"aux_logits": True, "init_weights": False} if name == "inception_v3" else {}
        return getattr(torchvision.models, name)(weights=None, **kwargs).eval()

    return NetworkSpec(
        name=f"bench_{name}",
        display_name=name,
        source="torchvision (random weights)",
        preprocessing=Preprocessing(size, crop_pct, "bilinear"),
        classes=IMAGENET_1K,
        num_params=0,
        dataset="none",
        weights=Weights("random-seed0"),
        build=build,
    )


def benchmark_specs(names: list[str]) -> dict[str, NetworkSpec]:
    """The benchmark's networks: the registry's EfficientNet-Lite0, torchvision for the others."""
    table: dict[str, Callable[[], NetworkSpec]] = {
        "efficientnet_lite0": lambda: get_network_spec("efficientnet_lite0"),
        "resnet50": lambda: torchvision_spec("resnet50", 224),
        "mobilenet_v2": lambda: torchvision_spec("mobilenet_v2", 224),
        "inception_v3": lambda: torchvision_spec("inception_v3", 299),
        "densenet121": lambda: torchvision_spec("densenet121", 224),
    }
    return {name: table[name]() for name in names}


def flops_per_image(module: torch.nn.Module, size: int) -> float:
    """FLOPs of one forward pass at batch 1 (convolutions and matmuls; 2 per multiply-add)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        module(torch.zeros(1, 3, size, size))
    return float(counter.get_total_flops())


# --------------------------------------------------------------------------------------- timing


def gemm_peak(n: int, dtype: torch.dtype, repeats: int = 3) -> float:
    """GFLOP/s of an n x n x n torch matmul (best of ``repeats`` after a warm-up)."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    torch.matmul(a, b)
    best = min(_timed(lambda: torch.matmul(a, b)) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def sample_gemm(gemm: dict[str, Any], log: Callable[[str], None]) -> None:
    """Add one fp32 and one bf16 GEMM measurement; the peaks are the highest samples (load varies)."""
    gemm["fp32_samples"].append(round(gemm_peak(gemm["n"], torch.float32), 1))
    gemm["bf16_samples"].append(round(gemm_peak(gemm["n"], torch.bfloat16), 1))
    gemm["fp32_gflops"], gemm["bf16_gflops"] = max(gemm["fp32_samples"]), max(gemm["bf16_samples"])
    log(f"GEMM fp32 {gemm['fp32_samples'][-1]:.0f} GFLOP/s, bf16 {gemm['bf16_samples'][-1]:.0f}")


def _timed(fn: Callable[[], Any]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def images_for(size: int, n: int) -> np.ndarray:
    """``n`` deterministic (S, S, 3) uint8 network inputs."""
    return np.resize(runtimes.validation_images(size), (n, size, size, 3))


class NaiveLoop:
    """One image per forward pass, torch eager: contiguous layout, ``no_grad`` only (a copy of the module)."""

    runtime = "naive loop"

    def __init__(self, module: torch.nn.Module, preprocessing: Preprocessing) -> None:
        self.module = copy.deepcopy(module).to(memory_format=torch.contiguous_format).eval()
        self.preprocessing = preprocessing

    def predict(self, images: np.ndarray) -> np.ndarray:
        out = []
        for image in images:
            x = torch.from_numpy(self.preprocessing.normalise(image[None]))
            with torch.no_grad():
                out.append(torch.softmax(self.module(x), dim=1).numpy())
        return np.concatenate(out)


def build_runners(
    module: torch.nn.Module, spec: NetworkSpec, cache: Path, runtime_names: tuple[str, ...], log: Callable[[str], None]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The naive loop and one runner per runtime (exported, validated and cached); failures are reported."""
    runners: dict[str, Any] = {"naive": NaiveLoop(module, spec.preprocessing)}
    info: dict[str, Any] = {"build_s": {}, "validation": {}, "errors": {}}
    for runtime in ordered(runtime_names):  # torch last: its runner makes the module channels-last in place
        start = time.perf_counter()
        try:
            runners[runtime] = runtimes.make_runner(module, spec, runtime, "cpu", cache_dir=cache)
        except Exception as exc:
            info["errors"][runtime] = str(exc)
            log(f"{spec.name}: {runtime} failed: {exc}")
            continue
        info["build_s"][runtime] = round(time.perf_counter() - start, 2)
        info["validation"][runtime] = getattr(runners[runtime], "validation", None)
    return runners, info


def round_robin(runners: dict[str, Any], images: np.ndarray, budget: Budget) -> dict[str, dict[str, float]]:
    """Images/s of each runner on ``images``, timed in turns so that load changes hit all alike.

    One warm-up each, then rounds of one timed run per runner: at least ``min_runs`` rounds,
    more while the batch's time budget (``seconds`` per runner) lasts. Best and median rates.
    """
    for runner in runners.values():
        runner.predict(images)
    times: dict[str, list[float]] = {name: [] for name in runners}
    start = time.perf_counter()
    rounds = 0
    while rounds < budget.min_runs or (time.perf_counter() - start < budget.seconds * len(runners) and rounds < budget.max_runs):
        for name, runner in runners.items():
            t = time.perf_counter()
            runner.predict(images)
            times[name].append(time.perf_counter() - t)
        rounds += 1
    n = len(images)
    return {
        name: {"images_per_s": n / min(ts), "median_images_per_s": n / statistics.median(ts), "runs": len(ts)}
        for name, ts in times.items()
    }


# --------------------------------------------------------------------------------------- one network


def bench_network(
    spec: NetworkSpec,
    cache: Path,
    batches: tuple[int, ...],
    runtime_names: tuple[str, ...],
    budget: Budget,
    log: Callable[[str], None],
) -> dict[str, Any]:
    """Each runtime at each batch size side by side with the naive loop, and ``auto``'s pick.

    The naive loop takes part in every batch size's rounds (it still runs one image per
    call), so each runtime's speed-up is a ratio of two rates measured in the same turns.
    """
    module = spec.build(None).eval()
    size = spec.input_size
    result: dict[str, Any] = {"input_size": size, "flops_per_image": flops_per_image(module, size)}
    runners, info = build_runners(module, spec, cache, runtime_names, log)
    result.update(info)
    result["runtimes"] = {name: {} for name in runners if name != "naive"}
    result["naive"] = {}
    for batch in batches:
        runs = budget.min_runs if batch < 32 else max(1, budget.min_runs - 1)
        rates = round_robin(runners, images_for(size, batch), Budget(runs, budget.seconds, budget.max_runs))
        for name, rate in rates.items():
            (result["naive"] if name == "naive" else result["runtimes"][name])[str(batch)] = rate
        log(f"{spec.name} batch {batch}: " + ", ".join(f"{k} {v['images_per_s']:.1f}" for k, v in rates.items()))
    del runners
    start = time.perf_counter()
    auto = runtimes.make_runner(module, spec, "auto", "cpu", cache_dir=cache)
    result["auto"] = {"choice": auto.runtime, "record": auto.auto, "pick_s": round(time.perf_counter() - start, 2)}
    if auto.runtime not in result["runtimes"]:  # not measured above (--runtimes left it out)
        result["runtimes"][auto.runtime] = {
            str(b): round_robin({"auto": auto}, images_for(size, b), budget)["auto"] for b in batches
        }
    log(f"{spec.name}: auto picked {auto.runtime} (its timing at batch {runtimes.AUTO_BATCH}: {auto.auto['images_per_s']})")
    return result


def ordered(runtime_names: tuple[str, ...]) -> tuple[str, ...]:
    """Runtimes in build order: exported ones first, torch last."""
    return tuple(sorted(runtime_names, key=lambda r: r == "torch"))


# --------------------------------------------------------------------------------------- report


def speedup(net: dict[str, Any], runtime: str) -> tuple[float, str]:
    """A runtime's best ratio to the naive loop measured in the same rounds, and its batch size."""
    ratios = {b: r["images_per_s"] / net["naive"][b]["images_per_s"] for b, r in net["runtimes"][runtime].items()}
    batch = max(ratios, key=ratios.get)
    return ratios[batch], batch


def summarise(report: dict[str, Any]) -> dict[str, Any]:
    """Goals: ``auto``'s pick vs. the naive loop, and each network's share of the fp32 GEMM peak."""
    peak = report["gemm"]["fp32_gflops"]
    goals: dict[str, Any] = {"auto_vs_naive": {}, "fp32_peak_share": {}}
    for name, net in report["networks"].items():
        goals["auto_vs_naive"][name] = round(speedup(net, net["auto"]["choice"])[0], 2)
        fp32 = [r["images_per_s"] for rt, rows in net["runtimes"].items() if rt != "openvino-bf16" for r in rows.values()]
        goals["fp32_peak_share"][name] = round(max(fp32) * net["flops_per_image"] / 1e9 / peak, 3)
    goals["auto_at_least_3x_naive"] = all(v >= 3 for v in goals["auto_vs_naive"].values())
    if "resnet50" in goals["fp32_peak_share"]:
        goals["resnet50_at_least_40pct_of_fp32_peak"] = goals["fp32_peak_share"]["resnet50"] >= 0.4
    return goals


def markdown(report: dict[str, Any], batches: tuple[int, ...]) -> str:
    """The results as a Markdown table: images/s per batch size; GFLOP/s and peak share at the
    best batch; the best speed-up over the naive loop in the same rounds (and its batch)."""
    peak = report["gemm"]["fp32_gflops"]
    head = "| network | runtime | " + " | ".join(f"batch {b}" for b in batches) + " | GFLOP/s | % fp32 peak | x naive |"
    lines = [head, "|" + "---|" * (len(batches) + 5)]
    for name, net in report["networks"].items():
        gflop = net["flops_per_image"] / 1e9
        naive = net["naive"]
        best = max(r["images_per_s"] for r in naive.values())
        cells = " | ".join(f"{naive[str(b)]['images_per_s']:.1f}" for b in batches)
        lines.append(
            f"| {name} ({gflop:.2f} GFLOP) | naive loop (1 image per call) | {cells} | {best * gflop:.0f} | "
            f"{100 * best * gflop / peak:.0f}% | 1 |"
        )
        for runtime, error in net.get("errors", {}).items():
            lines.append(f"| | {runtime} | failed: {error[:60]} |" + " |" * (len(batches) + 2))
        rows = [(runtime, runtime) for runtime in net["runtimes"]] + [(f"auto -> {net['auto']['choice']}", net["auto"]["choice"])]
        for label, runtime in rows:
            by_batch = net["runtimes"][runtime]
            best = max(r["images_per_s"] for r in by_batch.values())
            ratio, at = speedup(net, runtime)
            cells = " | ".join(f"{by_batch[str(b)]['images_per_s']:.1f}" for b in batches)
            lines.append(f"| | {label} | {cells} | {best * gflop:.0f} | {100 * best * gflop / peak:.0f}% | {ratio:.1f} (b{at}) |")
    gemm = report["gemm"]
    lines.append(
        f"\nGEMM peak ({gemm['n']}^3 torch matmul, {report['machine']['threads']} threads; the highest of "
        f"{len(gemm['fp32_samples'])} samples taken around the networks): fp32 {gemm['fp32_gflops']:.0f} GFLOP/s "
        f"(samples {', '.join(f'{v:.0f}' for v in gemm['fp32_samples'])}), bf16 {gemm['bf16_gflops']:.0f}; "
        "the bf16 rows' share is of the fp32 peak."
    )
    return "\n".join(lines)


def machine() -> dict[str, Any]:
    import onnxruntime
    import openvino

    return {
        "cpu": runtimes.machine_id(),
        "platform": platform.platform(),
        "threads": runtimes.num_threads(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "onnxruntime": onnxruntime.__version__,
        "openvino": openvino.__version__,
        "bf16": runtimes.cpu_supports_bf16(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three networks, batches 1 and 8, one timed run each")
    parser.add_argument(
        "--networks", nargs="+", default=None, help="subset of efficientnet_lite0 resnet50 mobilenet_v2 inception_v3 densenet121"
    )
    parser.add_argument("--runtimes", nargs="+", default=list(RUNTIMES), choices=RUNTIMES)
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help="artifact cache to (re)use; default a fresh temporary one, so exports are part of the run",
    )
    parser.add_argument("--out", type=Path, default=RESULTS / "networks.json")
    args = parser.parse_args(argv)
    names = args.networks or (
        ["efficientnet_lite0", "resnet50", "mobilenet_v2"]
        if args.quick
        else ["efficientnet_lite0", "resnet50", "mobilenet_v2", "inception_v3", "densenet121"]
    )
    batches = (1, 8) if args.quick else BATCHES
    budget = Budget(1, 0.3, 5) if args.quick else Budget()
    start = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {msg}", flush=True)

    cache = args.cache_dir or Path(tempfile.mkdtemp(prefix="viewvote-bench-"))
    try:
        n = 2048 if args.quick else 4096
        gemm: dict[str, Any] = {"n": n, "fp32_samples": [], "bf16_samples": []}
        report: dict[str, Any] = {"machine": machine(), "gemm": gemm, "batches": list(batches), "networks": {}}
        sample_gemm(gemm, log)
        for name, spec in benchmark_specs(names).items():
            report["networks"][name] = bench_network(spec, cache, batches, tuple(args.runtimes), budget, log)
            sample_gemm(gemm, log)
    finally:
        if args.cache_dir is None:
            shutil.rmtree(cache, ignore_errors=True)
    report["goals"] = summarise(report)
    report["total_s"] = round(time.perf_counter() - start, 1)
    report["created"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(markdown(report, batches))
    print(f"\ngoals: {json.dumps(report['goals'])}\ntotal {report['total_s']:.0f} s; wrote {args.out}")
    return report


if __name__ == "__main__":
    main()
