"""Segmenting a scene's objects: IoU and matching by hand, the footprint split on drawn shapes, real touching objects."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from viewvote import Renderer
from viewvote.scene.segment import (
    NOISE,
    SUPPORT,
    flood,
    match_segments,
    merge_regions,
    neck_lengths,
    segment_iou,
    segment_objects,
    split_score,
    watershed_regions,
)
from viewvote.scene.settings import SceneSettings
from viewvote.scene.simulate import SimulationSettings, simulate_scene
from viewvote.scene.support import find_support

CELL = 0.002


@pytest.fixture(scope="module")
def gl() -> Iterator[Renderer]:
    with Renderer() as r:
        yield r


def test_segment_iou_and_matching_by_hand() -> None:
    predicted = np.array([0, 0, 1, 1, -1, -2])
    truth = np.array([0, 0, 0, 1, 1, -1])
    iou = segment_iou(predicted, truth)
    # truth 0 = points {0, 1, 2}, truth 1 = {3, 4}; segment 0 = {0, 1}, segment 1 = {2, 3}
    assert iou == pytest.approx(np.array([[2 / 3, 1 / 4], [0.0, 1 / 3]]))
    assert match_segments(predicted, truth) == [(0, 0, pytest.approx(2 / 3)), (1, 1, pytest.approx(1 / 3))]
    assert match_segments(np.full(4, -1), np.array([0, 0, 1, 1])) == [(0, -1, 0.0), (1, -1, 0.0)]


def test_split_score_by_hand() -> None:
    assert split_score(0.01, 0.04, 0.05) == pytest.approx(1 - 0.01 / 0.08)
    assert split_score(0.2, 0.04, 0.05) == 0.0  # a neck wider than the smaller part: no neck
    assert split_score(0.2, 0.04, 0.05, 0.10, 0.02) == pytest.approx(0.8)  # a tall object beside a flat one
    assert split_score(0.01, 0.0, 0.05) == 0.0


def test_neck_length_of_a_straight_border() -> None:
    regions = np.array([[1, 1, 2, 2]] * 3 + [[0, 0, 0, 0]])
    assert neck_lengths(regions, CELL) == {(1, 2): pytest.approx(3 * CELL)}


def test_flood_splits_a_bar_between_two_markers() -> None:
    mask = np.ones((1, 9), bool)
    markers = np.zeros((1, 9), np.int64)
    markers[0, 0], markers[0, 8] = 1, 2
    labels = flood(markers, np.zeros((1, 9)), mask)
    assert labels.tolist() == [[1, 1, 1, 1, 1, 2, 2, 2, 2]] or labels.tolist() == [[1, 1, 1, 1, 2, 2, 2, 2, 2]]


def _discs(centres: list[tuple[float, float]], radius: float, shape: tuple[int, int] = (80, 140)) -> np.ndarray:
    rows, cols = np.mgrid[: shape[0], : shape[1]]
    mask = np.zeros(shape, bool)
    for r, c in centres:
        mask |= (rows - r) ** 2 + (cols - c) ** 2 <= radius**2
    return mask


def test_two_touching_discs_split_and_a_bar_does_not() -> None:
    discs = _discs([(40, 40), (40, 79)], 20)  # 4 cm discs overlapping by a sliver
    regions, distance = watershed_regions(discs, CELL, 0.012)
    merged, kept, inside = merge_regions(regions, distance, CELL, 0.45)
    assert merged.max() == 2 and min(kept.values()) > 0.6 and not inside
    cols = np.mgrid[: discs.shape[0], : discs.shape[1]][1]
    left, right = discs & (cols < 59.5), discs & (cols > 59.5)  # the cells nearer each centre
    ideal = np.where(left, 0, np.where(right, 1, -1))
    assert segment_iou(merged.ravel() - 1, ideal.ravel()).diagonal().min() > 0.95
    bar = np.zeros((40, 140), bool)
    bar[10:30, 10:130] = True  # a 4 x 24 cm box seen from above: a ridge of equal peaks
    regions, distance = watershed_regions(bar, CELL, 0.012)
    merged, _, _ = merge_regions(regions, distance, CELL, 0.45)
    assert merged.max() == 1
    # a disc with a thin handle (a pan): one region
    pan = _discs([(40, 40)], 30, (80, 160))
    pan[36:44, 70:150] = True
    regions, distance = watershed_regions(pan, CELL, 0.012)
    assert regions.max() == 1


def test_touching_real_objects(gl: Renderer) -> None:
    scene = simulate_scene(
        ["red_coffee_mug", "chefmate_8_frypan", "wine_bottle"],
        SimulationSettings(arrangement="touching", size=320, seed=1),
        renderer=gl,
    )
    cloud, truth = scene.cloud("camera")
    support = find_support(cloud.points, viewpoint=np.zeros(3))
    segmentation = segment_objects(cloud.points, support)
    assert len(segmentation) == 3
    matches = match_segments(segmentation.labels, truth)
    assert all(iou >= 0.9 for _, _, iou in matches), matches
    assert sum(s.split for s in segmentation.segments) >= 2  # the touching ones came out of one cluster
    assert all(0.45 <= s.confidence <= 1 for s in segmentation.segments)
    assert set(np.unique(segmentation.labels)) <= {SUPPORT, NOISE, 0, 1, 2}
    whole = segment_objects(cloud.points, support, SceneSettings(split=False))
    assert len(whole) < 3  # without splitting the touching objects stay one cluster
