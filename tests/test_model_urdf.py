"""URDF files: every link's visual geometry at its pose, package:// names, colours, joint defaults, pybullet's objects."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
import trimesh.transformations as tra
from scipy import ndimage

from viewvote import Model3D, ModelLoadError, RenderSettings, ViewSphere, load_model, render_views
from viewvote.model.image_limits import ImageLimits
from viewvote.model.model3d import model_sha256, normalise, source_files
from viewvote.model.parts import MeshPart
from viewvote.model.urdf import joint_positions, link_poses, mesh_candidates, read_urdf, urdf_files

VIEWS = ViewSphere(azimuth_step=90, polar_step=60).views()  # 16 views
SETTINGS = RenderSettings(size=96)
LIMITS = ImageLimits(64.0, "downscale")
IOU_BOUND = 0.97


@pytest.fixture(autouse=True)
def _no_ros_package_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)


def _urdf(folder: Path, body: str, name: str = "robot.urdf") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(f'<?xml version="1.0"?>\n<robot name="test">\n{body}\n</robot>\n')
    return path


def _box_stl(path: Path, extents: tuple[float, float, float] = (0.1, 0.2, 0.3)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=extents).export(path)
    return path


def _masks(model: Model3D, renderer) -> np.ndarray:
    return render_views(model, VIEWS, SETTINGS, mask=True, renderer=renderer).masks


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's rpy by its definition: roll about X, then pitch about Y, then yaw about Z, all fixed axes."""
    z, y, x = np.eye(3)[2], np.eye(3)[1], np.eye(3)[0]
    return tra.rotation_matrix(yaw, z) @ tra.rotation_matrix(pitch, y) @ tra.rotation_matrix(roll, x)


def _model(meshes: list[trimesh.Trimesh]) -> Model3D:
    """A Model3D straight from trimesh meshes placed by hand (no viewvote loader involved)."""
    mesh = trimesh.util.concatenate(meshes)
    part = MeshPart(mesh.vertices.astype(np.float32), mesh.vertex_normals.astype(np.float32), mesh.faces.astype(np.uint32))
    return normalise(Model3D([part]))


def _file_bounds(model: Model3D) -> np.ndarray:
    """A Z-up model's bounds (2, 3) back in file units."""
    vertices = model.all_vertices().astype(np.float64) / model.scale + model.offset
    return np.array([vertices.min(axis=0), vertices.max(axis=0)])


# --- poses ---------------------------------------------------------------------------------------------------------


