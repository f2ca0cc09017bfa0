"""Mesh files read with trimesh: COLLADA with textures and node transforms, point-only files as clouds, line-only refused."""

from __future__ import annotations

import shutil
from pathlib import Path

import collada
import numpy as np
import pytest
import trimesh
from PIL import Image

from viewvote import ModelLoadError, RenderSettings, ViewSphere, load_model, render_views
from viewvote.model.image_limits import DEFAULT_LIMITS
from viewvote.model.mesh_files import collada_up_axis, read_geometry

VIEWS = ViewSphere(azimuth_step=90, polar_step=60).views()  # 4 azimuths x 4 rings
SETTINGS = RenderSettings(size=128)


def _mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int64) - b.astype(np.int64)).mean())


def _turn(degrees: float, offset: tuple[float, float, float]) -> np.ndarray:
    """A 4x4 rotation about Z by ``degrees`` then a translation by ``offset``."""
    matrix = trimesh.transformations.rotation_matrix(np.radians(degrees), [0, 0, 1])
    matrix[:3, 3] = offset
    return matrix


def write_textured_dae(mesh: trimesh.Trimesh, texture: Path, out: Path, node_matrix: np.ndarray, uv_flip: bool = False) -> Path:
    """``mesh`` (per-vertex UVs) as a COLLADA file written by pycollada: its texture beside it, one node of ``node_matrix``."""
    shutil.copy(texture, out.parent / texture.name)
    doc = collada.Collada()
    image = collada.material.CImage("texture-image", texture.name)
    surface = collada.material.Surface("texture-surface", image)
    sampler = collada.material.Sampler2D("texture-sampler", surface)
    effect = collada.material.Effect(
        "effect", [surface, sampler], "lambert", diffuse=collada.material.Map(sampler, "UVSET0"), double_sided=True
    )
    material = collada.material.Material("material", "mug", effect)
    doc.images.append(image)
    doc.effects.append(effect)
    doc.materials.append(material)
    uv = np.asarray(mesh.visual.uv, np.float64)
    if uv_flip:
        uv = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])
    sources = [
        collada.source.FloatSource("positions", np.asarray(mesh.vertices, np.float64).ravel(), ("X", "Y", "Z")),
        collada.source.FloatSource("normals", np.asarray(mesh.vertex_normals, np.float64).ravel(), ("X", "Y", "Z")),
        collada.source.FloatSource("uvs", uv.ravel(), ("S", "T")),
    ]
    geometry = collada.geometry.Geometry(doc, "geometry", "mug", sources)
    inputs = collada.source.InputList()
    inputs.addInput(0, "VERTEX", "#positions")
    inputs.addInput(0, "NORMAL", "#normals")
    inputs.addInput(0, "TEXCOORD", "#uvs", set="0")
    geometry.primitives.append(geometry.createTriangleSet(np.asarray(mesh.faces, np.int64).ravel(), inputs, "mugref"))
    doc.geometries.append(geometry)
    bound = collada.scene.MaterialNode("mugref", material, inputs=[("UVSET0", "TEXCOORD", "0")])
    node = collada.scene.Node("mug", children=[collada.scene.GeometryNode(geometry, [bound])])
    node.transforms.append(collada.scene.MatrixTransform(np.asarray(node_matrix, np.float32).ravel()))
    node.save()
    scene = collada.scene.Scene("scene", [node])
    doc.scenes.append(scene)
    doc.scene = scene
    doc.write(str(out))
    return out


@pytest.fixture(scope="module")
def mug_mesh(mug_path: Path) -> trimesh.Trimesh:
    mesh = trimesh.load(mug_path, process=False)
    assert isinstance(mesh, trimesh.Trimesh) and mesh.visual.uv is not None
    return mesh


def _texture_of(mug_path: Path) -> Path:
    (name,) = {line.split()[-1] for line in mug_path.with_suffix(".mtl").read_text().splitlines() if "map_Kd" in line}
    return mug_path.parent / name


def test_a_textured_collada_renders_like_the_obj_with_its_node_transform(renderer, mug_path, mug_mesh, tmp_path):
    matrix = _turn(90, (0.1, -0.2, 0.05))
    dae = write_textured_dae(mug_mesh, _texture_of(mug_path), tmp_path / "mug.dae", matrix)
    assert b"<init_from>" in dae.read_bytes() and b"<matrix" in dae.read_bytes()
    model = load_model(dae, up="z")
    assert model.is_textured and model.n_faces == len(mug_mesh.faces)
    turned = mug_mesh.copy()
    turned.apply_transform(matrix)  # the transform placed by trimesh itself, as the reference
    obj = tmp_path / "turned" / "mug.obj"
    obj.parent.mkdir()
    turned.export(obj)
    reference = render_views(load_model(obj, up="z"), VIEWS, SETTINGS, renderer=renderer).images
    ours = render_views(model, VIEWS, SETTINGS, renderer=renderer).images
    unturned = render_views(load_model(mug_path, up="z"), VIEWS, SETTINGS, renderer=renderer).images
    flipped = write_textured_dae(mug_mesh, _texture_of(mug_path), tmp_path / "flipped.dae", matrix, uv_flip=True)
    flipped_images = render_views(load_model(flipped, up="z"), VIEWS, SETTINGS, renderer=renderer).images
    assert _mean_abs(ours, reference) < 1.5
    assert _mean_abs(unturned, reference) > 3 * 1.5  # the node transform matters at this bound
    assert _mean_abs(flipped_images, reference) > 1.5  # so does the texture's orientation


