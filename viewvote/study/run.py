"""Run a study: plan its tasks, compute what the result store lacks, summarise, report.

:func:`run_study` is what ``viewvote study`` calls. Every task's key is the store's key of the
same predictions (a views run of ``classify --store`` / ``evaluate``, a negatives run of
photos), so a rerun computes only what is missing and a study reuses what an evaluation
computed. Each finished task is stored as it arrives; one that fails is recorded in
``study.json`` with its error and the study goes on. The summaries are computed from the stored
predictions, so an interrupted and resumed study reports what an uninterrupted one does.
"""

from __future__ import annotations

import os
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .._files import ensure_writable_folder, write_json_atomic
from ..aggregate.votes import VOTES, vote_counts
from ..classify.scores import Predictions
from ..evaluate.metrics import summarize
from ..networks import get_network_spec, resolve_target
from ..pipeline.classifier import ModelSource, photos_key, views_key, views_record
from ..settings import DEFAULT_BATCH_SIZE, DEFAULT_STORE
from ..store import ResultStore, RunRecord
from .cluster import DaskCluster, InProcess, executor
from .references import Matches, match_objects, references_summary
from .report import write_study_report
from .spec import Combination, Study, StudyModel, StudyNetwork, load_study
from .summary import category_summary, confusions, failures, ring_success, summarize_tasks
from .tasks import FileBundle, PhotosTask, TaskOutput, ViewsTask, photo_bundle, weights_bytes, weights_digest

StudyInput = Study | str | os.PathLike[str]


@dataclass
class StudyProgress:
    """Where a running study stands (what the CLI's bar shows).

    Attributes
    ----------
    done, total : int
        Tasks finished (stored or failed, including those the store already held) and all tasks.
    cached : int
        Tasks the store already held.
    failed : int
    views_per_s : dict of str to float
        Rendered-and-classified views per second of each worker's busy time.
    eta_s : float or None
        Seconds left at the rate of the tasks computed so far.
    where : str
        ``'in process'``, ``'2 local worker processes'`` or the scheduler's address.
    dashboard : str or None
        The Dask dashboard's address; None where the scheduler serves none.
    """

    done: int
    total: int
    cached: int = 0
    failed: int = 0
    views_per_s: dict[str, float] = field(default_factory=dict)
    eta_s: float | None = None
    where: str = ""
    dashboard: str | None = None


ProgressFn = Callable[[StudyProgress], None]


@dataclass
class StudyResult:
    """A finished study: what ``study.json`` holds, the files written, the store's study run."""

    study: Study
    data: dict[str, Any]
    out_dir: Path
    files: list[Path]
    run_id: str | None = None

    @property
    def tasks(self) -> list[dict[str, Any]]:
        return list(self.data["tasks"])

    @property
    def summary(self) -> list[dict[str, Any]]:
        return list(self.data["summary"])

    @property
    def failures(self) -> list[dict[str, Any]]:
        return list(self.data["failures"])


@dataclass
class _Plan:
    """Every task of a study, keyed by the store's key, and which (model, combination) needs which."""

    study: Study
    views: dict[tuple[str, Combination], ViewsTask] = field(default_factory=dict)
    photos: dict[int, PhotosTask] = field(default_factory=dict)
    """Network index -> its photos task."""
    sources: dict[str, ModelSource] = field(default_factory=dict)
    settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Views key -> the run's settings."""
    weights_ids: dict[int, str] = field(default_factory=dict)

    def all_tasks(self) -> dict[str, ViewsTask | PhotosTask]:
        tasks: dict[str, ViewsTask | PhotosTask] = {t.key: t for t in self.views.values()}
        tasks.update({t.key: t for t in self.photos.values()})
        return tasks


def plan_study(study: Study, batch_size: int = DEFAULT_BATCH_SIZE) -> _Plan:
    """The tasks of ``study`` with their store keys (nothing is rendered or built; model files are hashed)."""
    plan = _Plan(study)
    models = [*study.objects, *(study.negatives.models if study.negatives else ())]
    plan.sources = {m.name: ModelSource(m.files, m.up, textures=study.textures) for m in models}
    for index, network in enumerate(study.networks):
        plan.weights_ids[index] = network.choice().weights_id
    for combination in study.combinations:
        network = study.networks[combination.network]
        spec = get_network_spec(network.key)
        sphere = study.views[combination.views]
        render = study.renders[combination.render].sized(spec.input_size)
        for model in models:
            source = plan.sources[model.name]
            key, settings = views_key(source, sphere, render, network.name, plan.weights_ids[combination.network])
            plan.settings[key] = settings
            plan.views[(model.name, combination)] = ViewsTask(
                key, model.name, source.sha256, model.up, network, sphere, render, batch_size, study.textures
            )
    photos = study.negatives.photos if study.negatives else ()
    if photos:
        for index in sorted({c.network for c in study.combinations}):
            network = study.networks[index]
            key, _config, _content = photos_key([Path(p) for p in photos], network.name, plan.weights_ids[index])
            plan.photos[index] = PhotosTask(key, network, tuple(photos))
    return plan