def test_links_render_at_their_joint_and_visual_poses(tmp_path, renderer, mug_path):
    xyz, rpy = (0.5, 0.1, 0.3), (0.3, 0.5, 0.7)
    tip_xyz, tip_rpy = (0.0, 0.3, 0.0), (0.0, 0.0, 1.2)
    path = _urdf(
        tmp_path,
        f"""
        <link name="base"><visual><origin xyz="0 0 0.05"/><geometry><box size="0.4 0.2 0.1"/></geometry></visual></link>
        <link name="arm">
          <visual name="rod"><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.05" length="0.6"/></geometry></visual>
        </link>
        <link name="tip"><visual><geometry><mesh filename="{mug_path}" scale="2 2 2"/></geometry></visual></link>
        <joint name="mount" type="fixed">
          <parent link="base"/><child link="arm"/><origin xyz="{" ".join(map(str, xyz))}" rpy="{" ".join(map(str, rpy))}"/>
        </joint>
        <joint name="wrist" type="fixed">
          <parent link="arm"/><child link="tip"/><origin xyz="{" ".join(map(str, tip_xyz))}" rpy="{" ".join(map(str, tip_rpy))}"/>
        </joint>""",
    )
    model = load_model(path)
    assert [p.name for p in model.parts[:2]] == ["base", "arm/rod"] and model.is_textured

    mount = tra.translation_matrix(xyz) @ _rpy(*rpy)
    wrist = tra.translation_matrix(tip_xyz) @ _rpy(*tip_rpy)

    mug_mesh = trimesh.load(mug_path, force="mesh", process=False)

    def by_hand(mount: np.ndarray, wrist: np.ndarray) -> Model3D:
        box = trimesh.creation.box(extents=(0.4, 0.2, 0.1))
        box.apply_translation((0, 0, 0.05))
        rod = trimesh.creation.cylinder(radius=0.05, height=0.6, sections=48)
        rod.apply_transform(mount @ tra.rotation_matrix(1.5708, (1, 0, 0)))
        mug = mug_mesh.copy()
        mug.apply_transform(mount @ wrist @ np.diag([2.0, 2.0, 2.0, 1.0]))
        return _model([box, rod, mug])

    urdf_masks = _masks(model, renderer)
    assert _iou(urdf_masks, _masks(by_hand(mount, wrist), renderer)) > IOU_BOUND
    # the bound tells a wrong pose: the offset dropped, the angles composed in the wrong order, the wrist dropped
    assert _iou(urdf_masks, _masks(by_hand(_rpy(*rpy), wrist), renderer)) < IOU_BOUND
    wrong_order = tra.translation_matrix(xyz) @ tra.euler_matrix(*rpy, "rxyz")
    assert _iou(urdf_masks, _masks(by_hand(wrong_order, wrist), renderer)) < IOU_BOUND
    assert _iou(urdf_masks, _masks(by_hand(mount, np.eye(4)), renderer)) < IOU_BOUND


def test_joint_defaults_limits_and_mimics(tmp_path):
    path = _urdf(
        tmp_path,
        """
        <link name="base"/>
        <link name="a"><visual><origin xyz="1 0 0"/><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
        <link name="b"><visual><origin xyz="1 0 0"/><geometry><sphere radius="0.05"/></geometry></visual></link>
        <link name="c"><visual><origin xyz="1 0 0"/><geometry><sphere radius="0.05"/></geometry></visual></link>
        <link name="d"><visual><geometry><sphere radius="0.05"/></geometry></visual></link>
        <link name="e"><visual><origin xyz="1 0 0"/><geometry><sphere radius="0.05"/></geometry></visual></link>
        <link name="f"><visual><origin xyz="1 0 0"/><geometry><sphere radius="0.05"/></geometry></visual></link>
        <joint name="ja" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
          <limit lower="0.5" upper="1.0" effort="1" velocity="1"/></joint>
        <joint name="jb" type="revolute"><parent link="base"/><child link="b"/><axis xyz="0 0 1"/>
          <limit lower="-1.0" upper="-0.2" effort="1" velocity="1"/></joint>
        <joint name="jc" type="continuous"><parent link="base"/><child link="c"/><axis xyz="0 0 1"/></joint>
        <joint name="jd" type="prismatic"><parent link="base"/><child link="d"/><axis xyz="0 0 2"/>
          <limit lower="0.1" upper="0.4" effort="1" velocity="1"/></joint>
        <joint name="je" type="revolute"><parent link="base"/><child link="e"/><axis xyz="0 0 1"/>
          <limit lower="-3" upper="3" effort="1" velocity="1"/><mimic joint="ja" multiplier="2" offset="0.1"/></joint>
        <joint name="jf" type="revolute"><parent link="base"/><child link="f"/><axis xyz="0 0 1"/>
          <limit lower="-3" upper="3" effort="1" velocity="1"/><mimic joint="je" offset="-1"/></joint>""",
    )
    centres = {m.metadata["name"]: m.bounds.mean(axis=0) for m in read_urdf(path, LIMITS)}
    for link, angle in {"a": 0.5, "b": -0.2, "c": 0.0, "e": 1.1, "f": 0.1}.items():  # e = 2 * 0.5 + 0.1, f follows e
        np.testing.assert_allclose(centres[link], (np.cos(angle), np.sin(angle), 0.0), atol=1e-9, err_msg=link)
    np.testing.assert_allclose(centres["d"], (0, 0, 0.1), atol=1e-9)  # along the unit axis

    # the same poses as yourdfpy's own forward kinematics at that configuration; not for "d" (yourdfpy moves a
    # prismatic joint along its axis unnormalised, 0.2 here; ROS/KDL along the unit axis) nor "f" (it has no mimic of a mimic)
    import yourdfpy

    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    values = joint_positions(path, robot.robot)
    robot.update_cfg({name: values[name] for name in ("ja", "jb", "jc", "jd")})
    poses = link_poses(path, robot.robot)
    for link in "abce":
        np.testing.assert_allclose(poses[link], robot.get_transform(link), atol=1e-9, err_msg=link)


