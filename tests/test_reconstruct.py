"""Turntable reconstruction (Open3D) from simulated scans of real textured models.

Tolerances, measured on this machine and kept with a margin (metres, degrees):

* registration, relative to the first scan: the known 24 deg steps with the table axis estimated
  from the scans: <= 1.5 deg and <= 2 mm RMS displacement of a scan's points (measured 0.4 deg /
  0.4 mm on the mug, 0.4 deg / 1.1 mm on the frying pan); unknown angles jittered by 2 deg:
  <= 2 deg / 3 mm (measured 1.3 deg / 2.1 mm mug, 0.8 deg / 2.4 mm pan);
* surface against the true mesh (both sampled, 50k points): Chamfer (mean of the two mean
  nearest-neighbour distances, not squared) <= 2.5 mm (measured 1.8-2.0 mm mug, 1.4-1.7 mm pan;
  most of it is the bottom no scan sees); precision at 1 % of the object's diagonal >= 0.9
  (measured 0.98-1.0 mug, 0.86-0.91 pan mesh), F-score at that tolerance >= 0.7.
"""

import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from viewvote import ViewSphere, classify_model, load_model
from viewvote._extras import MissingExtraError
from viewvote.errors import SettingsError
from viewvote.reconstruct import (
    ReconstructionError,
    ReconstructionNoteWarning,
    ReconstructSettings,
    RegistrationError,
    RegistrationSettings,
    Scan,
    ScanError,
    ScanSettings,
    ball_pivot_mesh,
    check_scan,
    cloud_to_model,
    consistent_masks,
    cross_scan_support,
    estimate_table_axis,
    fit_table_axis,
    mesh_to_model,
    radius_inliers,
    reconstruct,
    reconstruct_files,
    reconstruct_scans,
    screw_axis,
    simulate_scans,
    simulate_scans_to_dir,
    statistical_inliers,
    table_frame,
    turntable_poses,
    voxel_fuse,
)
from viewvote.reconstruct.quality import relative_pose_errors, surface_metrics
from viewvote.scans.scan import transform_points
from viewvote.scans.turntable import rotation_about_axis

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from incomplete_scans import format_incomplete, incomplete_scan_experiment  # the benchmark's experiment, beside it

try:
    import open3d  # noqa: F401
except (ImportError, OSError) as exc:  # pragma: no cover - the test extra installs it
    pytest.fail(f"the reconstruct extra is missing: pip install -e '.[reconstruct]' ({exc})", pytrace=False)

SIZE = 200
SPHERE = ViewSphere(azimuth_step=30, min_polar=30, max_polar=90)  # 12 x 3 = 36 views
MUG_TARGET = "coffee mug, cup"


def _settings(**changes):
    base = {"size": SIZE, "noise": 0.0005, "outliers": 0.01, "table_offset": (0.01, -0.005), "seed": 1}
    return ScanSettings(**{**base, **changes})


def _scan(model, renderer, **changes):
    return simulate_scans(model, _settings(**changes), renderer=renderer)


@pytest.fixture(scope="module")
def mug_set(mug, renderer):
    return _scan(mug, renderer)


@pytest.fixture(scope="module")
def mug_known(mug_set):
    """The known 24 deg steps; the table axis estimated from the scans (the bottom left open: what the scans saw)."""
    return reconstruct_scans(list(mug_set), ReconstructSettings(turntable_step_deg=24.0, close_bottom=False))


@pytest.fixture(scope="module")
def mug_jittered(mug, renderer):
    return _scan(mug, renderer, angle_jitter=2.0, seed=2)


@pytest.fixture(scope="module")
def pan_set(frypan, renderer):
    return _scan(frypan, renderer, angle_jitter=1.0, seed=3)


@pytest.fixture(scope="module")
def mug_unknown(mug_jittered):
    """Unknown table angles (the true ones jittered by 2 deg): global registration (the bottom left open)."""
    return reconstruct_scans(list(mug_jittered), ReconstructSettings(close_bottom=False))


@pytest.fixture(scope="module")
def pan_unknown(pan_set):
    """Unknown table angles (jittered by 1 deg; the bottom left open)."""
    return reconstruct_scans(list(pan_set), ReconstructSettings(close_bottom=False))


