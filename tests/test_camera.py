"""Projection and view matrices against textbook values (OpenGL reference pages)."""

import math

import numpy as np
import pytest

from viewvote.errors import SettingsError
from viewvote.render.camera import crop_to_box, distance_for_fill, frustum, look_at, orthographic, perspective


def test_frustum_matches_hand_derived_glfrustum():
    # glFrustum(l=-1, r=3, b=-2, t=2, n=1, f=5), worked out by hand from the man page
    expected = np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0], [0, 0, -1.5, -2.5], [0, 0, -1, 0]])
    np.testing.assert_allclose(frustum(-1, 3, -2, 2, 1, 5), expected)


def test_perspective_is_gluperspective():
    # fovy 90 deg, aspect 1, n=1, f=3: cot(45) = 1, (f+n)/(n-f) = -2, 2fn/(n-f) = -3
    expected = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -2, -3], [0, 0, -1, 0]])
    np.testing.assert_allclose(perspective(90, 1, 1, 3), expected, atol=1e-12)
    # the paper's Eq. 1 in terms of f = cot(fovy / 2) and the aspect ratio
    fovy, aspect, n, f = 37.0, 1.5, 0.3, 12.0
    c = 1 / math.tan(math.radians(fovy) / 2)
    eq1 = np.array([[c / aspect, 0, 0, 0], [0, c, 0, 0], [0, 0, (f + n) / (n - f), 2 * f * n / (n - f)], [0, 0, -1, 0]])
    np.testing.assert_allclose(perspective(fovy, aspect, n, f), eq1)


def test_perspective_maps_near_and_far_corners_to_the_ndc_cube():
    n, f = 0.5, 4.0
    p = perspective(60, 1.0, n, f)
    h = n * math.tan(math.radians(30))
    for x, y, z, expect in [(-h, -h, -n, (-1, -1, -1)), (h, h, -n, (1, 1, -1)), (h * f / n, -h * f / n, -f, (1, -1, 1))]:
        clip = p @ np.array([x, y, z, 1.0])
        np.testing.assert_allclose(clip[:3] / clip[3], expect, atol=1e-12)


def test_orthographic_matches_hand_derived_glortho():
    # glOrtho(l=-1, r=3, b=-2, t=2, n=1, f=5)
    expected = np.array([[0.5, 0, 0, -0.5], [0, 0.5, 0, 0], [0, 0, -0.5, -1.5], [0, 0, 0, 1]])
    np.testing.assert_allclose(orthographic(-1, 3, -2, 2, 1, 5), expected)
    # near plane -> z_ndc = -1, far plane -> +1 (the paper's printed Eq. 2 has the signs flipped)
    m = orthographic(-1, 1, -1, 1, 1, 5)
    assert (m @ [0, 0, -1, 1])[2] == pytest.approx(-1)
    assert (m @ [0, 0, -5, 1])[2] == pytest.approx(1)


@pytest.mark.parametrize("bad", [(1, 1, 0, 1, 1, 2), (0, 1, 0, 1, 0, 2), (0, 1, 0, 1, 3, 2)])
def test_frustum_rejects_degenerate_volumes(bad):
    with pytest.raises(SettingsError):
        frustum(*bad)


def test_look_at_is_rigid_and_maps_eye_and_target():
    eye, target = np.array([3.0, -2.0, 1.5]), np.array([0.2, 0.1, -0.3])
    m = look_at(eye, target, [0, 0, 1])
    r = m[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(m @ [*eye, 1], [0, 0, 0, 1], atol=1e-12)
    t = m @ [*target, 1]
    np.testing.assert_allclose(t[:2], 0, atol=1e-12)
    assert t[2] == pytest.approx(-np.linalg.norm(target - eye))


def test_distance_for_fill_makes_the_sphere_tangent_to_the_fill_window():
    fovy, fill, r = 30.0, 0.8, 1.0
    d = distance_for_fill(r, fill, fovy)
    # the tangent cone's half angle asin(r/d) must project to fill * tan(fovy/2)
    assert math.tan(math.asin(r / d)) == pytest.approx(fill * math.tan(math.radians(fovy / 2)))
    assert distance_for_fill(r, 0.5, fovy) > d
    with pytest.raises(SettingsError):
        distance_for_fill(r, 0.0, fovy)


def test_crop_to_box_maps_the_square_around_the_box_onto_the_viewport():
    lo, hi = np.array([0.1, -0.5]), np.array([0.5, 0.3])  # half-sides 0.2 and 0.4 -> square half 0.4
    m = crop_to_box(lo, hi, margin=0.0)
    corner = m @ [0.3 + 0.4, -0.1 + 0.4, 0.0, 1.0]
    np.testing.assert_allclose(corner[:2], [1, 1])
    centre = m @ [0.3, -0.1, 0.5, 1.0]
    np.testing.assert_allclose(centre[:3], [0, 0, 0.5], atol=1e-12)
