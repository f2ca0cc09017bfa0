"""Turntable scans: a scanner simulator, and reconstruction of one coloured mesh from the scans.

The data flow, one module per stage:

* :mod:`~viewvote.scans.scan` -- :class:`Scan` (coloured points in a camera frame), intrinsics, back-projection;
* :mod:`~viewvote.scans.simulate` -- :class:`ScanSettings` -> :func:`simulate_scans` -> :class:`ScanSet` (numpy and the renderer);
* :mod:`~viewvote.scans.scan_io` -- scan folders (one PLY per scan + ``poses.json``): :func:`write_scans`, :func:`read_scans`;
* :mod:`.settings` -- :class:`ReconstructSettings` (and its part :class:`RegistrationSettings`);
* :mod:`~viewvote.scans.filter` -- per-scan and cross-scan outlier filters, voxel fusion (numpy + scipy);
* :mod:`~viewvote.scans.turntable` -- table axis and turn geometry;
  :mod:`~viewvote.scans.register` -- :func:`register_scans` (Open3D);
* :mod:`.surface` -- normals, Poisson / ball pivoting, mesh files, Model3D conversion (Open3D);
* :mod:`.bottom` -- :func:`bottom_cap`: the footprint on the table plane that closes the unseen bottom;
* :mod:`.seen` -- :class:`SeenDirections`: where the scans saw the object from (``<mesh>.seen.json``),
  and :func:`seen_sphere`, the view sphere restricted to it (``viewvote classify`` uses it);
* :mod:`.pipeline` -- :func:`reconstruct_scans`: scans -> :class:`Reconstruction` (mesh, cloud, poses, report);
  :mod:`.report` -- :class:`ReconstructionReport` (what it did, printable and JSON);
* :mod:`.files` -- the file-level API of ``viewvote simulate-scans`` and ``viewvote reconstruct``;
* :mod:`.quality` -- Chamfer distance, F-score and pose errors against the ground truth.

Open3D (``pip install 'viewvote[reconstruct]'``) is imported lazily: without it,
:func:`reconstruct_scans` raises a one-line :class:`MissingOpen3DError` (a :class:`ReconstructionError`).

    from viewvote.reconstruct import ReconstructSettings, ScanSettings, simulate_scans, write_scans, reconstruct
    scans = simulate_scans("mug.obj", ScanSettings(n_scans=15, noise=0.0005))
    write_scans(scans, "scans/")
    mesh, report = reconstruct("scans/", ReconstructSettings(turntable_step_deg=24), output="mug_scan.ply")
    print(report.text())
"""

from ..scans import (
    Intrinsics,
    MissingOpen3DError,
    PairResult,
    ReconstructionError,
    Registration,
    RegistrationError,
    RegistrationSettings,
    Scan,
    ScanError,
    ScanSet,
    ScanSettings,
    back_project,
    consistent_masks,
    cross_scan_support,
    estimate_table_axis,
    fit_table_axis,
    ground_truth_mesh,
    radius_inliers,
    read_calibration,
    read_scans,
    register_scans,
    screw_axis,
    simulate_scans,
    statistical_inliers,
    table_frame,
    turntable_poses,
    voxel_fuse,
    write_scans,
)
from .bottom import BottomCap, bottom_cap, footprint_mask
from .files import reconstruct_files, simulate_scans_to_dir
from .pipeline import (
    FusedCloud,
    Reconstruction,
    ReconstructionNoteWarning,
    check_scan,
    reconstruct,
    reconstruct_scans,
)
from .report import ReconstructionReport, StageCounts
from .seen import SeenDirections, find_seen, read_seen, seen_path, seen_polar_range, seen_sphere, write_seen
from .settings import METHODS, ORIENTATIONS, ReconstructSettings
from .surface import ball_pivot_mesh, cloud_to_model, estimate_normals, mesh_to_model, poisson_mesh, transfer_colors, write_mesh

__all__ = [
    "METHODS",
    "ORIENTATIONS",
    "BottomCap",
    "FusedCloud",
    "Intrinsics",
    "MissingOpen3DError",
    "PairResult",
    "ReconstructSettings",
    "Reconstruction",
    "ReconstructionError",
    "ReconstructionNoteWarning",
    "ReconstructionReport",
    "Registration",
    "RegistrationError",
    "RegistrationSettings",
    "Scan",
    "ScanError",
    "ScanSet",
    "ScanSettings",
    "SeenDirections",
    "StageCounts",
    "back_project",
    "ball_pivot_mesh",
    "bottom_cap",
    "check_scan",
    "cloud_to_model",
    "consistent_masks",
    "cross_scan_support",
    "estimate_normals",
    "estimate_table_axis",
    "find_seen",
    "fit_table_axis",
    "footprint_mask",
    "ground_truth_mesh",
    "mesh_to_model",
    "poisson_mesh",
    "radius_inliers",
    "read_calibration",
    "read_scans",
    "read_seen",
    "reconstruct",
    "reconstruct_files",
    "reconstruct_scans",
    "register_scans",
    "screw_axis",
    "seen_path",
    "seen_polar_range",
    "seen_sphere",
    "simulate_scans",
    "simulate_scans_to_dir",
    "statistical_inliers",
    "table_frame",
    "transfer_colors",
    "turntable_poses",
    "voxel_fuse",
    "write_mesh",
    "write_scans",
    "write_seen",
]
