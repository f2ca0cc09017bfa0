"""The types a labelled scene travels in: :class:`SceneObject` and :class:`SceneResult` (``scene.json``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..classify.scores import Predictions
from .box import UprightBox
from .cloud import SceneCloud
from .segment import Segmentation
from .settings import SceneSettings
from .support import Support


@dataclass
class SceneObject:
    """One labelled object.

    Attributes
    ----------
    id : int
        Its index (the labelled PLY's ``object``).
    label : str
        With a reference library, its answer (``'unknown'`` below its threshold); else the vote's.
        The answer (``settings.aggregation`` of the ensemble, or of the one network).
    score : float
        The answer's score (that aggregation's, e.g. the weighted mean probability).
    margin : float
        The answer's score minus the runner-up's.
    segmentation_confidence : float
        How sure the segmentation is that these points are one whole object, in [0, 1].
    vocabulary_word : str or None
        The vocabulary word whose classes hold the answer.
    labels : dict
        Every aggregation's label.
    top_k : list of dict
        Classes by mean probability.
    networks : dict
        Per network: its label (``settings.aggregation``) and every aggregation's.
    n_points : int
    centroid : (3,) float64
        Input frame, metres.
    box : UprightBox
        Input frame.
    approach : dict
        See :func:`~viewvote.scene.box.approach`.
    best_views, worst_views : list of int
        The views that give the answer the highest and the lowest probability (indices into ``views``).
    views : list of dict
        Every view's azimuth and polar angle, degrees.
    images : (V, H, W, 3) uint8 or None
        The rendered views (for the contact sheet; not written to ``scene.json``).
    predictions : Predictions or None
        The predictions behind the answer, one row per view (vocabulary-restricted, the ensemble's
        with several networks; for the app's per-view labels; not written to ``scene.json``).
    seconds : float
        Time spent classifying it.
    """

    id: int
    label: str
    score: float
    margin: float
    segmentation_confidence: float
    vocabulary_word: str | None
    labels: dict[str, str]
    top_k: list[dict[str, object]]
    networks: dict[str, dict[str, object]]
    n_points: int
    centroid: NDArray[np.float64]
    box: UprightBox
    approach: dict[str, object]
    best_views: list[int]
    worst_views: list[int]
    views: list[dict[str, float]]
    images: NDArray[np.uint8] | None = field(default=None, repr=False)
    seconds: float = 0.0
    predictions: Predictions | None = field(default=None, repr=False)
    references: dict[str, object] | None = None
    """The reference library's match, when one was given (then :attr:`label` is its answer)."""

    def to_dict(self) -> dict[str, object]:
        return {
            **({"references": self.references} if self.references is not None else {}),
            "id": self.id,
            "label": self.label,
            "confidence": self.score,
            "margin": self.margin,
            "segmentation_confidence": self.segmentation_confidence,
            "vocabulary_word": self.vocabulary_word,
            "labels": self.labels,
            "top_k": self.top_k,
            "networks": self.networks,
            "n_points": self.n_points,
            "centroid": [float(x) for x in self.centroid],
            "box": self.box.to_dict(),
            "approach": self.approach,
            "best_views": [self.views[i] for i in self.best_views],
            "worst_views": [self.views[i] for i in self.worst_views],
            "seconds": self.seconds,
        }


@dataclass
class SceneResult:
    """A labelled scene (``scene.json`` and the files beside it).

    Attributes
    ----------
    cloud : SceneCloud
    support : Support
    segmentation : Segmentation
    objects : list of SceneObject
        Largest first (``segmentation.labels`` numbers them).
    settings : SceneSettings
    timings : dict
        Seconds: ``load_s``, ``support_s``, ``segment_s``, ``classify_s``, ``total_s``.
    notes : list of str
    """

    cloud: SceneCloud
    support: Support
    segmentation: Segmentation
    objects: list[SceneObject]
    settings: SceneSettings
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def labels(self) -> list[str]:
        """Every object's label, largest object first."""
        return [o.label for o in self.objects]

    def summary(self) -> str:
        """The lines ``viewvote scene`` prints: the support, then one line per object."""
        lines = [
            f"{self.cloud.name}: {len(self.cloud)} points; support: {self.support.kind} "
            f"({int(self.support.floor.sum())} floor points, {len(self.support.walls)} walls); {len(self.objects)} objects"
        ]
        if not self.objects:
            lines.append("no objects found on the support")
        for o in self.objects:
            c = ", ".join(f"{x:+.3f}" for x in o.centroid)
            lines.append(
                f"  {o.id}: {o.label} ({o.score:.3f}; segmentation {o.segmentation_confidence:.2f}) "
                f"{o.n_points} points at ({c}) m, box {' x '.join(f'{s:.3f}' for s in o.box.size)} m"
            )
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, object]:
        """The content of ``scene.json`` (plain JSON types)."""
        return {
            "scene": self.cloud.name,
            "n_points": len(self.cloud),
            "units": "metres",
            "frame": "the input's frame (a depth camera's: OpenCV x right, y down, z forward, when the input is one scan)",
            "viewpoint": None if self.cloud.viewpoint is None else np.asarray(self.cloud.viewpoint).tolist(),
            "support": self.support.to_dict(),
            "n_objects": len(self.objects),
            "objects": [o.to_dict() for o in self.objects],
            "aggregation": self.settings.aggregation,
            "networks": list(self.settings.networks),
            "views": self.settings.view_sphere().to_dict(),
            "render": self.settings.render_settings().to_dict(),
            "segmentation": {"eps": self.segmentation.eps, "grid": self.segmentation.grid, "notes": self.segmentation.notes},
            "settings": self.settings.to_dict(),
            "timings": self.timings,
            "notes": self.notes,
        }
