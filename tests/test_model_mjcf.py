"""MJCF (MuJoCo XML) models: real LIBERO objects against their OBJ, handmade scenes against trimesh placements."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from viewvote import Model3D, RenderSettings, ViewSphere, load_model, render_views
from viewvote.errors import ModelLoadError
from viewvote.model.image_limits import ImageLimits, OversizeImageWarning
from viewvote.model.mesh_files import MissingTextureWarning
from viewvote.model.mjcf import MuJoCoWarning, read_mjcf
from viewvote.model.mjcf_assets import mjcf_files
from viewvote.model.model3d import MeshPart, normalise

pytest.importorskip("mujoco")

VIEWS = ViewSphere(azimuth_step=90, polar_step=60).views()
SETTINGS = RenderSettings(size=96)
SIDE_VIEWS = [v for v in VIEWS if v.polar in (60, 120)]

LIBERO_PAIRS = {
    # the MJCF (a .msh mesh, the texture as a MuJoCo <texture>) and the OBJ + MTL it was made from
    "yellow_desk_caddy": ("turbosquid_objects/yellow_desk_caddy/yellow_desk_caddy.xml", "desk_caddy.obj"),
    "black_book": ("turbosquid_objects/black_book/black_book.xml", "black_book.obj"),
}
MAX_MEAN_DIFF = 2.0
"""Mean absolute pixel difference (0-255, every pixel of every view) allowed between an MJCF and its OBJ.

Measured at 96 px over these 16 views: 0.31 (caddy), 0.30 (book); with the texture's v flipped
11.4 and 18.7, mirrored in u 16.2 and 20.6. Of 56 LIBERO objects compared so, 41 measured at most
1.2 (most 0.00); the others differ by their assets (an OBJ whose MTL names a missing texture, an
XML that recolours the mesh or adds a geom).
"""


def _render(model: Model3D, renderer, views=VIEWS):
    return render_views(model, views, SETTINGS, mask=True, renderer=renderer)


def _mean_diff(a, b) -> float:
    return float(np.abs(a.images.astype(np.int16) - b.images.astype(np.int16)).mean())


def _iou(a, b) -> float:
    return float((a.masks & b.masks).sum() / (a.masks | b.masks).sum())


def _with_uv(model: Model3D, change) -> Model3D:
    return replace(model, parts=[replace(p, uv=None if p.uv is None else change(p.uv.copy())) for p in model.parts])


@pytest.mark.parametrize("name", sorted(LIBERO_PAIRS))
def test_libero_object_renders_like_its_obj(renderer, assets: Path, name: str):
    xml, obj = LIBERO_PAIRS[name]
    from_mjcf = load_model(assets / xml)
    from_obj = load_model((assets / xml).parent / obj)
    assert from_mjcf.is_textured and len(from_mjcf.parts) == 1  # the visual mesh only: no collision box
    a, b = _render(from_mjcf, renderer), _render(from_obj, renderer)
    assert _iou(a, b) > 0.99
    assert _mean_diff(a, b) < MAX_MEAN_DIFF
    # the bound fails for a texture mapped the wrong way up or mirrored
    flipped = _with_uv(from_mjcf, lambda uv: np.column_stack([uv[:, 0], 1 - uv[:, 1]]))
    mirrored = _with_uv(from_mjcf, lambda uv: np.column_stack([1 - uv[:, 0], uv[:, 1]]))
    assert _mean_diff(_render(flipped, renderer), b) > 2.5 * MAX_MEAN_DIFF
    assert _mean_diff(_render(mirrored, renderer), b) > 2.5 * MAX_MEAN_DIFF


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _model(meshes: list[trimesh.Trimesh]) -> Model3D:
    parts = [
        MeshPart(np.asarray(m.vertices, np.float32), np.asarray(m.vertex_normals, np.float32), np.asarray(m.faces, np.uint32))
        for m in meshes
    ]
    return normalise(Model3D(parts, source=("trimesh",)))


def test_two_bodies_render_at_their_poses(renderer, tmp_path: Path, mug_path: Path):
    # body "cup": the mug mesh, moved and turned 90 degrees about z; body "block": a box turned about x
    # with a child body holding a sphere, offsets composed
    xml = _write(
        tmp_path,
        "two.xml",
        f"""<mujoco model="two">
  <compiler angle="degree"/>
  <asset><mesh name="mug" file="{mug_path}"/></asset>
  <worldbody>
    <body name="cup" pos="0.15 0 0" quat="0.7071068 0 0 0.7071068"><geom type="mesh" mesh="mug"/></body>
    <body name="block" pos="-0.12 0.05 0.02">
      <geom type="box" size="0.03 0.02 0.05" euler="45 0 0"/>
      <body name="ball" pos="0 -0.1 0.04"><geom type="sphere" size="0.025"/></body>
    </body>
  </worldbody>
