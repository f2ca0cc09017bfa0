"""Benchmark of the answers on the realscan suite: aggregations, views, rendering, view budget, early stopping.

Run ``python benchmarks/bench_answers.py --store DIR/viewvote.db`` (``--part studies`` renders and
classifies what the store lacks; ``--part analyze`` only reads it). It writes
``benchmarks/results/answers.json`` and prints the README's Markdown tables.

Studies (``viewvote.run_study`` on 2 local workers, every result kept in the store):

- *suite*: the realscan suite as shipped (the paper's 420-view grid, the three EfficientNet-Lites,
  default rendering, its negatives), every aggregation of :data:`viewvote.aggregate.AGGREGATIONS`.
- *renders*: the suite's members on the grid's 84-view subset (30 degree azimuth steps) with one
  render setting changed at a time: ``crop``, ``light = "above"``, ``fill = 0.7``, a grey background.
  The default rendering at the same 84 views is the suite study's subset.
- *flips*: the same 84 views through the test-time-flip entries (``efficientnet_lite0_flip``...).
- *fibonacci*: the members on Fibonacci spheres of 1 ... 420 views (Lite0).

Analyses, from the stored per-view probabilities (nothing is tuned: the labels are the suite's):

- accuracy of every network (and the mean of the three, the ensemble) x aggregation, Wilson 95 %;
- the polar range (all, <= 120, <= 90 degrees) and every ring alone, as subsets of the grid;
- accuracy against the number of views: random subsets of the grid (50 draws per size) and
  Fibonacci spheres;
- early stopping (:mod:`viewvote.aggregate.stopping`): views used and accuracy against all 420 views;
- render settings and flips by object kind (flat, tall, compact: from the mesh's extents);
- the objects whose accepted classes no view ranks in its top 5 (limits of the weights).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from viewvote import RenderSettings, ViewSphere
from viewvote._files import write_json_atomic
from viewvote.aggregate.stopping import StoppingRule, simulate_stopping
from viewvote.aggregate.view_order import view_order
from viewvote.aggregate.votes import AGGREGATIONS, Vote
from viewvote.classify.scores import Predictions
from viewvote.evaluate.intervals import wilson_interval
from viewvote.networks import resolve_target
from viewvote.settings import DEFAULT_AGGREGATION, use_passive_openmp
from viewvote.store import ResultStore
from viewvote.study import Study, load_study, run_study, suite_path
from viewvote.study.spec import Combination, StudyNetwork

use_passive_openmp()

RESULTS = Path(__file__).parent / "results"
LITES = ("efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2")
ENSEMBLE = "mean of Lite0/1/2"
BUDGETS = (1, 2, 4, 6, 12, 20, 42, 80, 162, 420)
DRAWS = 50
SMALL_GRID = ViewSphere(azimuth_step=30)  # 84 views: every fifth azimuth of the paper's grid
RENDER_VARIANTS: dict[str, RenderSettings] = {
    "crop": RenderSettings(crop=True),
    "light above": RenderSettings(light="above"),
    "fill 0.7": RenderSettings(fill=0.7),
    "grey background": RenderSettings(background=(128, 128, 128)),
}


# ---- the studies ------------------------------------------------------------------------------


def _product(study: Study, **changes: Any) -> Study:
    """``study`` with ``changes`` and the product of its networks x views x renders as combinations."""
    changed = dataclasses.replace(study, **changes)
    combinations = tuple(
        Combination(n, v, r)
        for n in range(len(changed.networks))
        for v in range(len(changed.views))
        for r in range(len(changed.renders))
    )
    return dataclasses.replace(changed, combinations=combinations)


def studies(suite: Study) -> dict[str, Study]:
    """The benchmark's studies, built from the suite (its members, labels and networks)."""
    everything = tuple(AGGREGATIONS)
    members_only = {"negatives": None, "aggregations": everything}
    fibonacci = tuple(ViewSphere(layout="fibonacci", n_views=n) for n in BUDGETS)
    fib = dataclasses.replace(
        suite,
        name="realscan-fibonacci",
        views=fibonacci,
        renders=(RenderSettings(),),
        combinations=tuple(Combination(0, v, 0) for v in range(len(fibonacci))),
        **members_only,
    )
    return {
        "suite": _product(suite, aggregations=everything),
        "renders": _product(
            suite, name="realscan-renders", views=(SMALL_GRID,), renders=tuple(RENDER_VARIANTS.values()), **members_only
        ),
        "flips": _product(
            suite,
            name="realscan-flips",
            networks=tuple(StudyNetwork(f"{n}_flip") for n in LITES),
            views=(SMALL_GRID,),
            renders=(RenderSettings(),),
            **members_only,
        ),
        "fibonacci": fib,
    }


