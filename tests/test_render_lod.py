"""Level of detail for dense meshes (viewvote.render.lod), on real scans.

The dense scan is the realscan basket (Google Scanned Objects, 66,390 triangles, a 4096 px
texture atlas with UV seams, a closed surface); the bundled frying pan (9,320 triangles) is below
the budget of a 224 px view and above that of a 64 px one. Bounds on pixel differences were
measured on these 30 views (basket at 224 px, K = 0.5: mean absolute difference 3.0, at most 4.0
in a view; at most 2.7 % of pixels off by more than 32; 0.016 % of the inside torn; 11.7 without
the texture) and are set with margin.
"""

import shutil

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from viewvote import RenderSettings, ViewSphere, load_model, render_views
from viewvote.model.model3d import MeshPart, Model3D, is_closed_surface
from viewvote.render import lod

VIEWS = ViewSphere(azimuth_step=60, polar_step=45).views()  # 6 azimuths x 5 rings
SETTINGS = RenderSettings(size=224)


@pytest.fixture(scope="module")
def basket(assets):
    return load_model(assets / "stable_scanned_objects" / "basket" / "basket.obj", up="z")


@pytest.fixture(scope="module")
def basket_lod(basket):
    return lod.level_of_detail(basket, 224, cache=False)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache folder of the test's own; yields the LOD entries' folder."""
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "lod"


@pytest.fixture
def count_simplify(monkeypatch):
    """Counts the calls of ``simplify_part`` (the work a cache hit skips)."""
    calls = []
    real = lod.simplify_part

    def counted(part, target, size):
        calls.append(target)
        return real(part, target, size)

    monkeypatch.setattr(lod, "simplify_part", counted)
    return calls


def _copy_frypan(frypan_path, folder):
    """The frying pan's OBJ, MTL and texture in ``folder``: its path there."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("chefmate_8_frypan.obj", "chefmate_8_frypan.mtl", "texture.png"):
        shutil.copy(frypan_path.parent / name, folder / name)
    return folder / frypan_path.name


def test_the_budget_is_k_triangles_per_pixel_of_the_view():
    assert lod.triangle_budget(224) == int(np.ceil(lod.TRIANGLES_PER_PIXEL * 224 * 224))
    assert lod.triangle_budget(448) == 4 * lod.triangle_budget(224)
    with pytest.raises(ValueError):
        lod.triangle_budget(0)


def test_a_model_within_the_budget_comes_back_as_it_is(frypan, cache):
    assert frypan.n_faces < lod.triangle_budget(224)
    assert not lod.needs_lod(frypan, 224)
    assert lod.level_of_detail(frypan, 224) is frypan
    assert not cache.exists()  # nothing computed, nothing stored


def test_a_dense_scan_is_simplified_to_its_budget(basket, basket_lod):
    assert basket.n_faces == 66390
    assert lod.needs_lod(basket, 224)
    assert basket_lod is not basket
    assert basket_lod.n_faces <= lod.triangle_budget(224)
    assert basket_lod.n_faces >= 0.9 * lod.triangle_budget(224)  # not far below it either
    (part,) = basket_lod.parts
    assert len(part.vertices) == len(part.normals) == len(part.uv) < len(basket.parts[0].vertices)
    assert part.faces.dtype == np.uint32 and part.faces.max() < len(part.vertices)
    assert np.allclose(np.linalg.norm(part.normals, axis=1), 1, atol=1e-3)


def test_the_simplified_scan_keeps_its_texture_and_looks_the_same(basket, basket_lod, renderer):
    original = basket.parts[0]
    (part,) = basket_lod.parts
    assert part.texture is original.texture  # referenced, not copied
    assert part.uv is not None and part.uv.dtype == np.float32

    full = render_views(basket, VIEWS, SETTINGS, mask=True, renderer=renderer)
    simple = render_views(basket_lod, VIEWS, SETTINGS, mask=True, renderer=renderer)
    bare = Model3D([MeshPart(part.vertices, part.normals, part.faces, base_color=part.base_color)])
    untextured = render_views(bare, VIEWS, SETTINGS, renderer=renderer)

    diff = np.abs(full.images.astype(int) - simple.images.astype(int))
    per_view = diff.mean(axis=(1, 2, 3))
    assert per_view.mean() < 4.5  # measured 3.0
    assert per_view.max() < 6.0  # measured 4.0
    assert (diff.max(axis=-1) > 32).mean(axis=(1, 2)).max() < 0.045  # measured 0.027
    # without its texture the same mesh is much farther from the full render
    assert np.abs(full.images.astype(int) - untextured.images.astype(int)).mean() > 2 * per_view.mean()