@pytest.fixture(scope="module")
def pan_small(frypan, renderer):
    """8 scans at 45 deg, 160 px: for the quick cases."""
    return simulate_scans(frypan, ScanSettings(size=160, n_scans=8, noise=0.0005, seed=4), renderer=renderer)


def _object_frame(result, scan_set):
    """The reconstruction moved into the true object frame (through the first scan's true pose)."""
    to_object = scan_set[0].pose @ np.linalg.inv(result.frame)
    mesh = result.mesh.copy()
    mesh.apply_transform(to_object)
    return mesh, transform_points(result.cloud.points, to_object)


def _check_poses(result, scan_set, max_deg, max_m):
    errors = relative_pose_errors(result.poses, [s.pose for s in scan_set], [s.points for s in scan_set])
    assert errors.max_rotation_deg <= max_deg, errors.rotation_deg
    assert errors.max_displacement <= max_m, errors.displacement
    return errors


def _check_surface(result, scan_set, max_chamfer=0.0025, min_precision=0.9, min_f=0.7):
    truth = scan_set.ground_truth()
    tau = 0.01 * float(np.linalg.norm(truth.extents))
    mesh, cloud = _object_frame(result, scan_set)
    m = surface_metrics(mesh, truth, tau, n=50_000)
    assert m.chamfer <= max_chamfer, m.text()
    assert m.precision >= min_precision and m.fscore >= min_f, m.text()
    c = surface_metrics(cloud, truth, tau, n=50_000)
    assert c.chamfer <= max_chamfer and c.precision >= 0.95, c.text()
    return m


def test_known_steps_with_estimated_axis_register_the_mug(mug_known, mug_set):
    assert mug_known.report.mode == "turntable (estimated axis)"
    assert any("table axis estimated" in n for n in mug_known.report.notes)
    _check_poses(mug_known, mug_set, 1.5, 0.002)
    fitness = [s["fitness"] for s in mug_known.report.scans[1:]]
    assert min(fitness) > 0.8
    assert sum(p["kind"] == "loop" and p["accepted"] for p in mug_known.report.pairs) >= 10


def test_mug_mesh_matches_the_true_surface_upright_and_coloured(mug_known, mug_set):
    m = _check_surface(mug_known, mug_set)
    assert m.recall > 0.55  # the bottom is never seen
    # the output's +Z is the table axis, pointing up
    up_in_camera = mug_known.frame[2, :3]
    assert math.degrees(math.acos(np.clip(up_in_camera @ mug_set.table_axis, -1, 1))) < 1.0
    lo, hi = mug_known.mesh.bounds
    assert lo[2] == pytest.approx(0.0, abs=0.006) and hi[2] == pytest.approx(0.135 - 0.003, abs=0.004)  # origin: lowest point
    # vertex colours from the scans: a red mug with a white pattern and a white inside
    rgb = np.asarray(mug_known.mesh.visual.vertex_colors)[:, :3].astype(int)
    red = (rgb[:, 0] > 120) & (rgb[:, 1] < 90) & (rgb[:, 2] < 90)
    white = rgb.min(axis=1) > 170
    assert red.mean() > 0.2 and white.mean() > 0.2
    stages = mug_known.report.stages
    assert stages.input >= stages.downsampled >= stages.statistical >= stages.consistent > stages.fused >= stages.radius > 10_000
    assert 10_000 < mug_known.report.mesh["vertices"] < 100_000


def test_unknown_jittered_angles_register_the_mug(mug_unknown, mug_jittered):
    assert mug_unknown.report.mode == "turntable (unknown angles)"
    _check_poses(mug_unknown, mug_jittered, 2.0, 0.003)
    _check_surface(mug_unknown, mug_jittered)


def test_unknown_angles_register_the_frying_pan(pan_unknown, pan_set):
    _check_poses(pan_unknown, pan_set, 2.0, 0.003)
    _check_surface(pan_unknown, pan_set, min_precision=0.8)


def test_given_calibration_axis_registers_the_frying_pan(pan_set):
    settings = ReconstructSettings(
        turntable_step_deg=24.0, table_axis=pan_set.table_axis, table_point=pan_set.table_point, close_bottom=False
    )
    result = reconstruct_scans(list(pan_set), settings)
    assert result.report.mode == "turntable (given axis)"
    _check_poses(result, pan_set, 1.5, 0.003)  # 1 deg jitter that the known steps do not know
    _check_surface(result, pan_set, min_precision=0.8)


