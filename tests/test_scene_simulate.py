"""The scene simulator: the catalogue keeps the held-out objects out, poses settle and keep their gaps, the truth is right."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from viewvote import Renderer
from viewvote.errors import SettingsError
from viewvote.scans.simulate import ground_truth_mesh
from viewvote.scene.simulate import (
    EXCLUDED,
    SimulatedScene,
    SimulationSettings,
    catalogue,
    hull_outline,
    is_excluded,
    load_object,
    outline_distance,
    simulate_scene,
)

NAMES = ["red_coffee_mug", "chefmate_8_frypan", "wine_bottle"]


@pytest.fixture(scope="module")
def gl() -> Iterator[Renderer]:
    with Renderer() as r:
        yield r


@pytest.fixture(scope="module")
def apart(gl: Renderer) -> SimulatedScene:
    return simulate_scene(["porcelain_mug", "akita_black_bowl", "butter"], SimulationSettings(size=200, seed=5), renderer=gl)


def test_catalogue_never_holds_the_held_out_objects() -> None:
    objects = catalogue()
    assert {"red_coffee_mug", "chefmate_8_frypan", "wine_bottle", "basket"} <= set(objects)
    for name, obj in objects.items():
        assert not is_excluded(name, obj.files)
        assert not any(word in str(f).lower() for f in obj.files for word in EXCLUDED)
        assert obj.labels and all(f.is_file() for f in obj.files)
    for held_out in (
        "milk",
        "ketchup",
        "bbq_sauce",
        "moka_pot",
        "libero_mug",
        "libero_mug_yellow",
        "panda",
        "teapot",
        "soccerball",
    ):
        assert is_excluded(held_out)
    with pytest.raises(SettingsError, match="never placed"):
        simulate_scene(["milk"], pool={"milk": next(iter(objects.values()))})
    with pytest.raises(SettingsError, match="unknown scene object"):
        simulate_scene(["no_such_object"])


def test_outline_distance_of_squares_by_hand() -> None:
    square = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    a = hull_outline(square, step=0.001)
    assert outline_distance(a, a + np.array([0.15, 0.0])) == pytest.approx(0.05, abs=1e-9)
    assert outline_distance(a, a + np.array([0.05, 0.05])) == 0.0  # overlapping
    assert outline_distance(a, hull_outline(square * 0.2 + 0.04)) == 0.0  # one inside the other


def _footprints(scene: SimulatedScene) -> list[np.ndarray]:
    pool = catalogue()
    out = []
    for placed in scene.objects:
        _, verts = load_object(pool[placed.name])
        moved = verts @ placed.pose[:3, :3].T + placed.pose[:3, 3]
        out.append(moved)
    return out


def test_objects_rest_on_the_table_apart(apart: SimulatedScene) -> None:
    moved = _footprints(apart)
    for verts in moved:
        assert verts[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # settled on the table
    outlines = [hull_outline(v[:, :2]) for v in moved]
    for i in range(len(outlines)):
        for j in range(i + 1, len(outlines)):
            assert outline_distance(outlines[i], outlines[j]) >= 0.03 - 1e-9


def test_truth_labels_points_on_their_object(apart: SimulatedScene) -> None:
    from scipy.spatial import cKDTree

    points, colors, truth = apart.merged()
    assert set(np.unique(truth)) == {-1, 0, 1, 2} and colors.dtype == np.uint8
    assert np.abs(points[truth == -1, 2]).max() < 0.004  # the table, z = 0, 0.5 mm noise
    pool = catalogue()
    for k, placed in enumerate(apart.objects):
        model, _ = load_object(pool[placed.name])
        mesh = ground_truth_mesh(model, pool[placed.name].unit)
        surface = np.asarray(mesh.sample(20000, seed=k)) @ placed.pose[:3, :3].T + placed.pose[:3, 3]  # type: ignore[attr-defined]
        mine = points[truth == k]
        distance = cKDTree(surface).query(mine)[0]
        assert np.median(distance) < 0.003 and len(mine) > 200


def test_seeded_and_touching(gl: Renderer) -> None:
    settings = SimulationSettings(arrangement="touching", size=120, seed=9)
    a = simulate_scene(NAMES, settings, renderer=gl)
    b = simulate_scene(NAMES, settings, renderer=gl)
    assert np.array_equal(a.scans[0].points, b.scans[0].points) and np.array_equal(a.scans[0].truth, b.scans[0].truth)
    outlines = [hull_outline(v[:, :2]) for v in _footprints(a)]
    for i, outline in enumerate(outlines):
        nearest = min(outline_distance(outline, other) for j, other in enumerate(outlines) if j != i)
        assert nearest <= 0.001 + 1e-4  # each touches another (within 0.1 mm of the contact gap)
    for i in range(len(outlines)):
        for j in range(i + 1, len(outlines)):
            assert outline_distance(outlines[i], outlines[j]) >= 0.0005 - 1e-9  # none overlaps


def test_turntable_of_the_whole_scene(gl: Renderer) -> None:
    scene = simulate_scene(["wine_bottle"], SimulationSettings(n_scans=3, size=120, on_side=1.0, seed=2), renderer=gl)
    assert len(scene.scans) == 3 and scene.objects[0].on_side
    first, second = scene.scans[0].pose, scene.scans[1].pose
    turn = first @ np.linalg.inv(second)  # the table turned 120 degrees about +Z between the scans
    assert np.allclose(turn[2, :3], [0, 0, 1], atol=1e-9)
    assert np.degrees(np.arctan2(turn[1, 0], turn[0, 0])) == pytest.approx(120.0, abs=1e-6)
    points, _, truth = scene.merged()
    assert len(points) == sum(len(s) for s in scene.scans)
    lying = points[truth == 0]
    assert np.ptp(lying[:, 2]) < 0.1  # the 32 cm bottle lies on its side
    cloud, _ = scene.cloud("scene")
    assert np.array_equal(cloud.points, points)
    with pytest.raises(SettingsError, match="one scan"):
        scene.cloud("camera")