def test_uv_seams_neither_tear_nor_smear(basket, basket_lod, renderer):
    # tears: background showing through the inside of the object
    full = render_views(basket, VIEWS, SETTINGS, mask=True, renderer=renderer)
    simple = render_views(basket_lod, VIEWS, SETTINGS, mask=True, renderer=renderer)
    inside = np.stack([ndimage.binary_erosion(m, iterations=2) for m in full.masks])
    torn = (inside & ~simple.masks).sum(axis=(1, 2)) / inside.sum(axis=(1, 2))
    assert torn.max() < 0.002  # measured 0.00016
    # smears: a triangle whose corners take UVs from both sides of a seam spans the atlas
    original, (part,) = basket.parts[0], basket_lod.parts

    def span(p):
        return np.ptp(p.uv[p.faces.astype(int)], axis=1).max(axis=1)

    assert span(part).max() < 3 * span(original).max()  # measured 1.5 x (0.066 vs 0.045)
    # the welded surface stays closed: the renderer still culls its back faces
    assert is_closed_surface(original.vertices, original.faces)
    assert is_closed_surface(part.vertices, part.faces)


def test_the_input_model_is_not_changed(assets):
    model = load_model(assets / "stable_scanned_objects" / "basket" / "basket.obj", up="z")
    before = [a.copy() for a in (model.parts[0].vertices, model.parts[0].faces, model.parts[0].uv)]
    lod.level_of_detail(model, 224, cache=False)
    after = (model.parts[0].vertices, model.parts[0].faces, model.parts[0].uv)
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


def test_a_small_view_simplifies_the_frying_pan(frypan_path):
    frypan = load_model(frypan_path, up="z")
    simple = lod.level_of_detail(frypan, 64, cache=False)
    assert frypan.n_faces > lod.triangle_budget(64)
    assert simple.n_faces <= lod.triangle_budget(64)
    assert all(p.texture is q.texture for p, q in zip(frypan.parts, simple.parts, strict=True))


def test_the_budget_is_shared_in_proportion_and_small_parts_are_kept():
    shares = lod.part_budgets([100, 10_000, 30_000], 20_000)
    assert shares[0] == 100  # at most MIN_PART_FACES: never simplified
    assert sum(shares) <= 20_000
    assert shares[2] == pytest.approx(3 * shares[1], rel=0.01)
    assert lod.part_budgets([500, 600], 2000) == [500, 600]  # within the budget: kept whole


def test_parts_below_their_share_are_the_same_objects(frypan):
    small = MeshPart(frypan.parts[0].vertices, frypan.parts[0].normals, frypan.parts[0].faces[:200])
    model = Model3D([small, *frypan.parts], sha256="")
    simple = lod.level_of_detail(model, 64, cache=False)
    assert simple.parts[0] is small
    assert simple.parts[1] is not frypan.parts[0]


def test_point_clouds_are_untouched(frypan_path, tmp_path):
    scan = trimesh.load(frypan_path, process=False, force="mesh")
    points, faces, colors = trimesh.sample.sample_surface(scan, 20_000, sample_color=True, seed=0)
    cloud_file = tmp_path / "frypan_cloud.npy"
    np.save(cloud_file, np.hstack([points, np.asarray(colors)[:, :3] / 255.0, scan.face_normals[faces]]))
    model = load_model([frypan_path, cloud_file], up="z")
    assert model.clouds and model.parts
    simple = lod.level_of_detail(model, 64, cache=False)
    assert simple.n_faces < model.n_faces
    assert len(simple.clouds) == len(model.clouds)
    assert all(a is b for a, b in zip(simple.clouds, model.clouds, strict=True))


def test_the_same_model_gets_the_same_result_object(frypan_path, cache, count_simplify):
    model = load_model(frypan_path, up="z")
    first = lod.level_of_detail(model, 64)
    count_simplify.clear()
    assert lod.level_of_detail(model, 64) is first  # a renderer keeps it uploaded
    assert not count_simplify


