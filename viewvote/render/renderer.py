"""Offscreen rendering of a :class:`~viewvote.model.model3d.Model3D` from many views (moderngl).

One OpenGL context (EGL, headless) is created per :class:`Renderer` and reused for every view
and model. The model is uploaded once; views are drawn one at a time into an RGBA framebuffer
(multisampled when ``msaa > 0``) and read back in batches, so memory does not depend on the
number of views.
"""

from __future__ import annotations

import importlib.util
import threading
import weakref
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import RenderError
from ..model.model3d import Model3D, is_closed_surface
from ..settings import (
    DEFAULT_FILL,
    DEFAULT_IMAGE_SIZE,
    DEFAULT_RENDER_BATCH,
    LIGHTS,
    PROJECTIONS,
    as_floats,
    check_options,
    setting,
)
from ..views import View
from .camera import crop_to_box, distance_for_fill, orthographic, perspective
from .lod import level_of_detail
from .shaders import LEGACY_POINT_FRAGMENT, LEGACY_POINT_VERTEX, MESH_FRAGMENT, MESH_VERTEX, POINT_FRAGMENT, POINT_VERTEX
from .splats import CloudSplats, Supersampler, supersampling


@dataclass(frozen=True)
class RenderSettings:
    """How each view is rendered.

    Parameters
    ----------
    size : int or None
        Square image side, pixels; None means the classifying network's input size (224 when
        rendering alone).
    projection : {'perspective', 'orthographic'}
    fov : float
        Vertical field of view of the perspective camera, degrees.
    fill : float
        Fraction of the frame that the object's bounding sphere spans, in (0, 1]; sets the
        camera distance (perspective) or the view-volume size (orthographic).
    crop : bool
        Re-frame each view on the object's silhouette box (plus ``crop_margin``) so that the
        object fills the image from every angle, through an off-axis projection (no resampling).
    crop_margin : float
        Border around the silhouette box, as a fraction of its half-side.
    light : {'headlight', 'above'}
        A directional light that follows the camera (the paper's recommendation: direct
        illumination, no shadows) or one shining from above the object (+Z, the paper's set-up).
    ambient : float
        Ambient share of the lighting, in [0, 1].
    background : tuple of 3 int
        Background colour, RGB 0..255 (default white).
    msaa : int
        Multisample anti-aliasing samples (0 = off).
    point_radius : float or None
        Splat radius of point clouds, normalised model units (the model fits the unit sphere);
        None: 2.5 x the cloud's median nearest-neighbour spacing, which closes the gaps of a
        randomly sampled surface (1 x left holes that turned a mug into a 'vase'). Where the
        cloud is denser than the image, a view draws one point per cube of side ``h`` (at most
        a pixel) with the radius raised to ``0.8 h`` where that is larger
        (:mod:`~viewvote.render.splats`).
    point_size : float or None
        Fixed splat diameter in pixels (screen-space splats) instead of ``point_radius``.
    lod : bool
        Draw meshes with more triangles than the view can show simplified to its triangle
        budget (:func:`~viewvote.render.lod.level_of_detail`: texture coordinates kept, computed
        once per model and size and cached). Off by default: it renders the dense suite members
        1.5x faster but changed some household3d labels (``benchmarks/bench_lod.py``).

    A model of point clouds only is drawn without MSAA into a framebuffer ``ss`` times the
    image side (``ss * ss >= msaa``) that is averaged down: the same edge smoothing, shaded
    per sample, and about twice as fast as MSAA on llvmpipe.
    """

    size: int | None = setting(None, "image side, pixels (default: the network's input size)", metavar="PX", ge=8, le=4096)
    projection: str = setting("perspective", "camera projection", choices=PROJECTIONS)
    fov: float = setting(30.0, "vertical field of view, degrees", metavar="DEG", gt=0, lt=180)
    fill: float = setting(DEFAULT_FILL, "share of the frame the bounding sphere spans", gt=0, le=1)
    crop: bool = setting(False, "frame each view on the object's silhouette box")
    crop_margin: float = setting(0.05, "border around the silhouette box, share of its half-side", ge=0, app=False)
    light: str = setting("headlight", "light following the camera, or from above", choices=LIGHTS)
    ambient: float = setting(0.35, "ambient share of the light", ge=0, le=1, app=False)
    background: tuple[int, int, int] = setting(
        (255, 255, 255), "background colour, RGB 0..255", metavar="R,G,B", ge=0, le=255, app=False
    )
    msaa: int = setting(4, "multisample anti-aliasing samples, 0 = off", ge=0, le=16)
    point_radius: float | None = setting(
        None, "point-cloud splat radius in model radii (default: from the spacing)", gt=0, app=False
    )
    point_size: float | None = setting(None, "fixed point-cloud splat diameter, pixels", metavar="PX", gt=0, app=False)
    lod: bool = setting(False, "draw meshes denser than the view simplified (textures kept, cached per model and size)")

    def __post_init__(self) -> None:
        as_floats(self)
        check_options(self)  # the choices and bounds declared on the fields above

    def with_size(self, size: int) -> RenderSettings:
        """A copy with ``size`` set (used to default to the network's input size)."""
        return RenderSettings(**{**asdict(self), "size": size})

    def sized(self, default: int = DEFAULT_IMAGE_SIZE) -> RenderSettings:
        """These settings with an unset image size set to ``default`` (the network's input size, or 224)."""
        return self if self.size is not None else self.with_size(default)

    @property
    def image_size(self) -> int:
        """The image side, pixels: ``size``, or :data:`~viewvote.settings.DEFAULT_IMAGE_SIZE` when unset."""
        return self.sized().size or DEFAULT_IMAGE_SIZE

    def to_dict(self) -> dict[str, object]:
        """The fields as JSON values; ``lod`` only when set, so that the store keys of full-detail renders stay as they were."""
        d = asdict(self)
        d["background"] = list(self.background)
        if not self.lod:
            del d["lod"]
        return d


