"""Point-cloud splats: the level-of-detail, supersampled path against the old one, on a real scan.

The clouds are sampled (with colours and normals) from the bundled frying-pan scan and loaded
through ``load_model``. ``Renderer._legacy_splats`` keeps the old path (every point, MSAA,
per-fragment lighting) reachable for the comparison.
"""

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from viewvote import Model3D, Renderer, RenderSettings, ViewSphere, load_model, render_views
from viewvote.model.pointcloud import PointCloud
from viewvote.render import camera_distance, projection_matrix, splats
from viewvote.render.splats import morton_order, voxel_subset

VIEWS = ViewSphere(azimuth_step=60, polar_step=45).views()  # 6 azimuths x 5 rings, from above to below
SETTINGS = RenderSettings(size=224)  # the defaults: perspective, fill 0.9, headlight, 4x MSAA


@pytest.fixture(scope="module")
def scan(frypan_path):
    return trimesh.load(frypan_path, process=False, force="mesh")


def _cloud(scan, n, seed, folder):
    """``n`` points sampled from the scan's textured surface, saved as x y z r g b nx ny nz and loaded."""
    points, faces, colors = trimesh.sample.sample_surface(scan, n, sample_color=True, seed=seed)
    path = folder / f"frypan_{n}_{seed}.npy"
    np.save(path, np.hstack([points, np.asarray(colors)[:, :3] / 255.0, scan.face_normals[faces]]))
    return load_model(path)


@pytest.fixture(scope="module")
def cloud_100k(scan, tmp_path_factory):
    return _cloud(scan, 100_000, 0, tmp_path_factory.mktemp("clouds"))


@pytest.fixture(scope="module")
def legacy():
    with Renderer() as r:
        r._legacy_splats = True
        yield r


def _render(model, renderer, settings=SETTINGS, views=VIEWS):
    return render_views(model, views, settings, mask=True, renderer=renderer)


def _mad(a, b):
    """Mean absolute difference, grey levels per pixel and channel, over the pixels either render covers."""
    union = a.masks | b.masks
    return float(np.abs(a.images.astype(int) - b.images.astype(int)).mean(axis=-1)[union].mean())


def _iou(a, b):
    return float((a.masks & b.masks).sum() / (a.masks | b.masks).sum())


def _interior_mean(batch):
    """Mean grey level of the pixels at least 2 pixels inside the silhouette (no edge blending)."""
    inner = np.stack([ndimage.binary_erosion(m, iterations=2) for m in batch.masks])
    return float(batch.images[inner].mean())


def test_splats_look_like_the_old_path_within_the_noise_of_resampling_the_scan(scan, cloud_100k, renderer, legacy, tmp_path):
    new, old = _render(cloud_100k, renderer), _render(cloud_100k, legacy)
    resampled = _render(_cloud(scan, 100_000, 1, tmp_path), legacy)
    # the silhouette: IoU 0.974 measured (0.991 between two samplings, both old)
    assert _iou(new, old) >= 0.95
    # per pixel, the new path differs from the old less than two samplings of the scan do under
    # the old path (measured 21 vs 23 grey levels: the scan's speckled texture)
    assert _mad(new, old) <= _mad(resampled, old) <= 30


def test_splat_colours_are_the_scans_not_the_background(cloud_100k, frypan, renderer, legacy):
    """MSAA tested the round splat once per pixel and let the background through between samples.

    The supersampled path shades each sample: the pan's colour no longer depends on the
    background and matches the textured mesh render (the old path's was 12 levels lighter).
    """
    views = VIEWS[::2]
    black = RenderSettings(size=224, background=(0, 0, 0))
    mesh = _interior_mean(_render(frypan, renderer, views=views))
    new_white, new_black = (_interior_mean(_render(cloud_100k, renderer, s, views)) for s in (SETTINGS, black))
    old_white, old_black = (_interior_mean(_render(cloud_100k, legacy, s, views)) for s in (SETTINGS, black))
    assert abs(new_white - new_black) < 1.5
    assert abs(new_white - mesh) < 3
    assert old_white - old_black > 8  # the old path's bias, for the record
    assert abs(old_white - mesh) > 3 * abs(new_white - mesh)


