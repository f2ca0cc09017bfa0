"""The classification stage end to end: model -> views -> render -> classify -> aggregate.

- :mod:`.classifier`: the one classification path, :class:`ViewClassifier` (through a result
  store when given one), with :class:`ModelSource` and its output :class:`ClassifiedViews`.
  ``viewvote classify``, :func:`viewvote.evaluate_model`, the app's jobs and studies all call it.
- :mod:`.api`: :func:`classify_model` (one model, one network, aggregated) and :func:`render_model`.
- :mod:`.result`: :class:`ClassificationResult`, what ``viewvote classify`` reports (``result.json``).
"""

from ..aggregate import TargetSummary
from .api import classify_model, render_model
from .classifier import STAGE, ClassifiedViews, ModelInput, ModelSource, StoreInput, ViewClassifier, job_stage, views_key
from .result import ClassificationResult

__all__ = [
    "STAGE",
    "ClassificationResult",
    "ClassifiedViews",
    "ModelInput",
    "ModelSource",
    "StoreInput",
    "TargetSummary",
    "ViewClassifier",
    "classify_model",
    "job_stage",
    "render_model",
    "views_key",
]
