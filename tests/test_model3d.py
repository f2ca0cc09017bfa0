"""Loading real models in every supported format, normalisation, and clear errors."""

import shutil
import warnings

import numpy as np
import pytest
import trimesh

from viewvote import MissingTextureWarning, ModelLoadError, load_model
from viewvote.errors import SettingsError
from viewvote.model.mesh_files import missing_textures
from viewvote.model.model3d import UP_AXES, MeshPart, is_closed_surface, rotation_to_z


def _assert_normalised(model):
    v = model.all_vertices().astype(np.float64)
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose((v.min(0) + v.max(0)) / 2, 0, atol=1e-5)


def test_textured_obj_loads_normalised_with_texture(mug, mug_path):
    assert mug.n_faces == 11224
    assert mug.is_textured
    (part,) = mug.parts
    assert part.texture.shape == (4096, 4096, 3) and part.uv.shape == (len(part.vertices), 2)
    _assert_normalised(mug)
    np.testing.assert_allclose(np.linalg.norm(part.normals, axis=1), 1, atol=1e-5)
    assert mug.scale == pytest.approx(1 / np.linalg.norm(trimesh.load(mug_path).bounding_box.extents / 2), rel=0.2)
    assert len(mug.sha256) == 64


def test_multi_part_obj_merges_every_part_with_its_material(bottle_paths):
    body = load_model(bottle_paths[0])
    assert sorted(p.name for p in body.parts) == ["Glass", "Label", "Wine"]
    whole = load_model(bottle_paths)
    assert len(whole.parts) == 5
    assert whole.n_faces == sum(load_model(p).n_faces for p in bottle_paths)
    colours = {p.name: tuple(np.round(p.base_color[:3], 2)) for p in body.parts}
    assert colours["Wine"][0] > 0.5 > colours["Wine"][1]  # red wine, from the MTL's Kd
    _assert_normalised(whole)
    assert whole.source == tuple(str(p) for p in bottle_paths)


def test_up_axis_turns_the_object_top_onto_z(mug_path):
    z_up = load_model(mug_path, up="z").all_vertices()
    y_up = load_model(mug_path, up="-y").all_vertices()  # pretend the file were -y up
    # the file's -y axis now points along +z
    np.testing.assert_allclose(y_up[:, 2], -z_up[:, 1], atol=1e-5)
    for axis in UP_AXES:
        r = rotation_to_z(axis)
        a = np.zeros(3)
        a["xyz".index(axis[-1])] = -1 if axis.startswith("-") else 1
        np.testing.assert_allclose(r @ a, [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1)
    with pytest.raises(SettingsError):
        rotation_to_z("w")


@pytest.mark.parametrize("suffix", [".ply", ".off", ".stl", ".glb"])
def test_other_formats_of_the_real_mug(mug_path, tmp_path, suffix):
    source = trimesh.load(mug_path, process=False)
    if suffix == ".ply":
        source.visual = source.visual.to_color()  # vertex colours sampled from the texture
    path = tmp_path / f"mug{suffix}"
    source.export(path)
    model = load_model(path)
    assert model.n_faces == 11224
    _assert_normalised(model)
    part = model.parts[0]
    if suffix == ".ply":
        assert part.vertex_colors is not None and part.texture is None
        assert part.vertex_colors[:, 0].mean() > part.vertex_colors[:, 2].mean() + 40  # a red mug
    elif suffix == ".glb":
        assert model.is_textured
    else:
        assert not model.is_textured and part.vertex_colors is None


def test_missing_texture_warns_with_its_name_and_loads_untextured(mug_path, tmp_path):
    for name in ("red_coffee_mug.obj", "red_coffee_mug.mtl"):
        shutil.copy(mug_path.parent / name, tmp_path / name)
    assert [n for _, n in missing_textures(tmp_path / "red_coffee_mug.obj")] == ["red_coffee_mug_texture.png"]
    with pytest.warns(MissingTextureWarning, match="red_coffee_mug_texture.png"):
        model = load_model(tmp_path / "red_coffee_mug.obj")
    assert not model.is_textured
    assert model.n_faces == 11224


def test_complete_model_raises_no_texture_warning(frypan_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingTextureWarning)
        load_model(frypan_path)


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("garbage.glb", b"\x00\x01not a gltf binary at all" * 10, "not a binary glTF file"),
        ("empty.obj", b"", "empty"),
        ("text.obj", b"this is not\nan obj file\n", "no triangles"),
        ("nan.obj", b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "non-finite"),
        ("point.obj", b"v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n", "zero size"),
        ("model.fbx", b"binary", "unsupported file type"),
    ],
)
def test_bad_files_raise_one_line_errors_naming_the_file(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ModelLoadError, match=message) as info:
        load_model(path)
    text = str(info.value)
    assert str(path) in text and "\n" not in text