def test_collision_geometry_is_not_drawn(tmp_path, renderer):
    visual = '<visual><geometry><box size="0.1 0.2 0.3"/></geometry></visual>'
    collision = '<collision><geometry><box size="10 10 10"/></geometry></collision>'
    with_collision = _urdf(tmp_path / "a", f'<link name="base">{visual}{collision}</link>')
    without = _urdf(tmp_path / "b", f'<link name="base">{visual}</link>')
    (mesh,) = read_urdf(with_collision, LIMITS)
    np.testing.assert_allclose(mesh.bounds, [[-0.05, -0.1, -0.15], [0.05, 0.1, 0.15]])
    model = load_model(with_collision)
    np.testing.assert_allclose(model.scale, 1 / np.linalg.norm([0.05, 0.1, 0.15]), rtol=1e-6)
    a = render_views(model, VIEWS[:4], SETTINGS, renderer=renderer).images
    b = render_views(load_model(without), VIEWS[:4], SETTINGS, renderer=renderer).images
    assert np.array_equal(a, b)


# --- file names ----------------------------------------------------------------------------------------------------


def test_package_uris_resolve_through_package_paths_ancestors_and_ros_package_path(tmp_path, monkeypatch):
    packages = tmp_path / "workspace" / "src"
    _box_stl(packages / "my_pkg" / "meshes" / "part.stl")
    body = '<link name="base"><visual><geometry><mesh filename="package://my_pkg/meshes/part.stl"/></geometry></visual></link>'
    elsewhere = _urdf(tmp_path / "elsewhere", body)

    with pytest.raises(ModelLoadError, match=r"package://my_pkg/meshes/part\.stl.*was not found"):
        load_model(elsewhere)
    for folder in (packages, packages / "my_pkg"):  # a folder holding the package, or the package's own folder
        assert load_model(elsewhere, package_paths=[tmp_path / "nothing", folder]).n_faces == 12
    assert urdf_files(elsewhere, [packages]) == [elsewhere, packages / "my_pkg" / "meshes" / "part.stl"]
    assert urdf_files(elsewhere) == [elsewhere]

    inside = _urdf(packages / "my_pkg" / "urdf", body)  # the URDF inside its package: found through its folders
    assert load_model(inside).n_faces == 12
    beside = _urdf(packages / "my_pkg" / "meshes", body.replace("part.stl", "other.stl"))  # the mesh beside it
    _box_stl(packages / "my_pkg" / "meshes" / "other.stl")
    assert len(read_urdf(beside, LIMITS)) == 1

    # $ROS_PACKAGE_PATH first, then package_paths: a different part under each tells which was read
    ros = tmp_path / "ros"
    _box_stl(ros / "my_pkg" / "meshes" / "part.stl", extents=(1.0, 1.0, 1.0))
    monkeypatch.setenv("ROS_PACKAGE_PATH", os.pathsep.join([str(tmp_path / "missing"), str(ros)]))
    (mesh,) = read_urdf(elsewhere, LIMITS, [packages])
    np.testing.assert_allclose(mesh.extents, (1.0, 1.0, 1.0))
    assert mesh_candidates(elsewhere, "package://my_pkg/meshes/part.stl", [packages])[:3] == [
        tmp_path / "missing" / "my_pkg" / "meshes" / "part.stl",
        ros / "my_pkg" / "meshes" / "part.stl",
        packages / "my_pkg" / "meshes" / "part.stl",
    ]
    with_ros = model_sha256(elsewhere, [packages])
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    assert model_sha256(elsewhere, [packages]) != with_ros  # the mesh that is read is hashed