@dataclass
class RenderBatch:
    """Rendered views.

    Attributes
    ----------
    views : list of View
    images : (B, H, W, 3) uint8
        RGB, rows top to bottom.
    masks : (B, H, W) bool or None
        True where the object covers the pixel (coverage >= 50 %).
    depths : (B, H, W) float32 or None
        Eye-space distance along the viewing axis, normalised model units; inf on background.
    distances : (B,) float64
        Camera distance from the look-at centre of each view.
    """

    views: list[View]
    images: NDArray[np.uint8]
    masks: NDArray[np.bool_] | None = None
    depths: NDArray[np.float32] | None = None
    distances: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.views)


def projection_matrix(settings: RenderSettings, distance: float) -> NDArray[np.float64]:
    """Projection (4, 4) for a camera at ``distance`` from the centre of the unit sphere."""
    near = max(distance - 1.05, 1e-3)
    far = distance + 1.05
    if settings.projection == "perspective":
        return perspective(settings.fov, 1.0, near, far)
    half = 1.0 / settings.fill
    return orthographic(-half, half, -half, half, near, far)


def camera_distance(settings: RenderSettings) -> float:
    """Camera distance at which the unit bounding sphere spans ``settings.fill`` of the frame.

    The orthographic camera keeps the perspective one's distance; its view-volume size sets the
    fill there.
    """
    return distance_for_fill(1.0, settings.fill, settings.fov)


