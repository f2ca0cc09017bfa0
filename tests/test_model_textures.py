"""Textures bounded (issue 26): a texture's size is read from its header and kept within ``max_texture_mp``."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from viewvote import load_model
from viewvote.errors import ModelLoadError
from viewvote.model.image_limits import ImageLimits, OversizeImageWarning, fit_size
from viewvote.settings import DEFAULT_MAX_TEXTURE_MP

PEAK_RSS_MB = 1536
"""The issue's bound on a process that meets a decompression bomb: 1.5 GB."""


@pytest.fixture(autouse=True)
def _own_mesh_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test parses its files (no entry of another test or run is read back)."""
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))


def _pan_with_texture(folder: Path, frypan_path: Path, image: Image.Image, name: str = "tex.png") -> Path:
    """The bundled frying pan's OBJ with ``image`` as its texture, in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "pan.obj").write_bytes(frypan_path.read_bytes().replace(b"mtllib chefmate_8_frypan.mtl", b"mtllib pan.mtl"))
    mtl = (frypan_path.parent / "chefmate_8_frypan.mtl").read_text().replace("map_Kd texture.png", f"map_Kd {name}")
    (folder / "pan.mtl").write_text(mtl)
    image.save(folder / name)
    return folder / "pan.obj"


def _texture(model) -> np.ndarray:
    (texture,) = [p.texture for p in model.parts if p.texture is not None]
    return texture


def test_the_default_leaves_the_bundled_texture_as_decoded(frypan_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", OversizeImageWarning)
        model = load_model(frypan_path)
    with Image.open(frypan_path.parent / "texture.png") as im:
        expected = np.asarray(im.convert("RGBA" if "A" in im.mode or im.mode == "P" else "RGB"))
        assert im.width * im.height <= DEFAULT_MAX_TEXTURE_MP * 1e6
    np.testing.assert_array_equal(_texture(model), expected)


def test_a_texture_under_the_limit_is_bit_identical(tmp_path: Path, frypan_path: Path) -> None:
    image = Image.open(frypan_path.parent / "texture.png").convert("RGB").resize((600, 600))
    obj = _pan_with_texture(tmp_path / "pan", frypan_path, image)
    with warnings.catch_warnings():
        warnings.simplefilter("error", OversizeImageWarning)
        model = load_model(obj, max_texture_mp=0.36)  # exactly 600 x 600: not over
    np.testing.assert_array_equal(_texture(model), np.asarray(image))


def test_a_texture_just_over_the_limit_is_downscaled_as_pillow_resizes_it(tmp_path: Path, frypan_path: Path) -> None:
    image = Image.open(frypan_path.parent / "texture.png").convert("RGB").resize((601, 600))
    obj = _pan_with_texture(tmp_path / "pan", frypan_path, image)
    with pytest.warns(OversizeImageWarning, match=r"tex\.png: texture of 601 x 600 pixels .* downscaled to 600 x 599") as caught:
        model = load_model(obj, max_texture_mp=0.36)
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert fit_size((601, 600), 360_000) == (600, 599)
    reference = np.asarray(image.resize((600, 599), Image.Resampling.LANCZOS))  # Pillow's own resize, independently
    np.testing.assert_array_equal(_texture(model), reference)


def test_refuse_is_a_one_line_error_naming_file_size_and_limit(tmp_path: Path, frypan_path: Path) -> None:
    image = Image.open(frypan_path.parent / "texture.png").convert("RGB").resize((800, 500))
    obj = _pan_with_texture(tmp_path / "pan", frypan_path, image)
    with pytest.raises(ModelLoadError) as err:
        load_model(obj, max_texture_mp=0.25, oversize="refuse")
    message = str(err.value)
    assert "\n" not in message and "tex.png" in message and "800 x 500" in message and "0.25 MP" in message


def test_a_jpeg_texture_is_decoded_reduced(tmp_path: Path, frypan_path: Path) -> None:
    image = Image.open(frypan_path.parent / "texture.png").convert("RGB").resize((2400, 1600))
    obj = _pan_with_texture(tmp_path / "pan", frypan_path, image, "tex.jpg")
    with pytest.warns(OversizeImageWarning, match="2400 x 1600 pixels"):
        model = load_model(obj, max_texture_mp=0.5)
    assert _texture(model).shape == (*fit_size((2400, 1600), 500_000)[::-1], 3)


def test_the_mesh_cache_keeps_textures_apart_by_limit(tmp_path: Path, frypan_path: Path) -> None:
    image = Image.open(frypan_path.parent / "texture.png").convert("RGB").resize((700, 700))
    obj = _pan_with_texture(tmp_path / "pan", frypan_path, image)
    assert _texture(load_model(obj)).shape == (700, 700, 3)  # parsed and cached under the default limit
    assert _texture(load_model(obj)).shape == (700, 700, 3)  # read back
    with pytest.warns(OversizeImageWarning):
        assert _texture(load_model(obj, max_texture_mp=0.25)).shape == (500, 500, 3)  # not the cached full size
    with pytest.warns(OversizeImageWarning):  # a downscale is never cached: every load says so
        load_model(obj, max_texture_mp=0.25)


def test_a_glb_embedded_texture_is_bounded_both_ways(tmp_path: Path, frypan_path: Path) -> None:
    import trimesh

    mesh = trimesh.load(str(frypan_path), process=False)
    mesh.visual.material.image = Image.open(frypan_path.parent / "texture.png").convert("RGB").resize((900, 600))
    glb = tmp_path / "pan.glb"
    mesh.export(glb)
    with pytest.warns(OversizeImageWarning, match=r"pan\.glb .*900 x 600 pixels"):
        assert _texture(load_model(glb, max_texture_mp=0.3)).shape[:2] == fit_size((900, 600), 300_000)[::-1]
    with pytest.raises(ModelLoadError, match=r"pan\.glb.*900 x 600 pixels.*0\.3 MP"):
        load_model(glb, max_texture_mp=0.3, oversize="refuse")


def test_a_bad_limit_is_a_settings_error(frypan_path: Path) -> None:
    from viewvote.errors import SettingsError

    for bad in ({"max_texture_mp": 0}, {"max_texture_mp": float("inf")}, {"oversize": "crop"}):
        with pytest.raises(SettingsError):
            load_model(frypan_path, **bad)
    assert ImageLimits(20).max_texture_mp == 20.0 and ImageLimits().max_pixels == 16_800_000


@pytest.mark.parametrize("oversize", ["downscale", "refuse"])
def test_a_texture_bomb_is_one_line_and_no_memory_blow_up(texture_bomb: Path, run_measured, oversize: str) -> None:
    code = f"from viewvote import load_model; load_model({str(texture_bomb)!r}, oversize={oversize!r})"
    returncode, _, stderr, peak_mb = run_measured([sys.executable, "-c", code])
    assert returncode == 1 and peak_mb < PEAK_RSS_MB, (peak_mb, stderr)
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("viewvote.errors.ModelLoadError:") and "bomb.png" in last and "20000 x 20000" in last
    assert ("too large to decode" if oversize == "downscale" else "larger than the limit") in last
    assert "DecompressionBomb" not in stderr
    print(f"peak RSS of load_model on the 20,000 x 20,000 bomb ({oversize}): {peak_mb:.0f} MiB")


def test_the_bomb_fixture_is_small_and_never_decoded(texture_bomb: Path) -> None:
    bomb = texture_bomb.parent / "bomb.png"
    assert bomb.stat().st_size < 1_000_000
    from viewvote.model.image_limits import open_header

    with open_header(bomb) as im:
        assert im.size == (20_000, 20_000) and im.mode == "L"