@pytest.mark.slow
def test_mug_reconstruction_and_fused_cloud_keep_their_label(mug_known, lite0, renderer):
    for model in (
        mesh_to_model(mug_known.mesh),
        cloud_to_model(mug_known.cloud.points, mug_known.cloud.colors, mug_known.cloud.normals),
    ):
        result = classify_model(model, lite0, SPHERE, target=MUG_TARGET, renderer=renderer)
        assert result.soft.label in result.target.classes, (result.soft.label, result.top_k[:3])
        assert result.target.top1_share >= 0.3


@pytest.mark.slow
def test_frying_pan_reconstruction_keeps_its_label(pan_unknown, lite0, renderer):
    for model in (
        mesh_to_model(pan_unknown.mesh),
        cloud_to_model(pan_unknown.cloud.points, pan_unknown.cloud.colors, pan_unknown.cloud.normals),
    ):
        result = classify_model(model, lite0, SPHERE, target="frying pan", renderer=renderer)
        assert result.soft.label == "frying pan", result.top_k[:3]


def test_report_is_json_and_printable(mug_known):
    report = mug_known.report
    data = json.loads(json.dumps(report.to_dict()))
    assert len(data["scans"]) == 15 and data["scans"][0]["fitness"] is None
    assert data["settings"]["turntable_step_deg"] == 24.0 and data["mesh"]["faces"] == len(mug_known.mesh.faces)
    assert np.allclose(data["poses"][0], mug_known.frame)
    assert set(data["timings"]) >= {"register_s", "surface_s", "total_s"}
    text = report.text()
    assert "reconstructed 15 scans (turntable (estimated axis))" in text and "scan_014" in text and "mesh (poisson)" in text


def test_files_in_files_out_and_both_surface_methods(pan_small, frypan_path, tmp_path):
    scans_dir = tmp_path / "scans"
    summary = simulate_scans_to_dir(frypan_path, scans_dir, ScanSettings(size=160, n_scans=8, noise=0.0005, seed=4))
    assert summary.startswith("wrote 8 scans") and (scans_dir / "poses.json").is_file()
    out = tmp_path / "pan.ply"
    report = reconstruct_files(
        [scans_dir],
        out,
        ReconstructSettings(turntable_step_deg=45.0),
        calibration=scans_dir,
        report_path=tmp_path / "report.json",
    )
    assert report.output == str(out) and report.mode == "turntable (given axis)"
    assert json.loads((tmp_path / "report.json").read_text())["mesh"]["vertices"] == report.mesh["vertices"]
    model = load_model(out)
    assert model.n_faces == report.mesh["faces"] and model.parts[0].vertex_colors is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "pan.ply",
        "pan.seen.json",
        "report.json",
        "scans",
    ]  # no temporary files
    mesh, bp_report = reconstruct(
        list(pan_small), ReconstructSettings(turntable_step_deg=45.0, method="ball-pivoting"), output=tmp_path / "pan_bp.obj"
    )
    assert bp_report.mesh["method"] == "ball-pivoting" and len(mesh.faces) > 1000
    obj = load_model(tmp_path / "pan_bp.obj")
    assert obj.n_faces == len(mesh.faces) and obj.parts[0].vertex_colors is not None  # OBJ: v x y z r g b


def test_tangent_plane_normal_orientation_also_closes_the_surface(pan_small):
    result = reconstruct_scans(
        list(pan_small), ReconstructSettings(turntable_step_deg=45.0, orient="tangent-plane", close_bottom=False)
    )
    _check_poses(result, pan_small, 1.5, 0.003)
    _check_surface(result, pan_small, max_chamfer=0.003, min_precision=0.8, min_f=0.6)
    cloud = result.cloud
    outward = np.einsum("ij,ij->i", cloud.normals, cloud.points - cloud.points.mean(axis=0))
    assert (outward > 0).mean() > 0.5


def test_ball_pivoting_interpolates_the_fused_points(mug_known):
    cloud = mug_known.cloud
    spacing = mug_known.report.settings["fuse_voxel_m"]
    vertices, faces = ball_pivot_mesh(cloud.points.astype(float), cloud.normals.astype(float), spacing)
    assert len(faces) > len(cloud) // 2
    assert set(map(tuple, np.round(vertices, 6))) <= set(map(tuple, np.round(cloud.points.astype(float), 6)))


