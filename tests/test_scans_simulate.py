"""The turntable scanner simulator (numpy + renderer, no Open3D) on real textured meshes, and scan files."""

import json
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from viewvote.errors import ModelLoadError, SettingsError
from viewvote.reconstruct.quality import sample_surface
from viewvote.render.camera import perspective
from viewvote.scans.scan import Intrinsics, Scan, back_project
from viewvote.scans.scan_io import read_calibration, read_scans, write_scans
from viewvote.scans.simulate import GL_TO_CV, ScanSettings, simulate_scans

SIZE = 160


@pytest.fixture(scope="module")
def mug_scans(mug, renderer):
    """15 noise-free scans of the real mug, 160 px, the object 1 cm off the table axis."""
    return simulate_scans(mug, ScanSettings(size=SIZE, noise=0.0, table_offset=(0.01, -0.005)), renderer=renderer)


@pytest.fixture(scope="module")
def mug_surface(mug_scans):
    """Dense samples of the true surface (object frame, metres) and their KD-tree."""
    points = sample_surface(mug_scans.ground_truth(), 400_000, seed=0)
    return points, cKDTree(points)


def test_intrinsics_follow_the_projection():
    proj = perspective(30.0, 1.0, 0.1, 10.0)
    k = Intrinsics.from_projection(proj, 200, 200)
    assert k.fx == k.fy == pytest.approx(proj[1, 1] * 200 / 2) == pytest.approx(100 / math.tan(math.radians(15)))
    assert (k.cx, k.cy) == (100.0, 100.0)
    assert np.allclose(k.matrix(), [[k.fx, 0, 100], [0, k.fy, 100], [0, 0, 1]])
    # a pixel centre projects back onto its ray: u = fx x / z + cx
    depth = np.full((200, 200), np.inf)
    depth[10, 150] = 2.0
    points, pixels = back_project(depth, k)
    (x, y, z), (u, v) = points[0], pixels[0]
    assert (u, v) == (150, 10) and z == 2.0
    assert k.fx * x / z + k.cx == pytest.approx(150.5) and k.fy * y / z + k.cy == pytest.approx(10.5)


def test_noise_free_points_lie_on_the_true_surface(mug_scans, mug_surface):
    _, tree = mug_surface
    assert len(mug_scans) == 15
    spacing = math.sqrt(mug_scans.ground_truth().area / 400_000)
    for scan in mug_scans:
        assert 3000 < len(scan) < 20000
        d, _ = tree.query(scan.in_object_frame())
        assert np.median(d) < spacing and d.max() < 3 * spacing + 1e-4  # within the sampling of the truth


def test_scans_see_different_sides_and_never_the_bottom(mug_scans):
    settings = mug_scans.settings
    truth = mug_scans.ground_truth()
    table_z = truth.bounds[0, 2]
    for scan in mug_scans:
        obj = scan.in_object_frame()
        assert obj[:, 2].min() >= table_z + settings.table_cut - 1e-9  # table and bottom cut away
        # the scan's points face its camera: their mean lies on the camera's side of the object
        camera = scan.pose[:3, 3]
        horizontal = camera[:2] / np.linalg.norm(camera[:2])
        assert (obj[:, :2].mean(axis=0) - truth.centroid[:2]) @ horizontal > 0.005
    # points are in front of the camera, in OpenCV axes (z forward)
    assert all((s.points[:, 2] > 0).all() for s in mug_scans)


def test_true_poses_turn_the_camera_about_the_table_axis(mug_scans):
    settings = mug_scans.settings
    assert np.allclose([s.table_angle for s in mug_scans], settings.nominal_angles())
    assert np.allclose([s.true_table_angle for s in mug_scans], settings.nominal_angles())  # no jitter
    centres = np.array([s.pose[:3, 3] for s in mug_scans])
    axis_xy = -np.array(settings.table_offset)  # the table axis in the object frame
    radii = np.linalg.norm(centres[:, :2] - axis_xy, axis=1)
    assert np.ptp(radii) < 1e-9 and np.ptp(centres[:, 2]) < 1e-9
    elevation = math.degrees(math.atan2(centres[0, 2], radii[0]))
    assert elevation == pytest.approx(settings.elevation, abs=1e-6)
    # the calibration: table axis in the camera frame = object +Z seen from the camera
    for s in mug_scans:
        assert np.allclose(s.pose[:3, :3].T @ [0, 0, 1], mug_scans.table_axis)
    assert np.allclose(np.linalg.det(mug_scans[3].pose[:3, :3]), 1.0)
    assert np.allclose(GL_TO_CV @ GL_TO_CV, np.eye(4))


