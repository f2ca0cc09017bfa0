"""Labelling a scanned scene end to end: real scanned objects on a simulated table, real weights, the files written."""

from __future__ import annotations

import argparse
import dataclasses
import json
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from viewvote import Renderer
from viewvote.classify.scores import Predictions
from viewvote.cli.scene_command import add_scene_parser
from viewvote.errors import SettingsError
from viewvote.model.pointcloud import PointCloudNoteWarning
from viewvote.scans.scan_io import ply_bytes
from viewvote.scans.simulate import ScanSettings, simulate_scans
from viewvote.scene import (
    NoSupportError,
    SceneResult,
    SceneSettings,
    SimulatedScene,
    SimulationSettings,
    label_scene,
    simulate_scene,
)
from viewvote.scene.box import min_area_rectangle, upright_box
from viewvote.scene.label import ensemble, restricted
from viewvote.scene.segment import match_segments

NAMES = ["red_coffee_mug", "chefmate_8_frypan", "wine_bottle"]
SCANNER = SimulationSettings(n_scans=6, size=400, seed=1)
"""A turntable of the whole table: 6 scans, 400 px, 0.5 mm depth noise."""


@pytest.fixture(scope="module")
def gl() -> Iterator[Renderer]:
    with Renderer() as r:
        yield r


@pytest.fixture(scope="module")
def table(gl: Renderer) -> SimulatedScene:
    return simulate_scene(NAMES, SCANNER, renderer=gl)


@pytest.fixture(scope="module")
def labelled(table: SimulatedScene, gl: Renderer, tmp_path_factory: pytest.TempPathFactory) -> tuple[SceneResult, Path]:
    out = tmp_path_factory.mktemp("scene")
    cloud, _ = table.cloud("scene")
    return label_scene(cloud, renderer=gl, out_dir=out), out


def _accepted(label: str, labels: tuple[str, ...]) -> bool:
    return label in labels


def test_three_objects_segmented_and_labelled_as_alone(
    table: SimulatedScene, labelled: tuple[SceneResult, Path], gl: Renderer
) -> None:
    result, _ = labelled
    _, truth = table.cloud("scene")
    assert result.support.kind == "table" and len(result.objects) == 3
    matches = match_segments(result.segmentation.labels, truth)
    assert all(iou >= 0.9 for _, _, iou in matches), matches
    # each object alone on the same table, seen by the same scanner: where it is right alone, it is right in the scene
    alone_scanner = dataclasses.replace(SCANNER, support_size=(float(table.support_size[0]), float(table.support_size[1])))
    right_alone = 0
    for t, p, _ in matches:
        placed = table.objects[t]
        alone_cloud, _ = simulate_scene([placed.name], alone_scanner, renderer=gl).cloud("scene")
        alone = label_scene(alone_cloud, renderer=gl)
        assert len(alone.objects) == 1
        if _accepted(alone.objects[0].label, placed.labels):
            right_alone += 1
            assert _accepted(result.objects[p].label, placed.labels), (placed.name, result.objects[p].label)
    assert right_alone >= 2


def test_scene_json_ply_picture_and_sheet(table: SimulatedScene, labelled: tuple[SceneResult, Path]) -> None:
    result, out = labelled
    data = json.loads((out / "scene.json").read_text())
    assert data["n_objects"] == 3 and data["support"]["kind"] == "table"
    normal = np.array(data["support"]["plane"]["normal"])
    assert normal @ [0, 0, 1] > 0.999  # the scene frame's table is z = 0, +Z up
    points = result.cloud.points
    for obj, seg in zip(data["objects"], result.segmentation.segments, strict=True):
        assert {"label", "confidence", "top_k", "n_points", "centroid", "box", "approach", "segmentation_confidence"} <= set(obj)
        assert len(obj["top_k"]) == 5 and obj["labels"]["majority"] and obj["n_points"] == len(seg)
        mine = points[seg.index]
        assert np.allclose(obj["centroid"], mine.mean(axis=0))
        box = obj["box"]
        axes, size, centre = np.array(box["axes"]).T, np.array(box["size"]), np.array(box["centre"])
        local = (mine - centre) @ axes
        assert (np.abs(local) <= size / 2 + 1e-6).all()  # the box holds the object's points
        assert np.allclose(axes[:, 2], normal) and np.allclose(obj["approach"]["direction"], -normal)
        assert obj["approach"]["grasp_width"] == pytest.approx(size[1]) and size[1] <= size[0]
    # the labelled PLY: every point with its object and label
    raw = (out / "scene_labels.ply").read_bytes()
    header, body = raw.split(b"end_header\n", 1)
    assert f"element vertex {len(points)}".encode() in header
    table_rows = np.frombuffer(
        body,
        dtype=[
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("r", "u1"),
            ("g", "u1"),
            ("b", "u1"),
            ("object", "<i4"),
            ("label", "<i4"),
        ],
    )
    assert np.array_equal(table_rows["object"], result.segmentation.labels)
    names = data["label_names"]
    for obj in data["objects"]:
        rows = table_rows["label"][table_rows["object"] == obj["id"]]
        assert (rows == names.index(obj["label"])).all()
    assert (table_rows["label"][table_rows["object"] < 0] == -1).all()
    assert Image.open(out / "scene.png").size == (800, 800)
    sheet = Image.open(out / "objects.png")
    assert sheet.size[1] >= 3 * 150  # a row of best and worst views per object