def test_a_denser_scan_is_drawn_at_a_level_of_detail_and_looks_the_same(scan, cloud_100k, renderer, tmp_path):
    dense = _cloud(scan, 400_000, 2, tmp_path)
    a, b = _render(cloud_100k, renderer), _render(dense, renderer)
    assert _iou(a, b) >= 0.97
    assert abs(_interior_mean(a) - _interior_mean(b)) < 2
    # at 224 px both clouds are denser than the image (~4 and ~16 points per pixel): about as many
    # points are drawn for each, one per cube of at most a pixel
    d = camera_distance(SETTINGS)
    pixel = d / (projection_matrix(SETTINGS, d)[1, 1] * 224 / 2)  # model units per pixel at the centre
    drawn = {}
    for model in (cloud_100k, dense):
        render_views(model, VIEWS[:1], SETTINGS, renderer=renderer)
        (splats,) = renderer._clouds
        _, drawn[len(splats)], side = splats.level(pixel)
        assert 0.7 * pixel < side <= pixel
    assert drawn[100_000] < 0.5 * 100_000 and drawn[400_000] < 1.3 * drawn[100_000]
    # at 2048 px a pixel is finer than the 100k cloud's spacing: every point is drawn
    render_views(cloud_100k, VIEWS[:1], SETTINGS, renderer=renderer)
    (splats,) = renderer._clouds
    assert splats.level(pixel * 224 / 2048)[1:] == (100_000, 0.0)


def test_the_level_of_detail_changes_a_render_little(cloud_100k, renderer, monkeypatch):
    lod = _render(cloud_100k, renderer)
    monkeypatch.setattr(splats, "LOD_VOXEL_PIXELS", 1e-3)  # no level coarse enough: every point is drawn
    every = _render(cloud_100k, renderer)
    # measured: IoU 0.995, 4.0 grey levels (3.5 between two samplings of the scan, every point drawn)
    assert _iou(lod, every) >= 0.98 and _mad(lod, every) <= 6


def test_levels_are_random_points_one_per_cube_in_morton_order(cloud_100k):
    points = cloud_100k.clouds[0].points
    order = morton_order(points)
    assert sorted(order) == list(range(len(points)))
    steps = np.linalg.norm(np.diff(points[order], axis=0), axis=1)
    assert np.median(steps) < 0.2 * np.median(np.linalg.norm(np.diff(points, axis=0), axis=1))  # neighbours follow
    side = 0.02
    keep = voxel_subset(points, side, np.random.default_rng(0).permutation(len(points)))
    cells = np.floor((points - points.min(axis=0)) / side).astype(int)
    assert len(keep) == len(np.unique(cells, axis=0)) == len(np.unique(cells[keep], axis=0))  # one per occupied cube
    assert np.all(np.diff(keep) > 0)


def test_mesh_renders_are_unchanged(frypan, renderer, legacy):
    for msaa in (4, 0):
        settings = RenderSettings(size=224, msaa=msaa)
        new, old = _render(frypan, renderer, settings, VIEWS[::3]), _render(frypan, legacy, settings, VIEWS[::3])
        assert np.array_equal(new.images, old.images) and np.array_equal(new.masks, old.masks)


@pytest.mark.parametrize("size_setting", [{"point_radius": 0.05}, {"point_size": 15.0}])
def test_point_radius_and_point_size_keep_their_meaning(renderer, size_setting):
    """One point at the centre: a disc of the radius (model units) or diameter (pixels) asked for.

    (The old MSAA path drew it without smoothing and half a pixel off the centre.)
    """
    one = Model3D([], [PointCloud(np.zeros((1, 3), np.float32), np.array([[200, 30, 30, 255]], np.uint8))], source=("one point",))
    settings = RenderSettings(size=224, **size_setting)
    d = camera_distance(settings)
    diameter = size_setting.get("point_size") or 2 * 0.05 * projection_matrix(settings, d)[1, 1] * 224 / 2 / d
    for image, mask in zip(*(lambda b: (b.images, b.masks))(_render(one, renderer, settings, VIEWS[:2])), strict=True):
        # the pixels with at least 2 of their 2 x 2 supersamples inside the disc
        y, x = (np.mgrid[0:448, 0:448] + 0.5) / 2
        covered = ((x - 112) ** 2 + (y - 112) ** 2 <= diameter**2 / 4).reshape(224, 2, 224, 2).sum(axis=(1, 3)) >= 2
        assert abs(int(mask.sum()) - int(covered.sum())) <= 4 and (mask & covered).sum() >= covered.sum() - 4
        rows, cols = np.nonzero(mask)
        assert rows.mean() == pytest.approx(111.5, abs=0.05) and cols.mean() == pytest.approx(111.5, abs=0.05)
        assert tuple(image[112, 112]) == (200, 30, 30)  # unlit: the cloud has no normals


def test_depth_and_mask_of_a_supersampled_cloud(cloud_100k, renderer):
    batch = render_views(cloud_100k, VIEWS[:8], SETTINGS, depth=True, mask=True, renderer=renderer)
    d = camera_distance(SETTINGS)
    for image, depth, mask in zip(batch.images, batch.depths, batch.masks, strict=True):
        inside = depth[mask & np.isfinite(depth)]
        assert inside.size > 0.9 * mask.sum()
        assert inside.min() >= d - 1 - 1e-3 and inside.max() <= d + 1 + 1e-3
        far = ~ndimage.binary_dilation(mask, iterations=2)
        assert np.isinf(depth[far]).all() and (image[far] == 255).all()