def test_the_result_is_cached_by_content_hash(frypan_path, cache, count_simplify):
    first = lod.level_of_detail(load_model(frypan_path, up="z"), 64)
    assert count_simplify  # computed
    model = load_model(frypan_path, up="z")  # loaded again: the same content
    path = lod.cache_path(model, 64)
    assert path is not None and path.parent == cache and path.is_file()
    count_simplify.clear()
    second = lod.level_of_detail(model, 64)
    assert not count_simplify  # read from the cache, not simplified again
    for a, b in zip(first.parts, second.parts, strict=True):
        assert np.array_equal(a.faces, b.faces) and np.array_equal(a.uv, b.uv) and np.array_equal(a.vertices, b.vertices)
    # another view size is another entry
    lod.level_of_detail(model, 48)
    assert count_simplify and lod.cache_path(model, 48) != path
    assert len(list(cache.glob("*.npz"))) == 2


def test_a_changed_source_file_gets_a_new_entry(frypan_path, tmp_path, cache, count_simplify):
    obj = _copy_frypan(frypan_path, tmp_path / "pan")
    before = load_model(obj, up="z")
    lod.level_of_detail(before, 64)
    with open(obj, "a") as f:
        f.write("# edited\n")
    after = load_model(obj, up="z")
    assert after.sha256 != before.sha256
    count_simplify.clear()
    lod.level_of_detail(after, 64)
    assert count_simplify
    assert lod.cache_path(after, 64) != lod.cache_path(before, 64)
    assert len(list(cache.glob("*.npz"))) == 2
    texture = tmp_path / "pan" / "texture.png"
    texture.write_bytes(texture.read_bytes() + b"\0")
    assert lod.cache_key(load_model(obj, up="z"), 64) != lod.cache_key(after, 64)  # a texture is content too


@pytest.mark.parametrize("damage", ["truncated", "garbage", "other_model", "indices_out_of_range"])
def test_a_corrupt_entry_is_rebuilt(frypan_path, cache, count_simplify, damage, tmp_path):
    good = lod.level_of_detail(load_model(frypan_path, up="z"), 64)
    model = load_model(frypan_path, up="z")
    path = lod.cache_path(model, 64)
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)
    elif damage == "other_model":  # a valid entry of another model under this name
        other = load_model(_copy_frypan(frypan_path, tmp_path / "other"), up="z")
        other.parts[0].vertices = other.parts[0].vertices * 0.5
        lod._write_entry(path, other, lod.simplified_parts(other, 64))
    else:
        with np.load(path) as entry:
            arrays = dict(entry)
        arrays["source_0"] = arrays["source_0"] + len(model.parts[0].vertices)
        np.savez(path.with_suffix(""), **arrays)  # numpy adds .npz
    count_simplify.clear()
    rebuilt = lod.level_of_detail(model, 64)
    assert count_simplify  # not trusted: computed again
    assert np.array_equal(rebuilt.parts[0].faces, good.parts[0].faces)
    count_simplify.clear()
    lod.level_of_detail(load_model(frypan_path, up="z"), 64)
    assert not count_simplify  # and the entry was replaced by a good one


def test_a_read_only_cache_still_gives_the_result(frypan_path, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("VIEWVOTE_CACHE", str(blocker))  # the cache folder cannot be made
    simple = lod.level_of_detail(load_model(frypan_path, up="z"), 64)
    assert simple.n_faces <= lod.triangle_budget(64)


def test_render_settings_lod_draws_the_level_of_detail(basket, basket_lod, renderer, cache):
    """``RenderSettings(lod=True)`` renders exactly what the simplified model renders; off, the full mesh."""
    lod_settings = RenderSettings(size=SETTINGS.size, lod=True)
    through_settings = render_views(basket, VIEWS, lod_settings, renderer=renderer).images
    simplified = render_views(basket_lod, VIEWS, SETTINGS, renderer=renderer).images
    full = render_views(basket, VIEWS, SETTINGS, renderer=renderer).images
    np.testing.assert_array_equal(through_settings, simplified)
    assert (through_settings != full).any()


def test_lod_enters_the_settings_dict_only_when_set():
    """Stored results keep their keys: a default RenderSettings writes no ``lod``."""
    assert "lod" not in RenderSettings().to_dict()
    assert RenderSettings(lod=True).to_dict()["lod"] is True
    stored = RenderSettings(lod=True).to_dict()
    assert RenderSettings(**{**stored, "background": tuple(stored["background"])}).lod  # as the store reads it back