def test_file_uris_absolute_and_relative_names(tmp_path):
    mesh = _box_stl(tmp_path / "meshes dir" / "part.stl")
    for name in (f"file://{mesh.as_posix().replace(' ', '%20')}", str(mesh), "meshes dir/part.stl", "./meshes dir/part.stl"):
        path = _urdf(tmp_path, f'<link name="base"><visual><geometry><mesh filename="{name}"/></geometry></visual></link>')
        (read,) = read_urdf(path, LIMITS)
        np.testing.assert_allclose(read.extents, (0.1, 0.2, 0.3), err_msg=name)
        assert urdf_files(path) == [path, mesh]


def test_a_missing_mesh_is_named_with_where_it_was_looked_for(tmp_path):
    _box_stl(tmp_path / "meshes" / "real.stl")
    for name in ("package://ghost_pkg/meshes/ghost.dae", "meshes/ghost.stl"):
        path = _urdf(
            tmp_path,
            f"""<link name="base"><visual><geometry><mesh filename="meshes/real.stl"/></geometry></visual></link>
            <link name="hand"><visual><geometry><mesh filename="{name}"/></geometry></visual></link>
            <joint name="j" type="fixed"><parent link="base"/><child link="hand"/></joint>""",
        )
        with pytest.raises(ModelLoadError) as caught:
            load_model(path)
        message = str(caught.value)
        assert message.startswith(f"{path}: link 'hand' names the mesh '{name}', which was not found (looked in: ")
        first = tmp_path / name.removeprefix("package://")  # beside the URDF, or its folder holding the package
        assert f"(looked in: {first}" in message
        assert "\n" not in message and len(message) < 600
        assert urdf_files(path) == [path, tmp_path / "meshes" / "real.stl"]  # what exists is hashed


# --- materials -----------------------------------------------------------------------------------------------------


def test_material_colours_paint_primitives_and_plain_meshes(tmp_path, renderer):
    _box_stl(tmp_path / "plain.stl")
    path = _urdf(
        tmp_path,
        """<material name="green"><color rgba="0 1 0 1"/></material>
        <link name="red_box"><visual><geometry><box size="0.3 0.3 0.3"/></geometry>
          <material name="red"><color rgba="1 0 0 1"/></material></visual></link>
        <link name="green_ball"><visual><geometry><sphere radius="0.1"/></geometry><material name="green"/></visual></link>
        <link name="green_stl"><visual><geometry><mesh filename="plain.stl"/></geometry><material name="green"/></visual></link>
        <link name="red_again"><visual><geometry><cylinder radius="0.1" length="0.1"/></geometry>
          <material name="red"/></visual></link>
        <joint name="a" type="fixed"><parent link="red_box"/><child link="green_ball"/><origin xyz="1 0 0"/></joint>
        <joint name="b" type="fixed"><parent link="red_box"/><child link="green_stl"/><origin xyz="0 1 0"/></joint>
        <joint name="c" type="fixed"><parent link="red_box"/><child link="red_again"/><origin xyz="0 -1 0"/></joint>""",
    )
    colors = {p.name: p.vertex_colors for p in load_model(path).parts}
    expected = {
        "red_box": (255, 0, 0, 255),
        "green_ball": (0, 255, 0, 255),
        "green_stl": (0, 255, 0, 255),
        "red_again": (255, 0, 0, 255),
    }
    for name, rgba in expected.items():
        assert colors[name] is not None and (colors[name] == rgba).all(), name

    red_box = _urdf(
        tmp_path / "red",
        '<link name="b"><visual><geometry><box size="1 1 1"/></geometry>'
        '<material name="r"><color rgba="1 0 0 1"/></material></visual></link>',
    )
    batch = render_views(load_model(red_box), VIEWS[:6], SETTINGS, mask=True, renderer=renderer)
    inside = np.array([ndimage.binary_erosion(mask, iterations=2) for mask in batch.masks])  # edges blend with white
    pixels = batch.images[inside].astype(float)
    assert pixels[:, 0].mean() > 150 and pixels[:, 1:].max() < 30