class _Throughput:
    """Views per second per worker and the time left, from the outputs seen so far."""

    def __init__(self, remaining_views: int) -> None:
        self.start = time.perf_counter()
        self.remaining = remaining_views
        self.views: dict[str, int] = defaultdict(int)
        self.busy: dict[str, float] = defaultdict(float)

    def add(self, output: TaskOutput) -> None:
        n = 0 if output.probabilities is None else len(output.probabilities)
        self.remaining = max(0, self.remaining - n)
        if output.worker and n:
            self.views[output.worker] += n
            self.busy[output.worker] += output.duration_s

    def per_worker(self) -> dict[str, float]:
        return {w: self.views[w] / self.busy[w] for w in self.views if self.busy[w] > 0}

    def eta_s(self) -> float | None:
        done = sum(self.views.values())
        if done == 0:
            return None
        return self.remaining * (time.perf_counter() - self.start) / done


def run_study(
    study: StudyInput,
    out_dir: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    store: str | os.PathLike[str] = DEFAULT_STORE,
    batch_size: int = DEFAULT_BATCH_SIZE,
    progress: ProgressFn | None = None,
) -> StudyResult:
    """Run every task of a study that the result store lacks, then write its summary and report.

    Parameters
    ----------
    study : Study or path
        A checked study or its TOML file (see :mod:`viewvote.study.spec`); a bad file fails here,
        before any work, listing every problem.
    out_dir : path
        Receives ``study.json``, the tables, figures and ``report.html``.
    workers : int, optional
        Worker processes of a local Dask cluster (default: one per core); 0 runs in this process.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler instead of a local cluster.
    store : path
        The result store (default ``./viewvote.db``), shared with ``classify --store`` and ``evaluate``.
    batch_size : int
        Views per render batch and forward pass on the workers.
    progress : callable, optional
        Called with a :class:`StudyProgress` before the first task and after each.

    Returns
    -------
    StudyResult
    """
    start = time.perf_counter()
    study = study if isinstance(study, Study) else load_study(study)
    out = ensure_writable_folder(out_dir)  # a read-only or missing folder fails now, not after the work
    plan = plan_study(study, batch_size)
    errors: dict[str, TaskOutput] = {}
    outputs: dict[str, TaskOutput] = {}
    fresh: dict[str, RunRecord] = {}
    """The runs stored by this study (key -> run)."""
    with ResultStore(store) as results:
        matches: Matches = {}
        if study.references is not None:  # in this process, in the pass that classifies the objects' views too
            steps = StudyProgress(
                0,
                len(study.objects) * len(study.combinations),
                where="describing the objects for the reference library in process",
            )

            def described() -> None:
                steps.done += 1
                if progress:
                    progress(steps)

            matches = match_objects(study, results, described)
        tasks = plan.all_tasks()
        missing = [t for t in tasks.values() if not results.has_key(t.key)]
        state = StudyProgress(len(tasks) - len(missing), len(tasks), cached=len(tasks) - len(missing))
        clock = {"cluster_start_s": 0.0, "compute_s": 0.0}
        if missing:
            started = time.perf_counter()
            with executor(workers, scheduler) as run:
                clock["cluster_start_s"] = time.perf_counter() - started
                started = time.perf_counter()
                state.where, state.dashboard = run.description, run.dashboard_link
                _submit(run, plan, missing)
                meter = _Throughput(sum(len(t.views) for t in missing if isinstance(t, ViewsTask)))
                if progress:
                    progress(state)
                for output in run.completed():
                    meter.add(output)
                    if output.error is not None:
                        errors[output.key] = output
                        state.failed += 1
                    else:
                        fresh[output.key] = _store_output(results, plan, tasks[output.key], output)
                    outputs[output.key] = output
                    state.done += 1
                    state.views_per_s, state.eta_s = meter.per_worker(), meter.eta_s()
                    if progress:
                        progress(state)
                clock["compute_s"] = time.perf_counter() - started
        elif progress:
            progress(state)
        busy = sum(o.duration_s for o in outputs.values())
        data = _study_data(
            results, plan, errors, outputs, fresh, {**clock, "busy_s": busy, "total_s": time.perf_counter() - start}, matches
        )
        write_json_atomic(out / "study.json", data)
        files = [out / "study.json", *write_study_report(data, out)]
        inputs = [t["run"] for t in data["tasks"] if t.get("run")]
        record = results.add_study(
            {
                "name": study.name,
                "file": study.path,
                "out_dir": os.fspath(out.resolve()),
                "report": os.fspath((out / "report.html").resolve()),
                "n_tasks": len(data["tasks"]),
                "n_failed": len(data["failures"]),
                "summary": data["summary"],
            },
            inputs,
            time.perf_counter() - start,
        )
    return StudyResult(study, data, out, files, record.id)


