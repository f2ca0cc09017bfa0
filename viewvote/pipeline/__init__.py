"""The classification stage end to end: model -> views -> render -> classify -> aggregate.

- :mod:`.classifier`: the one classification path, :class:`ViewClassifier` (through a result
  store when given one), with :class:`ModelSource` and its output :class:`ClassifiedViews`.
  ``viewvote classify``, :func:`viewvote.evaluate_model`, the app's jobs and studies all call it.
- :mod:`.image_set`: :class:`ImageSet`, classified images of one source as the store keeps them.
- :mod:`.api`: :func:`classify_model` (one model, one network, aggregated) and :func:`render_model`.
- :mod:`.result`: :class:`ClassificationResult`, what ``viewvote classify`` reports (``result.json``).
- :mod:`.until_confident`: :func:`classify_until_confident`, views in a moving camera's order until the
  leading class is clear (``viewvote classify --stop-when-confident``).
"""

from .api import classify_model, render_model
from .classifier import ClassifiedViews, ModelInput, ModelSource, StoreInput, ViewClassifier, job_stage
from .image_set import ImageSet
from .result import ClassificationResult
from .until_confident import classify_until_confident

__all__ = [
    "ClassificationResult",
    "ClassifiedViews",
    "ImageSet",
    "ModelInput",
    "ModelSource",
    "StoreInput",
    "ViewClassifier",
    "classify_model",
    "classify_until_confident",
    "job_stage",
    "render_model",
]