def test_a_collada_texture_over_the_limit_is_refused_naming_it(mug_path, mug_mesh, tmp_path):
    dae = write_textured_dae(mug_mesh, _texture_of(mug_path), tmp_path / "mug.dae", np.eye(4))
    with pytest.raises(ModelLoadError, match=rf"{_texture_of(mug_path).name}.*max_texture_mp") as caught:
        load_model(dae, max_texture_mp=0.01, oversize="refuse")
    assert "\n" not in str(caught.value)


def test_a_vertex_only_obj_renders_as_a_cloud_with_its_colours(renderer, mug_path, mug_mesh, tmp_path):
    points = np.asarray(mug_mesh.vertices)
    colours = np.tile([0.8, 0.1, 0.1], (len(points), 1))
    obj = tmp_path / "points.obj"
    obj.write_text(
        "".join(f"v {x:.6f} {y:.6f} {z:.6f} {r} {g} {b}\n" for (x, y, z), (r, g, b) in zip(points, colours, strict=True))
    )
    xyz = tmp_path / "points.xyz"  # the same points through the point-cloud reader
    np.savetxt(xyz, np.column_stack([points, colours * 255]), fmt="%.6f")
    cloud, same = load_model(obj, up="z"), load_model(xyz, up="z")
    assert not cloud.parts and cloud.n_points == len(points)
    assert (cloud.clouds[0].colors[:, :3].astype(int) - [204, 26, 26]).__abs__().max() <= 1
    images = render_views(cloud, VIEWS, SETTINGS, mask=True, renderer=renderer)
    assert _mean_abs(images.images, render_views(same, VIEWS, SETTINGS, renderer=renderer).images) < 0.5
    mesh_masks = render_views(load_model(mug_path, up="z"), VIEWS, SETTINGS, mask=True, renderer=renderer).masks
    iou = (images.masks & mesh_masks).sum() / (images.masks | mesh_masks).sum()
    assert iou > 0.6  # splats of the vertices cover the mesh's silhouette
    red = images.images[images.masks]
    assert red[:, 0].mean() > red[:, 2].mean() + 60


def test_obj_points_and_lines_from_the_assimp_corpus(assimp_corpus):
    points = load_model(assimp_corpus / "OBJ" / "testpoints.obj")  # "p" statements: a cloud of its 8 vertices
    assert points.n_points == 8 and not points.parts
    with pytest.raises(ModelLoadError, match=r"testline\.obj: holds only lines .*no triangles or points"):
        load_model(assimp_corpus / "OBJ" / "testline.obj")


def test_gltf_point_primitives_load_as_a_cloud_and_line_primitives_are_refused(assimp_corpus):
    folder = assimp_corpus / "glTF2" / "glTF-Asset-Generator" / "Mesh_PrimitiveMode"
    found = read_geometry(folder / "Mesh_PrimitiveMode_00.gltf", DEFAULT_LIMITS)
    assert not found.meshes and len(found.clouds) == 1 and len(found.clouds[0]) == 1024
    assert load_model(folder / "Mesh_PrimitiveMode_00.gltf").n_points == 1024
    for number, what in (("01", "lines"), ("02", "line loops"), ("03", "line strips")):
        with pytest.raises(ModelLoadError, match=rf"Mesh_PrimitiveMode_{number}\.gltf: holds only {what}"):
            load_model(folder / f"Mesh_PrimitiveMode_{number}.gltf")
    with pytest.raises(ModelLoadError, match=r"triangle fans \(glTF mode 6\)"):
        load_model(folder / "Mesh_PrimitiveMode_05.gltf")


def test_a_mesh_with_points_beside_it_keeps_both_in_every_load(tmp_path, monkeypatch):
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(extents=(1, 1, 1)), node_name="box")
    scene.add_geometry(trimesh.PointCloud(np.array([[2.0, 0, 0], [2.0, 0.5, 0]])), node_name="points")
    path = tmp_path / "both.glb"
    scene.export(path)
    for _ in range(2):  # the second load would come from the parsed-mesh cache: the points must not be lost there
        model = load_model(path)
        assert model.n_faces == 12 and model.n_points == 2


def test_a_collada_file_that_is_not_xml_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "bad.dae"
    bad.write_text("<COLLADA><library_geometries>")
    with pytest.raises(ModelLoadError) as caught:
        load_model(bad)
    message = str(caught.value)
    assert message.startswith(f"{bad}: ") and "\n" not in message and "XML" in message


def test_a_texture_image_beside_the_collada_is_in_the_models_hash(mug_path, mug_mesh, tmp_path):
    from viewvote.model.model3d import model_sha256

    dae = write_textured_dae(mug_mesh, _texture_of(mug_path), tmp_path / "mug.dae", np.eye(4))
    before = model_sha256(dae)
    texture = tmp_path / _texture_of(mug_path).name
    Image.open(texture).convert("RGB").transpose(Image.Transpose.FLIP_LEFT_RIGHT).save(texture, format="JPEG")
    assert model_sha256(dae) != before


def test_the_up_axis_a_collada_file_declares_is_read(assimp_corpus, tmp_path):
    assert collada_up_axis(assimp_corpus / "Collada" / "duck.dae") == "y"
    z_up = tmp_path / "z.dae"
    z_up.write_bytes((assimp_corpus / "Collada" / "duck.dae").read_bytes().replace(b"<up_axis>Y_UP", b"<up_axis>Z_UP"))
    assert collada_up_axis(z_up) == "z"
    assert collada_up_axis(assimp_corpus / "Collada" / "cube_emptyTags.dae") is None  # no <asset>: the caller's default
