"""Recognition by example in a study: every object matched to the study's reference library, per network.

With ``references = "bundled"`` or ``references = "LIB.toml"`` in a study file, each classifier of
the study is also a feature extractor: the library is described with it (its references through
the store, once) and every object's views are matched to it. The descriptors are computed in this
process before the views tasks are sent out, in the same pass that classifies the views, so the
views tasks that follow are store hits. An object is right when the library's answer is its
category, or one of its accepted labels (compared case- and space-insensitively).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

from ..errors import ViewvoteError
from ..evaluate.intervals import wilson_interval
from ..networks.choice import NetworkChoice
from ..pipeline.classifier import ModelSource, ViewClassifier
from ..pipeline.describe import describe
from ..pipeline.references import build_library
from ..references.library import BUNDLED, ReferenceLibrary, bundled_library, label_key, load_library
from ..store import ResultStore
from .spec import Combination, Study, StudyNetwork

Matches = dict[tuple[str, Combination], dict[str, Any]]
"""(object name, combination) -> the ``references`` block of its entry (or ``{'error': ...}``)."""


def library_for(study: Study, network: StudyNetwork, classifier: ViewClassifier) -> ReferenceLibrary:
    """The study's library described with ``network`` (the bundled one's descriptors, or a file's references)."""
    assert study.references is not None
    if study.references == BUNDLED:
        return bundled_library(network.key)
    spec = replace(load_library(study.references), network=network.key, weights=network.weights)
    return build_library(spec, classifier)


def is_right(answer: str, category: str | None, labels: tuple[str, ...]) -> bool:
    """The library's answer names the object's category or one of its accepted labels."""
    wanted = {label_key(x) for x in (category, *labels) if x}
    return label_key(answer) in wanted


def match_objects(study: Study, store: ResultStore, on_object: Callable[[], None] | None = None) -> Matches:
    """The library's match of every object of ``study`` under every combination whose network is a classifier.

    Parameters
    ----------
    study : Study
        With :attr:`Study.references` set.
    store : ResultStore
        Keeps the descriptors and the predictions of the same pass.
    on_object : callable, optional
        Called after each (object, combination).
    """
    out: Matches = {}
    libraries: dict[str, ReferenceLibrary | str] = {}
    with ViewClassifier(store) as classifier:
        for combination in study.combinations:
            network = study.networks[combination.network]
            # the features come from torch whatever the study's runtime: the default runtime's weights id
            choice = NetworkChoice(network.name, network.weights)
            if network.name not in libraries:
                try:
                    libraries[network.name] = library_for(study, network, classifier)
                except ViewvoteError as exc:
                    libraries[network.name] = str(exc)
            library = libraries[network.name]
            for obj in study.objects:
                if isinstance(library, str):
                    out[(obj.name, combination)] = {"error": library}
                else:
                    source = ModelSource(obj.files, obj.up)
                    try:
                        features = describe(
                            classifier,
                            source,
                            choice,
                            study.views[combination.views],
                            study.renders[combination.render],
                            layer=library.settings.layer,
                        )
                        match = library.match(library.query_descriptor(features), exclude_sha256=[source.sha256])
                        out[(obj.name, combination)] = {
                            **match.to_dict(),
                            "right": is_right(match.label, obj.category, obj.labels),
                            "library": library.path,
                        }
                    except ViewvoteError as exc:
                        out[(obj.name, combination)] = {"error": f"{type(exc).__name__}: {exc}"}
                if on_object:
                    on_object()
    return out


def references_summary(entries: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per network, views and render: objects recognised by example, the share right (Wilson 95 %) and marked unknown."""
    groups: dict[tuple[str, int, int], list[Mapping[str, Any]]] = {}
    for entry in entries:
        block = entry.get("references")
        if isinstance(block, Mapping) and "error" not in block:
            groups.setdefault((entry["network"], entry["views"], entry["render"]), []).append(block)
    rows = []
    for (network, views, render), blocks in groups.items():
        n, right = len(blocks), sum(bool(b["right"]) for b in blocks)
        lo, hi = wilson_interval(right, n)
        rows.append(
            {
                "network": network,
                "views": views,
                "render": render,
                "n": n,
                "right": right,
                "accuracy": right / n,
                "interval": [lo, hi],
                "unknown": sum(bool(b["unknown"]) for b in blocks),
            }
        )
    return rows
