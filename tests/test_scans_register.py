"""Registration of turntable scans with unknown table angles: seeded, and the same bits every time.

Real data: simulated turntable scans of the real textured mug (15 scans, 200 px depth, 0.5 mm noise,
1 % outliers, the table angles jittered by 2 deg and not given to the registration). The same scans and
settings must give the same poses bit for bit -- twice in one process, in two processes at once, and
in this process against those -- and the same mesh file. Before the registration ran Open3D on one
thread, its RANSAC and ICP gave other poses from run to run on this 2-core machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from processes import communicate_all

from viewvote.reconstruct import ReconstructSettings, reconstruct_files
from viewvote.scans import RegistrationSettings, ScanSettings, read_scans, register_scans, simulate_scans, write_scans

BIN = Path(sys.executable).parent
UNKNOWN_ANGLES = {"turntable (unknown angles)": True, "global (unknown angles)": False}
"""Registration mode -> ``RegistrationSettings.turntable``: the two ways scans of unknown angles are registered."""


@pytest.fixture(scope="module")
def scan_folder(mug, renderer, tmp_path_factory) -> Path:
    """The mug's jittered turntable scans written as a scan folder (``scan_000.ply`` ..., ``poses.json``)."""
    settings = ScanSettings(size=200, noise=0.0005, outliers=0.01, table_offset=(0.01, -0.005), angle_jitter=2.0, seed=2)
    folder = tmp_path_factory.mktemp("mug_scans")
    write_scans(simulate_scans(mug, settings, renderer=renderer), folder)
    return folder


def _pair_fields(registration) -> list[tuple]:
    return [(p.source, p.target, p.kind, p.method, p.accepted, p.fitness, p.rmse) for p in registration.pairs]


def test_unknown_angle_registration_gives_the_same_bits_twice_in_one_run(scan_folder) -> None:
    import open3d as o3d

    scans = read_scans(scan_folder)
    threads = o3d.utility.get_max_threads()
    for mode, turntable in UNKNOWN_ANGLES.items():
        settings = RegistrationSettings(turntable=turntable)
        assert settings.table_angles(len(scans)) is None
        first, second = register_scans(scans, settings), register_scans(scans, settings)
        assert first.mode == second.mode == mode
        assert len(first.poses) == len(scans)
        for a, b in zip(first.poses, second.poses, strict=True):
            assert np.array_equal(a, b), mode  # bit for bit
        for a, b in zip(first.pairs, second.pairs, strict=True):
            assert np.array_equal(a.transformation, b.transformation) and np.array_equal(a.information, b.information)
        assert _pair_fields(first) == _pair_fields(second)
        assert all(p.fitness >= settings.min_fitness for p in first.pairs if p.kind == "odometry")
    assert o3d.utility.get_max_threads() == threads  # Open3D's thread limit is given back


def test_unknown_angle_reconstruction_gives_the_same_poses_and_mesh_in_two_processes(scan_folder, tmp_path) -> None:
    def command(name: str) -> list[str]:
        out = tmp_path / name
        return [str(BIN / "viewvote"), "reconstruct", str(scan_folder), "-o", f"{out}.ply", "--report", f"{out}.json"]

    procs = [subprocess.Popen(command(name), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name in "ab"]
    outputs = communicate_all(procs, timeout=600)  # both at once: they compete for the cores, as a study's workers do
    assert [proc.returncode for proc in procs] == [0, 0], [err for _, err in outputs]
    reconstruct_files([scan_folder], tmp_path / "c.ply", ReconstructSettings(), report_path=tmp_path / "c.json")

    reports = [json.loads((tmp_path / f"{name}.json").read_text()) for name in "abc"]
    assert {r["mode"] for r in reports} == {"turntable (unknown angles)"}
    assert reports[0]["poses"] == reports[1]["poses"] == reports[2]["poses"]  # floats written exactly (repr)
    assert reports[0]["pairs"] == reports[1]["pairs"] == reports[2]["pairs"]
    meshes = [(tmp_path / f"{name}.ply").read_bytes() for name in "abc"]
    assert meshes[0] == meshes[1] == meshes[2] and len(meshes[0]) > 100_000