</mujoco>""",
    )
    meshes = read_mjcf(xml, ImageLimits())
    assert len(meshes) == 3

    def placed(block_offset: tuple[float, float, float]) -> Model3D:
        mug = trimesh.load(mug_path, force="mesh", process=False)
        mug.apply_transform(
            trimesh.transformations.translation_matrix([0.15, 0, 0])
            @ trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1])
        )
        box = trimesh.creation.box(extents=[0.06, 0.04, 0.1])
        box.apply_transform(
            trimesh.transformations.translation_matrix(block_offset)
            @ trimesh.transformations.rotation_matrix(np.pi / 4, [1, 0, 0])
        )
        ball = trimesh.creation.icosphere(subdivisions=3, radius=0.025)
        ball.apply_translation(np.add(block_offset, [0, -0.1, 0.04]))
        return _model([mug, box, ball])

    got = _render(load_model(xml), renderer)
    expected = _render(placed((-0.12, 0.05, 0.02)), renderer)
    dropped = _render(placed((0, 0, 0)), renderer)  # the block body's offset lost
    assert _iou(got, expected) > 0.98
    assert _iou(got, dropped) < 0.8


def test_collision_geoms_are_not_rendered_when_visual_ones_exist(renderer, tmp_path: Path):
    both = _write(
        tmp_path,
        "both.xml",
        """<mujoco><worldbody><body>
  <geom name="visual" type="box" size="0.1 0.1 0.1" contype="0" conaffinity="0" group="1"/>
  <geom name="collision" type="sphere" size="0.1" pos="0.4 0 0" group="0" rgba="0.8 0.8 0.8 0.3"/>
  <geom name="hidden" type="capsule" size="0.05 0.1" pos="0 0.4 0" contype="0" conaffinity="0" group="3"/>
  <geom name="invisible" type="cylinder" size="0.05 0.1" pos="0 -0.4 0" contype="0" conaffinity="0" rgba="1 1 1 0"/>
  <geom name="floor" type="plane" size="1 1 0.1" contype="0" conaffinity="0"/>
</body></worldbody></mujoco>""",
    )
    only = _write(tmp_path, "only.xml", """<mujoco><worldbody><geom type="box" size="0.1 0.1 0.1"/></worldbody></mujoco>""")
    collide = _write(
        tmp_path,
        "collide.xml",
        """<mujoco><worldbody>
  <geom name="a" type="box" size="0.1 0.1 0.1"/><geom name="b" type="sphere" size="0.1" pos="0.4 0 0"/>
  <geom name="c" type="capsule" size="0.05 0.1" pos="0 0.4 0" group="4"/>
</worldbody></mujoco>""",
    )
    assert [m.metadata["name"] for m in read_mjcf(both, ImageLimits())] == ["visual"]
    # no visual-only geom: every geom is drawn, group 3+ ones dropped as MuJoCo's viewer does
    assert [m.metadata["name"] for m in read_mjcf(collide, ImageLimits())] == ["a", "b"]
    a, b = _render(load_model(both), renderer), _render(load_model(only), renderer)
    assert np.array_equal(a.masks, b.masks)


def test_missing_mesh_file_is_refused_with_its_name(tmp_path: Path):
    xml = _write(
        tmp_path,
        "missing.xml",
        """<mujoco><compiler meshdir="meshes"/><asset><mesh name="handle" file="no_such_handle.stl"/></asset>
