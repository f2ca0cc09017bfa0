"""viewvote: classify 3D objects by rendering many views and letting pre-trained 2D networks vote.

The public API follows the data flow::

    model = load_model("mug.obj", up="z")                  # Model3D, inside the unit sphere
    views = ViewSphere(max_polar=180).views()              # 420 View
    batch = render_views(model, views, RenderSettings())   # (420, H, W, 3) uint8
    net = get_network("efficientnet_lite0")
    preds = classify_images(net, batch.images)             # Predictions, (420, 1000)
    majority_vote(preds.probabilities, preds.labels)       # the paper's label

or all of it at once: ``classify_model("mug.obj", target="coffee mug")``.
"""

from __future__ import annotations

import os

# torch's OpenMP threads spin-wait by default; on a busy machine that made inference up to
# 20x slower. It must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .aggregate import Vote, log_vote, majority_vote, soft_vote, top_k, vote_counts  # noqa: E402
from .classify import Predictions, classify_batches, classify_images  # noqa: E402
from .evaluate import Evaluation, evaluate_model  # noqa: E402
from .errors import (ImageDecodeError, ModelLoadError, RenderError, SettingsError, UnknownNameError,  # noqa: E402
                     ViewvoteError, WeightsUnavailableError)
from .model.model3d import MeshPart, MissingTextureWarning, Model3D, load_model  # noqa: E402
from .networks import get_network, list_networks  # noqa: E402
from .pipeline import ClassificationResult, TargetSummary, classify_model, render_model  # noqa: E402
from .render import Renderer, RenderSettings, render_views  # noqa: E402
from .views import View, ViewSphere  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ClassificationResult", "Evaluation", "ImageDecodeError", "MeshPart", "MissingTextureWarning", "Model3D", "ModelLoadError",
    "Predictions", "RenderError", "RenderSettings", "Renderer", "SettingsError", "TargetSummary", "UnknownNameError",
    "View", "ViewSphere", "ViewvoteError", "Vote", "WeightsUnavailableError", "classify_batches", "classify_images",
    "classify_model", "evaluate_model", "get_network", "list_networks", "load_model", "log_vote", "majority_vote", "render_model",
    "render_views", "soft_vote", "top_k", "vote_counts",
]
