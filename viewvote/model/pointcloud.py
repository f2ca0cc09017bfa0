"""Point clouds: read PLY, PCD, XYZ/TXT and NPY files, and voxel-downsample huge ones.

A scanner's cloud is kept as points (no meshing): :class:`PointCloud` travels inside a
:class:`~viewvote.model.model3d.Model3D` and the renderer draws it as splats.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ModelLoadError

POINT_SUFFIXES = (".pcd", ".xyz", ".txt", ".npy", ".pts")
DEFAULT_MAX_POINTS = 2_000_000
MAX_PCD_VALUES = 4096
MAX_PLY_HEADER_BYTES = 1 << 20
"""Most values per point a PCD header may declare (the sum of its COUNTs; PCL's largest descriptors hold a few hundred)."""


class PointCloudNoteWarning(UserWarning):
    """A point cloud was changed on loading (non-finite points dropped, downsampled)."""


@dataclass
class PointCloud:
    """Points with colours and optional normals.

    Attributes
    ----------
    points : (N, 3) float32
        Positions (file units when read, normalised units inside a Model3D).
    colors : (N, 4) uint8
        RGBA; a uniform grey when the file has none.
    normals : (N, 3) float32 or None
        Unit normals, when the file has them.
    """

    points: NDArray[np.float32]
    colors: NDArray[np.uint8]
    normals: NDArray[np.float32] | None = None

    def __len__(self) -> int:
        return len(self.points)


def _grey(n: int) -> NDArray[np.uint8]:
    return np.tile(np.array([160, 160, 160, 255], np.uint8), (n, 1))


def _as_rgba(colors: NDArray[np.floating] | NDArray[np.integer]) -> NDArray[np.uint8]:
    """RGB(A) in 0..1 floats or 0..255 integers -> (N, 4) uint8."""
    c = np.asarray(colors)
    if c.dtype.kind == "f":
        c = np.nan_to_num(c, nan=0.0, posinf=255.0, neginf=0.0)  # a NaN colour is black, not a cast warning
        c = np.clip(c * 255.0 if c.max(initial=0) <= 1.0 else c, 0, 255).round()
    c = c.astype(np.uint8)
    if c.shape[1] == 3:
        c = np.hstack([c, np.full((len(c), 1), 255, np.uint8)])
    return c[:, :4]


def _from_columns(data: NDArray[np.float64], path: Path) -> PointCloud:
    """Split an (N, k) table into points, colours and normals.

    3 columns: x y z; 4: x y z intensity (ignored); 6: x y z + r g b, or + nx ny nz when every
    row's last three have unit length; 7: x y z r g b a; 9: x y z r g b nx ny nz.
    """
    if data.ndim != 2 or data.shape[1] < 3:
        raise ModelLoadError(f"{path}: expected rows of at least 3 numbers (x y z), got shape {data.shape}")
    points, rest = data[:, :3], data[:, 3:]
    colors, normals = None, None
    if rest.shape[1] == 6:
        colors, normals = rest[:, :3], rest[:, 3:]
    elif rest.shape[1] == 3:
        unit = np.abs(np.linalg.norm(rest, axis=1) - 1) < 1e-3
        if unit.all() and (rest < 0).any():
            normals = rest
        else:
            colors = rest
    elif rest.shape[1] == 4:
        colors = rest
    return as_point_cloud(points, colors, normals, path)


def as_point_cloud(
    points: NDArray[np.floating], colors: NDArray | None, normals: NDArray | None, path: Path | None = None
) -> PointCloud:
    """A :class:`PointCloud` of (N, 3) ``points``, RGB(A) ``colors`` (0..1 or 0..255; grey when None or of another
    shape) and (N, 3) ``normals`` (dropped when of another shape)."""
    pts = np.asarray(points, np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ModelLoadError(f"{path or 'point cloud'}: expected (N, 3) coordinates, got shape {pts.shape}")
    if colors is not None and (np.ndim(colors) != 2 or np.shape(colors)[1] < 3 or len(colors) != len(pts)):
        colors = None  # colour fields of another shape (a vector per point) are not colours
    rgba = _as_rgba(colors) if colors is not None else _grey(len(pts))
    nrm = np.asarray(normals, np.float32) if normals is not None else None
    if nrm is not None and nrm.shape != pts.shape:
        nrm = None
    return PointCloud(pts, rgba, nrm)


_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
}


def read_pcd(path: Path) -> PointCloud:
    """Read a PCL ``.pcd`` file (ASCII or binary; binary_compressed needs Open3D)."""
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    for line in raw.split(b"\n"):
        offset += len(line) + 1
        text = line.decode("ascii", "replace").strip()
        if not text or text.startswith("#"):
            continue
        key, *words = text.split()
        header[key.upper()] = words
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n = int(header["POINTS"][0])
        mode = header["DATA"][0].lower()
    except (KeyError, ValueError, IndexError) as exc:
        raise ModelLoadError(f"{path}: not a PCD file (bad header: {exc})") from exc
    _check_pcd_header(path, fields, sizes, types, counts, n, mode, len(raw) - offset)
    columns: list[str] = []
    dtype = []
    for name, size, kind, count in zip(fields, sizes, types, counts, strict=False):
        for i in range(count):
            col = name if count == 1 else f"{name}_{i}"
            columns.append(col)
            dtype.append((col, _PCD_TYPES.get((kind.upper(), size), f"V{size}")))
    if mode == "ascii":
        table = np.loadtxt(raw[offset:].decode("ascii", "replace").splitlines(), ndmin=2)
        values = {c: table[:, i] for i, c in enumerate(columns)}
    elif mode == "binary":
        array = np.frombuffer(raw, dtype=np.dtype(dtype), count=n, offset=offset)
        values = {c: array[c] for c in columns}
    else:
        raise ModelLoadError(
            f"{path}: PCD data mode {mode!r} is not supported; convert it with Open3D "
            "(pip install 'viewvote[reconstruct]') to binary or ascii"
        )
    if not {"x", "y", "z"} <= set(values):
        raise ModelLoadError(f"{path}: PCD file has no x, y, z fields")
    points = np.stack([values["x"], values["y"], values["z"]], axis=1).astype(np.float64)
    colors = None
    if "rgb" in values or "rgba" in values:
        packed = np.asarray(values.get("rgb", values.get("rgba")))
        as_int = packed.astype(np.float32).view(np.uint32) if packed.dtype.kind == "f" else packed.astype(np.uint32)
        colors = np.stack([(as_int >> 16) & 255, (as_int >> 8) & 255, as_int & 255], axis=1).astype(np.uint8)
    normals = None
    if {"normal_x", "normal_y", "normal_z"} <= set(values):
        normals = np.stack([values["normal_x"], values["normal_y"], values["normal_z"]], axis=1)
    return as_point_cloud(points, colors, normals, path)


def _check_pcd_header(
    path: Path, fields: list[str], sizes: list[int], types: list[str], counts: list[int], n: int, mode: str, data_bytes: int
) -> None:
    """Refuse a PCD header whose counts are inconsistent or claim more data than the file holds (before allocating)."""
    if not (len(fields) == len(sizes) == len(types) == len(counts)) or not fields:
        raise ModelLoadError(
            f"{path}: not a PCD file (bad header: {len(fields)} FIELDS, {len(sizes)} SIZE, {len(types)} TYPE, "
            f"{len(counts)} COUNT)"
        )
    if any(size not in (1, 2, 4, 8) for size in sizes) or any(count < 1 for count in counts):
        raise ModelLoadError(f"{path}: not a PCD file (bad header: SIZE {sizes}, COUNT {counts})")
    if sum(counts) > MAX_PCD_VALUES:
        raise ModelLoadError(f"{path}: PCD header declares {sum(counts)} values per point (limit {MAX_PCD_VALUES})")
    if n < 0:
        raise ModelLoadError(f"{path}: PCD header declares {n} points")
    row = sum(size * count for size, count in zip(sizes, counts, strict=True))
    if mode == "binary" and n * row > data_bytes:
        raise ModelLoadError(f"{path}: PCD header declares {n} points of {row} bytes, but the file holds {data_bytes} data bytes")


def _npy_fits(path: Path) -> None:
    """Refuse an NPY file whose header claims more data than the file holds (before numpy allocates it)."""
    with open(path, "rb") as f:
        try:
            version = np.lib.format.read_magic(f)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = read_header(f, max_header_size=10_000)
        except (ValueError, SyntaxError, TypeError, EOFError, OverflowError, UnicodeDecodeError) as exc:
            raise ModelLoadError(f"{path}: not an NPY file ({' '.join(str(exc).split())[:200]})") from exc
        data_bytes = path.stat().st_size - f.tell()
    if dtype.hasobject:
        raise ModelLoadError(f"{path}: NPY file holds Python objects, not numbers")
    claimed = math.prod(shape) * dtype.itemsize
    if claimed > data_bytes:
        raise ModelLoadError(
            f"{path}: NPY header declares shape {shape} of {dtype} ({claimed} bytes), but the file holds {data_bytes}"
        )


def read_point_cloud(path: str | Path) -> PointCloud:
    """Read a point cloud file (PLY without faces, PCD, XYZ/TXT/PTS columns, NPY).

    Raises
    ------
    ModelLoadError
        An unreadable file or one without points; the message names the file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".pcd":
            cloud = read_pcd(path)
        elif suffix == ".npy":
            _npy_fits(path)
            array = np.load(path, allow_pickle=False)
            if array.dtype.names:
                names = array.dtype.names
                pick = [n for n in ("x", "y", "z") if n in names]
                if len(pick) < 3:
                    raise ModelLoadError(f"{path}: structured array without x, y, z fields")
                colors = np.stack([array[c] for c in ("red", "green", "blue")], 1) if "red" in names else None
                cloud = as_point_cloud(np.stack([array[c] for c in pick], 1), colors, None, path)
            elif array.ndim == 0 or array.size == 0:
                raise ModelLoadError(f"{path}: contains no points (array of shape {array.shape})")
            else:
                cloud = _from_columns(np.asarray(array, np.float64).reshape(len(array), -1), path)
        elif suffix == ".ply":
            cloud = _read_ply_points(path)
        else:
            text = path.read_text("utf-8", "replace")
            rows = [r for r in text.splitlines() if r.strip() and not r.lstrip().startswith(("#", "//"))]
            if suffix == ".pts" and rows and re.fullmatch(r"\s*\d+\s*", rows[0]):
                rows = rows[1:]  # a PTS header holds the point count
            data = np.loadtxt([re.sub(r"[,;]", " ", r) for r in rows], ndmin=2) if rows else np.zeros((0, 3))
            cloud = _from_columns(data, path)
    except ModelLoadError:
        raise
    except Exception as exc:
        raise ModelLoadError(
            f"{path}: cannot read point cloud ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from exc
    return _drop_non_finite(cloud, path)


_PLY_SIZES = {
    **dict.fromkeys(("char", "uchar", "int8", "uint8"), 1),
    **dict.fromkeys(("short", "ushort", "int16", "uint16", "float16"), 2),
    **dict.fromkeys(("int", "uint", "int32", "uint32", "float", "float32"), 4),
    **dict.fromkeys(("int64", "uint64", "double", "float64"), 8),
}


def check_ply_header(path: Path) -> dict[str, int]:
    """The element counts a PLY header declares (``{'vertex': V, 'face': F}``), checked against the file's size.

    A header that claims more elements than the file's bytes can hold (``element vertex 10^12`` in a
    small file) is refused before a reader allocates them. Each element needs at least the bytes of
    its scalar properties and list counts (binary) or one character per property (ASCII).

    Raises
    ------
    ModelLoadError
        No ``end_header`` in the first MiB, or counts the file cannot hold.
    """
    with open(path, "rb") as f:
        head = f.read(MAX_PLY_HEADER_BYTES)
    end = re.search(rb"end_header[ \t]*\r?\n", head)
    if end is None:
        raise ModelLoadError(f"{path}: not a PLY file (no end_header in its first {MAX_PLY_HEADER_BYTES // 1024} KiB)")
    data_bytes = path.stat().st_size - end.end()
    binary = re.search(rb"^format[ \t]+binary", head[: end.start()], re.MULTILINE) is not None
    declared: list[tuple[str, int, int]] = []  # (element, count, bytes per element at least)
    for line in head[: end.start()].decode("ascii", "replace").splitlines():
        words = line.split()
        if words[:1] == ["element"]:
            if len(words) != 3 or not words[2].isdigit():
                raise ModelLoadError(f"{path}: not a PLY file (bad header line {line.strip()[:80]!r})")
            declared.append((words[1], int(words[2]), 0))
        elif words[:1] == ["property"] and declared:
            kind = words[2] if len(words) > 2 and words[1] == "list" else words[1] if len(words) > 1 else ""
            name, count, size = declared[-1]
            declared[-1] = (name, count, size + (_PLY_SIZES.get(kind, 1) if binary else 1))
    counts: dict[str, int] = {}
    for name, count, _ in declared:
        counts[name] = counts.get(name, 0) + count
    need = sum(count * max(size, 1) for _, count, size in declared)
    if need > data_bytes:
        what = ", ".join(f"{n} {name}" for name, n in counts.items())
        raise ModelLoadError(
            f"{path}: PLY header declares {what} elements, at least {need} bytes of data, but the file holds {data_bytes} "
            "after its header (a truncated file?)"
        )
    return counts


def _read_ply_points(path: Path) -> PointCloud:
    import trimesh

    check_ply_header(path)
    loaded = trimesh.load(str(path), process=False)
    if not isinstance(loaded, trimesh.PointCloud):
        raise ModelLoadError(f"{path}: holds a mesh, not a point cloud")
    colors = np.asarray(loaded.colors) if loaded.colors is not None and len(loaded.colors) == len(loaded.vertices) else None
    normals = None
    element = (loaded.metadata or {}).get("_ply_raw", {}).get("vertex", {}).get("data")
    names = getattr(getattr(element, "dtype", None), "names", None) or (tuple(element) if isinstance(element, dict) else ())
    if element is not None and all(k in names for k in ("nx", "ny", "nz")):  # a structured array (binary) or a dict (ASCII)
        normals = np.stack([np.asarray(element["nx"]), np.asarray(element["ny"]), np.asarray(element["nz"])], axis=1)
    return as_point_cloud(np.asarray(loaded.vertices), colors, normals, path)


def _drop_non_finite(cloud: PointCloud, path: Path) -> PointCloud:
    finite = np.isfinite(cloud.points).all(axis=1)
    if cloud.normals is not None:
        finite &= np.isfinite(cloud.normals).all(axis=1)
    if not finite.all():
        warnings.warn(
            f"{path}: dropped {int((~finite).sum())} points with non-finite coordinates", PointCloudNoteWarning, stacklevel=3
        )
        cloud = PointCloud(cloud.points[finite], cloud.colors[finite], None if cloud.normals is None else cloud.normals[finite])
    if len(cloud) == 0:
        raise ModelLoadError(f"{path}: contains no points")
    return cloud


def voxel_downsample(cloud: PointCloud, max_points: int) -> tuple[PointCloud, float]:
    """Average the points in cubic voxels, with the voxel chosen so that at most ``max_points`` remain.

    Returns
    -------
    (PointCloud, float)
        The downsampled cloud and the voxel side (the cloud's units; 0 when nothing changed).
    """
    if len(cloud) <= max_points:
        return cloud, 0.0
    pts = cloud.points.astype(np.float64)
    lo = pts.min(axis=0)
    extent = float(np.max(pts.max(axis=0) - lo)) or 1.0
    # the occupied voxel count falls with the side; search the side on a log scale
    small, large = extent / 1e5, extent
    for _ in range(30):
        side = np.sqrt(small * large)
        if _occupied(pts, lo, side) > max_points:
            small = side
        else:
            large = side
    side = large
    keys = np.floor((pts - lo) / side).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()

    def mean(values: NDArray) -> NDArray[np.float64]:
        return np.stack([np.bincount(inverse, values[:, j], len(counts)) for j in range(values.shape[1])], 1) / counts[:, None]

    normals = None
    if cloud.normals is not None:
        normals = mean(cloud.normals.astype(np.float64))
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    out = PointCloud(
        mean(pts).astype(np.float32),
        mean(cloud.colors.astype(np.float64)).round().astype(np.uint8),
        None if normals is None else normals.astype(np.float32),
    )
    return out, float(side)


def _occupied(points: NDArray[np.float64], lo: NDArray[np.float64], side: float) -> int:
    keys = np.floor((points - lo) / side).astype(np.int64)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    return len(np.unique(flat))


def point_spacing(points: NDArray[np.floating], sample: int = 2000, seed: int = 0) -> float:
    """Median distance from a point to its nearest neighbour (on a random sample), same units."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    rng = np.random.default_rng(seed)
    query = pts[rng.choice(len(pts), min(sample, len(pts)), replace=False)]
    # an unbalanced tree without node shrinking builds 2.7x faster (1M points: 0.4 s) and answers the same
    distances, _ = cKDTree(pts, balanced_tree=False, compact_nodes=False).query(query, k=2)
    return float(np.median(distances[:, 1]))