def run_studies(store: Path, out: Path, workers: int, only: Sequence[str] | None) -> dict[str, dict[str, Any]]:
    """Run each study (what the store lacks), returning ``study.json`` of each and its wall time."""
    done: dict[str, dict[str, Any]] = {}
    for name, study in studies(load_study(suite_path("realscan"))).items():
        if only and name not in only:
            continue
        start = time.perf_counter()
        result = run_study(study, out / name, workers=workers, store=store)
        computed = sum(t["computed"] for t in result.tasks)
        print(f"{name}: {len(result.tasks)} tasks, {computed} computed, {time.perf_counter() - start:.0f} s", file=sys.stderr)
        done[name] = result.data
    return done


# ---- reading the stored predictions -----------------------------------------------------------


@dataclasses.dataclass
class Case:
    """One object's predictions under one network, view sphere and render setting of a study."""

    object: str
    network: str
    views: int
    render: int
    accepted: list[int]
    predictions: Predictions
    seconds: float


def cases_of(data: Mapping[str, Any], store: ResultStore) -> list[Case]:
    """The successful tasks of ``study.json`` ``data`` with their stored predictions and compute time."""
    out = []
    for task in data["tasks"]:
        if task["error"] is not None:
            continue
        found = store.get_predictions(task["key"])
        if found is None:
            raise SystemExit(f"the store lacks task {task['object']} x {task['network']}: run --part studies first")
        record, predictions = found
        accepted = resolve_target(task["accepted"], predictions.labels)
        out.append(
            Case(task["object"], task["network"], task["views"], task["render"], accepted, predictions, record.duration_s or 0.0)
        )
    return out


def subset(p: Predictions, keep: np.ndarray) -> Predictions:
    """The predictions of the views ``keep`` (a boolean mask or indices) selects."""
    return dataclasses.replace(
        p,
        probabilities=p.probabilities[keep],
        azimuth=p.azimuth[keep],
        polar=p.polar[keep],
        azimuth_index=p.azimuth_index[keep],
        polar_index=p.polar_index[keep],
    )


def ensemble_cases(cases: Sequence[Case]) -> list[Case]:
    """Per object, the mean of the Lites' probabilities on the same views (the ensemble's answer)."""
    by_object: dict[tuple[str, int, int], dict[str, Case]] = {}
    for case in cases:
        by_object.setdefault((case.object, case.views, case.render), {})[case.network] = case
    out = []
    for (name, views, render), members in by_object.items():
        if not all(n in members for n in LITES):
            continue
        first = members[LITES[0]]
        mean = np.mean([members[n].predictions.probabilities for n in LITES], axis=0, dtype=np.float64).astype(np.float32)
        p = dataclasses.replace(first.predictions, probabilities=mean, network=ENSEMBLE)
        out.append(Case(name, ENSEMBLE, views, render, first.accepted, p, sum(members[n].seconds for n in LITES)))
    return out


# ---- scoring ----------------------------------------------------------------------------------


def score(vote: Vote, accepted: Sequence[int]) -> str:
    """``'correct'``, ``'general'`` (a node above an accepted class) or ``'wrong'``."""
    return "correct" if vote.is_within(accepted) else "general" if vote.is_above(accepted) else "wrong"