def test_vocabulary_restricts_the_votes(table: SimulatedScene, gl: Renderer) -> None:
    p = np.array([[0.5, 0.3, 0.2, 0.0], [0.1, 0.1, 0.0, 0.8]], np.float32)
    kept = restricted(Predictions(p, ("a", "b", "c", "d"), "net"), [1, 2]).probabilities
    assert kept == pytest.approx(np.array([[0, 0.6, 0.4, 0], [0, 1.0, 0, 0]]))
    cloud, truth = table.cloud("scene")
    vocabulary = ("coffee mug, cup", "frying pan", "wine bottle, beer bottle", "mixing bowl", "plate")
    result = label_scene(cloud, SceneSettings(vocabulary=vocabulary), renderer=gl)
    for t, p_, _ in match_segments(result.segmentation.labels, truth):
        obj = result.objects[p_]
        assert obj.vocabulary_word is not None and obj.label in {c.strip() for w in vocabulary for c in w.split(",")}
        assert all(
            k["label"] in {"coffee mug", "cup", "frying pan", "wine bottle", "beer bottle", "mixing bowl", "plate"}
            for k in obj.top_k
            if k["mean_probability"] > 0
        )
        assert _accepted(obj.label, table.objects[t].labels), (table.objects[t].name, obj.label)


def test_several_scans_are_registered_and_merged(gl: Renderer, tmp_path: Path) -> None:
    scene = simulate_scene(NAMES, SimulationSettings(n_scans=4, size=240, seed=1), renderer=gl)
    for i, scan in enumerate(scene.scans):  # each scan in its own camera frame, as a scanner writes them; no poses
        (tmp_path / f"scan_{i:03d}.ply").write_bytes(ply_bytes(scan.points, scan.colors))
    result = label_scene(tmp_path, renderer=gl)
    assert any("4 scans registered" in note for note in result.notes)
    assert np.array_equal(result.cloud.viewpoint, np.eye(4))  # the first scan's camera
    truth = np.concatenate([s.truth for s in scene.scans])
    matches = match_segments(result.segmentation.labels, truth)
    assert len(result.objects) == 3 and all(iou >= 0.9 for _, _, iou in matches), matches


def test_a_mesh_scene_is_sampled_and_its_thick_table_top_found(gl: Renderer, mug_path: Path, tmp_path: Path) -> None:
    import trimesh

    mug = trimesh.load(mug_path, force="mesh")
    mug.apply_translation([0.0, 0.0, -mug.bounds[0][2]])
    table = trimesh.creation.box([0.6, 0.5, 0.03])  # a slab: its underside is a plane too
    table.apply_translation([0.0, 0.0, -0.015])
    table.visual.face_colors = [150, 120, 90, 255]
    path = tmp_path / "mug_on_table.glb"
    trimesh.Scene([mug, table]).export(path)
    result = label_scene(path, SceneSettings(mesh_points=150_000), renderer=gl)
    assert any("sampled over its surface" in n for n in result.notes)
    assert result.support.kind == "table" and result.support.normal[2] > 0.999 and abs(result.support.d) < 0.002
    assert result.support.mask[result.cloud.points[:, 2] < 0.001].all()  # the slab's top, sides and underside
    assert len(result.objects) == 1
    _, footprint = trimesh.bounds.oriented_bounds_2D(mug.vertices[mug.vertices[:, 2] > 0.003, :2])  # the true smallest rectangle
    assert sorted(result.objects[0].box.size[:2]) == pytest.approx(sorted(footprint), abs=0.004)
    assert result.objects[0].box.size[2] == pytest.approx(mug.bounds[1][2], abs=0.003)


