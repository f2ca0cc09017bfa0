"""Simulate scans of a table top or a bin holding several real scanned objects, with the truth kept.

:func:`simulate_scene` places ``n_objects`` real objects (:func:`catalogue`: the tabletop-sized
members of the realscan suite) at random, seeded, non-overlapping poses on a table or in a bin,
each settled upright or on a side (lowest point on the support, a random turn about the vertical),
then renders what a fixed depth camera sees, or a turntable of the whole scene (``n_scans`` scans),
with depth noise and outliers. It follows the turntable simulator
(:mod:`viewvote.scans.simulate`: OpenCV camera frame, pinhole back-projection, seeded noise)
and reuses its camera and back-projection; unlike it, nothing is cut: the support stays in the scan.

* **Frames.** The *scene frame* has its origin on the support's top surface at the centre of the
  arrangement, +Z up, metres. Each object's pose maps its model frame (the loaded model's frame:
  up axis on +Z, bounding-box centre at the origin, metres) into the scene frame.
* **Arrangements.** 'apart': every pair of footprints (the objects' convex hulls seen from above)
  at least ``gap`` apart; 'touching': every object after the first is pushed against one placed
  before it until their footprints are ``contact`` apart (no other footprint nearer).
* **Truth.** A second render of the same views draws every object in a flat colour of its own (the
  renderer's albedo with ambient light 1, no anti-aliasing), so each back-projected point knows the
  object it came from (-1: the support).

The objects kept for independent checks (HOPE milk, ketchup and barbecue sauce, the moka pot, the
white-and-yellow mug and its recolours, the panda, teapot and soccer ball) are never in the catalogue.
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._checker import package_path
from ..errors import SettingsError
from ..model.model3d import MeshPart, Model3D, load_model, normalise
from ..render import Renderer, RenderSettings
from ..render.camera import distance_for_fill, perspective
from ..render.renderer import borrowed_renderer
from ..scans.scan import Intrinsics, back_project, transform_points
from ..scans.simulate import GL_TO_CV, camera_in_room, noisy_depth, rotation_z, translation, view_for_pose
from ..settings import check_options, setting
from .cloud import SceneCloud

SUITE = Path(__file__).resolve().parent.parent / "data" / "suites" / "realscan" / "suite.toml"
"""The realscan suite, where the catalogue's objects come from."""

EXCLUDED = (
    "milk",
    "ketchup",
    "bbq",
    "barbecue",
    "moka",
    "libero_mug",
    "white_yellow",
    "yellow_white",
    "panda",
    "teapot",
    "soccer",
)
"""Name and file fragments of the objects kept for independent checks: never placed in a scene."""

HOPE_UNIT = 0.01
"""HOPE scans are in centimetres."""

SUPPORT_KINDS = ("table", "bin")
ARRANGEMENTS = ("apart", "touching")
SUPPORT_ID = -1
"""The truth label of the support's points."""


@dataclass(frozen=True)
class CatalogueObject:
    """A real object that a scene can hold.

    Attributes
    ----------
    name : str
    files : tuple of Path
    up : str
        The files' up axis.
    unit : float
        Metres per file unit.
    labels : tuple of str
        Its accepted ImageNet classes.
    """

    name: str
    files: tuple[Path, ...]
    up: str
    unit: float
    labels: tuple[str, ...]


def is_excluded(name: str, files: Sequence[str | Path] = ()) -> bool:
    """Whether an object is one of those kept for independent checks (:data:`EXCLUDED`)."""
    text = " ".join([name, *(str(f) for f in files)]).lower()
    return any(word in text for word in EXCLUDED)