def silhouette_box(points: NDArray[np.float64], mvp: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """NDC bounding box (min (2,), max (2,)) of ``points`` (K, 3) under ``mvp`` (4, 4)."""
    clip = np.c_[points, np.ones(len(points))] @ mvp.T
    ndc = clip[:, :2] / clip[:, 3:4]
    return ndc.min(axis=0), ndc.max(axis=0)


def _preload_triton() -> None:
    """Import triton (if installed) before any GL context exists.

    triton, which CUDA builds of torch pull in lazily, ships its own LLVM. Loading it after
    Mesa's llvmpipe has loaded the system libLLVM crashes the process (a segfault on
    ``import torchvision``); loaded first, both work.
    """
    if importlib.util.find_spec("triton") is not None:
        try:
            import triton  # noqa: F401
        except Exception:  # a broken triton must not stop rendering
            pass


# One OpenGL context per backend and process, shared by every Renderer: releasing a standalone
# EGL context terminates the EGL display, which broke the other renderers' contexts.
_CONTEXTS: dict[str | None, list[Any]] = {}  # backend -> [context, number of renderers using it]
_CONTEXTS_LOCK = threading.Lock()


def _acquire_context(backend: str | None) -> Any:
    with _CONTEXTS_LOCK:
        return _acquire_context_locked(backend)


def _acquire_context_locked(backend: str | None) -> Any:
    if backend not in _CONTEXTS:
        import moderngl

        _preload_triton()
        try:
            options: dict[str, Any] = {"backend": backend} if backend else {}
            ctx = moderngl.create_standalone_context(**options)
        except Exception as exc:
            raise RenderError(
                f"cannot create a headless OpenGL context ({exc}); install EGL and Mesa: "
                "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri"
            ) from exc
        _CONTEXTS[backend] = [ctx, 0]
    _CONTEXTS[backend][1] += 1
    return _CONTEXTS[backend][0]


def _release_context(backend: str | None) -> None:
    with _CONTEXTS_LOCK:
        entry = _CONTEXTS[backend]
        entry[1] -= 1
        if entry[1] == 0:
            del _CONTEXTS[backend]
            entry[0].release()


class Renderer:
    """A headless OpenGL renderer; use as a context manager or call :meth:`release`.

    Parameters
    ----------
    backend : str or None
        moderngl standalone backend; ``'egl'`` (default) runs without a display, on Mesa's
        llvmpipe or on a GPU driver's EGL. Renderers of one backend share one context, so
        render from one thread at a time (the web app renders in a worker process).
    """

    def __init__(self, backend: str | None = "egl") -> None:
        self._backend = backend
        # moderngl objects are typed Any: its stubs type ``program[name]`` as a union of uniform,
        # attribute and varying, which every uniform write would have to narrow.
        self.ctx: Any = _acquire_context(backend)
        self.program: Any = self.ctx.program(vertex_shader=MESH_VERTEX, fragment_shader=MESH_FRAGMENT)
        self.point_program: Any = self.ctx.program(vertex_shader=POINT_VERTEX, fragment_shader=POINT_FRAGMENT)
        self.ctx.enable(self.ctx.PROGRAM_POINT_SIZE)
        self._targets: dict[tuple[int, int], tuple[Any, ...]] = {}
        self._supersampler = Supersampler(self.ctx)
        self._model_ref: weakref.ref[Model3D] | None = None  # the last model uploaded, kept on the GPU
        self._parts: list[tuple[Any, Any, Any, NDArray[np.float32], bool]] = []
        self._closed: list[bool] = []  # per part: a closed surface, whose back faces are culled from outside
        self._clouds: list[CloudSplats] = []
        # True: draw clouds as before the level-of-detail path (every point, file order, per-fragment
        # lighting, MSAA); set before the first render, for comparisons in tests and benchmarks.
        self._legacy_splats = False
        self._legacy_program: Any = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        """Free the framebuffers, the uploaded model and the context."""
        if self.ctx is None:
            return
        self._free_model()
        for target in self._targets.values():
            for obj in target:
                if obj is not None:
                    obj.release()
        self._targets.clear()
        self._supersampler.release()
        self.program.release()
        self.point_program.release()
        if self._legacy_program is not None:
            self._legacy_program.release()
        _release_context(self._backend)
        self.ctx = None

    @property
    def info(self) -> dict[str, str]:
        """The OpenGL renderer, vendor and version strings."""
        return {k: str(self.ctx.info[k]) for k in ("GL_RENDERER", "GL_VENDOR", "GL_VERSION")}

    def _target(self, size: int, msaa: int) -> tuple[Any, ...]:
        key = (size, msaa)
        if key not in self._targets:
            ctx = self.ctx
            resolve = ctx.framebuffer(ctx.renderbuffer((size, size), 4), ctx.depth_renderbuffer((size, size)))
            if msaa > 0:
                samples = min(msaa, ctx.max_samples)
                draw = ctx.framebuffer(
                    ctx.renderbuffer((size, size), 4, samples=samples), ctx.depth_renderbuffer((size, size), samples=samples)
                )
            else:
                draw = None
            self._targets[key] = (resolve, draw)
        return self._targets[key]

    def _free_model(self) -> None:
        for vao, buffers, texture, _, _ in self._parts:
            vao.release()
            for b in buffers:
                b.release()
            if texture is not None:
                texture.release()
        for cloud in self._clouds:
            cloud.release()
        self._parts, self._clouds, self._model_ref, self._closed = [], [], None, []

    def _model_on_gpu(self, model: Model3D) -> list[tuple[Any, Any, Any, NDArray[np.float32], bool]]:
        """Upload ``model`` unless it is the one uploaded last (rendering it again is common)."""
        if self._model_ref is None or self._model_ref() is not model:
            self._free_model()
            self._parts = self._upload(model)
            self._closed = [is_closed_surface(part.vertices, part.faces) for part in model.parts]
            self._clouds = self._upload_clouds(model)
            self._model_ref = weakref.ref(model)
        return self._parts

    def _splat_program(self) -> Any:
        """The point-splat program in use (the legacy one when ``_legacy_splats``)."""
        if not self._legacy_splats:
            return self.point_program
        if self._legacy_program is None:
            self._legacy_program = self.ctx.program(vertex_shader=LEGACY_POINT_VERTEX, fragment_shader=LEGACY_POINT_FRAGMENT)
        return self._legacy_program

    def _upload_clouds(self, model: Model3D) -> list[CloudSplats]:
        """The point clouds on the GPU (Morton-ordered, with levels of detail unless ``_legacy_splats``)."""
        return [CloudSplats(self.ctx, self._splat_program(), cloud, lod=not self._legacy_splats) for cloud in model.clouds]

    def _upload(self, model: Model3D) -> list[tuple[Any, Any, Any, NDArray[np.float32], bool]]:
        ctx = self.ctx
        uploaded = []
        for part in model.parts:
            n = len(part.vertices)
            uv = part.uv if part.uv is not None else np.zeros((n, 2), np.float32)
            colors = (
                part.vertex_colors.astype(np.float32) / 255.0 if part.vertex_colors is not None else np.ones((n, 4), np.float32)
            )
            data = np.hstack([part.vertices, part.normals, uv, colors]).astype(np.float32)
            vbo = ctx.buffer(data.tobytes())
            ibo = ctx.buffer(part.faces.astype(np.uint32).tobytes())
            vao = ctx.vertex_array(
                self.program,
                [(vbo, "3f 3f 2f 4f", "in_position", "in_normal", "in_uv", "in_color")],
                index_buffer=ibo,
                index_element_size=4,
            )
            texture = None
            if part.texture is not None and part.uv is not None:
                image = np.ascontiguousarray(np.flipud(part.texture))  # GL's first row is v = 0
                texture = ctx.texture((image.shape[1], image.shape[0]), image.shape[2], image.tobytes())
                texture.build_mipmaps()
                texture.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
                # no anisotropic filtering: on Mesa's llvmpipe it made some views 50x slower
                texture.repeat_x = texture.repeat_y = True
            uploaded.append((vao, (vbo, ibo), texture, part.base_color, texture is not None))
        return uploaded

    def iter_batches(
        self,
        model: Model3D,
        views: Sequence[View],
        settings: RenderSettings | None = None,
        batch_size: int = DEFAULT_RENDER_BATCH,
        depth: bool = False,
        mask: bool = False,
    ) -> Iterator[RenderBatch]:
        """Render ``views`` of ``model`` and yield them ``batch_size`` at a time.

        Parameters
        ----------
        model : Model3D
            A normalised model (inside the unit sphere).
        views : sequence of View
        settings : RenderSettings, optional
        batch_size : int
            Views per yielded batch; memory is O(batch_size * size^2).
        depth, mask : bool
            Also return depth maps and object masks.

        Yields
        ------
        RenderBatch
        """
        settings = (settings or RenderSettings()).sized()
        size = settings.image_size
        if settings.lod:
            model = level_of_detail(model, size)
        ctx = self.ctx
        resolve, draw = self._target(size, settings.msaa)
        depth_target = self._target(size, 0)[0] if depth and draw is not None else resolve
        hull = model.hull_vertices() if settings.crop else None
        background = tuple(c / 255.0 for c in settings.background)
        parts = self._model_on_gpu(model)
        # point clouds alone: supersampled instead of multisampled (meshes keep MSAA)
        max_side = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        ss = 1 if parts or self._legacy_splats else supersampling(min(settings.msaa, ctx.max_samples), size, max_side)
        ctx.enable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE)
        for start in range(0, len(views), batch_size):
            chunk = list(views[start : start + batch_size])
            images = np.empty((len(chunk), size, size, 3), np.uint8)
            masks = np.empty((len(chunk), size, size), bool) if mask else None
            depths = np.empty((len(chunk), size, size), np.float32) if depth else None
            distances = np.empty(len(chunk))
            for i, view in enumerate(chunk):
                distance = view.radius if view.radius is not None else camera_distance(settings)
                distances[i] = distance
                view_m = view.view_matrix(distance)
                proj = projection_matrix(settings, distance)
                if hull is not None:
                    lo, hi = silhouette_box(hull, proj @ view_m)
                    proj = crop_to_box(lo, hi, settings.crop_margin) @ proj
                mvp = proj @ view_m
                light = np.array([0.0, 0.0, 1.0]) if settings.light == "headlight" else view_m[:3, :3] @ np.array([0.0, 0.0, 1.0])
                light_dir = tuple(float(x) for x in light / np.linalg.norm(light))
                for program in (self.program, self._splat_program()):
                    program["u_mvp"].write(mvp.T.astype("f4").tobytes())
                    program["u_view"].write(view_m.T.astype("f4").tobytes())
                    program["u_light_dir"].value = light_dir
                    program["u_ambient"].value = settings.ambient
                cull = distance > 1.0
                if ss > 1:
                    self._draw(self._supersampler.target(size, ss), parts, background, settings, mvp=mvp, proj=proj, cull=cull)
                    self._supersampler.resolve(resolve, size, ss)
                else:
                    fbo = draw if draw is not None else resolve
                    self._draw(fbo, parts, background, settings, mvp=mvp, proj=proj, cull=cull)
                    if draw is not None:
                        ctx.copy_framebuffer(resolve, draw)
                rgba = np.frombuffer(resolve.read(components=4, alignment=1), np.uint8).reshape(size, size, 4)[::-1]
                images[i] = rgba[..., :3]
                if masks is not None:
                    masks[i] = rgba[..., 3] >= 128
                if depths is not None:
                    if depth_target is not resolve:
                        self._draw(depth_target, parts, background, settings, mvp=mvp, proj=proj, cull=cull)
                    z = np.frombuffer(depth_target.read(components=1, attachment=-1, dtype="f4"), np.float32).reshape(size, size)[
                        ::-1
                    ]
                    depths[i] = linear_depth(z, proj)
            yield RenderBatch(chunk, images, masks, depths, distances)

    def _draw(
        self,
        fbo: Any,
        parts: list[tuple[Any, Any, Any, NDArray[np.float32], bool]],
        background: tuple[float, ...],
        settings: RenderSettings,
        *,
        mvp: NDArray[np.float64],
        proj: NDArray[np.float64],
        cull: bool = False,
    ) -> None:
        """Clear ``fbo`` and draw the uploaded model; ``cull``: the camera is outside the unit sphere."""
        fbo.use()
        fbo.clear(*background, 0.0, depth=1.0)
        for (vao, _, texture, base_color, textured), closed in zip(parts, self._closed, strict=True):
            # Culling a closed surface's back faces from outside it leaves the image as it is
            # (each is behind a front face) and halves the triangles llvmpipe sets up.
            if cull and closed:
                self.ctx.enable(self.ctx.CULL_FACE)
            else:
                self.ctx.disable(self.ctx.CULL_FACE)
            self.program["u_base_color"].value = tuple(float(c) for c in base_color)
            self.program["u_use_texture"].value = textured
            if texture is not None:
                texture.use(0)
                self.program["u_texture"].value = 0
            vao.render()
        for cloud in self._clouds:
            cloud.draw(mvp, proj, settings.image_size, fbo.size[1], settings.point_radius, settings.point_size)