def test_ensemble_is_the_mean_probability() -> None:
    a = Predictions(np.array([[0.6, 0.4], [0.2, 0.8]], np.float32), ("x", "y"), "n1", "w1")
    b = Predictions(np.array([[0.2, 0.8], [0.4, 0.6]], np.float32), ("x", "y"), "n2", "w2")
    mean = ensemble([a, b])
    assert mean.network == "mean" and mean.probabilities == pytest.approx(np.array([[0.4, 0.6], [0.3, 0.7]]))
    with pytest.raises(SettingsError, match="do not share"):
        ensemble([a, Predictions(a.probabilities, ("x", "z"), "n3", "w3")])


def _cli(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="viewvote")
    add_scene_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_empty_table_gives_no_objects_and_says_so(gl: Renderer, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty, _ = simulate_scene([], SimulationSettings(size=200, seed=3), renderer=gl).cloud("camera")
    path = tmp_path / "empty.ply"
    path.write_bytes(ply_bytes(empty.points, empty.colors))
    with pytest.warns(PointCloudNoteWarning, match="voxel-downsampled"):
        result = label_scene(path, SceneSettings(max_points=10_000), renderer=gl, out_dir=tmp_path / "out")
    assert len(result.cloud) <= 10_000 and any("downsampled" in n for n in result.notes)
    assert result.objects == [] and any("no objects" in n for n in result.notes)
    assert "no objects found" in result.summary()
    data = json.loads((tmp_path / "out" / "scene.json").read_text())
    assert data["n_objects"] == 0 and data["objects"] == [] and data["files"]["contact_sheet"] is None
    assert not (tmp_path / "out" / "objects.png").exists() and (tmp_path / "out" / "scene.png").is_file()
    args = _cli(["scene", str(path), "--out", str(tmp_path / "cli"), "-q"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PointCloudNoteWarning)
        assert args.func(args) == 0
    assert "0 objects" in capsys.readouterr().out and (tmp_path / "cli" / "scene.json").is_file()


def test_a_scene_without_a_plane_is_a_clear_error(gl: Renderer, mug_path: Path, tmp_path: Path) -> None:
    scan = simulate_scans(mug_path, ScanSettings(n_scans=1, size=160), renderer=gl)[0]
    path = tmp_path / "mug_only.ply"
    path.write_bytes(ply_bytes(scan.points, scan.colors))
    with pytest.raises(NoSupportError, match=r"mug_only\.ply: no support plane") as error:
        label_scene(path, renderer=gl, out_dir=tmp_path / "out")
    assert "\n" not in str(error.value)
    assert not (tmp_path / "out").exists()  # nothing half-written
    args = _cli(["scene", str(path), "--out", str(tmp_path / "cli"), "--network", "efficientnet_lite0"])
    with pytest.raises(NoSupportError):
        args.func(args)


def test_min_area_rectangle_against_trimesh() -> None:
    import trimesh

    rng = np.random.default_rng(0)
    for _ in range(5):
        angle = rng.uniform(0, np.pi)
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        points = (rng.normal(size=(300, 2)) * [0.1, 0.03]) @ rotation.T + rng.normal(size=2)
        centre, axes, size = min_area_rectangle(points)
        _, extents = trimesh.bounds.oriented_bounds_2D(points)
        assert np.prod(size) == pytest.approx(np.prod(extents), rel=1e-6) and size[0] >= size[1]
        local = (points - centre) @ axes
        assert (np.abs(local) <= size / 2 + 1e-9).all() and np.linalg.det(axes) == pytest.approx(1.0)
    box = upright_box(np.array([[0.0, 0.0, 0.01], [0.2, 0.0, 0.05], [0.2, 0.1, 0.02], [0.0, 0.1, 0.03]]))
    assert box.size == pytest.approx([0.2, 0.1, 0.05]) and box.centre == pytest.approx([0.1, 0.05, 0.025])
    assert len(box.corners()) == 8
