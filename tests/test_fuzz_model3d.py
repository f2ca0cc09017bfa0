"""Fuzzing load_model, the front door to trimesh's loaders: mutations of real meshes and hostile MTL texture names.

Every input loads as a valid model (finite vertices inside the unit sphere, faces within range)
or raises a one-line ModelLoadError naming the file, within time and memory bounds; a material
never makes viewvote read outside the model's folder, block on a FIFO or open a folder.
"""

from __future__ import annotations

import os
import shutil
import warnings

import pytest
from fuzzing import fuzz_settings, harness, mutate, mutations, run_property, seeds
from hypothesis import given
from hypothesis import strategies as st

from viewvote import ModelLoadError, load_model
from viewvote.model.mesh_files import texture_file
from viewvote.model.model3d import MissingTextureWarning, model_sha256, source_files

H = harness("model3d")
SEEDS = seeds("model3d")
OBJ_WORDS = (
    b"v ",
    b"vt ",
    b"vn ",
    b"f ",
    b"usemtl",
    b"mtllib",
    b"map_Kd",
    b"newmtl",
    b"element",
    b"property",
    b"end_header",
    b"OFF",
    b"solid",
    b"facet",
)
MAP_NAMES = (
    "../../../../etc/passwd",
    "/etc/passwd",
    "/dev/zero",
    "/dev/stdin",
    "/proc/self/mem",
    "tex\x00ture.png",
    "a" * 300 + ".png",
    "a/" * 3000 + "t.png",
    "folder.png",
    "pipe.png",
    "link.png",
    "C:\\Users\\scan\\texture.png",
    "\\\\server\\share\\texture.png",
    "~/texture.png",
    "texture.png\r",
    "tex\u202eture.png",
    "\U0001f600.png",
    "-s 1 1 1 -o 0 0 0 texture.png",
    "",
    ".",
    "..",
    "file:///etc/passwd",
    "http://example.invalid/t.png",
    "%2e%2e/%2e%2e/etc/passwd",
)


@fuzz_settings(250)
@given(seed=st.sampled_from(sorted(SEEDS)), ops=mutations(OBJ_WORDS))
def test_mutated_real_meshes_load_or_fail_cleanly(seed, ops):
    data = SEEDS[seed]
    H.check(data[:1] + mutate(data[1:], ops))


@fuzz_settings(60)
@given(
    name=st.one_of(st.sampled_from(MAP_NAMES), st.text(max_size=40)),
    statement=st.sampled_from(["map_Kd", "map_Ka", "mtllib", "map_d"]),
)
def test_hostile_texture_and_material_names(name, statement):
    obj, _, mtl = SEEDS["obj_textured"][1:].partition(H.MTL_SEPARATOR)
    encoded = name.encode("utf-8", "surrogatepass")
    if statement == "mtllib":
        obj = obj.replace(b"mtllib material.mtl", b"mtllib " + encoded)
    else:
        mtl = mtl.replace(b"map_Kd texture.png", statement.encode() + b" " + encoded)
    H.check(SEEDS["obj_textured"][:1] + obj + H.MTL_SEPARATOR + mtl)


@pytest.mark.parametrize(
    "name", ["../../../../etc/passwd", "/etc/passwd", "/dev/zero", "pipe.png", "folder.png", "link.png", "a" * 300]
)
def test_textures_outside_the_folder_or_not_regular_files_are_missing(frypan_path, tmp_path, name):
    folder = tmp_path / "scan"
    shutil.copytree(frypan_path.parent, folder)
    mtl = folder / "chefmate_8_frypan.mtl"
    mtl.write_text(mtl.read_text().replace("map_Kd texture.png", f"map_Kd {name}"))
    (folder / "folder.png").mkdir()
    os.mkfifo(folder / "pipe.png")
    os.symlink("/etc/passwd", folder / "link.png")
    obj = folder / "chefmate_8_frypan.obj"
    assert texture_file(mtl, name) is None
    assert all(p.parent == folder for p in source_files([obj]))
    with pytest.warns(MissingTextureWarning, match=r"chefmate_8_frypan\.mtl: texture file"):
        model = run_property("load_model", lambda: load_model(obj), name=obj.name, n_bytes=obj.stat().st_size, seconds=10)
        load_model(obj)  # outside run_property, whose catch_warnings hides the warning
    assert model is not None and not model.is_textured
    model_sha256(obj)


def test_the_real_textured_scan_loads_as_before(frypan_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingTextureWarning)
        model = load_model(frypan_path)
    assert model.is_textured and model.n_faces == 9320
    assert [p.name for p in source_files([frypan_path])] == ["chefmate_8_frypan.obj", "chefmate_8_frypan.mtl", "texture.png"]


def test_a_truncated_texture_renders_untextured_with_a_warning(frypan_path, tmp_path):
    folder = tmp_path / "scan"
    shutil.copytree(frypan_path.parent, folder)
    texture = folder / "texture.png"
    texture.write_bytes(texture.read_bytes()[:5000])
    with pytest.warns(MissingTextureWarning, match="does not decode"):
        model = load_model(folder / frypan_path.name)
    assert not model.is_textured


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (b"element vertex 1000000000000", "PLY header declares 1000000000000 vertex"),
        (b"element face 1000000000000", "1000000000000 face"),
        (b"element vertex -3", "bad header line"),
    ],
)
def test_ply_element_counts_are_checked_against_the_file_size(tmp_path, header, message):
    data = SEEDS["ply_binary"][1:]
    key = header.rsplit(b" ", 1)[0]
    lines = [header if line.startswith(key + b" ") else line for line in data.split(b"\n")]
    path = tmp_path / "scan.ply"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(ModelLoadError, match=message) as error:
        load_model(path)
    assert "scan.ply" in str(error.value) and "\n" not in str(error.value)


def test_faces_that_index_past_the_vertices_are_a_load_error(tmp_path):
    import numpy as np

    header = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    header += b"element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    path = tmp_path / "scan.ply"
    path.write_bytes(header + np.eye(3, dtype=np.float32).tobytes() + b"\x03" + np.array([0, 1, 99], np.int32).tobytes())
    with pytest.raises(ModelLoadError, match=r"scan\.ply: a mesh has faces that refer to vertices outside 0\.\.2 \(of its 3\)"):
        load_model(path)


@fuzz_settings(12)
@given(ops=mutations(OBJ_WORDS))
def test_mutations_of_the_whole_real_scan(frypan_path, tmp_path_factory, ops):
    """The full 9,320-face scan with its real MTL and 2k texture, mutated (fewer examples: a load is ~0.3 s)."""
    data = frypan_path.read_bytes()
    mtl = (frypan_path.parent / "chefmate_8_frypan.mtl").read_bytes()
    H.check(
        bytes([H.FORMATS.index(".obj")])
        + mutate(data.replace(b"mtllib chefmate_8_frypan.mtl", b"mtllib material.mtl"), ops)
        + H.MTL_SEPARATOR
        + mtl
    )
