"""The parsed-mesh cache: a second load of the same bytes reads arrays back, without trimesh."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from viewvote import load_model
from viewvote.model import model3d
from viewvote.model.mesh_cache import evict, mesh_cache_root


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))
    return mesh_cache_root()


@pytest.fixture
def parses(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """The files trimesh parses from now on."""
    seen: list[Path] = []
    parse = model3d._read_file
    monkeypatch.setattr(model3d, "_read_file", lambda path, *args: seen.append(path) or parse(path, *args))
    return seen


def _same(a: model3d.Model3D, b: model3d.Model3D) -> None:
    assert len(a.parts) == len(b.parts) and a.sha256 == b.sha256 and a.scale == b.scale
    for x, y in zip(a.parts, b.parts, strict=True):
        for name in ("vertices", "normals", "faces", "uv", "texture", "vertex_colors", "base_color"):
            u, v = getattr(x, name), getattr(y, name)
            assert (u is None) == (v is None), name
            if u is not None:
                assert u.dtype == v.dtype, name
                np.testing.assert_array_equal(u, v, err_msg=name)
        assert x.name == y.name


def test_a_second_load_reads_the_cache_and_gives_the_same_model(frypan_path: Path, cache: Path, parses: list[Path]) -> None:
    first = load_model(frypan_path, up="z")
    second = load_model(frypan_path, up="z")
    assert parses == [frypan_path] and len(list(cache.glob("*.npz"))) == 1
    assert second.is_textured and second.parts[0].texture is not None and second.parts[0].texture.shape[0] >= 512
    _same(first, second)
    load_model(frypan_path, up="y")  # another up rotation is another entry
    assert len(parses) == 2 and len(list(cache.glob("*.npz"))) == 2


def test_a_warm_load_never_imports_trimesh(frypan_path: Path, cache: Path) -> None:
    code = (
        "import sys; from viewvote import load_model; m = load_model(sys.argv[1], up='z'); "
        "print(m.n_faces, 'trimesh' in sys.modules)"
    )
    command = [sys.executable, "-c", code, str(frypan_path)]
    runs = [subprocess.run(command, capture_output=True, text=True, check=True) for _ in "ab"]
    (faces_cold, cold), (faces_warm, warm) = (r.stdout.split() for r in runs)
    assert (cold, warm) == ("True", "False") and faces_cold == faces_warm


def test_a_changed_texture_is_parsed_again(frypan_path: Path, cache: Path, parses: list[Path], tmp_path: Path) -> None:
    copy = tmp_path / "pan"
    shutil.copytree(frypan_path.parent, copy)
    obj = copy / frypan_path.name
    before = load_model(obj, up="z")
    texture = next(p for p in copy.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    with Image.open(texture) as image:
        Image.fromarray(255 - np.asarray(image.convert("RGB"))).save(texture)
    after = load_model(obj, up="z")
    assert len(parses) == 2 and after.sha256 != before.sha256
    assert before.parts[0].texture is not None and after.parts[0].texture is not None
    assert np.abs(after.parts[0].texture[..., :3].astype(int) - before.parts[0].texture[..., :3]).mean() > 50


def test_a_damaged_entry_is_rebuilt(frypan_path: Path, cache: Path, parses: list[Path], caplog: pytest.LogCaptureFixture) -> None:
    first = load_model(frypan_path, up="z")
    (entry,) = cache.glob("*.npz")
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    again = load_model(frypan_path, up="z")
    assert len(parses) == 2 and "does not read" in caplog.text
    _same(first, again)
    assert load_model(frypan_path, up="z") and len(parses) == 2  # rewritten whole


def test_a_file_that_does_not_parse_is_not_cached(tmp_path: Path, cache: Path) -> None:
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    with pytest.raises(model3d.ModelLoadError, match=r"bad\.obj"):
        load_model(bad)
    assert not list(cache.glob("*.npz"))


def test_a_file_whose_parse_warns_is_not_cached_and_warns_every_time(frypan_path, cache, parses, tmp_path) -> None:
    folder = tmp_path / "scan"
    shutil.copytree(frypan_path.parent, folder)
    texture = folder / "texture.png"
    texture.write_bytes(texture.read_bytes()[:5000])
    for _ in range(2):
        with pytest.warns(model3d.MissingTextureWarning, match="does not decode"):
            assert not load_model(folder / frypan_path.name).is_textured
    assert len(parses) == 2 and not list(cache.glob("*.npz"))


def test_a_gltf_is_cached_with_its_buffer_in_the_key(tmp_path: Path, cache: Path, parses: list[Path], frypan_path: Path) -> None:
    mesh = trimesh.load(frypan_path, force="mesh")
    for name, scale in (("pan", 1.0), ("bigger", 2.0)):
        (tmp_path / name).mkdir()
        mesh.copy().apply_scale(scale).export(tmp_path / name / "pan.gltf")  # the JSON and its .bin beside it
    gltf = tmp_path / "pan" / "pan.gltf"
    first = load_model(gltf)
    assert load_model(gltf).n_faces == first.n_faces and parses == [gltf]  # the second load came from the cache
    for buffer in (tmp_path / "bigger").glob("*.bin"):  # the same layout, other vertices
        (tmp_path / "pan" / buffer.name).write_bytes(buffer.read_bytes())
    load_model(gltf)
    assert parses == [gltf, gltf]


@pytest.mark.parametrize(("name", "reader"), [("urdf", "yourdfpy"), ("xml", "mujoco"), ("3mf", "lib3mf")])
def test_a_warm_load_of_a_description_or_3mf_imports_neither_trimesh_nor_its_reader(
    frypan_path: Path, cache: Path, tmp_path: Path, name: str, reader: str
) -> None:
    shutil.copytree(frypan_path.parent, tmp_path / "pan")
    obj = tmp_path / "pan" / frypan_path.name
    path = tmp_path / "pan" / f"pan.{name}"
    if name == "urdf":
        visual = f'<visual><geometry><mesh filename="{obj.name}"/></geometry></visual>'
        path.write_text(f'<robot name="pan"><link name="base">{visual}</link></robot>')
    elif name == "xml":
        geom = f'<geom type="mesh" mesh="{obj.stem}"/>'
        path.write_text(f'<mujoco><asset><mesh file="{obj.name}"/></asset><worldbody>{geom}</worldbody></mujoco>')
    else:
        path.write_bytes(trimesh.exchange.threemf.export_3MF(trimesh.load(obj, force="mesh")))
    code = (
        "import sys; from viewvote import load_model; m = load_model(sys.argv[1], up='z'); "
        f"print(m.n_faces, 'trimesh' in sys.modules or {reader!r} in sys.modules)"
    )
    command = [sys.executable, "-c", code, str(path)]
    runs = [subprocess.run(command, capture_output=True, text=True, check=True) for _ in "ab"]
    (faces_cold, cold), (faces_warm, warm) = (r.stdout.split() for r in runs)
    assert (cold, warm) == ("True", "False") and faces_cold == faces_warm


def test_eviction_removes_the_oldest_entries_first(tmp_path: Path) -> None:
    for i, name in enumerate("abcd"):
        path = tmp_path / f"{name}.npz"
        path.write_bytes(b"x" * 1000)
        os.utime(path, (1000 + i, 1000 + i))
    evict(tmp_path, 2500)
    assert sorted(p.stem for p in tmp_path.glob("*.npz")) == ["c", "d"]