def _submit(run: InProcess | DaskCluster, plan: _Plan, missing: Sequence[ViewsTask | PhotosTask]) -> None:
    """Send the files each missing task needs (once each) and submit the tasks, largest first."""
    models = {m.name: m for m in [*plan.study.objects, *(plan.study.negatives.models if plan.study.negatives else ())]}
    for task in sorted(missing, key=lambda t: -len(t.views) if isinstance(t, ViewsTask) else 0):
        if isinstance(task, ViewsTask):
            files = models[task.model].files
            bundle = run.put(("model", task.sha256, task.model), partial(FileBundle.of_model, files))
        else:
            bundle = run.put(("photos", task.key), partial(photo_bundle, task.paths))
        network = task.network
        weights = (
            run.put(("weights", weights_digest(network)), partial(weights_bytes, network))
            if network.weights is not None
            else None
        )
        run.submit(task, bundle, weights)


def _store_output(results: ResultStore, plan: _Plan, task: ViewsTask | PhotosTask, output: TaskOutput) -> RunRecord:
    """Keep a task's predictions in the store as ``classify --store`` / ``evaluate`` keep theirs; returns the run."""
    assert output.probabilities is not None
    network = task.network
    spec = get_network_spec(network.key)
    index = plan.study.networks.index(network)
    weights_id = plan.weights_ids[index]
    if isinstance(task, ViewsTask):
        predictions = Predictions.of_views(output.probabilities, spec.labels, network.name, weights_id, task.views.views())
        source = plan.sources[task.model]
        record = views_record(source, predictions, plan.settings[task.key], weights_id, output.model_summary, output.duration_s)
        return results.put_predictions(task.key, predictions, **record)
    predictions = Predictions.of_images(output.probabilities, spec.labels, network.name, weights_id)
    _key, config, content = photos_key([Path(p) for p in task.paths], network.name, weights_id)
    names = plan.study.negatives.photo_sources if plan.study.negatives else ()
    return results.put_predictions(
        task.key,
        predictions,
        kind="negatives",
        model_path=", ".join(names),
        model_sha256=content,
        settings={**config, "paths": output.paths, "failed": [list(f) for f in output.failed]},
        network=network.name,
        weights_id=weights_id,
        duration_s=output.duration_s,
    )


def _accepted(model: StudyModel, labels: tuple[str, ...]) -> list[int]:
    return resolve_target(list(model.labels), labels) if model.labels else []