def test_scans_that_do_not_overlap_fail_and_write_nothing(mug_set, pan_set, tmp_path):
    pan = pan_set[0]
    scans = [mug_set[0], Scan(pan.points, pan.colors, "pan_000")]
    out = tmp_path / "bad.ply"
    for options in (
        {"turntable_step_deg": 24.0, "table_axis": mug_set.table_axis, "table_point": mug_set.table_point},
        {"turntable_step_deg": 24.0},
        {},
    ):
        with pytest.raises(RegistrationError) as info:
            reconstruct_scans(scans, ReconstructSettings(**options), output=out)
        assert info.value.fitness < 0.3 and {info.value.scan, info.value.target} == {"scan_000", "pan_000"}
        assert "pan_000" in str(info.value) and f"fitness {info.value.fitness:.3f}" in str(info.value)
        assert "\n" not in str(info.value)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_empty_planar_collinear_and_tiny_scans_are_refused(mug_set):
    rng = np.random.default_rng(0)

    def grey(n):
        return np.full((n, 3), 128, np.uint8)

    tilt = rotation_about_axis(np.array([1.0, 1, 0]), np.zeros(3), 30)[:3, :3]
    plane = np.c_[rng.uniform(size=(2000, 2)), np.full(2000, 0.5)] @ tilt.T
    line = np.outer(rng.uniform(size=2000), [0.1, 0.2, 0.3]) + 1e-6 * rng.normal(size=(2000, 3))
    cases = {
        "empty": (np.zeros((0, 3)), "is empty"),
        "plane": (plane, "planar"),
        "line": (line, "collinear"),
        "tiny": (rng.normal(size=(20, 3)), "only 20 points"),
    }
    for name, (points, message) in cases.items():
        bad = Scan(points, grey(len(points)), name)
        with pytest.raises(ScanError, match=message):
            check_scan(bad)
        with pytest.raises(ScanError, match=f"scan '{name}'"):
            reconstruct_scans([mug_set[0], bad, mug_set[2]], ReconstructSettings(turntable_step_deg=24.0))
    with pytest.raises(ScanError, match="no scans"):
        reconstruct_scans([])


def test_huge_scans_are_voxel_downsampled_with_a_note(pan_small):
    scans = list(pan_small)
    rng = np.random.default_rng(1)
    big = scans[2]
    dense = np.repeat(big.points, 12, axis=0) + rng.normal(0, 0.0002, (len(big) * 12, 3))
    scans[2] = Scan(dense, np.repeat(big.colors, 12, axis=0), big.name)
    with pytest.warns(ReconstructionNoteWarning, match="voxel-downsampled") as caught:
        result = reconstruct_scans(scans, ReconstructSettings(turntable_step_deg=45.0, max_points_per_scan=20_000))
    notes = [w for w in caught if issubclass(w.category, ReconstructionNoteWarning)]
    assert [w.filename for w in notes] == [__file__]  # the warning names the caller's line
    row = result.report.scans[2]
    assert row["points"] == len(dense) and row["used"] <= 20_000
    assert any("max_points_per_scan=20000" in n for n in result.report.notes)
    assert result.report.mesh["faces"] > 1000


def test_missing_open3d_gives_one_line_error(monkeypatch, mug_set, tmp_path):
    monkeypatch.setitem(sys.modules, "open3d", None)
    with pytest.raises(ReconstructionError, match=r"needs open3d.*pip install 'viewvote\[reconstruct\]'.*libusb-1.0-0") as info:
        reconstruct_scans(list(mug_set)[:3], ReconstructSettings(turntable_step_deg=24.0), output=tmp_path / "x.ply")
    assert isinstance(info.value, MissingExtraError)
    assert "\n" not in str(info.value) and not (tmp_path / "x.ply").exists()


