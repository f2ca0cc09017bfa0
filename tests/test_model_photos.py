"""Negative images: decoding real photos (EXIF, modes, transparency), failures, errors, real weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skimage.data
from PIL import Image

from viewvote import ImageDecodeError, classify_images
from viewvote.model.photos import (
    NegativeImages,
    bundled_photo_negatives,
    load_negative_images,
    read_rgb,
    write_negative_folder,
)


@pytest.fixture(scope="module")
def bundled() -> list[tuple[str, np.ndarray]]:
    return bundled_photo_negatives()


@pytest.fixture(scope="module")
def coffee_crop() -> np.ndarray:
    """A (64, 96, 3) piece of the real espresso photo."""
    return np.ascontiguousarray(skimage.data.coffee()[100:164, 200:296])


def _jpeg_bytes(image: np.ndarray, quality: int = 95) -> bytes:
    from io import BytesIO

    buf = BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def _mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int64) - b.astype(np.int64)).mean())


def _names(paths: list[str], folder: Path) -> list[str]:
    return [Path(p).relative_to(folder).as_posix() for p in paths]


# ---------------------------------------------------------------------------
# bundled photos
# ---------------------------------------------------------------------------


def test_bundled_photos_are_real_rgb_photos(bundled):
    names = [n for n, _ in bundled]
    assert {"astronaut", "chelsea", "coffee", "camera", "china", "flower", "grace_hopper"} <= set(names)
    assert names == sorted(names)
    for _, image in bundled:
        assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and min(image.shape[:2]) >= 256
    photos = dict(bundled)
    np.testing.assert_array_equal(photos["coffee"], skimage.data.coffee())
    np.testing.assert_array_equal(photos["camera"], np.repeat(skimage.data.camera()[..., None], 3, axis=2))


def test_negative_folder_round_trip_is_lossless(tmp_path, bundled):
    folder = write_negative_folder(tmp_path / "negatives")
    loaded = load_negative_images(folder)
    assert isinstance(loaded, NegativeImages) and loaded.failed == []
    assert len(loaded) == len(bundled)
    assert _names(loaded.paths, folder) == [f"{name}.png" for name, _ in bundled]
    for image, (_, original) in zip(loaded.images, bundled, strict=True):
        np.testing.assert_array_equal(image, original)


# ---------------------------------------------------------------------------
# decoding
# ---------------------------------------------------------------------------


def test_exif_orientation_is_applied(tmp_path):
    cat = skimage.data.chelsea()  # (300, 451, 3)
    exif = Image.Exif()
    exif[0x0112] = 6  # Orientation: rotate 90 degrees clockwise to display
    Image.fromarray(cat).save(tmp_path / "cat.jpg", quality=95, exif=exif.tobytes())
    upright = read_rgb(tmp_path / "cat.jpg")
    assert upright.shape == (451, 300, 3)
    assert _mean_abs(upright, np.rot90(cat, k=-1)) < 3.0  # clockwise
    assert _mean_abs(upright, np.rot90(cat, k=1)) > 20.0  # not the other way round


def test_greyscale_and_16_bit_become_rgb(tmp_path, coffee_crop):
    grey = np.asarray(Image.fromarray(coffee_crop).convert("L"))
    Image.fromarray(grey).save(tmp_path / "grey.png")
    np.testing.assert_array_equal(read_rgb(tmp_path / "grey.png"), np.repeat(grey[..., None], 3, axis=2))

    deep = np.array([[0, 257 * 100, 65535, 1000]], np.uint16).repeat(3, axis=0)
    Image.fromarray(deep).save(tmp_path / "deep.png")
    assert Image.open(tmp_path / "deep.png").mode.startswith("I")  # really a 16-bit file
    rgb = read_rgb(tmp_path / "deep.png")
    assert rgb.dtype == np.uint8 and rgb.shape == (3, 4, 3)
    np.testing.assert_array_equal(rgb[0, :, 0], [0, 100, 255, 4])  # scaled, not clipped


def test_transparency_is_composited_onto_white(tmp_path, coffee_crop):
    alpha = np.full(coffee_crop.shape[:2], 255, np.uint8)
    alpha[:, :40] = 0
    alpha[:, 40] = 128
    Image.fromarray(np.dstack([coffee_crop, alpha])).save(tmp_path / "rgba.png")
    rgb = read_rgb(tmp_path / "rgba.png")
    assert rgb.shape == coffee_crop.shape
    assert (rgb[:, :40] == 255).all()
    np.testing.assert_array_equal(rgb[:, 41:], coffee_crop[:, 41:])
    half = (coffee_crop[:, 40].astype(float) * 128 + 255 * 127) / 255
    np.testing.assert_allclose(rgb[:, 40], half, atol=1.0)

    grey = np.asarray(Image.fromarray(coffee_crop).convert("L"))
    Image.fromarray(np.dstack([grey, alpha]), mode="LA").save(tmp_path / "la.png")
    la = read_rgb(tmp_path / "la.png")
    assert (la[:, :40] == 255).all()
    np.testing.assert_array_equal(la[:, 41:], np.repeat(grey[:, 41:, None], 3, axis=2))


def test_palettes_become_rgb_and_transparent_index_white(tmp_path, coffee_crop):
    palette = Image.fromarray(coffee_crop).quantize(32)
    palette.save(tmp_path / "p.png")
    np.testing.assert_array_equal(read_rgb(tmp_path / "p.png"), np.asarray(palette.convert("RGB")))

    index = np.asarray(palette)
    clear = int(index[0, 0])
    palette.save(tmp_path / "pt.png", transparency=clear)
    rgb = read_rgb(tmp_path / "pt.png")
    opaque = np.asarray(palette.convert("RGB"))
    assert (rgb[index == clear] == 255).all()
    np.testing.assert_array_equal(rgb[index != clear], opaque[index != clear])
    assert (opaque[index == clear] != 255).any()  # the transparent colour was not white already


def test_cmyk_jpeg_bmp_and_webp_decode(tmp_path, coffee_crop):
    Image.fromarray(coffee_crop).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    assert Image.open(tmp_path / "cmyk.jpg").mode == "CMYK"
    assert _mean_abs(read_rgb(tmp_path / "cmyk.jpg"), coffee_crop) < 3.0
    Image.fromarray(coffee_crop).save(tmp_path / "a.BMP")
    Image.fromarray(coffee_crop).save(tmp_path / "b.WebP", lossless=True)
    loaded = load_negative_images(tmp_path)
    assert _names(loaded.paths, tmp_path) == ["a.BMP", "b.WebP", "cmyk.jpg"]
    np.testing.assert_array_equal(loaded.images[0], coffee_crop)
    np.testing.assert_array_equal(loaded.images[1], coffee_crop)


# ---------------------------------------------------------------------------
# folders, failures and errors
# ---------------------------------------------------------------------------


@pytest.fixture
def mixed_folder(tmp_path, coffee_crop) -> Path:
    """good.png, sub/deep.jpg, a truncated JPEG, a text file named .jpg, and files to ignore."""
    folder = tmp_path / "mixed"
    (folder / "sub").mkdir(parents=True)
    (folder / ".git").mkdir()
    Image.fromarray(coffee_crop).save(folder / "good.png")
    (folder / "sub" / "deep.jpg").write_bytes(_jpeg_bytes(coffee_crop))
    data = _jpeg_bytes(skimage.data.chelsea())
    (folder / "trunc.jpg").write_bytes(data[: len(data) // 2])
    (folder / "text.jpg").write_text("not a picture\n")
    (folder / "notes.txt").write_text("ignored\n")
    Image.fromarray(coffee_crop).save(folder / ".hidden.png")
    Image.fromarray(coffee_crop).save(folder / ".git" / "x.png")
    return folder


def test_undecodable_files_are_listed_and_the_rest_load(mixed_folder, coffee_crop):
    loaded = load_negative_images(mixed_folder)
    assert _names(loaded.paths, mixed_folder) == ["good.png", "sub/deep.jpg"]
    np.testing.assert_array_equal(loaded.images[0], coffee_crop)
    assert _mean_abs(loaded.images[1], coffee_crop) < 3.0
    assert _names([p for p, _ in loaded.failed], mixed_folder) == ["text.jpg", "trunc.jpg"]
    for _, reason in loaded.failed:
        assert reason and "\n" not in reason
    assert "truncated" in dict(loaded.failed)[str(mixed_folder / "trunc.jpg")]


def test_non_recursive_skips_sub_folders(mixed_folder):
    loaded = load_negative_images(mixed_folder, recursive=False)
    assert _names(loaded.paths, mixed_folder) == ["good.png"]


def test_explicit_paths_keep_their_order(mixed_folder):
    loaded = load_negative_images([mixed_folder / "sub" / "deep.jpg", mixed_folder / "text.jpg", mixed_folder / "good.png"])
    assert _names(loaded.paths, mixed_folder) == ["sub/deep.jpg", "good.png"]
    assert _names([p for p, _ in loaded.failed], mixed_folder) == ["text.jpg"]


def _message(excinfo: pytest.ExceptionInfo[ImageDecodeError]) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    return message


def test_missing_folder_is_an_error(tmp_path):
    with pytest.raises(ImageDecodeError) as excinfo:
        load_negative_images(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in _message(excinfo) and "does not exist" in _message(excinfo)


def test_folder_without_images_is_an_error(tmp_path):
    (tmp_path / "notes.txt").write_text("no pictures here\n")
    with pytest.raises(ImageDecodeError) as excinfo:
        load_negative_images(tmp_path)
    assert _message(excinfo) == f"no images (jpg/png/webp/bmp) in {tmp_path}"


def test_folder_where_nothing_decodes_is_an_error(mixed_folder):
    for name in ("good.png", "sub/deep.jpg"):
        (mixed_folder / name).unlink()
    with pytest.raises(ImageDecodeError) as excinfo:
        load_negative_images(mixed_folder)
    message = _message(excinfo)
    assert message.startswith(f"none of the 2 images in {mixed_folder} decodes: text.jpg (")
    assert "trunc.jpg (image file is truncated" in message


def test_missing_listed_file_is_an_error(mixed_folder):
    with pytest.raises(ImageDecodeError) as excinfo:
        load_negative_images([mixed_folder / "good.png", mixed_folder / "gone.jpg"])
    assert str(mixed_folder / "gone.jpg") in _message(excinfo)


# ---------------------------------------------------------------------------
# real weights
# ---------------------------------------------------------------------------


def test_lite0_does_not_see_a_frying_pan_in_the_photos(lite0, bundled):
    preds = classify_images(lite0, [image for _, image in bundled])
    pan = preds.probabilities[:, preds.labels.index("frying pan")]
    assert (pan < 0.2).all(), dict(zip([n for n, _ in bundled], pan, strict=True))
    top1 = dict(zip([n for n, _ in bundled], preds.top1_labels(), strict=True))
    assert top1["coffee"] in ("espresso", "cup")


# -- photos bounded by the texture limit (issue 26) -----------------------------------------------

_DECODE = """
import sys
from PIL import Image
from viewvote.model.image_limits import ImageLimits
from viewvote.model.photos import read_rgb
path, how = sys.argv[1], sys.argv[2]
with open("/proc/self/clear_refs", "w") as f:  # Linux: reset the peak RSS (VmHWM), so the imports do not count
    f.write("5")