def test_noise_outliers_and_jitter_are_seeded_and_sized(mug, renderer):
    base = ScanSettings(size=SIZE, n_scans=3, noise=0.0, seed=5)
    clean = simulate_scans(mug, base, renderer=renderer)
    noisy = simulate_scans(mug, ScanSettings(size=SIZE, n_scans=3, noise=0.001, seed=5, table_cut=0.0), renderer=renderer)
    again = simulate_scans(mug, ScanSettings(size=SIZE, n_scans=3, noise=0.001, seed=5, table_cut=0.0), renderer=renderer)
    other = simulate_scans(mug, ScanSettings(size=SIZE, n_scans=3, noise=0.001, seed=6, table_cut=0.0), renderer=renderer)
    assert np.array_equal(noisy[1].points, again[1].points)
    assert not np.array_equal(noisy[1].points[:100], other[1].points[:100])
    # depth noise: compare the same pixels, z is the optical axis
    uncut = simulate_scans(mug, ScanSettings(size=SIZE, n_scans=3, noise=0.0, seed=5, table_cut=0.0), renderer=renderer)

    def key(scan):
        return scan.pixels[:, 1] * SIZE + scan.pixels[:, 0]

    _, i, j = np.intersect1d(key(uncut[1]), key(noisy[1]), return_indices=True)
    dz = noisy[1].points[j, 2] - uncut[1].points[i, 2]
    assert dz.std() == pytest.approx(0.001, rel=0.05) and abs(dz.mean()) < 1e-4
    assert len(clean[1]) < len(uncut[1])  # the height cut removes the table and the lowest millimetres
    # outliers: the requested share of pixels moves far off the surface
    flying = simulate_scans(
        mug, ScanSettings(size=SIZE, n_scans=1, noise=0.0, outliers=0.05, seed=2, table=False, table_cut=0.0), renderer=renderer
    )[0]
    flat = simulate_scans(
        mug, ScanSettings(size=SIZE, n_scans=1, noise=0.0, seed=2, table=False, table_cut=0.0), renderer=renderer
    )[0]
    _, i, j = np.intersect1d(key(flat), key(flying), return_indices=True)
    assert len(i) >= len(flat) - 20  # outliers below the table plane are cut like any point there
    moved = np.abs(flying.points[j, 2] - flat.points[i, 2]) > 0.003
    assert moved.mean() == pytest.approx(0.05 * 0.93, abs=0.015)  # a few land near the surface by chance
    jittered = ScanSettings(size=SIZE, n_scans=15, angle_jitter=2.0, seed=1)
    scans = simulate_scans(mug, jittered, renderer=renderer)
    delta = np.array([s.true_table_angle - s.table_angle for s in scans])
    assert 0.8 < delta.std() < 3.5 and np.allclose([s.table_angle for s in scans], jittered.nominal_angles())


def test_frying_pan_scans_cover_its_top(frypan, renderer):
    scans = simulate_scans(frypan, ScanSettings(size=SIZE, n_scans=6, noise=0.0005), renderer=renderer)
    truth = scans.ground_truth()
    height = truth.extents[2]
    top = np.vstack([s.in_object_frame() for s in scans])
    assert len(top) > 10_000
    assert top[:, 2].max() == pytest.approx(truth.bounds[1, 2], abs=0.003)
    assert np.ptp(top[:, 0]) == pytest.approx(truth.extents[0], rel=0.05)  # the handle is seen
    assert (top[:, 2] > truth.bounds[0, 2] + 0.3 * height).mean() > 0.5