def test_a_textured_mesh_keeps_its_texture_under_a_urdf_colour(tmp_path, renderer, mug_path):
    path = _urdf(
        tmp_path,
        f"""<link name="mug"><visual><geometry><mesh filename="{mug_path}"/></geometry>
        <material name="blue"><color rgba="0 0 1 1"/></material></visual></link>""",
    )
    from_urdf, alone = load_model(path), load_model(mug_path)
    assert from_urdf.is_textured and all(p.vertex_colors is None for p in from_urdf.parts)
    a = render_views(from_urdf, VIEWS[4:8], SETTINGS, renderer=renderer).images.astype(float)
    b = render_views(alone, VIEWS[4:8], SETTINGS, renderer=renderer).images.astype(float)
    assert np.abs(a - b).mean() < 1.0  # the mug's own red texture, not the URDF's blue


# --- pybullet's objects --------------------------------------------------------------------------------------------


def _pybullet(name: str) -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / name


@pytest.mark.parametrize(
    ("urdf", "mesh", "placements", "textured"),
    [
        ("duck_vhacd.urdf", "duck.obj", [((0.05, 0.05, 0.05), (0, 0, 0))], True),
        ("objects/mug.urdf", "objects/mug.obj", [((1, 1, 1), (0, 0, 0))], False),
        ("tray/tray.urdf", "tray/tray_textured4.obj", [((0.5, 0.5, 0.5), (0, 0, 0))], True),
        (
            "table/table.urdf",
            "table/table.obj",
            [((1.5, 1, 0.05), (0, 0, 0.6))] + [((0.1, 0.1, 0.58), (x, y, 0.29)) for x in (-0.65, 0.65) for y in (-0.4, 0.4)],
            True,
        ),
    ],
)
def test_pybullet_objects_are_their_mesh_files_placed(urdf, mesh, placements, textured):
    path, mesh_path = _pybullet(urdf), _pybullet(mesh)
    loaded, alone = load_model(path), load_model(mesh_path)
    assert loaded.n_vertices == len(placements) * alone.n_vertices and loaded.n_faces == len(placements) * alone.n_faces
    lo, hi = _file_bounds(alone)
    corners = [(lo * np.array(s) + o, hi * np.array(s) + o) for s, o in placements]  # scales here are positive
    expected = np.array([np.min([c[0] for c in corners], axis=0), np.max([c[1] for c in corners], axis=0)])
    np.testing.assert_allclose(_file_bounds(loaded), expected, atol=1e-5)
    assert loaded.is_textured == textured
    if not textured:  # pybullet's mug.obj has no material: the URDF's colour "1 0.2 0.2 1" paints it
        assert (loaded.parts[0].vertex_colors == (255, 51, 51, 255)).all()
    assert urdf_files(path) == [path, mesh_path]
    assert mesh_path in source_files([path])


# --- broken files --------------------------------------------------------------------------------------------------


