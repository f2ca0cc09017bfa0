"""Turntable scans: a scanner simulator, and reconstruction of one coloured mesh from the scans.

The simulator (:mod:`.simulate`) needs only numpy and the viewvote renderer; the reconstruction
(:mod:`.register`, :mod:`.surface`, :mod:`.pipeline`) needs Open3D (``pip install 'viewvote[reconstruct]'``),
imported lazily: without it, :func:`reconstruct` raises a one-line :class:`ReconstructionError`.
The filters (:mod:`.filter`) are numpy + scipy.

    from viewvote.reconstruct import ScanSettings, simulate_scans, write_scans, reconstruct
    scans = simulate_scans("mug.obj", ScanSettings(n_scans=15, noise=0.0005))
    write_scans(scans, "scans/")
    mesh, report = reconstruct("scans/", turntable_step_deg=24, output="mug_scan.ply")
    print(report.text())
"""

from .filter import consistent_masks, cross_scan_support, radius_inliers, statistical_inliers, voxel_fuse
from .pipeline import (
                       METHODS,
                       Reconstruction,
                       ReconstructionNoteWarning,
                       ReconstructionReport,
                       StageCounts,
                       check_scan,
                       format_incomplete,
                       incomplete_scan_experiment,
                       reconstruct,
                       reconstruct_files,
                       reconstruct_scans,
                       simulate_scans_to_dir,
)
from .register import (
                       PairResult,
                       ReconstructionError,
                       Registration,
                       RegistrationError,
                       ScanError,
                       estimate_table_axis,
                       fit_table_axis,
                       register_scans,
                       screw_axis,
                       table_frame,
                       turntable_poses,
)
from .simulate import (
                       Intrinsics,
                       Scan,
                       ScanSet,
                       ScanSettings,
                       back_project,
                       ground_truth_mesh,
                       read_calibration,
                       read_scans,
                       simulate_scans,
                       write_scans,
)
from .surface import ball_pivot_mesh, cloud_to_model, estimate_normals, mesh_to_model, poisson_mesh, transfer_colors, write_mesh

__all__ = [
    "METHODS", "Intrinsics", "PairResult", "Reconstruction", "ReconstructionError", "ReconstructionNoteWarning",
    "ReconstructionReport", "Registration", "RegistrationError", "Scan", "ScanError", "ScanSet", "ScanSettings", "StageCounts",
    "back_project", "ball_pivot_mesh", "check_scan", "cloud_to_model", "consistent_masks", "cross_scan_support",
    "estimate_normals", "estimate_table_axis", "fit_table_axis", "format_incomplete", "ground_truth_mesh",
    "incomplete_scan_experiment", "mesh_to_model", "poisson_mesh", "radius_inliers", "read_calibration", "read_scans",
    "reconstruct", "reconstruct_files", "reconstruct_scans", "register_scans", "screw_axis", "simulate_scans",
    "simulate_scans_to_dir", "statistical_inliers", "table_frame", "transfer_colors", "turntable_poses", "voxel_fuse",
    "write_mesh", "write_scans",
]