def test_write_and_read_scans_round_trip(mug_scans, tmp_path):
    paths = write_scans(mug_scans, tmp_path / "scans")
    assert [p.name for p in paths] == [f"scan_{i:03d}.ply" for i in range(15)]
    written = sorted(f.name for f in (tmp_path / "scans").iterdir())
    assert written == sorted([*(p.name for p in paths), "poses.json"])  # no temporary files
    meta = json.loads((tmp_path / "scans" / "poses.json").read_text())
    assert meta["format"] == "viewvote-scans/1" and meta["units"] == "metres"
    assert meta["intrinsics"]["fx"] == pytest.approx(mug_scans.intrinsics.fx)
    assert meta["settings"]["n_scans"] == 15 and meta["turntable_step_deg"] == 24.0
    assert np.allclose(meta["scans"][4]["pose"], mug_scans[4].pose)
    back = read_scans(tmp_path / "scans")
    assert [s.name for s in back] == [s.name for s in mug_scans]
    for a, b in zip(back, mug_scans, strict=True):
        assert np.allclose(a.points, b.points, atol=1e-6)  # float32 on disk
        assert np.array_equal(a.colors, b.colors)
        assert np.allclose(a.pose, b.pose) and a.table_angle == b.table_angle
    calibration = read_calibration(tmp_path / "scans")
    assert np.allclose(calibration["table_axis"], mug_scans.table_axis)
    # single files read without poses.json too
    (tmp_path / "loose").mkdir()
    (tmp_path / "loose" / "a.ply").write_bytes(paths[0].read_bytes())
    (one,) = read_scans([tmp_path / "loose" / "a.ply"])
    assert one.pose is None and len(one) == len(mug_scans[0])


def test_bad_settings_and_files_fail_with_one_line_errors(mug, tmp_path):
    for bad in (
        {"n_scans": 0},
        {"size": 4},
        {"elevation": 95},
        {"noise": -1},
        {"outliers": 1.0},
        {"fill": 0},
        {"unit": 0},
        {"ambient": 2},
    ):
        with pytest.raises(SettingsError):
            ScanSettings(**bad)
    with pytest.raises(SettingsError, match=r"^ScanSettings\.n_scans must be >= 1, got 0$"):
        ScanSettings(n_scans=0)
    with pytest.raises(SettingsError, match=r"^ScanSettings\.up must be one of x, y, z, -x, -y, -z, got 'w'$"):
        ScanSettings(up="w")
    with pytest.raises(SettingsError, match="no scans"):
        write_scans([], tmp_path / "none")
    with pytest.raises(SettingsError, match="unique"):
        write_scans([Scan(np.zeros((3, 3)), np.zeros((3, 3), np.uint8), "a")] * 2, tmp_path / "dup")
    with pytest.raises(ModelLoadError, match="no such file"):
        read_scans([tmp_path / "missing.ply"])
    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(ModelLoadError, match="empty"):
        read_scans([tmp_path / "empty.ply"])
    (tmp_path / "nothing").mkdir()
    with pytest.raises(ModelLoadError, match="holds no scans"):
        read_scans(tmp_path / "nothing")
    with pytest.raises(SettingsError, match="inside the object"):
        simulate_scans(mug, ScanSettings(n_scans=1, size=32, distance=0.05))


def test_true_cloud_fuses_the_scans_and_drops_their_outliers(mug, renderer):
    settings = ScanSettings(size=SIZE, n_scans=6, noise=0.0, outliers=0.02, seed=3)
    scans = simulate_scans(mug, settings, renderer=renderer)
    full, one, raw = scans.true_cloud(name="all"), scans.true_cloud(1, name="one"), scans.true_cloud(clean=False)
    n_raw = sum(len(s.points) for s in scans)
    assert len(raw.clouds[0].points) == n_raw and not raw.parts
    assert 0.95 * n_raw < len(full.clouds[0].points) < n_raw  # about the 2 % outliers are gone
    assert len(one.clouds[0].points) < len(full.clouds[0].points) / 4  # one side of six
    # the outliers set the uncleaned cloud's bounding sphere: the object is drawn smaller in it
    assert raw.scale < 0.8 * full.scale
    assert full.sha256 == simulate_scans(mug, settings, renderer=renderer).true_cloud().sha256 != one.sha256