<worldbody><geom type="mesh" mesh="handle"/></worldbody></mujoco>""",
    )
    with pytest.raises(ModelLoadError) as info:
        load_model(xml)
    message = str(info.value)
    assert message.startswith(f"{xml}: the mesh file 'no_such_handle.stl' of mesh 'handle' does not exist")
    assert str(tmp_path / "meshes" / "no_such_handle.stl") in message and "\n" not in message


def test_non_mjcf_and_malformed_xml_are_refused(tmp_path: Path):
    urdf_like = _write(tmp_path, "robot.xml", """<?xml version="1.0"?>\n<robot name="r"><link name="a"/></robot>""")
    with pytest.raises(ModelLoadError) as info:
        load_model(urdf_like)
    assert str(info.value) == f"{urdf_like}: not an MJCF file (its root element is <robot>, not <mujoco>)"
    broken = _write(tmp_path, "broken.xml", """<mujoco>\n<worldbody>\n<geom type="box" size="1 1 1">\n</worldbody>\n</mujoco>""")
    with pytest.raises(ModelLoadError) as info:
        load_model(broken)
    message = str(info.value)
    assert message.startswith(f"{broken}: not well-formed XML: mismatched tag: line 4") and "\n" not in message
    included = _write(tmp_path, "includes.xml", """<mujoco><include file="broken.xml"/></mujoco>""")
    with pytest.raises(ModelLoadError, match=r"its included file .*broken\.xml is not well-formed XML"):
        load_model(included)
    typo = _write(tmp_path, "typo.xml", """<mujoco><worldbody><geom type="boxx" size="1 1 1"/></worldbody></mujoco>""")
    with pytest.raises(ModelLoadError) as info:
        load_model(typo)
    assert str(info.value) == f"{typo}: MuJoCo cannot compile it: invalid keyword: 'boxx' (element 'geom', line 1) (ValueError)"


def test_material_rgba_reaches_the_parts(renderer, tmp_path: Path):
    xml = _write(
        tmp_path,
        "red.xml",
        """<mujoco><asset><material name="red" rgba="1 0 0 1"/><material name="green" rgba="0 1 0 1"/></asset>
<worldbody>
  <geom name="red_box" type="box" size="0.1 0.1 0.1" material="red"/>
  <geom name="blue_ball" type="sphere" size="0.05" pos="0.3 0 0" material="green" rgba="0 0 1 1"/>
</worldbody></mujoco>""",
    )
    model = load_model(xml)
    colors = {p.name: p.vertex_colors[0].tolist() for p in model.parts}
    assert colors == {"red_box": [255, 0, 0, 255], "blue_ball": [0, 0, 255, 255]}  # a geom's own rgba wins, as in MuJoCo
    red = Model3D([p for p in model.parts if p.name == "red_box"], source=model.source)
    batch = _render(normalise(red), renderer, SIDE_VIEWS)
    pixels = batch.images[batch.masks].astype(float)
    assert pixels[:, 0].mean() > 100 and pixels[:, 1:].mean() < 10


def _textured_quad(folder: Path, size: tuple[int, int]) -> Path:
    """An MJCF holding one textured square (an OBJ with texture coordinates) whose texture is ``size`` (W, H) pixels."""
    (folder / "quad.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"
    )
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(folder / "noise.png")
    return _write(
        folder,
        "quad.xml",
        """<mujoco><asset><texture name="noise" type="2d" file="noise.png"/><material name="m" texture="noise"/>