if how == "full":  # what a plain decode costs
    with Image.open(path) as im:
        im.load()
        print(im.size)
else:
    print(read_rgb(path, ImageLimits(1.0)).shape)
with open("/proc/self/status") as f:
    print("peak", next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024, file=sys.stderr)
"""


def test_a_large_jpeg_photo_is_decoded_reduced_in_far_less_memory(tmp_path, run_measured):
    import sys

    from viewvote.model.image_limits import ImageLimits, OversizeImageWarning, bounded_decode, fit_size, open_header

    path = tmp_path / "big.jpg"
    Image.fromarray(skimage.data.coffee()).resize((8000, 6000)).save(path, quality=85)  # 48 MP, 144 MB as RGB
    with open_header(path) as im, pytest.warns(OversizeImageWarning, match="8000 x 6000 pixels"):
        small = bounded_decode(im, str(path), ImageLimits(1.0), "photo")
        assert im.size == (2000, 1500)  # what the decoder produced: 1/4 scale, the smallest covering the target
    assert small.size == fit_size((8000, 6000), 1_000_000) == (1154, 866)
    peaks = {}
    for how in ("full", "bounded"):
        code, out, err, peaks[how] = run_measured([sys.executable, "-c", _DECODE, path, how])
        assert code == 0, err
        peaks[f"{how} decode"] = float(err.split("peak")[-1])  # the peak RSS from the decode on, MiB
    assert "(866, 1154, 3)" in out and "downscaled to 1154 x 866" in err
    assert peaks["full decode"] - peaks["bounded decode"] > 100, peaks  # the full image's 144 MB is never held
    print(
        f"peak RSS during the decode of an 8000 x 6000 JPEG: full {peaks['full decode']:.0f} MiB, bounded (draft 1/4) "
        f"{peaks['bounded decode']:.0f} MiB; process peaks {peaks['full']:.0f} / {peaks['bounded']:.0f} MiB"
    )


def test_a_png_photo_bomb_is_listed_as_not_decoded_and_the_rest_load(tmp_path, coffee_crop):
    from conftest import write_png_bomb

    from viewvote.model.image_limits import ImageLimits

    write_png_bomb(tmp_path / "bomb.png", 20_000, 20_000)
    Image.fromarray(coffee_crop).save(tmp_path / "coffee.png")
    loaded = load_negative_images(tmp_path)
    assert len(loaded) == 1 and loaded.paths == [str(tmp_path / "coffee.png")]
    ((path, reason),) = loaded.failed
    assert path == str(tmp_path / "bomb.png") and "20000 x 20000" in reason and "too large to decode" in reason
    with pytest.raises(ImageDecodeError, match=r"bomb\.png.*20000 x 20000"):
        read_rgb(tmp_path / "bomb.png")
    with pytest.raises(ImageDecodeError, match=r"coffee\.png.*larger than the limit"):
        read_rgb(tmp_path / "coffee.png", ImageLimits(0.0001, "refuse"))
