"""The support of a scene: the plane fit against numpy's least squares, tables, bins, and scenes without one."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from viewvote import Renderer
from viewvote.scans.simulate import ScanSettings, simulate_scans
from viewvote.scene.errors import NoSupportError
from viewvote.scene.segment import match_segments, segment_objects
from viewvote.scene.settings import SceneSettings
from viewvote.scene.simulate import SimulationSettings, simulate_scene
from viewvote.scene.support import find_support, fit_plane, heights, orthonormal_axes, support_frame


@pytest.fixture(scope="module")
def gl() -> Iterator[Renderer]:
    with Renderer() as r:
        yield r


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, cos)))


def _lstsq_normal(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The plane z = a x + b y + c fitted by numpy's least squares, as a unit normal (+z side) and offset."""
    design = np.column_stack([points[:, 0], points[:, 1], np.ones(len(points))])
    (a, b, c), *_ = np.linalg.lstsq(design, points[:, 2], rcond=None)
    n = np.array([-a, -b, 1.0])
    length = float(np.linalg.norm(n))
    return n / length, -c / length


def test_fit_plane_matches_numpy_least_squares() -> None:
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.3, 0.3, (2000, 2))
    z = 0.1 * xy[:, 0] - 0.2 * xy[:, 1] + 0.3 + rng.normal(0, 1e-4, 2000)
    points = np.column_stack([xy, z])
    normal, d = fit_plane(points)
    reference, ref_d = _lstsq_normal(points)
    assert _angle_deg(normal, reference) < 0.01
    assert normal @ reference > 0 and d == pytest.approx(ref_d, abs=1e-4)
    assert np.abs(heights(points, normal, d)).max() < 1e-3


def test_support_frame_is_a_rotation_with_z_on_the_normal() -> None:
    normal = np.array([0.2, -0.3, 0.9]) / np.linalg.norm([0.2, -0.3, 0.9])
    axes = orthonormal_axes(normal)
    assert np.allclose(axes.T @ axes, np.eye(3)) and np.linalg.det(axes) == pytest.approx(1.0)
    frame = support_frame(normal, [1.0, 2.0, 3.0])
    assert np.allclose(frame[:3, 2], normal) and np.allclose(frame[:3, 3], [1, 2, 3])


def test_empty_table_seen_by_a_depth_camera(gl: Renderer) -> None:
    scene = simulate_scene([], SimulationSettings(size=160, seed=2), renderer=gl)
    cloud, truth = scene.cloud("camera")
    assert (truth == -1).all() and len(cloud) > 5000
    support = find_support(cloud.points, viewpoint=np.zeros(3))
    assert support.kind == "table" and not support.walls
    # against numpy's least squares in the scene frame, where the table is z = 0
    in_scene = cloud.points @ scene.scans[0].pose[:3, :3].T + scene.scans[0].pose[:3, 3]
    assert np.abs(in_scene[:, 2]).max() < 0.005  # the simulated table is the plane z = 0, with 0.5 mm noise
    reference, _ = _lstsq_normal(in_scene)
    normal_in_scene = scene.scans[0].pose[:3, :3] @ support.normal
    assert _angle_deg(normal_in_scene, reference) < 0.2 and normal_in_scene[2] > 0  # up, towards the camera
    assert support.d > 0  # the camera (the origin) is above the table
    assert support.mask.mean() > 0.99
    assert len(segment_objects(cloud.points, support)) == 0


def test_bin_floor_and_walls(gl: Renderer) -> None:
    scene = simulate_scene(["white_bowl", "butter"], SimulationSettings(support="bin", size=240, seed=4), renderer=gl)
    cloud, truth = scene.cloud("camera")
    support = find_support(cloud.points, SceneSettings(), viewpoint=np.zeros(3))
    assert support.kind == "bin" and len(support.walls) >= 2
    for wall in support.walls:
        assert abs(90 - _angle_deg(wall.normal, support.normal)) < 2
    segmentation = segment_objects(cloud.points, support)
    assert len(segmentation) == 2
    assert all(iou >= 0.9 for _, _, iou in match_segments(segmentation.labels, truth))
    # a table is not asked to have walls; a bin is, and a table scene has none
    with pytest.raises(NoSupportError, match="no bin walls"):
        table, _ = simulate_scene([], SimulationSettings(size=120), renderer=gl).cloud("camera")
        find_support(table.points, SceneSettings(support="bin"), name="table.ply")


def test_a_scan_without_a_table_has_no_support(gl: Renderer, mug_path) -> None:
    scans = simulate_scans(mug_path, ScanSettings(n_scans=1, size=160), renderer=gl)
    with pytest.raises(NoSupportError, match=r"^mug\.ply: no support plane"):
        find_support(scans[0].points, name="mug.ply")
    with pytest.raises(NoSupportError, match="too few"):
        find_support(scans[0].points[:20], name="mug.ply")
