"""Scan folders in, mesh and report files out: the file-level API behind ``viewvote simulate-scans`` and ``reconstruct``.

:func:`simulate_scans_to_dir` simulates turntable scans of a mesh file and writes them as a scan
folder (one PLY per scan and ``poses.json``, :func:`~viewvote.scans.scan_io.write_scans`);
:func:`reconstruct_files` reconstructs scan files (or one such folder) into a mesh file, optionally
with the table calibration of a scan folder and the report as JSON. Both return what the command
prints; nothing is written unless the work succeeded.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from .._files import write_json_atomic
from ..errors import SettingsError
from ..scans.errors import ScanError
from ..scans.scan_io import read_calibration, write_scans
from ..scans.simulate import ScanSettings, simulate_scans
from ..settings import ProgressCallback
from .pipeline import reconstruct_scans
from .report import ReconstructionReport
from .settings import ReconstructSettings, as_reconstruct_settings


def simulate_scans_to_dir(
    mesh_path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    settings: ScanSettings | None = None,
) -> str:
    """Simulate turntable scans of a mesh file and write them to ``out_dir``; returns the printable summary.

    Parameters
    ----------
    mesh_path : path or paths
        The mesh file (or its parts), loaded with ``settings.up``.
    out_dir : path
        The scan folder (created): ``scan_000.ply`` ... and ``poses.json``.
    settings : ScanSettings, optional

    Raises
    ------
    ScanError
        No scan saw the object (all empty).
    """
    settings = settings or ScanSettings()
    t = time.perf_counter()
    scan_set = simulate_scans(mesh_path, settings)
    empty = [s.name for s in scan_set if len(s) == 0]
    if len(empty) == len(scan_set):
        raise ScanError(
            f"{mesh_path}: no scan saw the object (camera elevation {settings.elevation:g} deg, table cut "
            f"{settings.table_cut:g} m)"
        )
    paths = write_scans(scan_set, out_dir)
    sizes = [len(s) for s in scan_set]
    return (
        f"wrote {len(paths)} scans to {out_dir} ({min(sizes)}..{max(sizes)} points each, {settings.size} px depth, "
        f"elevation {settings.elevation:g} deg, step {settings.step:g} deg, noise {settings.noise * 1000:g} mm, "
        f"outliers {settings.outliers:.1%}) and {Path(out_dir) / 'poses.json'} in {time.perf_counter() - t:.1f} s"
    )


def reconstruct_files(
    scan_paths: Sequence[str | os.PathLike[str]],
    output: str | os.PathLike[str],
    settings: ReconstructSettings | None = None,
    *,
    calibration: str | os.PathLike[str] | None = None,
    report_path: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
) -> ReconstructionReport:
    """Scan files (or one folder) -> mesh file; returns the report (``.text()`` prints it).

    Parameters
    ----------
    scan_paths : paths
        Point-cloud files in table order, or one scan folder (:func:`simulate_scans_to_dir`).
    output : path
        The mesh (.ply or .obj), written only on success.
    settings : ReconstructSettings, optional
    calibration : path, optional
        A scan folder (or its ``poses.json``) whose ``calibration`` gives the table axis in the
        camera frame (it replaces ``settings.table_axis`` and ``table_point``).
    report_path : path, optional
        Also write the report as JSON.
    progress : callable, optional
        ``progress(stage, done, total)``.
    """
    chosen = as_reconstruct_settings(settings)
    if calibration is not None:
        folder = Path(calibration)
        folder = folder.parent if folder.is_file() else folder
        cal = read_calibration(folder)
        if not cal:
            raise SettingsError(f"{calibration}: holds no table calibration (poses.json with 'calibration')")
        chosen = chosen.with_changes(**cal)
    paths = list(scan_paths)
    scans = paths[0] if len(paths) == 1 and Path(paths[0]).is_dir() else paths
    result = reconstruct_scans(scans, chosen, output=output, progress=progress)
    if report_path is not None:
        write_json_atomic(report_path, result.report.to_dict())
    return result.report
