"""The one render -> score loop: batches in order, the stop hook, the first batch, the inference thread stopped."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from viewvote import RenderSettings, ViewSphere
from viewvote.classify.loop import FIRST_BATCH, render_and_score
from viewvote.classify.scores import classify_images


def _inference_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "viewvote-inference"]


@pytest.fixture(scope="module")
def views():
    return ViewSphere(azimuth_step=30, polar_step=60, min_polar=30, max_polar=150).views()  # 12 x 3 = 36 views


def test_every_view_scored_in_order_with_a_short_first_batch(frypan, lite0, renderer, views):
    settings = RenderSettings(size=lite0.input_size)
    seen: list[tuple[list[int], np.ndarray, np.ndarray]] = []

    def keep(batch, scores):
        seen.append(([v.index for v in batch.views], batch.images.copy(), scores))
        return False

    n = render_and_score(frypan, lite0, views, settings, keep, renderer=renderer, batch_size=16)
    assert n == len(views)
    assert [len(ix) for ix, _, _ in seen] == [FIRST_BATCH, 16, 12]
    assert [i for ix, _, _ in seen for i in ix] == [v.index for v in views]
    # the scores are those of the images they came with (the network run on the batch's own pixels)
    images = np.concatenate([im for _, im, _ in seen])
    scores = np.concatenate([s for _, _, s in seen])
    np.testing.assert_allclose(scores, classify_images(lite0, images).probabilities, atol=1e-5)
    np.testing.assert_allclose(scores.sum(axis=1), 1.0, atol=1e-4)


def test_the_hook_stops_the_loop_and_the_inference_thread(frypan, lite0, renderer, views):
    settings = RenderSettings(size=lite0.input_size)
    rendered: list[int] = []
    calls: list[int] = []

    def stop_after_two(batch, scores):
        calls.append(len(scores))
        return len(calls) == 2

    n = render_and_score(
        frypan,
        lite0,
        views,
        settings,
        stop_after_two,
        renderer=renderer,
        batch_size=4,
        first_batch=0,
        on_render=lambda b: rendered.append(len(b)),
        prefetch=2,
    )
    assert calls == [4, 4] and n == 8
    assert len(rendered) < len(views) // 4  # the views after the stop were never all rendered
    assert _inference_threads() == []  # the thread ended with the loop


def test_an_error_in_the_hook_stops_everything_and_is_raised(frypan, lite0, renderer, views):
    def broken(batch, scores):
        raise RuntimeError("hook failed")

    with pytest.raises(RuntimeError, match="hook failed"):
        render_and_score(frypan, lite0, views, RenderSettings(size=64), broken, renderer=renderer, batch_size=8)
    assert _inference_threads() == []