def catalogue(suite: Path = SUITE) -> dict[str, CatalogueObject]:
    """The tabletop objects of the realscan suite whose files are installed, by name (file order).

    Objects of the excluded list (:func:`is_excluded`) are never in it, nor what is no tabletop
    object: anything under ``scenes/`` or ``articulated_objects/``, shelves and trays.
    """
    data = tomllib.loads(suite.read_text("utf-8"))
    out: dict[str, CatalogueObject] = {}
    for entry in data.get("objects", []):
        name, files = str(entry["name"]), [str(f) for f in entry["files"]]
        if is_excluded(name, files) or any(w in " ".join(files) for w in ("scenes/", "articulated_objects/", "shelf", "tray")):
            continue
        paths = [package_path(f) for f in files]
        if any(p is None for p in paths):
            continue
        unit = HOPE_UNIT if any("stable_hope_objects" in f for f in files) else 1.0
        out[name] = CatalogueObject(
            name, tuple(p for p in paths if p is not None), str(entry["up"]), unit, tuple(entry["labels"])
        )
    return out


@dataclass(frozen=True)
class SimulationSettings:
    """The simulated scene and scanner.

    Attributes
    ----------
    support : {'table', 'bin'}
    arrangement : {'apart', 'touching'}
    gap : float
        Smallest distance between two footprints of an 'apart' arrangement, metres.
    contact : float
        Distance between touching footprints, metres.
    on_side : float
        Share of the objects laid on a side, in [0, 1].
    margin : float
        Support beyond the objects (table) or between them and the walls (bin), metres.
    wall_height : float
        Height of a bin's walls, metres.
    support_size : tuple of 2 float or None
        The table's or bin floor's side lengths, metres; None: the objects' extent plus ``margin``
        on every side. (An object scanned alone with a scene's ``support_size`` is seen from the
        scene's camera distance.)
    n_scans : int
        1: a fixed camera; more: a turntable turning the whole scene ``360 / n_scans`` degrees between scans.
    size : int
        Depth image side, pixels.
    fov : float
        Field of view, degrees.
    elevation : float
        Camera elevation above the support, degrees.
    fill : float
        Share of the frame the scene's bounding sphere (objects and support) spans.
    noise : float
        Depth noise sigma, metres.
    outliers : float
        Share of outlier pixels (uniform depth over the scan's range).
    seed : int
        Seed of the objects' choice, their poses, the noise.
    """

    support: str = setting("table", "what the objects stand on", choices=SUPPORT_KINDS)
    arrangement: str = setting("apart", "objects apart, or each touching another", choices=ARRANGEMENTS)
    gap: float = setting(0.03, "smallest gap between objects that are apart, metres", ge=0)
    contact: float = setting(0.001, "gap between touching objects, metres", ge=0)
    on_side: float = setting(0.0, "share of the objects laid on a side", ge=0, le=1)
    margin: float = setting(0.08, "support beyond the objects, metres", gt=0)
    wall_height: float = setting(0.1, "bin wall height, metres", gt=0)
    support_size: tuple[float, float] | None = setting(
        None, "the support's side lengths, metres (default: objects + margin)", gt=0
    )
    n_scans: int = setting(1, "scans: 1 fixed camera, more: a turntable of the whole scene", ge=1, le=360)
    size: int = setting(320, "depth image side, pixels", ge=16, le=4096)
    fov: float = setting(40.0, "field of view, degrees", gt=1, lt=170)
    elevation: float = setting(50.0, "camera above the support, degrees", gt=0, lt=90)
    fill: float = setting(0.95, "share of the frame the scene spans", gt=0, le=1)
    noise: float = setting(0.0005, "depth noise sigma, metres", ge=0)
    outliers: float = setting(0.0, "share of outlier pixels", ge=0, lt=1)
    seed: int = setting(0, "seed of the choice, poses and noise")

    def __post_init__(self) -> None:
        check_options(self)
        if self.support_size is not None:
            object.__setattr__(self, "support_size", (float(self.support_size[0]), float(self.support_size[1])))


@dataclass
class PlacedObject:
    """One object of a simulated scene.

    Attributes
    ----------
    name : str
    labels : tuple of str
        Accepted classes.
    pose : (4, 4) float64
        Model frame (metres) -> scene frame.
    on_side : bool
    radius : float
        Footprint radius about its centre, metres.
    """

    name: str
    labels: tuple[str, ...]
    pose: NDArray[np.float64]
    on_side: bool
    radius: float

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "labels": list(self.labels), "pose": self.pose.tolist(), "on_side": self.on_side}


