"""Point clouds: reading every format, downsampling, splat rendering and classification."""

import warnings

import numpy as np
import pytest
import trimesh

from viewvote import ModelLoadError, RenderSettings, ViewSphere, classify_model, load_model, render_views
from viewvote.model.pointcloud import PointCloud, PointCloudNoteWarning, point_spacing, read_point_cloud, voxel_downsample


@pytest.fixture(scope="module")
def mug_cloud(mug_path):
    """200k coloured points sampled from the real mug's textured surface, in file units."""
    mesh = trimesh.load(mug_path, process=False)
    points, faces, colors = trimesh.sample.sample_surface(mesh, 200_000, sample_color=True, seed=0)
    return points, np.asarray(colors, np.uint8), mesh.face_normals[faces]


def _write_pcd(path, points, colors, binary):
    rgb = (colors[:, 0].astype(np.uint32) << 16) | (colors[:, 1].astype(np.uint32) << 8) | colors[:, 2]
    header = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(points)}\nDATA {'binary' if binary else 'ascii'}\n"
    )
    if binary:
        table = np.zeros(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("rgb", "f4")])
        table["x"], table["y"], table["z"] = points.T
        table["rgb"] = rgb.view(np.float32)
        path.write_bytes(header.encode() + table.tobytes())
    else:
        lines = "\n".join(f"{x:.6f} {y:.6f} {z:.6f} {v}" for (x, y, z), v in zip(points, rgb.view(np.float32), strict=True))
        path.write_text(header + lines + "\n")


@pytest.mark.parametrize("fmt", ["ply", "pcd-ascii", "pcd-binary", "xyz", "npy"])
def test_every_format_reads_points_and_colours(tmp_path, mug_cloud, fmt):
    points, colors, normals = mug_cloud
    points, colors, normals = points[:5000], colors[:5000], normals[:5000]
    if fmt == "ply":
        path = tmp_path / "cloud.ply"
        trimesh.PointCloud(points, colors=colors).export(path)
    elif fmt.startswith("pcd"):
        path = tmp_path / "cloud.pcd"
        _write_pcd(path, points, colors, binary=fmt.endswith("binary"))
    elif fmt == "xyz":
        path = tmp_path / "cloud.xyz"
        np.savetxt(path, np.hstack([points, colors[:, :3], normals]), fmt="%.6f")
    else:
        path = tmp_path / "cloud.npy"
        np.save(path, np.hstack([points, colors[:, :3] / 255.0]))
    cloud = read_point_cloud(path)
    assert len(cloud) == 5000
    np.testing.assert_allclose(cloud.points, points, atol=1e-5)
    np.testing.assert_allclose(cloud.colors[:, :3].astype(int), colors[:, :3], atol=1)
    if fmt == "xyz":
        np.testing.assert_allclose(cloud.normals, normals, atol=1e-5)
    model = load_model(path)
    assert model.n_points == 5000 and model.n_faces == 0
    assert np.linalg.norm(model.all_vertices(), axis=1).max() == pytest.approx(1.0, abs=1e-5)


def test_bad_clouds(tmp_path):
    empty = tmp_path / "empty.xyz"
    empty.write_text("# no points\n")
    with pytest.raises(ModelLoadError, match="contains no points"):
        load_model(empty)
    nan = tmp_path / "nan.xyz"
    nan.write_text("nan nan nan\n0 0 0\n1 1 1\n")
    with pytest.warns(PointCloudNoteWarning, match="dropped 1 points"):
        assert load_model(nan).n_points == 2
    garbage = tmp_path / "garbage.pcd"
    garbage.write_text("not a pcd\n")
    with pytest.raises(ModelLoadError, match=r"garbage\.pcd"):
        load_model(garbage)


def test_huge_cloud_is_voxel_downsampled_with_a_note(tmp_path, mug_cloud):
    points, colors, _ = mug_cloud
    path = tmp_path / "big.npy"
    np.save(path, np.hstack([points, colors[:, :3].astype(float)]))
    with pytest.warns(PointCloudNoteWarning, match="voxel-downsampled"):
        model = load_model(path, max_points=50_000)
    assert 25_000 <= model.n_points <= 50_000
    small, side = voxel_downsample(PointCloud(points.astype(np.float32), colors), 10_000)
    assert len(small) <= 10_000 and side > 0
    # averaging keeps the object's extent and its red colour
    np.testing.assert_allclose(small.points.min(0), points.min(0), atol=2 * side)
    assert small.colors[:, 0].mean() > small.colors[:, 2].mean() + 20


def test_splats_are_depth_correct_and_on_white(renderer):
    # a near red point and a far blue point on the line of sight of the top view
    for order in ([0, 1], [1, 0]):
        pts = np.array([[0, 0, 0.5], [0, 0, -0.5], [1, 0, 0], [-1, 0, 0]], np.float32)[[*order, 2, 3]]
        cols = np.array([[255, 0, 0, 255], [0, 0, 255, 255], [0, 255, 0, 255], [0, 255, 0, 255]], np.uint8)[[*order, 2, 3]]
        from viewvote.model.model3d import Model3D

        model = Model3D([], [PointCloud(pts, cols)], source=("synthetic",))
        top = ViewSphere().views()[:1]
        batch = render_views(model, top, RenderSettings(size=64, point_size=9, msaa=0), mask=True, renderer=renderer)
        centre = batch.images[0, 32, 32]
        assert tuple(centre) == (255, 0, 0)
        assert (batch.images[0][~batch.masks[0]] == 255).all()


def test_sampled_mug_cloud_is_classified_like_the_mesh(tmp_path, mug_cloud, lite0, renderer):
    points, colors, _ = mug_cloud
    path = tmp_path / "mug.ply"
    trimesh.PointCloud(points, colors=colors).export(path)
    model = load_model(path)
    assert point_spacing(model.clouds[0].points) < 0.02
    result = classify_model(
        model, lite0, ViewSphere(azimuth_step=30, min_polar=30, max_polar=90), target="coffee mug, cup", renderer=renderer
    )
    assert result.soft.label in {"coffee mug", "cup"}
    assert result.target.top1_share > 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        render_views(model, ViewSphere().views()[:2], RenderSettings(size=96, point_radius=0.01), renderer=renderer)
