"""Point-cloud splats for the renderer: Morton-ordered upload, level of detail, supersampled target.

On Mesa's llvmpipe a splat costs about the same whatever its size (~0.35 us: setup and binning
of each point run on the calling thread), so the cost of a view is the number of points drawn,
and 4x MSAA about doubles it. Three things make a view 8x (100k points) to 40x (1M) faster:

* The points are uploaded in Morton (Z-curve) order: neighbours in the buffer are neighbours
  on screen, which made llvmpipe's binning and tile raster about 1.6x faster than file order.
* Level of detail: when the cloud is denser than the image (at 224 px a 100k-point scan has
  about four points per pixel), a view draws one point per cube of side ``h`` (at most
  :data:`LOD_VOXEL_PIXELS` pixels at the object's centre), chosen at random inside each cube,
  with the splat radius raised to ``LOD_RADIUS_FACTOR * h`` where that is larger.
* A point-only model is drawn without MSAA into a target ``ss`` times larger in each direction
  (``ss * ss`` >= the MSAA samples) and averaged down (:class:`Supersampler`). MSAA evaluated
  the round-splat test once per pixel and let the background show through between a pixel's
  samples (a white background lightened a dark scan by ~12 grey levels); the averaged
  supersamples shade each sample and match the mesh render of the same scan.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..model.pointcloud import PointCloud, point_spacing
from .shaders import DOWNSAMPLE_2X_FRAGMENT, DOWNSAMPLE_FRAGMENT, DOWNSAMPLE_VERTEX

SPLAT_SPACING_FACTOR = 2.5  # default splat radius / median point spacing
LOD_VOXEL_PIXELS = 1.0  # the largest cube side of a level of detail, image pixels at the object's centre
LOD_RADIUS_FACTOR = 0.8  # splat radius of a level's points / its cube side (closes the gaps between cubes)
LOD_MIN_SIDE = 1.5  # no level with a cube side under this many point spacings (it would drop few points)
LOD_MAX_SHARE = 0.6  # a level keeping more than this share of the points is not used (the full cloud is drawn)
LOD_STEPS_PER_OCTAVE = 8  # cube sides of the levels: the point spacing times powers of 2 ** (1 / 8)
MORTON_BITS = 10  # Morton-code cells per axis: 2 ** 10


def _spread_bits(v: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """Insert two zero bits above each of the low 10 bits of ``v`` (Morton code of one axis)."""
    v = (v | (v << np.uint64(16))) & np.uint64(0x030000FF)
    v = (v | (v << np.uint64(8))) & np.uint64(0x0300F00F)
    v = (v | (v << np.uint64(4))) & np.uint64(0x030C30C3)
    return (v | (v << np.uint64(2))) & np.uint64(0x09249249)


def morton_order(points: NDArray[np.floating]) -> NDArray[np.intp]:
    """The order of ``points`` (N, 3) along a Morton (Z-order) curve through their bounding cube.

    Returns
    -------
    (N,) intp
        Indices into ``points``; stable, so equal cells keep their input order.
    """
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return np.zeros(0, np.intp)
    lo = pts.min(axis=0)
    extent = float(np.max(pts.max(axis=0) - lo)) or 1.0
    cells = np.clip((pts - lo) / extent * (1 << MORTON_BITS), 0, (1 << MORTON_BITS) - 1).astype(np.uint64)
    code = _spread_bits(cells[:, 0]) | (_spread_bits(cells[:, 1]) << np.uint64(1)) | (_spread_bits(cells[:, 2]) << np.uint64(2))
    bits = max(1, (len(pts) - 1).bit_length())
    if 3 * MORTON_BITS + bits > 63:
        return np.argsort(code, kind="stable")
    # the code and the index packed into one integer: one plain sort, 3x faster than a stable argsort
    packed = np.sort((code.astype(np.int64) << bits) | np.arange(len(pts), dtype=np.int64))
    return (packed & ((1 << bits) - 1)).astype(np.intp)


def voxel_subset(points: NDArray[np.floating], side: float, priority: NDArray[np.intp]) -> NDArray[np.intp]:
    """One point per occupied cube of side ``side``: the one that comes first in ``priority``.

    Parameters
    ----------
    points : (N, 3) float
    side : float
        Cube side, the points' units; the grid starts at the points' minimum corner.
    priority : (N,) intp
        A permutation of ``range(N)`` (a random one picks a random point per cube).

    Returns
    -------
    (M,) intp
        Indices into ``points``, ascending (so a Morton-ordered cloud stays in that order).
    """
    pts = np.asarray(points, np.float64)
    cells = np.floor((pts - pts.min(axis=0)) / side).astype(np.int64)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    bits = max(1, (len(pts) - 1).bit_length())
    if int(keys.max(initial=0)).bit_length() + bits > 62:  # too many cubes to pack with a rank: sort pairs
        _, first = np.unique(keys[priority], return_index=True)  # the first occurrence: the earliest in priority
        return np.sort(priority[first])
    rank = np.empty(len(pts), np.int64)
    rank[priority] = np.arange(len(pts))
    packed = np.sort((keys << bits) | rank)  # by cube, then by priority (one sort of integers: 2.7x faster)
    first = np.flatnonzero(np.diff(packed >> bits, prepend=-1))
    return np.sort(priority[packed[first] & ((1 << bits) - 1)])


class CloudSplats:
    """One point cloud on the GPU: every point in Morton order, and the level-of-detail subsets.

    Parameters
    ----------
    ctx : moderngl.Context
    program : moderngl.Program
        The splat program (attributes ``in_position``, ``in_normal``, ``in_color``).
    cloud : PointCloud
        Normalised units.
    lod : bool
        Build and draw level-of-detail subsets; False draws every point in file order (the
        renderer's pre-LOD path, kept for comparisons).
    seed : int
        Seed of the random choice of a level's point in each cube (renders are reproducible).
    """

    def __init__(self, ctx: Any, program: Any, cloud: PointCloud, lod: bool = True, seed: int = 0) -> None:
        self.ctx, self.program, self.lod = ctx, program, lod
        n = len(cloud)
        normals = cloud.normals if cloud.normals is not None else np.zeros((n, 3), np.float32)
        data = np.hstack([cloud.points, normals, cloud.colors.astype(np.float32) / 255.0]).astype(np.float32)
        self.data: NDArray[np.float32] = data[morton_order(cloud.points)] if lod else data
        self.has_normals = cloud.normals is not None
        self.spacing = point_spacing(cloud.points)
        self._priority = np.random.default_rng(seed).permutation(n)
        self.vbo, self.vao = self._upload(self.data)
        self._levels: dict[int, tuple[Any, Any, int, float] | None] = {}

    def __len__(self) -> int:
        return len(self.data)

    def _upload(self, data: NDArray[np.float32]) -> tuple[Any, Any]:
        vbo = self.ctx.buffer(data.tobytes())
        return vbo, self.ctx.vertex_array(self.program, [(vbo, "3f 3f 4f", "in_position", "in_normal", "in_color")])

    def level(self, pixel: float) -> tuple[Any, int, float]:
        """What to draw where one image pixel spans ``pixel`` model units at the object's centre.

        Returns
        -------
        (vao, count, side)
            The vertex array, its number of points, and the level's cube side in model units
            (0.0 for every point of the cloud).
        """
        full = (self.vao, len(self.data), 0.0)
        if not self.lod or not 0 < self.spacing < math.inf or not pixel > 0:  # (a single point has no spacing)
            return full
        step = math.floor(LOD_STEPS_PER_OCTAVE * math.log2(LOD_VOXEL_PIXELS * pixel / self.spacing))
        side = self.spacing * 2.0 ** (step / LOD_STEPS_PER_OCTAVE)
        if side < LOD_MIN_SIDE * self.spacing:
            return full
        if step not in self._levels:
            keep = voxel_subset(self.data[:, :3], side, self._priority)
            worth_it = len(keep) <= LOD_MAX_SHARE * len(self.data)
            self._levels[step] = (*self._upload(self.data[keep]), len(keep), side) if worth_it else None
        level = self._levels[step]
        return full if level is None else (level[1], level[2], level[3])

    def draw(
        self,
        mvp: NDArray[np.float64],
        proj: NDArray[np.float64],
        image_size: int,
        target_size: int,
        point_radius: float | None = None,
        point_size: float | None = None,
    ) -> None:
        """Draw the splats of one view (the program's view uniforms are set) in one draw call.

        Parameters
        ----------
        mvp, proj : (4, 4) float64
            Model-view-projection and projection matrices of the view.
        image_size, target_size : int
            Side of the output image and of the framebuffer drawn into (``ss`` times larger
            when supersampled), pixels.
        point_radius : float, optional
            Splat radius, model units (default: :data:`SPLAT_SPACING_FACTOR` point spacings);
            a level of detail raises it to ``LOD_RADIUS_FACTOR`` times its cube side.
        point_size : float, optional
            Fixed splat diameter, image pixels, likewise raised for a level of detail.
        """
        ss = target_size / image_size
        scale = float(proj[1, 1] * target_size / 2)  # framebuffer pixels per model unit at w = 1
        pixel = float(mvp[3, 3]) * ss / scale  # model units per image pixel at the look-at centre
        vao, count, side = self.level(pixel)
        radius = max(float(point_radius or SPLAT_SPACING_FACTOR * self.spacing), LOD_RADIUS_FACTOR * side)
        program = self.program
        program["u_has_normals"].value = self.has_normals
        program["u_radius"].value = radius
        program["u_radius_scale"].value = scale
        size = float(point_size or 0.0)
        program["u_pixel_size"].value = max(size, 2 * LOD_RADIUS_FACTOR * side / pixel) * ss if size else 0.0
        if "u_min_size" in program:
            program["u_min_size"].value = ss
        vao.render(mode=self.ctx.POINTS, vertices=count)

    def release(self) -> None:
        """Free the buffers and vertex arrays."""
        for level in self._levels.values():
            if level is not None:
                level[1].release()
                level[0].release()
        self.vao.release()
        self.vbo.release()
        self._levels.clear()


def supersampling(samples: int, size: int, max_size: int) -> int:
    """Supersampling factor ``ss`` per axis standing in for ``samples`` MSAA samples (1: none).

    ``ss * ss >= samples``, limited so that ``size * ss`` fits ``max_size`` (the largest
    framebuffer side).
    """
    if samples <= 0:
        return 1
    return max(1, min(math.ceil(math.sqrt(samples)), max_size // size))


class Supersampler:
    """Framebuffers ``ss`` times the image side and the pass that averages them down.

    Parameters
    ----------
    ctx : moderngl.Context
    """

    def __init__(self, ctx: Any) -> None:
        self.ctx = ctx
        fragments = {True: DOWNSAMPLE_2X_FRAGMENT, False: DOWNSAMPLE_FRAGMENT}  # by: the factor is 2
        self._programs: dict[bool, Any] = {
            two: ctx.program(vertex_shader=DOWNSAMPLE_VERTEX, fragment_shader=fragment) for two, fragment in fragments.items()
        }
        self._vaos = {key: ctx.vertex_array(program, []) for key, program in self._programs.items()}
        self._targets: dict[tuple[int, int], tuple[Any, Any, Any]] = {}

    def target(self, size: int, ss: int) -> Any:
        """The RGBA8 + depth framebuffer of side ``size * ss`` (created once)."""
        if (size, ss) not in self._targets:
            side = (size * ss, size * ss)
            color, depth = self.ctx.texture(side, 4), self.ctx.depth_renderbuffer(side)
            color.filter = (self.ctx.LINEAR, self.ctx.LINEAR)  # the factor-2 resolve fetches 2 x 2 texels at once
            self._targets[size, ss] = (self.ctx.framebuffer(color, depth), color, depth)
        return self._targets[size, ss][0]

    def resolve(self, dst: Any, size: int, ss: int) -> None:
        """Average each ``ss x ss`` block of :meth:`target` into a pixel of ``dst`` (side ``size``)."""
        ctx = self.ctx
        dst.use()
        self._targets[size, ss][1].use(0)
        program = self._programs[ss == 2]
        program["u_image"].value = 0
        if ss != 2:
            program["u_factor"].value = ss
        ctx.disable(ctx.DEPTH_TEST)
        self._vaos[ss == 2].render(mode=ctx.TRIANGLES, vertices=3)
        ctx.enable(ctx.DEPTH_TEST)

    def release(self) -> None:
        """Free the framebuffers and the program."""
        for target in self._targets.values():
            for obj in target:
                obj.release()
        self._targets.clear()
        for key in self._programs:
            self._vaos[key].release()
            self._programs[key].release()
