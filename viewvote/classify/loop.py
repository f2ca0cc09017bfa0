"""The one render -> score loop: views rendered in the calling thread, classified in another, with a stop hook.

:func:`render_and_score` is what every classification of a model's views runs: the full run
(:class:`~viewvote.pipeline.classifier.ViewClassifier`, which checkpoints and stores each batch)
and the run that stops when the leading class is clear
(:func:`~viewvote.pipeline.until_confident.classify_until_confident`, whose hook feeds an
:class:`~viewvote.aggregate.stopping.AnytimeClassifier`). The hook sees every batch with its
scores, in view order, and stops the loop by returning True: the inference thread then stops
and the batches rendered ahead are dropped.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence

import numpy as np
from numpy.typing import NDArray

from ..model.model3d import Model3D
from ..networks import Network
from ..render import RenderBatch, Renderer, RenderSettings
from ..settings import DEFAULT_BATCH_SIZE, DEFAULT_PREFETCH
from ..views import View
from .scores import iter_scores

FIRST_BATCH = 8
"""Views in the first batch of a run: the inference thread waits for 8 views to render, not a whole batch."""

StopHook = Callable[[RenderBatch, NDArray[np.float32]], bool | None]
"""``hook(batch, scores)`` after each classified batch ((b, C) float32 scores); True stops the loop."""


def render_and_score(
    model: Model3D,
    network: Network,
    views: Sequence[View],
    render: RenderSettings,
    on_scores: StopHook,
    *,
    renderer: Renderer,
    batch_size: int = DEFAULT_BATCH_SIZE,
    first_batch: int = FIRST_BATCH,
    on_render: Callable[[RenderBatch], None] | None = None,
    prefetch: int = DEFAULT_PREFETCH,
) -> int:
    """Render ``views`` of ``model`` batch by batch in this thread while another thread classifies them.

    Parameters
    ----------
    model : Model3D
    network : Network
    views : sequence of View
        Rendered and classified in this order.
    render : RenderSettings
    on_scores : callable
        ``on_scores(batch, scores)`` with every rendered batch and its (b, C) float32 scores, in
        order, in this thread; returning True stops the loop (the batches rendered ahead are
        dropped unclassified).
    renderer : Renderer
        Used from this thread only (it owns the OpenGL context).
    batch_size : int
        Views per render batch and forward pass after the first batch.
    first_batch : int
        Views of the first batch: a short first batch starts inference sooner; 0 makes every
        batch ``batch_size`` long.
    on_render : callable, optional
        Called with every :class:`~viewvote.render.RenderBatch` as it is rendered, before it is classified.
    prefetch : int
        Rendered batches that may wait for inference (:func:`~viewvote.classify.scores.iter_scores`).

    Returns
    -------
    int
        The views scored and handed to ``on_scores``.
    """
    first = max(0, min(first_batch, len(views)))

    def rendered() -> Generator[RenderBatch, None, None]:
        for part, size in ((views[:first], first), (views[first:], batch_size)):
            for batch in renderer.iter_batches(model, part, render, batch_size=max(1, size)):
                if on_render is not None:
                    on_render(batch)
                yield batch

    frames = rendered()
    scored = iter_scores(network, frames, batch_size, prefetch)
    n = 0
    try:
        for batch, scores in scored:
            n += len(scores)
            if on_scores(batch, scores):
                break
    finally:
        # closing the scores stops the inference thread; closing the frames ends the renderer's
        # batch generator here, while its OpenGL context is still alive
        scored.close()
        frames.close()
    return n