def accuracy(outcomes: Sequence[str]) -> dict[str, Any]:
    """Counts, accuracy and the Wilson 95 % interval of a list of outcomes."""
    n, correct = len(outcomes), outcomes.count("correct")
    low, high = wilson_interval(correct, n, 0.95) if n else (None, None)
    return {
        "n": n,
        "correct": correct,
        "general": outcomes.count("general"),
        "accuracy": correct / n if n else None,
        "ci_low": low,
        "ci_high": high,
    }


def table(
    cases: Sequence[Case], aggregations: Sequence[str], select: Callable[[Predictions], np.ndarray] | None = None
) -> list[dict[str, Any]]:
    """Accuracy of each network x aggregation over ``cases``, on the views ``select`` keeps (default all)."""
    rows = []
    for network in dict.fromkeys(c.network for c in cases):
        mine = [c for c in cases if c.network == network]
        for name in aggregations:
            outcomes = []
            for case in mine:
                p = case.predictions if select is None else subset(case.predictions, select(case.predictions))
                outcomes.append(score(AGGREGATIONS[name].vote(p), case.accepted))
            rows.append({"network": network, "aggregation": name, **accuracy(outcomes), "n_views": len(p)})
    return rows


def per_object(cases: Sequence[Case], aggregations: Sequence[str]) -> list[dict[str, Any]]:
    """Every object x network: each aggregation's label and outcome."""
    rows = []
    for case in cases:
        votes = {name: AGGREGATIONS[name].vote(case.predictions) for name in aggregations}
        rows.append(
            {
                "object": case.object,
                "network": case.network,
                "labels": {name: v.label for name, v in votes.items()},
                "outcome": {name: score(v, case.accepted) for name, v in votes.items()},
            }
        )
    return rows


