"""The classify stage: rendered views (or photos) through a network -> :class:`Predictions`.

- :mod:`.scores`: :class:`Predictions` and scoring batches of images in a second thread
  (:func:`~viewvote.classify.scores.iter_scores`, :func:`classify_images`).
- :mod:`.loop`: the one render -> score loop, with a stop hook
  (:func:`~viewvote.classify.loop.render_and_score`), that the full run and the early-stopping
  run both use.
"""

from __future__ import annotations

from .scores import Predictions, classify_batches, classify_images, iter_scores

__all__ = ["Predictions", "classify_batches", "classify_images", "iter_scores"]