@dataclass
class SimulatedScan:
    """One scan of a scene.

    Attributes
    ----------
    points : (N, 3) float64
        Camera frame (OpenCV), metres.
    colors : (N, 3) uint8
    truth : (N,) int64
        The object each point came from (index into :attr:`SimulatedScene.objects`), -1: the support.
    pose : (4, 4) float64
        Camera -> scene frame.
    """

    points: NDArray[np.float64]
    colors: NDArray[np.uint8]
    truth: NDArray[np.int64]
    pose: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.points)


@dataclass
class SimulatedScene:
    """Simulated scans of a scene and its truth.

    Attributes
    ----------
    scans : list of SimulatedScan
    objects : list of PlacedObject
    settings : SimulationSettings
    intrinsics : Intrinsics
    support_size : (2,) float64
        The table's or bin floor's side lengths, metres (centred on the scene origin).
    models : list of Model3D
        The placed objects' models (each normalised; ``1 / scale`` metres per unit times the unit).
    """

    scans: list[SimulatedScan]
    objects: list[PlacedObject]
    settings: SimulationSettings
    intrinsics: Intrinsics
    support_size: NDArray[np.float64]
    models: list[Model3D] = field(default_factory=list, repr=False)

    def merged(self) -> tuple[NDArray[np.float64], NDArray[np.uint8], NDArray[np.int64]]:
        """Every scan's points in the scene frame (N, 3) metres, their colours (N, 3) and truth (N,)."""
        points = np.concatenate([transform_points(s.points, s.pose) for s in self.scans])
        return points, np.concatenate([s.colors for s in self.scans]), np.concatenate([s.truth for s in self.scans])

    def cloud(self, frame: str = "camera") -> tuple[SceneCloud, NDArray[np.int64]]:
        """The scene as a :class:`~viewvote.scene.cloud.SceneCloud` and its per-point truth (N,).

        Parameters
        ----------
        frame : {'camera', 'scene'}
            'camera': the first scan's camera frame (as a depth camera delivers it; only with one
            scan); 'scene': every scan merged into the scene frame, the first camera as the viewpoint.
        """
        if frame == "camera":
            if len(self.scans) != 1:
                raise SettingsError(f"the camera frame holds one scan; this scene has {len(self.scans)} (use frame='scene')")
            scan = self.scans[0]
            return SceneCloud(scan.points, scan.colors, "simulated scene", np.eye(4)), scan.truth
        if frame != "scene":
            raise SettingsError(f"frame must be 'camera' or 'scene', got {frame!r}")
        points, colors, truth = self.merged()
        return SceneCloud(points, colors, "simulated scene", self.scans[0].pose.copy()), truth

    @property
    def labels(self) -> list[tuple[str, ...]]:
        """The accepted classes of each object."""
        return [o.labels for o in self.objects]

    def to_dict(self) -> dict[str, object]:
        return {
            "settings": asdict(self.settings),
            "objects": [o.to_dict() for o in self.objects],
            "intrinsics": self.intrinsics.to_dict(),
            "support_size": [float(x) for x in self.support_size],
            "scans": [{"n_points": len(s), "pose": s.pose.tolist()} for s in self.scans],
        }


@functools.lru_cache(maxsize=16)
def load_object(obj: CatalogueObject) -> tuple[Model3D, NDArray[np.float64]]:
    """An object's model and its vertices in metres (V, 3), in the model frame (cached: treat both as read-only)."""
    model = load_model(list(obj.files), up=obj.up)
    return model, model.all_vertices().astype(np.float64) * (obj.unit / model.scale)


def _rotation(axis: Sequence[float], angle: float) -> NDArray[np.float64]:
    """Rotation (3, 3) about a unit ``axis`` by ``angle`` radians (Rodrigues)."""
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def settled_rotation(on_side: bool, yaw: float, tilt_axis: float) -> NDArray[np.float64]:
    """Rotation (3, 3): upright or on a side (90 deg about a horizontal axis at angle ``tilt_axis``), turned by ``yaw`` (rad)."""
    r = np.eye(3)
    if on_side:
        r = _rotation([math.cos(tilt_axis), math.sin(tilt_axis), 0.0], math.pi / 2)
    return _rotation([0.0, 0.0, 1.0], yaw) @ r