@pytest.mark.parametrize(
    "options, message",
    [
        ({"method": "marching-cubes"}, "ReconstructSettings.method must be one of poisson, ball-pivoting, got 'marching-cubes'"),
        ({"orient": "north"}, "ReconstructSettings.orient must be one of cameras, tangent-plane"),
        ({"max_points_per_scan": 10}, "ReconstructSettings.max_points_per_scan must be >= 100, got 10"),
        ({"min_fitness": 5}, "ReconstructSettings.min_fitness must be <= 1, got 5"),
        ({"poisson_depth": 40}, "ReconstructSettings.poisson_depth must be <= 12, got 40"),
        ({"consistency_radius": -1}, "ReconstructSettings.consistency_radius must be > 0, got -1"),
        ({"density_quantile": 1.0}, "ReconstructSettings.density_quantile must be < 1, got 1.0"),
        ({"prior_tolerance_deg": 0.0}, "ReconstructSettings.prior_tolerance_deg must be > 0"),
        ({"fuse_voxel": 0.0}, "ReconstructSettings.fuse_voxel must be > 0"),
        ({"turntable_step_deg": 24.0, "table_angles_deg": [0, 24]}, "not both"),
        ({"turntable_step_deg": 360.0}, "within \\(0, 360\\)"),
        ({"table_axis": (0, 0, 1)}, "both table_axis and table_point"),
        ({"table_axis": (0, 0), "table_point": (0, 0, 0)}, "3 finite numbers"),
        ({"voxel_size": -0.001}, "ReconstructSettings.voxel_size must be > 0, got -0.001"),
    ],
)
def test_settings_refuse_bad_values(options, message):
    with pytest.raises(SettingsError, match=message):
        ReconstructSettings(**options)


def test_reconstruction_refuses_settings_of_another_type(tmp_path):
    step = json.loads("24.0")  # the old API's positional step, as a caller without type checks passes it
    for call in (reconstruct_scans, reconstruct):
        with pytest.raises(SettingsError, match=r"settings must be a ReconstructSettings, got float 24\.0"):
            call([], step)
    with pytest.raises(SettingsError, match="got float"):
        reconstruct_files([], tmp_path / "out.ply", step)
    assert not list(tmp_path.iterdir())


def test_settings_turn_sequences_into_tuples_and_know_the_angles():
    settings = ReconstructSettings(table_axis=np.array([0, 0, 1]), table_point=[0.0, 0.1, 0.4], table_angles_deg=[0, 90, 180])
    assert settings.table_axis == (0.0, 0.0, 1.0) and settings.table_point == (0.0, 0.1, 0.4)
    assert settings.table_angles(3) == [0.0, 90.0, 180.0] and isinstance(settings, RegistrationSettings)
    with pytest.raises(SettingsError, match="3 table angles for 4 scans"):
        settings.table_angles(4)
    assert ReconstructSettings(turntable_step_deg=-30.0).table_angles(3) == [0.0, -30.0, -60.0]
    assert ReconstructSettings().table_angles(3) is None
    assert settings.with_changes(method="ball-pivoting").method == "ball-pivoting"
    with pytest.raises(SettingsError, match="unknown ReconstructSettings field"):
        settings.with_changes(depth=9)


# ----------------------------------------------------------------------------- pure geometry and filters


def test_screw_axis_and_turntable_poses_round_trip():
    axis, point = np.array([0.0, -0.866, -0.5]), np.array([0.0, 0.1, 0.4])
    poses = turntable_poses([0, 24, 48, 72], axis, point)
    assert np.allclose(poses[0], np.eye(4))
    w, p, angle = screw_axis(np.linalg.inv(poses[1]) @ poses[2])  # T[1 <- 2]: a turn by -24 deg
    assert angle == pytest.approx(24) and np.allclose(-w, axis / np.linalg.norm(axis))
    assert np.allclose(np.cross(p - point, axis), 0, atol=1e-9)  # on the axis
    motions = [np.linalg.inv(poses[i]) @ poses[i + 1] for i in range(3)]
    motions.append(rotation_about_axis(np.array([1.0, 0, 0]), np.zeros(3), 24))  # a wrong match, rejected
    est_axis, est_point, used = estimate_table_axis(motions, [24, 24, 24, 24])
    assert used == 3 and np.allclose(est_axis, axis / np.linalg.norm(axis)) and np.allclose(np.cross(est_point - point, axis), 0)
    fit = fit_table_axis(poses)
    assert fit is not None and fit[2] < 1e-9 and abs(abs(fit[0] @ axis) / np.linalg.norm(axis) - 1) < 1e-9


