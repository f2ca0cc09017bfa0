"""viewvote: classify 3D objects by rendering many views and letting pre-trained 2D networks vote.

The public API follows the data flow::

    model = load_model("mug.obj", up="z")                  # Model3D, inside the unit sphere
    views = ViewSphere(max_polar=180).views()              # 420 View
    batch = render_views(model, views, RenderSettings())   # (420, H, W, 3) uint8
    net = get_network("efficientnet_lite0")
    preds = classify_images(net, batch.images)             # Predictions, (420, 1000)
    majority_vote(preds.probabilities, preds.labels)       # the paper's label
    AGGREGATIONS["area"].vote(preds)                       # the default: views weighted by solid angle

or all of it at once: ``classify_model("mug.obj", target="coffee mug")``; one view at a time, stopping
when the answer is clear: :class:`AnytimeClassifier`, ``classify_until_confident``.

Threads: importing viewvote changes nothing in the caller's environment. torch's OpenMP threads
spin-wait by default, which made inference up to 20x slower on a busy machine; the ``viewvote``
command and the app's job worker therefore set ``OMP_WAIT_POLICY=PASSIVE`` for their own
processes. A program that uses the library can do the same: set ``OMP_WAIT_POLICY=PASSIVE`` in
its environment, or call :func:`viewvote.settings.use_passive_openmp` before torch is imported.
"""

from __future__ import annotations

from .aggregate.stopping import AnytimeClassifier, StoppingRule, simulate_stopping
from .aggregate.view_order import view_order
from .aggregate.votes import (
    AGGREGATIONS,
    TargetSummary,
    Vote,
    hierarchy_vote,
    log_vote,
    majority_vote,
    soft_vote,
    solid_angle_weights,
    top_k,
    vote_counts,
    weighted_soft_vote,
)
from .classify.scores import Predictions, classify_batches, classify_images
from .errors import (
    ImageDecodeError,
    ModelLoadError,
    RenderError,
    SettingsError,
    UnknownNameError,
    ViewvoteError,
    WeightsUnavailableError,
)
from .evaluate import Evaluation, evaluate_model
from .model.model3d import MeshPart, MissingTextureWarning, Model3D, load_model
from .networks import get_network, list_networks
from .pipeline import ClassificationResult, classify_model, classify_until_confident, render_model
from .pipeline.describe import describe
from .pipeline.references import build_library
from .references.library import LibraryFileError, ReferenceLibrary, ReferenceSettings, bundled_library, load_library
from .render import Renderer, RenderSettings, render_views
from .scene import SceneResult, SceneSettings, label_scene
from .study import StudyResult, load_study, run_study
from .views import View, ViewSphere

__version__ = "0.1.0"

__all__ = [
    "AGGREGATIONS",
    "AnytimeClassifier",
    "ClassificationResult",
    "Evaluation",
    "ImageDecodeError",
    "LibraryFileError",
    "MeshPart",
    "MissingTextureWarning",
    "Model3D",
    "ModelLoadError",
    "Predictions",
    "ReferenceLibrary",
    "ReferenceSettings",
    "RenderError",
    "RenderSettings",
    "Renderer",
    "SceneResult",
    "SceneSettings",
    "SettingsError",
    "StoppingRule",
    "StudyResult",
    "TargetSummary",
    "UnknownNameError",
    "View",
    "ViewSphere",
    "ViewvoteError",
    "Vote",
    "WeightsUnavailableError",
    "build_library",
    "bundled_library",
    "classify_batches",
    "classify_images",
    "classify_model",
    "classify_until_confident",
    "describe",
    "evaluate_model",
    "get_network",
    "hierarchy_vote",
    "label_scene",
    "list_networks",
    "load_library",
    "load_model",
    "load_study",
    "log_vote",
    "majority_vote",
    "render_model",
    "render_views",
    "run_study",
    "simulate_stopping",
    "soft_vote",
    "solid_angle_weights",
    "top_k",
    "view_order",
    "vote_counts",
    "weighted_soft_vote",
]