def budget_curve(cases: Sequence[Case], aggregations: Sequence[str], seed: int = 0) -> list[dict[str, Any]]:
    """Accuracy against the number of views: ``DRAWS`` random subsets of each size per object (seeded)."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in BUDGETS:
        draws = [rng.choice(420, size=k, replace=False) for _ in range(DRAWS if k < 420 else 1)]
        for network in dict.fromkeys(c.network for c in cases):
            mine = [c for c in cases if c.network == network]
            for name in aggregations:
                outcomes = [score(AGGREGATIONS[name].vote(subset(c.predictions, d)), c.accepted) for c in mine for d in draws]
                result = accuracy(outcomes)
                rows.append(
                    {"views": k, "network": network, "aggregation": name, "accuracy": result["accuracy"], "draws": len(draws)}
                )
    return rows


STOPPING_RULES: dict[str, StoppingRule] = {
    "vote": StoppingRule(),
    "vote, at most 40 views": StoppingRule(max_views=40),
    "margin": StoppingRule(test="margin"),
    "margin, at most 40 views": StoppingRule(test="margin", max_views=40),
}
STARTS = 10


def early_stopping(cases: Sequence[Case]) -> list[dict[str, Any]]:
    """Each rule on each network: mean views used and accuracy against all 420 views, over ``STARTS`` camera starts."""
    views = ViewSphere().views()
    starts = np.linspace(0, len(views), STARTS, endpoint=False).astype(int)
    orders = {(rule.order, int(s)): view_order(views, rule.order, int(s)) for rule in STOPPING_RULES.values() for s in starts}
    rows = []
    for network in dict.fromkeys(c.network for c in cases):
        mine = [c for c in cases if c.network == network]
        for name, rule in STOPPING_RULES.items():
            full = "majority" if rule.test == "vote" else "soft"
            used, stopped, agree, outcomes = [], [], 0, []
            for case in mine:
                p = case.predictions
                everything = AGGREGATIONS[full].vote(p)
                for start in starts:
                    stop = simulate_stopping(p.probabilities, p.labels, orders[(rule.order, int(start))], rule)
                    used.append(stop.n_used)
                    stopped.append(score(stop.vote, case.accepted))
                    agree += stop.vote.index == everything.index
                outcomes += [score(everything, case.accepted)] * len(starts)
            rows.append(
                {
                    "network": network,
                    "rule": name,
                    "mean_views": float(np.mean(used)),
                    "median_views": float(np.median(used)),
                    "agreement": agree / len(used),
                    "accuracy_stopped": stopped.count("correct") / len(stopped),
                    "accuracy_all_views": outcomes.count("correct") / len(outcomes),
                    "runs": len(used),
                }
            )
    return rows


def top5_limits(cases: Sequence[Case]) -> list[dict[str, Any]]:
    """Object x network pairs where no view ranks an accepted class in its top 5."""
    out = []
    for case in cases:
        top5 = np.argpartition(-case.predictions.probabilities, 5, axis=1)[:, :5]
        if not np.isin(top5, case.accepted).any():
            out.append({"object": case.object, "network": case.network})
    return out


def object_kinds(study: Study) -> dict[str, str]:
    """Each member's kind from its normalised mesh's extents: flat (height < 0.4 x width), tall (> 1.3 x), compact."""
    from viewvote.model.model3d import load_model

    kinds = {}
    for obj in study.objects:
        model = load_model(list(obj.files), up=obj.up)
        points = np.concatenate([part.vertices for part in model.parts] + [c.points for c in model.clouds])
        extent = points.max(axis=0) - points.min(axis=0)
        ratio = extent[2] / max(extent[0], extent[1])
        kinds[obj.name] = "flat" if ratio < 0.4 else "tall" if ratio > 1.3 else "compact"
    return kinds


# ---- the analysis -----------------------------------------------------------------------------


def _ring(polar: float) -> Callable[[Predictions], np.ndarray]:
    return lambda p: p.polar == polar


def _max_polar(limit: float) -> Callable[[Predictions], np.ndarray]:
    return lambda p: p.polar <= limit


def _small_grid(p: Predictions) -> np.ndarray:
    return p.azimuth_index % 5 == 0  # the 84 views of SMALL_GRID among the 420


def analyze(data: Mapping[str, Mapping[str, Any]], store: ResultStore) -> dict[str, Any]:
    """Every table of the benchmark from the studies' ``study.json`` and the stored predictions."""
    suite = load_study(suite_path("realscan"))
    members = {o.name for o in suite.objects}
    aggregations = list(AGGREGATIONS)
    grid = [c for c in cases_of(data["suite"], store) if c.object in members]
    grid += ensemble_cases(grid)
    out: dict[str, Any] = {"n_objects": len(members)}
    out["aggregations"] = {name: a.title for name, a in AGGREGATIONS.items()}
    out["accuracy"] = table(grid, aggregations)
    out["objects"] = per_object(grid, aggregations)
    out["cost_s"] = {
        n: float(np.mean([c.seconds for c in grid if c.network == n])) for n in dict.fromkeys(c.network for c in grid)
    }
    out["polar_range"] = {
        f"<= {limit:g}": table(grid, aggregations, _max_polar(limit)) for limit in (180.0, 150.0, 120.0, 90.0, 60.0)
    }
    out["rings"] = {f"{polar:g}": table(grid, ["majority", "soft"], _ring(polar)) for polar in range(0, 181, 30)}
    out["budget_grid"] = budget_curve(grid, ["majority", "soft", "area", "entropy"])
    out["early_stopping"] = early_stopping(grid)
    out["limits"] = top5_limits([c for c in grid if c.network != ENSEMBLE])
    kinds = object_kinds(suite)
    out["kinds"] = kinds
    small = table(grid, aggregations, _small_grid)
    variants: dict[str, list[dict[str, Any]]] = {"default (84 views)": small}
    by_kind: dict[str, dict[str, Any]] = {}
    if "renders" in data:
        renders = cases_of(data["renders"], store)
        for index, name in enumerate(RENDER_VARIANTS):
            chosen = [c for c in renders if c.render == index]
            variants[name] = table(chosen + ensemble_cases(chosen), aggregations)
            by_kind[name] = _by_kind(chosen, kinds)
    if "flips" in data:
        flips = cases_of(data["flips"], store)
        variants["flips"] = table(flips, aggregations)
        by_kind["flips"] = _by_kind(flips, kinds)
    by_kind["default (84 views)"] = _by_kind(
        [
            dataclasses.replace(c, predictions=subset(c.predictions, _small_grid(c.predictions)))
            for c in grid
            if c.network in LITES
        ],
        kinds,
    )
    out["renders"], out["renders_by_kind"] = variants, by_kind
    if "fibonacci" in data:
        fib = cases_of(data["fibonacci"], store)
        sizes = {v["n_views"]: i for i, v in enumerate(data["fibonacci"]["study"]["views"])}
        out["budget_fibonacci"] = [
            {"views": n, **row}
            for n, index in sizes.items()
            for row in table([c for c in fib if c.views == index], ["majority", "soft", "area", "entropy"])
        ]
    return out