def test_missing_file(tmp_path):
    with pytest.raises(ModelLoadError, match="no such file"):
        load_model(tmp_path / "nope.obj")


def test_model_hash_covers_mtl_and_textures_without_loading(mug_path, tmp_path):
    from viewvote.model.model3d import model_sha256, source_files

    for name in ("red_coffee_mug.obj", "red_coffee_mug.mtl", "red_coffee_mug_texture.png"):
        shutil.copy(mug_path.parent / name, tmp_path / name)
    obj = tmp_path / "red_coffee_mug.obj"
    assert [p.name for p in source_files([obj])] == ["red_coffee_mug.obj", "red_coffee_mug.mtl", "red_coffee_mug_texture.png"]
    before = model_sha256(obj)
    assert before == model_sha256(mug_path) == load_model(mug_path).sha256
    texture = tmp_path / "red_coffee_mug_texture.png"
    data = bytearray(texture.read_bytes())
    data[-20] ^= 0xFF
    texture.write_bytes(bytes(data))
    assert model_sha256(obj) != before


def test_closed_surfaces_are_told_from_open_and_inside_out_ones(frypan_path):
    """The scanned pan is closed although its texture seams split vertices; a box too, unless flipped or opened."""
    (part,) = load_model(frypan_path).parts
    assert len(part.vertices) > 2 * len(np.unique(part.vertices, axis=0))  # seams: the same position, other uv
    assert is_closed_surface(part.vertices, part.faces)
    box = trimesh.creation.box()
    assert is_closed_surface(box.vertices, box.faces)
    assert not is_closed_surface(box.vertices, box.faces[:, ::-1])  # wound inside out: its front faces point in
    assert not is_closed_surface(box.vertices, box.faces[1:])  # one triangle missing: a hole
    assert not is_closed_surface(part.vertices, part.faces[:-1])


def test_a_texture_named_by_another_machines_absolute_path_is_found_beside_its_mtl(mug_path, tmp_path):
    from viewvote.model.model3d import source_files

    for name in ("red_coffee_mug.obj", "red_coffee_mug_texture.png"):
        shutil.copy(mug_path.parent / name, tmp_path / name)
    mtl = (mug_path.parent / "red_coffee_mug.mtl").read_text()
    (tmp_path / "red_coffee_mug.mtl").write_text(
        mtl.replace("map_Kd red_coffee_mug", "map_Kd /home/someone/textures/red_coffee_mug")
    )
    obj = tmp_path / "red_coffee_mug.obj"
    assert missing_textures(obj) == []
    assert [p.name for p in source_files([obj])] == ["red_coffee_mug.obj", "red_coffee_mug.mtl", "red_coffee_mug_texture.png"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingTextureWarning)
        model = load_model(obj)
    assert model.is_textured  # as trimesh finds it: the files a study sends its workers hold it too


def _trimesh_closed(part: MeshPart) -> bool:
    """The reference: trimesh's own checks after its vertex merge."""
    mesh = trimesh.Trimesh(part.vertices.astype(np.float64), part.faces.astype(np.int64), process=True)
    return bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)


def test_the_closed_surface_check_agrees_with_trimesh_on_real_scans(assets, frypan_path, mug_path, bottle_paths):
    parts = [
        *load_model(frypan_path).parts,
        *load_model(mug_path).parts,
        *load_model(bottle_paths).parts,
        *load_model(assets / "stable_scanned_objects" / "akita_black_bowl" / "akita_black_bowl.obj").parts,
        *load_model(assets / "stable_hope_objects" / "alphabet_soup" / "textured.obj").parts,
    ]
    box = trimesh.creation.box()
    answers = [is_closed_surface(p.vertices, p.faces) for p in parts]
    assert answers == [_trimesh_closed(p) for p in parts]
    assert True in answers and False in answers  # both kinds met
    for faces in (box.faces, box.faces[:, ::-1], box.faces[1:], np.vstack([box.faces, box.faces[:1]])):
        ours = is_closed_surface(box.vertices, faces)
        reference = trimesh.Trimesh(box.vertices, faces, process=True)
        assert ours == bool(reference.is_watertight and reference.is_winding_consistent and reference.volume > 0)