<mesh name="quad" file="quad.obj"/></asset>
<worldbody><geom type="mesh" mesh="quad" material="m" contype="0" conaffinity="0"/></worldbody></mujoco>""",
    )


def test_textures_over_the_limit_are_downscaled_or_refused(tmp_path: Path):
    xml = _textured_quad(tmp_path, (300, 200))  # 0.06 MP
    (part,) = load_model(xml).parts
    assert part.texture is not None and part.texture.shape == (200, 300, 3)
    with pytest.warns(OversizeImageWarning, match=r"noise\.png: texture of 300 x 200 pixels"):
        (small,) = load_model(xml, max_texture_mp=0.03).parts
    assert small.texture is not None and small.texture.shape[0] * small.texture.shape[1] <= 30_000
    with pytest.raises(ModelLoadError, match=r"quad\.xml: texture .*noise\.png of 300 x 200 pixels .* larger than the limit"):
        load_model(xml, max_texture_mp=0.03, oversize="refuse")
    with pytest.raises(ModelLoadError, match=r"quad\.xml: texture .*noise\.png of 300 x 200 pixels .* too large to decode"):
        load_model(xml, max_texture_mp=0.01)  # over 4x the limit: MuJoCo would decode it whole


def test_missing_texture_renders_untextured(tmp_path: Path):
    xml = _textured_quad(tmp_path, (8, 8))
    (tmp_path / "noise.png").unlink()
    with pytest.warns(MissingTextureWarning, match=r"texture file 'noise\.png' is missing"):
        (part,) = load_model(xml).parts
    assert part.texture is None


def test_mjcf_files_lists_what_the_model_names(tmp_path: Path):
    (tmp_path / "assets").mkdir()
    for name in ("assets/a.stl", "assets/t.png", "parts.xml"):
        (tmp_path / name).write_bytes(b"x")
    _write(
        tmp_path,
        "parts.xml",
        """<mujoco><asset><mesh name="a" file="a.stl"/><mesh name="gone" file="gone.stl"/></asset></mujoco>""",
    )
    xml = _write(
        tmp_path,
        "main.xml",
        """<mujoco><compiler assetdir="assets"/><include file="parts.xml"/>
<asset><texture name="t" type="2d" file="t.png"/></asset></mujoco>""",
    )
    assert mjcf_files(xml) == [xml, tmp_path / "parts.xml", tmp_path / "assets/a.stl", tmp_path / "assets/t.png"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert mjcf_files(_write(tmp_path, "bad.xml", "<mujoco><")) == [tmp_path / "bad.xml"]


def test_textures_that_cannot_be_mapped_give_their_mean_colour(tmp_path: Path):
    xml = _write(
        tmp_path,
        "checker.xml",
        """<mujoco><asset>
  <texture name="c" type="2d" builtin="checker" rgb1="1 0 0" rgb2="0 0 1" width="64" height="64"/>
  <texture name="huge" type="2d" builtin="flat" width="20000" height="20000"/>
  <material name="m" texture="c"/></asset>
<worldbody><geom name="box" type="box" size="0.1 0.1 0.1" material="m"/></worldbody></mujoco>""",
    )
    with pytest.raises(ModelLoadError, match=r"procedural texture 'huge' of 20000 x 20000 pixels .* too large to generate"):
        load_model(xml)
    xml.write_text(xml.read_text().replace('width="20000" height="20000"', 'width="8" height="8"'))
    (part,) = load_model(xml).parts  # a box has no texture coordinates: the checker's mean colour
    assert part.texture is None and np.abs(part.vertex_colors[0].astype(int) - [128, 0, 128, 255]).max() <= 1


def test_libero_articulated_object_without_masses_loads(assets: Path):
    # its collision geoms (contype 0, conaffinity 1) are dropped, its bodies have no mass: MuJoCo alone refuses it
    model = load_model(assets / "articulated_objects" / "microwave.xml")
    assert len(model.parts) == 8 and {p.name for p in model.parts} >= {"micro", "microdoor", "microwindow"}


def test_mujocos_warnings_are_python_warnings_and_no_log_file_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo's own handler appends to MUJOCO_LOG.TXT in the working folder
    path = _write(
        tmp_path,
        "nan.xml",
        """<mujoco><worldbody><geom type="box" size="0.1 0.1 0.1"/>
        <body pos="1 0 0" euler="0 0 nan"><geom type="sphere" size="0.1"/></body></worldbody></mujoco>""",
    )
    with pytest.warns(MuJoCoWarning, match=r"nan\.xml: MuJoCo: XML contains a 'NaN'"), pytest.raises(ModelLoadError):
        load_model(path)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
