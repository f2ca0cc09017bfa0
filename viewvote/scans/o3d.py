"""Open3D, imported lazily (the ``reconstruct`` extra), numpy -> Open3D point clouds, and one-thread sections."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._extras import MissingExtraError, require
from .errors import MissingOpen3DError

DEBIAN_HINT = "Debian also needs apt-get install libusb-1.0-0"
"""Open3D's wheels link libusb-1.0, which slim Debian images lack."""


def open3d() -> Any:
    """Import Open3D (errors only on its log) or raise a one-line :class:`MissingOpen3DError` telling how to install it."""
    try:
        o3d = require("open3d", "reconstruct", "reconstruction")
    except MissingExtraError as exc:
        raise MissingOpen3DError(f"{exc} ({DEBIAN_HINT})") from exc.__cause__
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d


def to_o3d(
    points: NDArray[np.floating], colors: NDArray[np.uint8] | None = None, normals: NDArray[np.floating] | None = None
) -> Any:
    """An ``open3d.geometry.PointCloud`` from points (N, 3), RGB(A) uint8 colours (N, 3|4) and normals (N, 3)."""
    o3d = open3d()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if colors is not None:
        pcd.colors = o3d.utility.Vector3dVector(np.asarray(colors, np.float64)[:, :3] / 255.0)
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    return pcd


_THREADS_LOCK = threading.RLock()
"""Held by :func:`single_threaded`: Open3D's thread limit is process-wide, so one section sets and restores it at a time."""


@contextmanager
def single_threaded() -> Iterator[None]:
    """Run the enclosed Open3D calls on one thread, so that they give the same bits every time.

    Open3D's RANSAC draws its samples from one seeded generator shared by its TBB threads, and its
    ICP sums per-thread partial results in the order the threads finish: with several threads
    the same inputs and seed give other transforms from run to run. The limit is process-wide
    (``open3d.utility.set_max_threads``); it is restored afterwards (no limit when it was the default).
    """
    o3d = open3d()
    with _THREADS_LOCK:
        before = int(o3d.utility.get_max_threads())
        o3d.utility.set_max_threads(1)
        try:
            yield
        finally:  # 0: Open3D's automatic default (one thread per core this process may use)
            o3d.utility.set_max_threads(0 if before >= len(os.sched_getaffinity(0)) else before)
