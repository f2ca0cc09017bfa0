"""Scan files: one PLY per scan plus ``poses.json`` (:func:`write_scans`), read back by :func:`read_scans`.

``poses.json`` holds the format tag (:data:`SCAN_FORMAT`), the camera-frame convention, the
intrinsics and scanner settings when known, the table calibration of a simulated
:class:`~viewvote.scans.simulate.ScanSet`, and per scan its file, nominal and true table
angles and true pose. Other point-cloud files (PCD, XYZ, NPY, PLY) read as scans too.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._files import write_bytes_atomic, write_json_atomic
from ..errors import ModelLoadError, SettingsError
from ..model.pointcloud import read_point_cloud
from .scan import Intrinsics, Scan
from .simulate import ScanSet, ScanSettings

SCAN_FORMAT = "viewvote-scans/1"
"""The ``format`` tag of ``poses.json``."""

POSES_FILE = "poses.json"
"""The index of a scan folder."""


def ply_bytes(
    points: NDArray[np.floating], colors: NDArray[np.uint8] | None = None, normals: NDArray[np.floating] | None = None
) -> bytes:
    """A binary little-endian PLY point cloud: float32 x y z, optional nx ny nz, optional uchar rgb."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    table = np.zeros(len(points), dtype=fields)
    table["x"], table["y"], table["z"] = np.asarray(points, np.float64).T
    if normals is not None:
        table["nx"], table["ny"], table["nz"] = np.asarray(normals, np.float64).T
    if colors is not None:
        table["red"], table["green"], table["blue"] = np.asarray(colors)[:, :3].T
    props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {n}\n" for n, t in fields)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{props}end_header\n"
    return header.encode("ascii") + table.tobytes()


def write_scans(
    scans: ScanSet | Sequence[Scan],
    directory: str | os.PathLike[str],
    *,
    intrinsics: Intrinsics | None = None,
    settings: ScanSettings | None = None,
) -> list[Path]:
    """Write one PLY per scan (``<name>.ply``, points in its camera frame, metres, RGB) and ``poses.json``.

    Every file is written atomically; ``poses.json`` comes last, so a folder with it is complete.
    It holds the format tag, the camera-frame convention, the intrinsics and settings (when known),
    the table calibration of a :class:`ScanSet`, and per scan its file, nominal and true table
    angles and true pose (camera -> object frame, 4x4 row-major, metres).

    Returns
    -------
    list of Path
        The PLY files, in scan order.
    """
    out = Path(directory)
    scan_list = list(scans)
    if not scan_list:
        raise SettingsError("no scans to write")
    names = [s.name for s in scan_list]
    if len(set(names)) != len(names):
        raise SettingsError(f"scan names must be unique, got {names}")
    paths = []
    for scan in scan_list:
        path = out / f"{scan.name}.ply"
        write_bytes_atomic(path, ply_bytes(scan.points, scan.colors, scan.normals))
        paths.append(path)
    meta: dict[str, object] = {
        "format": SCAN_FORMAT,
        "units": "metres",
        "camera_frame": "OpenCV: x right, y down, z forward (optical axis)",
        "pose": "camera -> object frame (4x4, row-major); object frame: model up on +Z, bounding-box centre at the origin",
    }
    if isinstance(scans, ScanSet):
        intrinsics = intrinsics or scans.intrinsics
        settings = settings or scans.settings
        meta["calibration"] = scans.calibration()
        meta["source"] = list(scans.model.source) if scans.model is not None else []
    if intrinsics is not None:
        meta["intrinsics"] = intrinsics.to_dict()
    if settings is not None:
        meta["settings"] = settings.to_dict()
        meta["turntable_step_deg"] = settings.step
    meta["scans"] = [
        {
            "file": p.name,
            "name": s.name,
            "n_points": len(s),
            "table_angle_deg": s.table_angle,
            "true_table_angle_deg": s.true_table_angle,
            "pose": None if s.pose is None else np.asarray(s.pose).tolist(),
        }
        for p, s in zip(paths, scan_list, strict=True)
    ]
    write_json_atomic(out / POSES_FILE, meta)
    return paths


def read_scans(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Scan]:
    """Read scans from point-cloud files (PLY, PCD, XYZ, NPY), or from a folder written by :func:`write_scans`.

    A folder is read in the order of its ``poses.json`` (or of its sorted ``*.ply`` files). When a
    ``poses.json`` lies beside the files, the scans get its nominal table angles and true poses
    (poses are only used to evaluate, never to reconstruct).
    """
    path_list = [Path(paths)] if isinstance(paths, (str, os.PathLike)) else [Path(p) for p in paths]
    if len(path_list) == 1 and path_list[0].is_dir():
        folder = path_list[0]
        meta = _read_meta(folder)
        if meta is not None:
            path_list = [folder / e["file"] for e in meta.get("scans", [])]
        else:
            path_list = sorted(folder.glob("*.ply"))
        if not path_list:
            raise ModelLoadError(f"{folder}: holds no scans (no poses.json and no .ply files)")
    scans = []
    metas: dict[Path, dict[str, dict]] = {}
    for path in path_list:
        if not path.is_file():
            raise ModelLoadError(f"{path}: no such file")
        if path.stat().st_size == 0:
            raise ModelLoadError(f"{path}: file is empty")
        folder = path.parent
        if folder not in metas:
            meta = _read_meta(folder)
            metas[folder] = {e["file"]: e for e in meta.get("scans", [])} if meta else {}
        entry = metas[folder].get(path.name, {})
        cloud = read_point_cloud(path)
        pose = entry.get("pose")
        scans.append(
            Scan(
                cloud.points.astype(np.float64),
                cloud.colors[:, :3].copy(),
                path.stem,
                None if pose is None else np.asarray(pose, np.float64),
                entry.get("table_angle_deg"),
                entry.get("true_table_angle_deg"),
                None,
                cloud.normals,
            )
        )
    return scans


def read_calibration(directory: str | os.PathLike[str]) -> dict[str, list[float]] | None:
    """The table calibration (``table_axis``, ``table_point``, camera frame) of a scan folder, if any."""
    meta = _read_meta(Path(directory))
    return None if meta is None else meta.get("calibration")


def _read_meta(folder: Path) -> dict | None:
    path = folder / POSES_FILE
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise ModelLoadError(f"{path}: cannot read ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != SCAN_FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise ModelLoadError(f"{path}: not a viewvote scan index (format {found!r})")
    return meta
