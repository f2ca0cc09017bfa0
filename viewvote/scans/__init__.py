"""Depth scans and their primitives, shared by :mod:`viewvote.reconstruct` and :mod:`viewvote.scene`.

- :mod:`.scan`: :class:`Scan` (points in the camera frame, a pose), :class:`Intrinsics`, back-projection.
- :mod:`.scan_io`: reading and writing scan folders (PLY clouds, depth images, calibration).
- :mod:`.register`: turntable-aware registration of scans (:func:`register_scans`), with
  :mod:`.turntable` (the table's axis and poses) and :mod:`.settings` (:class:`RegistrationSettings`).
- :mod:`.filter`: point filters (statistical and radius outliers, cross-scan support, voxel fusion).
- :mod:`.simulate`: scans of a model simulated with the renderer's depth (:func:`simulate_scans`).
- :mod:`.o3d`: Open3D, imported lazily (the ``reconstruct`` extra).
- :mod:`.errors`: the errors of bad scans and failed registrations.
"""

from __future__ import annotations

from .errors import MissingOpen3DError, ReconstructionError, RegistrationError, ScanError
from .filter import consistent_masks, cross_scan_support, radius_inliers, statistical_inliers, voxel_fuse
from .register import PairResult, Registration, register_scans
from .scan import Intrinsics, Scan, back_project
from .scan_io import read_calibration, read_scans, write_scans
from .settings import RegistrationSettings
from .simulate import ScanSet, ScanSettings, ground_truth_mesh, simulate_scans
from .turntable import estimate_table_axis, fit_table_axis, screw_axis, table_frame, turntable_poses

__all__ = [
    "Intrinsics",
    "MissingOpen3DError",
    "PairResult",
    "ReconstructionError",
    "Registration",
    "RegistrationError",
    "RegistrationSettings",
    "Scan",
    "ScanError",
    "ScanSet",
    "ScanSettings",
    "back_project",
    "consistent_masks",
    "cross_scan_support",
    "estimate_table_axis",
    "fit_table_axis",
    "ground_truth_mesh",
    "radius_inliers",
    "read_calibration",
    "read_scans",
    "register_scans",
    "screw_axis",
    "simulate_scans",
    "statistical_inliers",
    "table_frame",
    "turntable_poses",
    "voxel_fuse",
    "write_scans",
]