def linear_depth(z_window: NDArray[np.float32], proj: NDArray[np.float64]) -> NDArray[np.float32]:
    """Eye-space depth (distance along -Z) from window depth in [0, 1]; inf where z == 1.

    Inverts the projection's z row: ``z_ndc = (P22 * z_e + P23) / (P32 * z_e)`` for
    perspective and ``z_ndc = P22 * z_e + P23`` for orthographic matrices.
    """
    z_ndc = z_window.astype(np.float64) * 2 - 1
    a, b = proj[2, 2], proj[2, 3]
    if proj[3, 2] != 0:  # perspective: z_e = b / (-z_ndc - a) with P32 = -1
        z_eye = b / (-z_ndc - a)
    else:
        z_eye = (z_ndc - b) / a
    out = (-z_eye).astype(np.float32)
    out[z_window >= 1.0] = np.inf
    return out


def render_views(
    model: Model3D,
    views: Sequence[View],
    settings: RenderSettings | None = None,
    *,
    depth: bool = False,
    mask: bool = False,
    renderer: Renderer | None = None,
) -> RenderBatch:
    """Render all ``views`` of ``model`` into one :class:`RenderBatch`.

    For many views or large images prefer :meth:`Renderer.iter_batches`, which keeps memory
    bounded. A temporary :class:`Renderer` is created when none is given.
    """
    with borrowed_renderer(renderer) as gl:
        batches = list(gl.iter_batches(model, views, settings, batch_size=max(1, len(views)), depth=depth, mask=mask))
    if not batches:
        size = (settings or RenderSettings()).image_size
        return RenderBatch([], np.zeros((0, size, size, 3), np.uint8))
    (batch,) = batches
    return batch


@contextmanager
def borrowed_renderer(renderer: Renderer | None = None) -> Iterator[Renderer]:
    """Use ``renderer``, or a new :class:`Renderer` released on exit when none is given.

    Parameters
    ----------
    renderer : Renderer, optional
        The caller's renderer (kept open: its OpenGL context outlives the ``with`` block).

    Yields
    ------
    Renderer
    """
    if renderer is not None:
        yield renderer
        return
    own = Renderer()
    try:
        yield own
    finally:
        own.release()
