"""What ``label_scene`` writes: ``scene.json``, the labelled PLY, the scene's picture and the objects' contact sheet.

* ``scene.json``: :meth:`~viewvote.scene.result.SceneResult.to_dict` plus ``label_names`` (the
  labelled PLY's label numbers) and the file names.
* ``scene_labels.ply``: every point (input frame, metres) with ``object`` (0.., -1 support, -2 no
  object) and ``label`` (index into ``label_names``, -1 none), coloured by label (the support grey).
* ``scene.png``: the scene's points seen from the scanner (its viewpoint; without one, from 45 deg
  above the support), each object outlined (the hull of its points) and named in its label's colour.
* ``objects.png``: per object one row, its three best and three worst views (the answer's probability).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._files import write_bytes_atomic, write_json_atomic
from ..render import contact_sheet, write_png
from .result import SceneResult
from .support import orthonormal_axes

SCENE_JSON = "scene.json"
LABELLED_PLY = "scene_labels.ply"
PICTURE = "scene.png"
CONTACT_SHEET = "objects.png"

PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [188, 189, 34],
        [23, 190, 207],
        [127, 127, 127],
    ],
    np.uint8,
)
"""Label colours (matplotlib's tab10), in order of the labels' first appearance."""

SUPPORT_GREY = (170, 170, 170)
PICTURE_SIZE = 800
"""Side of ``scene.png``, pixels."""


def label_names(result: SceneResult) -> list[str]:
    """The distinct object labels, in the order of the objects."""
    names: list[str] = []
    for o in result.objects:
        if o.label not in names:
            names.append(o.label)
    return names


def label_colors(result: SceneResult) -> dict[str, tuple[int, int, int]]:
    """Each label's colour (:data:`PALETTE`, repeating)."""
    return {name: tuple(int(c) for c in PALETTE[i % len(PALETTE)]) for i, name in enumerate(label_names(result))}  # type: ignore[misc]


def point_labels(result: SceneResult) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Per point: its object (N,) int32 (-1 support, -2 none) and its label's index in :func:`label_names` (-1 none)."""
    objects = result.segmentation.labels.astype(np.int32)
    names = label_names(result)
    lookup = np.array([names.index(o.label) for o in result.objects] + [-1], np.int32)
    labels = np.where(objects >= 0, lookup[np.clip(objects, 0, len(result.objects))], -1).astype(np.int32)
    return objects, labels


def labelled_ply_bytes(
    points: NDArray[np.floating], colors: NDArray[np.uint8], objects: NDArray[np.int32], labels: NDArray[np.int32]
) -> bytes:
    """A binary little-endian PLY: float32 x y z, uchar red green blue, int32 object and label per point."""
    fields = [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("red", "u1"),
        ("green", "u1"),
        ("blue", "u1"),
        ("object", "<i4"),
        ("label", "<i4"),
    ]
    table = np.zeros(len(points), dtype=fields)
    table["x"], table["y"], table["z"] = np.asarray(points, np.float64).T
    table["red"], table["green"], table["blue"] = np.asarray(colors)[:, :3].T
    table["object"], table["label"] = objects, labels
    kinds = {"<f4": "float", "u1": "uchar", "<i4": "int"}
    props = "".join(f"property {kinds[t]} {n}\n" for n, t in fields)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{props}end_header\n"
    return header.encode("ascii") + table.tobytes()


def _label_point_colors(result: SceneResult, labels: NDArray[np.int32]) -> NDArray[np.uint8]:
    palette = np.array([*label_colors(result).values(), SUPPORT_GREY], np.uint8).reshape(-1, 3)
    return palette[np.where(labels >= 0, labels, len(palette) - 1)]


def picture_camera(result: SceneResult) -> NDArray[np.float64]:
    """The picture's camera -> input frame (4, 4), OpenCV axes: the scanner's viewpoint, or 45 deg above the support."""
    if result.cloud.viewpoint is not None:
        return np.asarray(result.cloud.viewpoint, np.float64)
    objects = result.segmentation.labels >= 0
    pts = result.cloud.points[objects] if objects.any() else result.cloud.points
    centre = pts.mean(axis=0)
    axes = orthonormal_axes(result.support.normal)
    radius = float(np.linalg.norm(result.cloud.points - centre, axis=1).max())
    eye = centre + 2.5 * radius * (math.cos(math.pi / 4) * axes[:, 0] + math.sin(math.pi / 4) * axes[:, 2])
    forward = (centre - eye) / np.linalg.norm(centre - eye)
    right = np.cross(forward, result.support.normal)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, forward, eye
    return m


def project(
    points: NDArray[np.floating], camera: NDArray[np.float64], size: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixel positions (N, 2) (column, row) and depths (N,) of points in a pinhole camera fitted to them.

    The focal length and principal point are chosen so that every point in front of the camera
    fits the ``size`` x ``size`` image with a 4 % border; points behind it get depth <= 0.
    """
    inverse = np.linalg.inv(camera)
    local = np.asarray(points, np.float64) @ inverse[:3, :3].T + inverse[:3, 3]
    z = local[:, 2]
    front = z > 1e-9
    uv = np.zeros((len(local), 2))
    if not front.any():
        return uv, z
    xy = local[front, :2] / z[front, None]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    focal = 0.92 * size / max(float(np.max(hi - lo)), 1e-9)
    centre = size / 2 - focal * (lo + hi) / 2
    uv[front] = focal * xy + centre
    return uv, z


def splat_size(pixels: NDArray[np.float64], sample: int = 2000, largest: int = 6) -> int:
    """Side (pixels) of the square drawn for each point: 1.5 x the median distance between neighbouring pixels, 2..``largest``."""
    from scipy.spatial import cKDTree

    if len(pixels) < 2:
        return 2
    pick = np.random.default_rng(0).choice(len(pixels), min(sample, len(pixels)), replace=False)
    distance = cKDTree(pixels).query(pixels[pick], k=2)[0][:, 1]
    return int(np.clip(math.ceil(1.5 * float(np.median(distance))), 2, largest))


def scene_picture(result: SceneResult, size: int = PICTURE_SIZE) -> NDArray[np.uint8]:
    """The scene from the scanner with every object outlined and named: (size, size, 3) uint8 (module docstring)."""
    from PIL import Image, ImageDraw
    from scipy.spatial import ConvexHull, QhullError

    uv, depth = project(result.cloud.points, picture_camera(result), size)
    image = np.full((size, size, 3), 255, np.uint8)
    order = np.argsort(-depth, kind="stable")
    order = order[depth[order] > 0]
    cols, rows = np.clip(uv[order, 0].astype(int), 0, size - 1), np.clip(uv[order, 1].astype(int), 0, size - 1)
    colors = result.cloud.colors[order]
    splat = splat_size(uv[order])
    for dr in range(splat):  # square splats, far points first
        for dc in range(splat):
            image[np.clip(rows + dr, 0, size - 1), np.clip(cols + dc, 0, size - 1)] = colors
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    palette = label_colors(result)
    for o in result.objects:
        members = (result.segmentation.labels == o.id) & (depth > 0)
        if members.sum() < 3:
            continue
        pixels = uv[members]
        color = palette[o.label]
        try:
            hull = pixels[ConvexHull(pixels).vertices]
        except (QhullError, ValueError):
            continue
        draw.line([tuple(p) for p in np.vstack([hull, hull[:1]])], fill=color, width=3)
        text = f"{o.id}: {o.label} {o.score:.2f}"
        x, y = float(pixels[:, 0].min()), max(0.0, float(pixels[:, 1].min()) - 16)
        box = draw.textbbox((x, y), text)
        draw.rectangle(box, fill=(255, 255, 255))
        draw.text((x, y), text, fill=color)
    return np.asarray(picture, np.uint8)


def objects_sheet(result: SceneResult, per_side: int = 3, tile: int = 160) -> NDArray[np.uint8] | None:
    """Each object's best and worst views in one row (``per_side`` of each), captioned; None without objects."""
    images, captions = [], []
    for o in result.objects:
        if o.images is None or len(o.images) == 0:
            continue
        for kind, chosen in (("best", o.best_views[:per_side]), ("worst", o.worst_views[:per_side])):
            for i in chosen:
                images.append(o.images[i])
                v = o.views[i]
                captions.append(f"{o.id} {o.label[:14]} {kind} az{v['azimuth']:.0f} po{v['polar']:.0f}")
            for _ in range(per_side - len(chosen)):
                images.append(np.full_like(o.images[0], 255))
                captions.append("")
    if not images:
        return None
    return contact_sheet(np.stack(images), columns=2 * per_side, labels=captions, tile=tile)


def write_outputs(result: SceneResult, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write ``scene.json``, ``scene_labels.ply``, ``scene.png`` and (with objects) ``objects.png`` into ``out_dir``.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    objects, labels = point_labels(result)
    written = [out / LABELLED_PLY]
    write_bytes_atomic(written[0], labelled_ply_bytes(result.cloud.points, _label_point_colors(result, labels), objects, labels))
    write_png(out / PICTURE, scene_picture(result))
    written.append(out / PICTURE)
    sheet = objects_sheet(result)
    if sheet is not None:
        write_png(out / CONTACT_SHEET, sheet)
        written.append(out / CONTACT_SHEET)
    data = result.to_dict()
    data["label_names"] = label_names(result)
    data["files"] = {
        "labelled_ply": LABELLED_PLY,
        "picture": PICTURE,
        "contact_sheet": CONTACT_SHEET if sheet is not None else None,
    }
    write_json_atomic(out / SCENE_JSON, data)
    written.append(out / SCENE_JSON)
    return written
