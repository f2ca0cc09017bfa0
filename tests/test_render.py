"""Rendering real scanned models with moderngl on EGL."""

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from viewvote import Model3D, RenderSettings, ViewSphere, load_model, render_views
from viewvote.model.model3d import MeshPart, normalise
from viewvote.render import camera_distance

SPHERE_SMALL = ViewSphere(azimuth_step=45)  # 8 azimuths x 7 rings = 56 views


def _unit_sphere() -> Model3D:
    ico = trimesh.creation.icosphere(subdivisions=5)
    part = MeshPart(ico.vertices.astype(np.float32), ico.vertex_normals.astype(np.float32), ico.faces.astype(np.uint32))
    return normalise(Model3D([part], source=("icosphere",)))


def test_background_is_exactly_white_and_mask_matches_it(renderer, frypan):
    batch = render_views(frypan, SPHERE_SMALL.views(), RenderSettings(size=224), mask=True, renderer=renderer)
    assert batch.images.shape == (56, 224, 224, 3) and batch.images.dtype == np.uint8
    assert batch.masks.shape == (56, 224, 224)
    for image, mask in zip(batch.images, batch.masks, strict=True):
        assert mask.any()
        far = ~ndimage.binary_dilation(mask, iterations=2)  # beyond anti-aliased edges
        assert (image[far] == 255).all()
        assert (image[mask].mean(axis=1) < 250).mean() > 0.95  # the object is not white


def test_unit_sphere_fills_the_requested_fraction(renderer):
    sphere = _unit_sphere()
    for projection in ("perspective", "orthographic"):
        for fill in (0.5, 0.9):
            batch = render_views(
                sphere,
                ViewSphere(azimuth_step=120, polar_step=90).views(),
                RenderSettings(size=200, fill=fill, projection=projection, msaa=0),
                mask=True,
                renderer=renderer,
            )
            for mask in batch.masks:
                rows, cols = np.nonzero(mask)
                assert (rows.max() - rows.min() + 1) == pytest.approx(fill * 200, abs=2.5)
                assert (cols.max() - cols.min() + 1) == pytest.approx(fill * 200, abs=2.5)
                assert rows.mean() == pytest.approx(99.5, abs=1.0) and cols.mean() == pytest.approx(99.5, abs=1.0)


def test_crop_centres_the_object_and_fills_the_frame(renderer, mug):
    margin = 0.05
    batch = render_views(
        mug, SPHERE_SMALL.views(), RenderSettings(size=224, crop=True, crop_margin=margin), mask=True, renderer=renderer
    )
    plain = render_views(mug, SPHERE_SMALL.views(), RenderSettings(size=224), mask=True, renderer=renderer)
    for mask in batch.masks:
        rows, cols = np.nonzero(mask)
        extent = max(rows.max() - rows.min(), cols.max() - cols.min()) + 1
        assert extent == pytest.approx(224 / (1 + margin), abs=4)
        centre = np.array([(rows.max() + rows.min()) / 2, (cols.max() + cols.min()) / 2])
        assert np.abs(centre - 111.5).max() < 0.03 * 224
    assert batch.masks.mean() > 1.5 * plain.masks.mean()


def test_texture_is_present(renderer, mug, mug_path):
    textured = render_views(mug, SPHERE_SMALL.views()[8:24], RenderSettings(size=224), mask=True, renderer=renderer)
    flat = load_model(mug_path)
    for part in flat.parts:
        part.texture = None
    untextured = render_views(flat, SPHERE_SMALL.views()[8:24], RenderSettings(size=224), mask=True, renderer=renderer)
    red = textured.images[textured.masks].astype(float)
    assert red[:, 0].mean() > red[:, 1].mean() + 25  # the red mug's texture, not the grey material
    grey = untextured.images[untextured.masks].astype(float)
    assert np.abs(grey[:, 0] - grey[:, 1]).mean() < 3
    # colour variance inside the mask beyond what shading alone gives
    assert red.std(axis=0).sum() > 1.0 * grey.std(axis=0).sum()


def test_renders_are_bit_identical(renderer, frypan):
    views = SPHERE_SMALL.views()
    a = render_views(frypan, views, RenderSettings(size=160), renderer=renderer)
    b = render_views(frypan, views, RenderSettings(size=160), renderer=renderer)
    assert np.array_equal(a.images, b.images)


def test_batches_equal_one_render(renderer, frypan):
    views = SPHERE_SMALL.views()
    whole = render_views(frypan, views, RenderSettings(size=96), renderer=renderer).images
    parts = [b.images for b in renderer.iter_batches(frypan, views, RenderSettings(size=96), batch_size=16)]
    assert [len(p) for p in parts] == [16, 16, 16, 8]
    assert np.array_equal(np.concatenate(parts), whole)


