"""The view sphere: the paper's counts and angles, well-defined poses, the Fibonacci layout."""

import numpy as np
import pytest

from viewvote.errors import SettingsError
from viewvote.render.camera import look_at
from viewvote.views import ViewSphere


@pytest.mark.parametrize(
    "max_polar, n_views, polars",
    [
        (180, 420, [0, 30, 60, 90, 120, 150, 180]),
        (120, 300, [0, 30, 60, 90, 120]),
        (90, 240, [0, 30, 60, 90]),
    ],
)
def test_paper_view_counts(max_polar, n_views, polars):
    sphere = ViewSphere(max_polar=max_polar)
    views = sphere.views()
    assert len(views) == len(sphere) == n_views
    assert sphere.polars == polars
    assert sphere.azimuths == [6.0 * i for i in range(60)]
    assert sorted({v.polar for v in views}) == polars
    assert [v.index for v in views] == list(range(n_views))
    # ring by ring: the first 60 views are the top ring, azimuth increasing
    assert [v.azimuth for v in views[:60]] == sphere.azimuths
    assert all(v.polar == 0 for v in views[:60])


def test_view_zero_looks_straight_down():
    view = ViewSphere().views()[0]
    pose = view.pose(3.0)
    np.testing.assert_allclose(pose[:3, 3], [0, 0, 3], atol=1e-12)
    np.testing.assert_allclose(-pose[:3, 2], [0, 0, -1], atol=1e-12)  # camera looks down its -Z


def test_poses_are_orthonormal_right_handed_and_look_at_the_centre():
    for view in ViewSphere(azimuth_step=15, polar_step=15).views():
        pose = view.pose(2.5)
        r = pose[:3, :3]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        forward = -r[:, 2]
        np.testing.assert_allclose(pose[:3, 3] + 2.5 * forward, view.center, atol=1e-12)
        np.testing.assert_allclose(view.view_matrix(2.5) @ pose, np.eye(4), atol=1e-12)


def test_view_matrix_equals_glu_look_at_off_the_poles():
    for view in ViewSphere(azimuth_step=30).views():
        if 0 < view.polar < 180:
            np.testing.assert_allclose(view.view_matrix(4.0), look_at(view.eye(4.0), view.center, [0, 0, 1]), atol=1e-12)


def test_equator_camera_has_world_up_and_angles_match_position():
    sphere = ViewSphere()
    view = next(v for v in sphere.views() if v.polar == 90 and v.azimuth == 90)
    np.testing.assert_allclose(view.direction, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(view.up, [0, 0, 1], atol=1e-12)


def test_pole_ring_rotates_in_plane_with_the_azimuth():
    top = ViewSphere().views()[:60]
    ups = np.array([v.up for v in top])
    assert np.allclose([v.direction for v in top], [0, 0, 1])
    angles = np.degrees(np.arctan2(ups[:, 1], ups[:, 0])) % 360
    np.testing.assert_allclose(np.diff(angles) % 360, 6.0, atol=1e-9)


def test_fibonacci_sphere_is_even():
    sphere = ViewSphere(layout="fibonacci", n_views=400)
    d = np.array([v.direction for v in sphere.views()])
    assert len(d) == 400
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1)
    assert abs(d[:, 2].mean()) < 1e-3  # equal areas: z uniform on [-1, 1]
    nearest = np.sort(np.linalg.norm(d[:, None] - d[None], axis=2), axis=1)[:, 1]
    assert nearest.std() / nearest.mean() < 0.15
    cap = ViewSphere(layout="fibonacci", n_views=100, max_polar=90)
    assert max(v.polar for v in cap.views()) <= 90


@pytest.mark.parametrize(
    "kwargs",
    [{"max_polar": 200}, {"min_polar": 100, "max_polar": 90}, {"azimuth_step": 0}, {"layout": "spiral"}, {"radius": 0.5}],
)
def test_bad_settings_raise(kwargs):
    with pytest.raises(SettingsError):
        ViewSphere(**kwargs).views()