def test_table_frame_puts_the_axis_on_z_and_the_cameras_above():
    axis, point = np.array([0.0, -0.866, -0.5]), np.array([0.0, 0.0, 0.45])
    poses = turntable_poses(np.arange(0, 360, 30.0), axis, point)
    rng = np.random.default_rng(0)
    points = point + rng.normal(0, 0.03, (500, 3))
    frame, how = table_frame(poses, points)
    assert "fitted" in how
    assert np.allclose(frame[2, :3], axis / np.linalg.norm(axis), atol=1e-6)  # +Z up, though the fit's sign is free
    moved = transform_points(points, frame)
    assert np.quantile(moved[:, 2], 0.005) == pytest.approx(0.0, abs=1e-9)
    camera = transform_points(poses[0][:3, 3][None], frame)[0]
    assert camera[2] > 0 and abs(camera[1]) < 1e-9 and camera[0] > 0


def test_filters_match_brute_force():
    rng = np.random.default_rng(0)
    specks = rng.normal(size=(10, 3))
    blob = rng.normal(0, 0.01, (400, 3))
    points = np.vstack([blob, specks / np.linalg.norm(specks, axis=1, keepdims=True)])  # blob + far specks
    d = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    mean_k = np.sort(d, axis=1)[:, 1:9].mean(axis=1)
    expected = mean_k <= mean_k.mean() + 2.0 * mean_k.std()
    assert np.array_equal(statistical_inliers(points, 8, 2.0), expected)
    assert not statistical_inliers(points, 8, 2.0)[400:].any()
    assert np.array_equal(radius_inliers(points, 0.01, 3), (d <= 0.01).sum(axis=1) - 1 >= 3)
    clouds = [points[:200] + 0.0005, points[:300], points[100:410]]
    support = cross_scan_support(clouds, 0.002)
    for i, cloud in enumerate(clouds):
        brute = sum(
            (np.sqrt(((cloud[:, None] - other[None]) ** 2).sum(-1)).min(axis=1) <= 0.002)
            for j, other in enumerate(clouds)
            if j != i
        )
        assert np.array_equal(support[i], brute)
    masks = consistent_masks(clouds, 0.002, 2)
    assert all(np.array_equal(m, s >= 2) for m, s in zip(masks, support, strict=True))
    assert masks[0][100:].all() and not masks[2][300:].any()  # seen by both others / the specks by none


def test_voxel_fuse_averages_and_keeps_labels():
    points = np.array([[0.0001, 0, 0], [0.0009, 0, 0], [0.0101, 0, 0], [0.0102, 0.0001, 0]])
    colors = np.array([[0, 0, 0], [100, 100, 100], [200, 0, 0], [0, 200, 0]], np.uint8)
    fused, fused_colors, labels = voxel_fuse(points, colors, 0.005, np.array([0, 1, 2, 3]))
    assert len(fused) == 2
    order = np.argsort(fused[:, 0])
    assert np.allclose(fused[order[0]], [0.0005, 0, 0]) and np.array_equal(fused_colors[order[0]], [50, 50, 50])
    assert set(labels) <= {0, 1, 2, 3} and len(labels) == 2


@pytest.mark.slow
def test_incomplete_top_only_scans_classified_on_half_and_whole_spheres(mug_path, lite0, renderer):
    result = incomplete_scan_experiment(
        mug_path,
        MUG_TARGET,
        network=lite0,
        renderer=renderer,
        include_original=False,
        scan=ScanSettings(size=160, n_scans=10, noise=0.0005, elevation=45.0),
        views=ViewSphere(azimuth_step=90),
    )
    models = result["models"]
    assert set(models) == {"complete", "top_only"}
    for spheres in models.values():
        assert list(spheres["max_polar_180"]["top1_share_by_polar"]) == ["0", "30", "60", "90", "120", "150", "180"]
        assert list(spheres["max_polar_90"]["top1_share_by_polar"]) == ["0", "30", "60", "90"]
        assert spheres["max_polar_90"]["n_views"] == 16 and spheres["max_polar_180"]["n_views"] == 28
    recon = result["reconstruction"]
    assert recon["top_only"]["table_cut_m"] == pytest.approx(0.5 * 0.135, abs=0.001)
    assert recon["top_only"]["faces"] < recon["complete"]["faces"]
    # the top-only model is recognised from above, where it was scanned
    top = models["top_only"]["max_polar_90"]
    assert top["top1_share_by_polar"]["30"] > 0 or top["top1_share_by_polar"]["60"] > 0
    text = format_incomplete(result)
    assert "top_only" in text and "max_polar_90" in text
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        json.dumps(result)