def test_orthographic_differs_from_perspective(renderer, mug):
    views = SPHERE_SMALL.views()[8:16]
    persp = render_views(mug, views, RenderSettings(size=128, projection="perspective"), renderer=renderer).images
    ortho = render_views(mug, views, RenderSettings(size=128, projection="orthographic"), renderer=renderer).images
    assert not np.array_equal(persp, ortho)
    assert np.abs(persp.astype(int) - ortho).mean() > 1


def test_light_from_above_lights_the_top_and_the_headlight_every_side(renderer):
    sphere = _unit_sphere()  # uniform white albedo: brightness is the lighting alone
    views = ViewSphere(azimuth_step=120).views()
    top = [v for v in views if v.polar == 0]
    bottom = [v for v in views if v.polar == 180]

    def brightness(light, chosen):
        b = render_views(sphere, chosen, RenderSettings(size=96, light=light, ambient=0.3), mask=True, renderer=renderer)
        return b.images[b.masks].mean()

    # from above the bottom only gets the ambient term (0.3 * 255)
    assert brightness("above", bottom) == pytest.approx(0.3 * 255, abs=1.5)
    assert brightness("above", top) > 2 * brightness("above", bottom)
    assert brightness("headlight", top) == pytest.approx(brightness("headlight", bottom), rel=0.01)


def test_depth_is_within_the_unit_sphere_and_background_is_inf(renderer, mug):
    settings = RenderSettings(size=128)
    batch = render_views(mug, SPHERE_SMALL.views()[:16], settings, depth=True, mask=True, renderer=renderer)
    d = camera_distance(settings)
    assert batch.depths.dtype == np.float32
    for depth, mask in zip(batch.depths, batch.masks, strict=True):
        inside = depth[mask & np.isfinite(depth)]
        assert inside.size > 0.9 * mask.sum()
        assert inside.min() >= d - 1 - 1e-3 and inside.max() <= d + 1 + 1e-3
        assert np.isinf(depth[~ndimage.binary_dilation(mask, iterations=2)]).all()


def test_background_colour_is_configurable(renderer, frypan):
    b = render_views(
        frypan, SPHERE_SMALL.views()[:4], RenderSettings(size=64, background=(0, 128, 255), msaa=0), mask=True, renderer=renderer
    )
    np.testing.assert_array_equal(b.images[~b.masks], np.broadcast_to([0, 128, 255], b.images[~b.masks].shape))


def test_torchvision_imports_after_a_gl_context_exists():
    # triton's bundled LLVM used to segfault the process when loaded after Mesa's llvmpipe
    import subprocess
    import sys

    code = "from viewvote import Renderer\nr = Renderer()\nimport torchvision\nprint('ok')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "ok"


def test_releasing_another_renderer_keeps_this_one_working(renderer, frypan_path):
    from viewvote import Renderer

    views = SPHERE_SMALL.views()[:3]
    before = render_views(load_model(frypan_path), views, RenderSettings(size=64), renderer=renderer).images
    with Renderer() as other:
        render_views(load_model(frypan_path), views, RenderSettings(size=64), renderer=other)
    after = render_views(load_model(frypan_path), views, RenderSettings(size=64), renderer=renderer).images
    assert np.array_equal(before, after)


def test_culling_the_back_faces_of_a_closed_scan_leaves_its_views_as_they_were(frypan):
    """The scanned pan is a closed surface: from outside, culling its back faces changes no visible pixel."""
    from viewvote import Renderer

    views = SPHERE_SMALL.views()  # from above, the side and below
    with Renderer() as gl:
        culled = np.concatenate([b.images for b in gl.iter_batches(frypan, views, RenderSettings(size=224))])
        assert gl._closed == [True]  # found closed, so culled above
        gl._closed = [False]  # the same uploaded model, drawn with every face
        drawn = np.concatenate([b.images for b in gl.iter_batches(frypan, views, RenderSettings(size=224))])
    differing = (culled != drawn).any(axis=-1)
    assert differing.mean() < 1e-4  # a few pixels on shared edges, where rasterisation rounds differently
    assert np.abs(culled.astype(int) - drawn.astype(int)).mean() < 0.01


def test_an_open_box_shows_its_inside(renderer):
    """A box without its top is not closed: looking in from above shows the floor's inside, lit."""
    box = trimesh.creation.box()
    top = box.face_normals[:, 2] > 0.5
    part = MeshPart(box.vertices.astype(np.float32), box.vertex_normals.astype(np.float32), box.faces[~top].astype(np.uint32))
    model = normalise(Model3D([part], source=("open box",)))
    batch = render_views(model, ViewSphere(azimuth_step=180, polar_step=90).views()[:1], RenderSettings(size=64), mask=True)
    assert batch.views[0].polar == 0  # looking straight down into the box
    assert batch.masks[0][32, 32]  # the floor's inside is drawn, not culled away