def hull_outline(points2d: NDArray[np.floating], step: float = 0.002) -> NDArray[np.float64]:
    """The convex hull of 2D points, its edges sampled every ``step`` metres: (K, 2)."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(points2d, np.float64)
    corners = pts[ConvexHull(pts).vertices]
    out = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
        out.append(a + (b - a) * np.arange(n)[:, None] / n)
    return np.concatenate(out)


def outline_distance(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Distance between two convex footprints given by their sampled outlines (:func:`hull_outline`), 0 when they overlap."""
    from scipy.spatial import ConvexHull, cKDTree

    for outer, inner in ((a, b), (b, a)):
        facets = ConvexHull(outer).equations  # n . x + c <= 0 inside
        if ((inner @ facets[:, :2].T + facets[:, 2]) <= 1e-12).all(axis=1).any():
            return 0.0
    return float(cKDTree(a).query(b)[0].min())


def _place(
    outlines: list[NDArray[np.float64]], rng: np.random.Generator, settings: SimulationSettings
) -> list[NDArray[np.float64]]:
    """2D offsets (metres) of footprints (each centred on its object's origin) so that they keep the arrangement."""
    offsets: list[NDArray[np.float64]] = []
    placed: list[NDArray[np.float64]] = []
    for k, outline in enumerate(outlines):
        for attempt in range(400):
            if not placed:
                offset = np.zeros(2)
            elif settings.arrangement == "apart":
                spread = sum(float(np.linalg.norm(o, axis=1).max()) for o in outlines) * (0.6 + attempt / 200)
                offset = rng.uniform(-spread, spread, 2)
            else:
                anchor = int(rng.integers(len(placed)))
                direction = rng.normal(size=2)
                direction /= np.linalg.norm(direction)
                offset = _touch(placed[anchor], outline, offsets[anchor], direction, settings.contact)
            moved = outline + offset
            distances = [outline_distance(moved, p) for p in placed]
            least = settings.gap if settings.arrangement == "apart" else 0.5 * settings.contact
            if all(d >= least for d in distances):
                break
        else:
            raise SettingsError(f"could not place object {k + 1} of {len(outlines)} ({settings.arrangement}) after 400 tries")
        offsets.append(offset)
        placed.append(moved)
    centre = np.mean(np.concatenate(placed), axis=0)
    return [o - centre for o in offsets]


def _touch(
    anchor: NDArray[np.float64],
    outline: NDArray[np.float64],
    anchor_offset: NDArray[np.float64],
    direction: NDArray[np.float64],
    contact: float,
) -> NDArray[np.float64]:
    """The offset along ``direction`` from the anchor's centre at which ``outline`` is ``contact`` from ``anchor`` (bisection)."""
    near, far = (
        0.0,
        float(np.linalg.norm(anchor - anchor_offset, axis=1).max() + np.linalg.norm(outline, axis=1).max()) + contact + 0.01,
    )
    for _ in range(30):
        mid = 0.5 * (near + far)
        if outline_distance(outline + anchor_offset + mid * direction, anchor) < contact:
            near = mid
        else:
            far = mid
    return np.asarray(anchor_offset + far * direction, np.float64)


def _quad(corners: NDArray[np.float64], color: Sequence[float], name: str) -> MeshPart:
    """A flat two-triangle part through 4 corners (metres, counter-clockwise seen from its front)."""
    normal = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    normal /= np.linalg.norm(normal)
    return MeshPart(
        corners.astype(np.float32),
        np.tile(normal.astype(np.float32), (4, 1)),
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
        base_color=np.array([*color, 1.0], np.float32),
        name=name,
    )


TABLE_COLOR = (0.62, 0.52, 0.42)
BIN_COLOR = (0.35, 0.45, 0.6)


