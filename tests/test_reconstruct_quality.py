"""Geometry metrics: Chamfer distance, F-score and pose errors against brute force and known cases."""

import numpy as np
import pytest
import trimesh

from viewvote.errors import SettingsError
from viewvote.reconstruct.quality import (
    chamfer_distance,
    fscore,
    nearest_distances,
    relative_pose_errors,
    rotation_angle_deg,
    sample_surface,
    surface_metrics,
)


def _brute_nn(a, b):
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min(axis=1)


def _brute(a, b, tau):
    da, db = _brute_nn(a, b), _brute_nn(b, a)
    p, r = (da <= tau).mean(), (db <= tau).mean()
    return (da.mean() + db.mean()) / 2, ((da**2).mean() + (db**2).mean()) / 2, p, r, 0 if p + r == 0 else 2 * p * r / (p + r)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_brute_force_on_small_sets(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(300, 3)), rng.normal(size=(211, 3)) + 0.1
    chamfer, chamfer_sq, p, r, f = _brute(a, b, 0.3)
    assert nearest_distances(a, b) == pytest.approx(_brute_nn(a, b), abs=1e-12)
    assert chamfer_distance(a, b) == pytest.approx(chamfer, rel=1e-12)
    assert chamfer_distance(a, b, squared=True) == pytest.approx(chamfer_sq, rel=1e-12)
    assert fscore(a, b, 0.3) == pytest.approx((f, p, r), rel=1e-12)
    m = surface_metrics(a, b, 0.3)
    measured = (m.chamfer, m.chamfer_squared, m.precision, m.recall, m.fscore)
    assert measured == pytest.approx((chamfer, chamfer_sq, p, r, f), rel=1e-12)
    assert m.hausdorff == pytest.approx(max(_brute_nn(a, b).max(), _brute_nn(b, a).max()))
    assert (m.n_a, m.n_b) == (300, 211)


def test_identical_sets_are_perfect_and_symmetric():
    rng = np.random.default_rng(3)
    a = rng.uniform(size=(500, 3))
    assert chamfer_distance(a, a) == 0.0
    assert fscore(a, a, 1e-9) == (1.0, 1.0, 1.0)
    b = rng.uniform(size=(400, 3))
    assert chamfer_distance(a, b) == pytest.approx(chamfer_distance(b, a))


def test_shifted_copy_has_chamfer_equal_to_the_shift():
    # points far apart (spacing > 2 x shift): every nearest neighbour is the shifted twin
    grid = np.stack(np.meshgrid(*[np.arange(5.0)] * 3), -1).reshape(-1, 3)
    shift = np.array([0.1, -0.2, 0.05])
    s = float(np.linalg.norm(shift))
    assert chamfer_distance(grid, grid + shift) == pytest.approx(s, rel=1e-12)
    assert chamfer_distance(grid, grid + shift, squared=True) == pytest.approx(s**2, rel=1e-12)
    assert fscore(grid, grid + shift, 0.99 * s)[0] == 0.0
    assert fscore(grid, grid + shift, 1.01 * s)[0] == 1.0


def test_plane_shifted_along_its_normal_by_a_known_distance():
    # a sampled square and its copy 2 mm above: every nearest neighbour is the twin (the others are farther)
    square = trimesh.Trimesh([[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    a = sample_surface(square, 40_000, seed=0)
    b = a + np.array([0.0, 0.0, 0.002])
    assert chamfer_distance(a, b) == pytest.approx(0.002, rel=1e-9)
    assert fscore(a, b, 0.0021) == (1.0, 1.0, 1.0)
    assert fscore(a, b, 0.0019)[0] == 0.0
    # independent samples of the shifted plane: the sampling adds to the distance, less the denser it is
    lifted = square.copy()
    lifted.apply_translation([0, 0, 0.002])
    coarse, dense = chamfer_distance(square, lifted, n=5_000), chamfer_distance(square, lifted, n=100_000)
    assert 0.002 < dense < coarse and dense == pytest.approx(0.002, rel=0.03)


def test_half_covered_ground_truth_has_recall_one_half():
    rng = np.random.default_rng(4)
    truth = rng.uniform(size=(2000, 3))
    recon = truth[truth[:, 0] < 0.5]  # only half of the object reconstructed, exactly
    f, p, r = fscore(recon, truth, 1e-6)
    assert p == 1.0
    assert r == pytest.approx((truth[:, 0] < 0.5).mean())
    assert f == pytest.approx(2 * r / (1 + r))


def test_meshes_are_sampled_by_area_and_seeded():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    a, b = sample_surface(sphere, 5000, seed=1), sample_surface(sphere, 5000, seed=1)
    assert np.array_equal(a, b)
    assert np.linalg.norm(a, axis=1) == pytest.approx(np.full(5000, 0.05), abs=2e-4)
    bigger = sphere.copy()
    bigger.apply_scale(1.02)  # 1 mm larger radius: chamfer just above 1 mm (sample spacing 0.4 mm)
    assert 0.001 < chamfer_distance(sphere, bigger, n=200_000) < 0.00106


def test_bad_inputs_raise_settings_errors():
    with pytest.raises(SettingsError, match="empty"):
        chamfer_distance(np.zeros((0, 3)), np.ones((3, 3)))
    with pytest.raises(SettingsError, match=r"shape \(N, 3\)"):
        chamfer_distance(np.zeros((4, 2)), np.ones((3, 3)))
    with pytest.raises(SettingsError, match="NaN"):
        fscore(np.array([[np.nan, 0, 0]]), np.ones((3, 3)), 0.1)
    with pytest.raises(SettingsError, match="positive"):
        fscore(np.ones((3, 3)), np.ones((3, 3)), 0.0)


def _pose(angle_deg, axis, t):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(angle_deg)
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    m[:3, 3] = t
    return m


def test_relative_pose_errors_ignore_the_common_frame_and_measure_the_residual():
    truth = [_pose(24 * i, [0, 0, 1], [0.1 * i, 0, 0]) for i in range(5)]
    frame = _pose(33, [1, 2, 3], [0.5, -0.2, 0.1])
    same = [frame @ t for t in truth]
    err = relative_pose_errors(same, truth)
    assert err.max_rotation_deg < 1e-6 and err.max_translation < 1e-9
    wrong = list(same)
    wrong[3] = wrong[3] @ _pose(2.0, [0, 1, 0], [0, 0, 0])
    points = [np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])] * 5
    err = relative_pose_errors(wrong, truth, points)
    assert err.rotation_deg[3] == pytest.approx(2.0) and err.rotation_deg[[0, 1, 2, 4]].max() < 1e-6
    assert err.displacement[3] == pytest.approx(2 * np.sin(np.radians(1.0)), rel=1e-6)  # chord of a 2 deg turn at radius 1
    assert rotation_angle_deg(_pose(170, [1, 1, 0], [0, 0, 0])[:3, :3]) == pytest.approx(170)
    with pytest.raises(SettingsError):
        relative_pose_errors(truth[:2], truth)