def _study_data(
    results: ResultStore,
    plan: _Plan,
    errors: dict[str, TaskOutput],
    outputs: dict[str, TaskOutput],
    fresh: dict[str, RunRecord],
    timings: dict[str, float],
    matches: Matches | None = None,
) -> dict[str, Any]:
    """``study.json``: one entry per (object, combination) from the stored predictions, and the summaries."""
    study = plan.study

    def read(key: str) -> tuple[RunRecord, Predictions] | None:
        if key in fresh:  # stored by this study: read back, not a cache hit
            return fresh[key], results.load_predictions(fresh[key])
        return results.get_predictions(key)

    entries: list[dict[str, Any]] = []
    negative_failures: list[dict[str, Any]] = []
    for combination in study.combinations:
        network = study.networks[combination.network]
        labels = get_network_spec(network.key).labels
        stored: dict[str, tuple[str, Predictions]] = {}
        for (name, c), task in plan.views.items():
            if c == combination and task.key not in errors:
                hit = read(task.key)
                if hit is not None:
                    stored[name] = (hit[0].id, hit[1])
        photos_task = plan.photos.get(combination.network)
        photos = read(photos_task.key) if photos_task is not None and photos_task.key not in errors else None
        negatives = [p for n, (_, p) in stored.items() if study.negatives and n in {m.name for m in study.negatives.models}]
        if photos is not None:
            negatives.append(photos[1])
        for model in study.negatives.models if study.negatives else ():
            task = plan.views[(model.name, combination)]
            if task.key in errors:
                negative_failures.append(_failure_entry(f"negative {model.name}", network, combination, errors[task.key]))
        if photos_task is not None and photos_task.key in errors:
            negative_failures.append(_failure_entry("negative photos", network, combination, errors[photos_task.key]))
        classes = {o.name: _accepted(o, labels) for o in study.objects}
        for obj in study.objects:
            task = plan.views[(obj.name, combination)]
            entry = _base_entry(obj, network, combination, task, [labels[i] for i in classes[obj.name]], outputs)
            if matches and (obj.name, combination) in matches:
                entry["references"] = matches[(obj.name, combination)]
            if task.key in errors or obj.name not in stored:
                entry["error"] = errors[task.key].error if task.key in errors else "the predictions are missing from the store"
                entries.append(entry)
                continue
            run_id, predictions = stored[obj.name]
            others: list[Predictions] = []
            if study.negatives and study.negatives.other_objects and obj.labels:
                others = [
                    stored[o.name][1]
                    for o in study.objects
                    if o.name != obj.name and o.name in stored and not set(classes[o.name]) & set(classes[obj.name])
                ]
            scores = scores_of(
                predictions,
                classes[obj.name],
                study.aggregations,
                [*negatives, *others] if study.negatives and obj.labels else None,
            )
            if not obj.labels:  # no accepted class: nothing to share or score, only the labels it got
                scores.update(target_top1_share=None, mean_target_score=None, top1_share_by_polar={})
            entries.append({**entry, "run": run_id, **scores})
    return {
        "study": study.to_dict(),
        "tasks": entries,
        "summary": summarize_tasks(entries, list(study.aggregations)),
        "categories": category_summary(entries, list(study.aggregations)) if study.categories else [],
        "references": references_summary(entries),
        "rings": ring_success(entries),
        "confusions": confusions(entries),
        "failures": [*failures(entries), *negative_failures],
        "timings": {**timings, "computed_tasks": len(outputs), "failed_tasks": len(errors)},
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _base_entry(
    obj: StudyModel,
    network: StudyNetwork,
    combination: Combination,
    task: ViewsTask,
    accepted: list[str],
    outputs: dict[str, TaskOutput],
) -> dict[str, Any]:
    output = outputs.get(task.key)
    return {
        "object": obj.name,
        "category": obj.category,
        "labelled": bool(obj.labels),
        "network": network.name,
        "runtime": network.runtime,
        "views": combination.views,
        "render": combination.render,
        "key": task.key,
        "run": None,
        "accepted": accepted,
        "n_views": len(task.views),
        "labels": {},
        "correct": {},
        "general": {},
        "target_top1_share": None,
        "mean_target_score": None,
        "top1_share_by_polar": {},
        "n_views_by_polar": {},
        "votes_top5": {},
        "paper": None,
        "error": None,
        "computed": output is not None,
        "duration_s": output.duration_s if output is not None else 0.0,
        "worker": output.worker if output is not None else None,
        "built_network": output.built_network if output is not None else False,
        "peak_rss_mb": output.peak_rss_mb if output is not None else None,
    }


def _failure_entry(what: str, network: StudyNetwork, combination: Combination, output: TaskOutput) -> dict[str, Any]:
    return {
        "object": what,
        "network": network.name,
        "views": combination.views,
        "render": combination.render,
        "error": output.error,
    }


def scores_of(
    predictions: Predictions, classes: Sequence[int], aggregations: Sequence[str], negatives: Sequence[Predictions] | None
) -> dict[str, Any]:
    """One object's results under one network: every aggregation's label, target shares, the paper's row.

    Parameters
    ----------
    predictions : Predictions
        (N, C) of the object's views.
    classes : sequence of int
        The accepted classes.
    aggregations : names of :data:`viewvote.aggregate.VOTES`
    negatives : sequence of Predictions, optional
        The negative images' predictions; with them the paper's best threshold is found.
    """
    p, labels = predictions.probabilities, predictions.labels
    accepted = set(classes)
    chosen = {name: VOTES[name](predictions) for name in aggregations}
    hit = np.isin(predictions.top1, list(accepted))
    rings = np.unique(predictions.polar)
    paper = None
    if negatives:
        negative_scores = np.concatenate([n.target_score(classes) for n in negatives])
        if negative_scores.size:
            best = summarize(predictions.target_score(classes), negative_scores).best
            paper = {
                "overall_success": best.accuracy,
                "view_success": best.tpr,
                "threshold": best.threshold,
                "n_negatives": int(negative_scores.size),
            }
    return {
        "labels": {name: vote.label for name, vote in chosen.items()},
        "correct": {name: vote.is_within(accepted) for name, vote in chosen.items()},
        "general": {name: vote.is_above(accepted) for name, vote in chosen.items()},
        "target_top1_share": float(hit.mean()),
        "mean_target_score": float(predictions.target_score(classes).mean()),
        "top1_share_by_polar": {f"{r:g}": float(hit[predictions.polar == r].mean()) for r in rings},
        "n_views_by_polar": {f"{r:g}": int((predictions.polar == r).sum()) for r in rings},
        "votes_top5": dict(list(vote_counts(p, labels).items())[:5]),
        "paper": paper,
    }