def support_parts(kind: str, half: NDArray[np.float64], wall_height: float) -> list[MeshPart]:
    """The table top (a square at z = 0) or a bin (floor and four walls), metres, half side lengths ``half`` (2,)."""
    x, y = float(half[0]), float(half[1])
    floor = np.array([[-x, -y, 0.0], [x, -y, 0.0], [x, y, 0.0], [-x, y, 0.0]])
    if kind == "table":
        return [_quad(floor, TABLE_COLOR, "table")]
    parts = [_quad(floor, BIN_COLOR, "bin floor")]
    h = wall_height
    for a, b in ((floor[0], floor[1]), (floor[1], floor[2]), (floor[2], floor[3]), (floor[3], floor[0])):
        up = np.array([0.0, 0.0, h])
        parts.append(_quad(np.array([a, b, b + up, a + up]), BIN_COLOR, "bin wall"))
    return parts


def _moved(part: MeshPart, rotation: NDArray[np.float64], t: NDArray[np.float64], metres: float, name: str) -> MeshPart:
    v = (part.vertices.astype(np.float64) * metres) @ rotation.T + t
    n = part.normals.astype(np.float64) @ rotation.T
    return MeshPart(
        v.astype(np.float32), n.astype(np.float32), part.faces, part.uv, part.texture, part.vertex_colors, part.base_color, name
    )


def _id_part(part: MeshPart, value: int) -> MeshPart:
    """The part in the flat colour ``(value, 0, 0) / 255`` (no texture): the truth render."""
    color = np.array([value / 255.0, 0.0, 0.0, 1.0], np.float32)
    return MeshPart(part.vertices, part.normals, part.faces, base_color=color, name=part.name)


def simulate_scene(
    objects: Sequence[str] | int | None = None,
    settings: SimulationSettings | None = None,
    *,
    renderer: Renderer | None = None,
    pool: dict[str, CatalogueObject] | None = None,
) -> SimulatedScene:
    """Place real objects on a table or in a bin and simulate its scans (module docstring).

    Parameters
    ----------
    objects : list of str, int or None
        Catalogue names (in placing order), or how many to draw at random (seeded); None: 3.
    settings : SimulationSettings, optional
    renderer : Renderer, optional
        Reuse an OpenGL context.
    pool : dict, optional
        The objects to draw from (default :func:`catalogue`).

    Returns
    -------
    SimulatedScene
    """
    settings = settings or SimulationSettings()
    pool = pool if pool is not None else catalogue()
    rng = np.random.default_rng([settings.seed, 7])
    if objects is None or isinstance(objects, int):
        count = 3 if objects is None else int(objects)
        if not 0 <= count <= len(pool):
            raise SettingsError(f"a scene holds 0 to {len(pool)} catalogue objects, not {count}")
        names = [str(n) for n in rng.choice(sorted(pool), size=count, replace=False)]
    else:
        names = list(objects)
    for name in names:
        if name not in pool:
            raise SettingsError(f"unknown scene object {name!r}; known: {', '.join(sorted(pool))}")
        if is_excluded(name, pool[name].files):
            raise SettingsError(f"{name} is kept for independent checks and is never placed in a scene")

    loaded = [load_object(pool[n]) for n in names]
    rotations, outlines, lifts, sides = [], [], [], []
    for _, verts in loaded:
        side = bool(rng.random() < settings.on_side)
        rot = settled_rotation(side, float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(0, 2 * math.pi)))
        turned = verts @ rot.T
        rotations.append(rot)
        lifts.append(-float(turned[:, 2].min()))
        outlines.append(hull_outline(turned[:, :2]))
        sides.append(side)
    offsets = _place(outlines, rng, settings) if names else []

    parts: list[MeshPart] = []
    id_parts: list[MeshPart] = []
    placed: list[PlacedObject] = []
    for k, ((model, _), name) in enumerate(zip(loaded, names, strict=True)):
        t = np.array([offsets[k][0], offsets[k][1], lifts[k]])
        metres = pool[name].unit / model.scale
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rotations[k], t
        for part in model.parts:
            moved = _moved(part, rotations[k], t, metres, name)
            parts.append(moved)
            id_parts.append(_id_part(moved, k + 1))
        radius = float(np.linalg.norm(outlines[k], axis=1).max())
        placed.append(PlacedObject(name, pool[name].labels, pose, sides[k], radius))
    extent = np.concatenate([o + off for o, off in zip(outlines, offsets, strict=True)]) if names else np.zeros((1, 2))
    half = np.maximum(np.abs(extent).max(axis=0), 0.05) + settings.margin
    if settings.support_size is not None:
        half = np.asarray(settings.support_size, np.float64) / 2
    support = support_parts(settings.support, half, settings.wall_height)
    parts += support
    id_parts += [_id_part(p, 0) for p in support]
    return _scan_scene(parts, id_parts, placed, half, settings, renderer, [m for m, _ in loaded], len(support))