def _by_kind(cases: Sequence[Case], kinds: Mapping[str, str]) -> dict[str, Any]:
    """Accuracy of the default aggregation per object kind, all networks pooled."""
    out = {}
    for kind in sorted(set(kinds.values())):
        vote = AGGREGATIONS[DEFAULT_AGGREGATION].vote
        outcomes = [score(vote(c.predictions), c.accepted) for c in cases if kinds.get(c.object) == kind]
        out[kind] = accuracy(outcomes)
    return out


# ---- Markdown ---------------------------------------------------------------------------------


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _cell(row: Mapping[str, Any]) -> str:
    return f"{_pct(row['accuracy'])} ({_pct(row['ci_low'])}-{_pct(row['ci_high'])})"


def markdown(results: Mapping[str, Any]) -> str:
    """The README's tables."""
    names = list(results["aggregations"])
    networks = list(dict.fromkeys(r["network"] for r in results["accuracy"]))
    lines = [f"Accuracy (%) on the {results['n_objects']} realscan objects, 420-view grid, Wilson 95 % interval:", ""]
    lines += ["| Network | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for network in networks:
        rows = {r["aggregation"]: r for r in results["accuracy"] if r["network"] == network}
        lines.append(f"| {network} | " + " | ".join(_cell(rows[n]) for n in names) + " |")
    general = {r["network"]: r["general"] for r in results["accuracy"] if r["aggregation"] == "hierarchy"}
    lines += [
        "",
        "hierarchy: correct but general (a node above an accepted class): " + ", ".join(f"{k} {v}" for k, v in general.items()),
        "",
    ]
    lines += [
        f"Polar range ({DEFAULT_AGGREGATION} vote):",
        "",
        "| Views | " + " | ".join(networks) + " |",
        "|---|" + "---|" * len(networks),
    ]
    for limit, rows in results["polar_range"].items():
        soft = {r["network"]: r for r in rows if r["aggregation"] == DEFAULT_AGGREGATION}
        lines.append(
            f"| polar {limit} ({soft[networks[0]]['n_views']} views) | " + " | ".join(_cell(soft[n]) for n in networks) + " |"
        )
    lines += [
        "",
        f"Render settings and flips (84 views, {DEFAULT_AGGREGATION} vote):",
        "",
        "| Setting | " + " | ".join(networks) + " |",
    ]
    lines.append("|---|" + "---|" * len(networks))
    for setting, rows in results["renders"].items():
        soft = {r["network"].removesuffix("_flip"): r for r in rows if r["aggregation"] == DEFAULT_AGGREGATION}
        lines.append(f"| {setting} | " + " | ".join(_cell(soft[n]) if n in soft else "-" for n in networks) + " |")
    lines += ["", "Early stopping (10 camera starts per object):", ""]
    lines += [
        "| Network | Rule | Mean views | Agrees with all views | Accuracy stopped | Accuracy all views |",
        "|---|---|---|---|---|---|",
    ]
    for r in results["early_stopping"]:
        lines.append(
            f"| {r['network']} | {r['rule']} | {r['mean_views']:.1f} | {_pct(r['agreement'])} % | "
            f"{_pct(r['accuracy_stopped'])} % | {_pct(r['accuracy_all_views'])} % |"
        )
    if "budget_fibonacci" in results:
        lines += ["", f"Views budget, Fibonacci spheres ({DEFAULT_AGGREGATION} vote):", ""]
        for r in results["budget_fibonacci"]:
            if r["aggregation"] == DEFAULT_AGGREGATION:
                lines.append(f"- {r['network']}, {r['views']} views: {_cell(r)}")
    lines += ["", f"Views budget, random subsets of the grid ({DEFAULT_AGGREGATION} vote, {DRAWS} draws):", ""]
    lines += ["| Views | " + " | ".join(networks) + " |", "|---|" + "---|" * len(networks)]
    for k in BUDGETS:
        got = {
            r["network"]: r["accuracy"]
            for r in results["budget_grid"]
            if r["views"] == k and r["aggregation"] == DEFAULT_AGGREGATION
        }
        lines.append(f"| {k} | " + " | ".join(_pct(got.get(n)) for n in networks) + " |")
    lines += ["", "Never in any view's top 5: " + ", ".join(f"{r['object']} ({r['network']})" for r in results["limits"])]
    return "\n".join(lines) + "\n"


def budget_figure(results: Mapping[str, Any], path: Path) -> None:
    """Accuracy against the number of views, one panel per aggregation, a line per network (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["aggregation"] for r in results["budget_grid"]))
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.2), sharey=True)
    for ax, name in zip(axes, names, strict=True):
        for network in dict.fromkeys(r["network"] for r in results["budget_grid"]):
            rows = [r for r in results["budget_grid"] if r["aggregation"] == name and r["network"] == network]
            ax.plot(
                [r["views"] for r in rows], [100 * r["accuracy"] for r in rows], marker="o", label=f"{network} (grid subsets)"
            )
        fib = [r for r in results.get("budget_fibonacci", []) if r["aggregation"] == name and r["network"] == LITES[0]]
        if fib:
            ax.plot(
                [r["views"] for r in fib], [100 * r["accuracy"] for r in fib], "k--", marker="s", label=f"{LITES[0]} (Fibonacci)"
            )
        ax.set(xscale="log", title=name, xlabel="views")
    axes[0].set_ylabel("objects labelled correctly (%)")
    axes[-1].legend(fontsize="x-small", loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def contact_sheets(objects: Sequence[str], folder: Path) -> list[str]:
    """A contact sheet of 24 views (8 azimuths x polar 30, 90, 150) of each of ``objects``, as PNG in ``folder``."""
    from viewvote import Renderer
    from viewvote.model.model3d import load_model
    from viewvote.render import contact_sheet, write_png

    suite = {o.name: o for o in load_study(suite_path("realscan")).objects}
    views = ViewSphere(azimuth_step=45, polar_step=60, min_polar=30, max_polar=150).views()
    written = []
    with Renderer() as renderer:
        for name in objects:
            model = load_model(list(suite[name].files), up=suite[name].up)
            images = np.concatenate([b.images for b in renderer.iter_batches(model, views, RenderSettings(size=128))])
            write_png(folder / f"{name}.png", contact_sheet(images, columns=8, tile=128))
            written.append(f"{folder.name}/{name}.png")
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--store", type=Path, required=True, help="the result store (kept between runs: everything is resumable)")
    parser.add_argument("--out", type=Path, default=None, help="the studies' output folders (default: beside the store)")
    parser.add_argument("--part", choices=("studies", "analyze", "all"), default="all")
    parser.add_argument("--only", nargs="*", help="run only these studies")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    out = args.out or args.store.parent / "answers"
    if args.part in ("studies", "all"):
        run_studies(args.store, out, args.workers, args.only)
    if args.part == "studies":
        return 0
    data = {p.name: json.loads((p / "study.json").read_text()) for p in sorted(out.iterdir()) if (p / "study.json").is_file()}
    start = time.perf_counter()
    with ResultStore(args.store) as store:
        results = analyze(data, store)
    results["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "analysis_s": time.perf_counter() - start}
    RESULTS.mkdir(exist_ok=True)
    objects = sorted({r["object"] for r in results["limits"]})
    limited = [o for o in objects if sum(r["object"] == o for r in results["limits"]) == len(LITES)]  # no Lite ranks it
    results["contact_sheets"] = contact_sheets(limited, RESULTS / "limits")
    budget_figure(results, RESULTS / "answers_budget.png")
    write_json_atomic(RESULTS / "answers.json", results)
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