LINK = '<link name="{}"><visual><geometry><box size="1 1 1"/></geometry></visual></link>'


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("this is not xml <", "not well-formed XML"),
        ('<?xml version="1.0"?><sdf version="1.6"/>', "its root element is <sdf>, not <robot>"),
        (
            "<robot name='r'>"
            + LINK.format("a")
            + "<joint name='j' type='fixed'><parent link='a'/><child link='ghost'/></joint></robot>",
            "joint 'j' names the child link 'ghost', which the file does not define",
        ),
        (
            "<robot name='r'>"
            + LINK.format("a")
            + LINK.format("b")
            + "<joint name='j1' type='fixed'><parent link='a'/><child link='b'/></joint>"
            "<joint name='j2' type='fixed'><parent link='b'/><child link='a'/></joint></robot>",
            "cycle",
        ),
        (
            "<robot name='r'>"
            + LINK.format("a")
            + LINK.format("b")
            + LINK.format("c")
            + "<joint name='j1' type='fixed'><parent link='a'/>"
            "<child link='b'/></joint><joint name='j2' type='fixed'><parent link='b'/><child link='c'/></joint>"
            "<joint name='j3' type='fixed'><parent link='c'/><child link='b'/></joint></robot>",
            "link 'b' is the child of two joints",
        ),
        ("<robot name='r'>" + LINK.format("a") + LINK.format("b") + "</robot>", "2 root links ('a', 'b')"),
        ("<robot name='r'>" + LINK.format("a") + LINK.format("a") + "</robot>", "two links are named 'a'"),
        (
            "<robot name='r'><link name='a'><visual><geometry><capsule radius='1' length='1'/></geometry>"
            "</visual></link></robot>",
            "link 'a' has a <visual> whose <geometry> holds <capsule>",
        ),
        (
            "<robot name='r'><link name='a'><visual><origin xyz='1 2'/><geometry><box size='1 1 1'/></geometry>"
            "</visual></link></robot>",
            "link 'a' has <origin xyz='1 2'>, which needs 3 number",
        ),
        (
            "<robot name='r'><link name='a'><visual><geometry><box size='1 x 1'/></geometry></visual></link></robot>",
            "link 'a' has <box size='1 x 1'>, which is not numbers",
        ),
        (
            "<robot name='r'>"
            + LINK.format("a")
            + LINK.format("b")
            + "<joint name='j' type='hinge'><parent link='a'/><child link='b'/></joint></robot>",
            "joint 'j' has the type 'hinge'",
        ),
        (
            "<robot name='r'>"
            + LINK.format("a")
            + LINK.format("b")
            + "<joint name='j' type='revolute'><parent link='a'/><child link='b'/>"
            "<mimic joint='nothing'/></joint></robot>",
            "joint 'j' mimics the joint 'nothing', which the file does not define",
        ),
        ("<robot name='r' xmlns:xacro='http://www.ros.org/wiki/xacro'><xacro:property name='w' value='1'/></robot>", "xacro"),
        (
            "<robot name='r'><link name='a'><collision><geometry><box size='1 1 1'/></geometry></collision></link></robot>",
            "none of its 1 link has <visual> geometry",
        ),
    ],
)
def test_broken_urdfs_are_refused_in_one_line(tmp_path, text, problem):
    path = tmp_path / "broken.urdf"
    path.write_text(text)
    with pytest.raises(ModelLoadError) as caught:
        load_model(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and problem in message and "\n" not in message
    assert urdf_files(path)[0] == path  # the hash never fails on what the load reports


def test_a_mesh_that_does_not_load_is_named(tmp_path):
    (tmp_path / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\n")
    (tmp_path / "notes.txt").write_text("not a mesh")
    for name, problem in (
        ("broken.obj", r"which does not load: .*broken\.obj: a face refers to a vertex"),
        ("points.obj", "which gives nothing to draw: it holds only lines"),
        ("notes.txt", "a .txt file, not a mesh format"),
    ):
        path = _urdf(tmp_path, f'<link name="base"><visual><geometry><mesh filename="{name}"/></geometry></visual></link>')
        with pytest.raises(ModelLoadError, match=f"link 'base' names the mesh '{name}'.*{problem}"):
            read_urdf(path, LIMITS)


def test_importing_the_module_imports_neither_trimesh_nor_yourdfpy():
    code = "import sys, viewvote.model.urdf; print(sorted(m for m in ('trimesh', 'yourdfpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