def _scan_scene(
    parts: list[MeshPart],
    id_parts: list[MeshPart],
    placed: list[PlacedObject],
    half: NDArray[np.float64],
    settings: SimulationSettings,
    renderer: Renderer | None,
    models: list[Model3D],
    n_support: int,
) -> SimulatedScene:
    """Render the scans (colour, depth and truth) of the scene's parts (scene frame, metres)."""
    scene = normalise(Model3D(parts, source=("simulated scene",)))
    truth_model = Model3D(id_parts, scale=scene.scale, offset=scene.offset)
    for part in truth_model.parts:  # the same normalisation as the scene
        part.vertices = ((part.vertices.astype(np.float64) - scene.offset) * scene.scale).astype(np.float32)
    metres = 1.0 / scene.scale  # metres per normalised unit
    object_vertices = [p.vertices for p in scene.parts[: len(scene.parts) - n_support]]
    if object_vertices:
        objects_m = np.concatenate(object_vertices).astype(np.float64) * metres + scene.offset
    else:
        objects_m = np.array([[-half[0], -half[1], 0.0], [half[0], half[1], 0.05]])
    look_at = np.array([0.0, 0.0, 0.5 * float(objects_m[:, 2].max())])
    scene_radius = float(np.linalg.norm(scene.all_vertices().astype(np.float64) * metres + scene.offset - look_at, axis=1).max())
    distance = max(distance_for_fill(scene_radius, settings.fill, settings.fov), 1.2 * scene_radius)
    cam_room = camera_in_room(distance, settings.elevation)
    render = RenderSettings(size=settings.size, fov=settings.fov, msaa=0, projection="perspective", ambient=1.0)
    intrinsics = Intrinsics.from_projection(perspective(settings.fov, 1.0, 1.0, 2.0), settings.size, settings.size)
    poses = []
    for i in range(settings.n_scans):
        scene_to_room = rotation_z(360.0 * i / settings.n_scans) @ translation([float(x) for x in -look_at])
        poses.append(np.linalg.inv(scene_to_room) @ cam_room)  # camera -> scene
    views = []
    for pose in poses:
        gl = pose @ GL_TO_CV
        gl[:3, 3] = (gl[:3, 3] - scene.offset) / metres
        views.append(view_for_pose(gl))
    scans: list[SimulatedScan] = []
    with borrowed_renderer(renderer) as gl_renderer:
        images = [(b.images, b.depths) for b in gl_renderer.iter_batches(scene, views, render, batch_size=4, depth=True)]
        ids = [b.images for b in gl_renderer.iter_batches(truth_model, views, render, batch_size=4)]
    colour = np.concatenate([i for i, _ in images])
    depth = np.concatenate([d for _, d in images if d is not None])
    truth_images = np.concatenate(ids)
    for i, pose in enumerate(poses):
        rng = np.random.default_rng([settings.seed, 1000 + i])
        d = noisy_depth(depth[i].astype(np.float64) * metres, settings.noise, settings.outliers, rng)
        points, pixels = back_project(d, intrinsics)
        u, v = pixels[:, 0], pixels[:, 1]
        red = truth_images[i][v, u, 0].astype(np.int64)
        scans.append(SimulatedScan(points, np.ascontiguousarray(colour[i][v, u]), red - 1, pose))
    return SimulatedScene(scans, placed, settings, intrinsics, 2 * half, models)
