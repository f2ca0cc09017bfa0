"""Reconstructed scans keep their label (issue 12, part 5): the closed bottom and the seen-directions record.

Real scans: the TurboSquid red coffee mug simulated on the turntable (15 scans of 160 px, 0.5 mm
noise, 1 % outliers, the table cut 3 mm above the plane) and reconstructed with the known steps.
Measured here: without ``close_bottom`` about 215 boundary edges lie within 1 cm of the table plane
(the open bottom, sagging up to 5 mm into the table); with it none do, nothing lies below the plane,
and the only boundary edges left are at the rim (about 35).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from trimesh.grouping import group_rows

from viewvote import ViewSphere
from viewvote.cli.main import main
from viewvote.errors import ModelLoadError, SettingsError
from viewvote.reconstruct import (
    ReconstructSettings,
    ScanSettings,
    SeenDirections,
    bottom_cap,
    find_seen,
    footprint_mask,
    read_seen,
    reconstruct_scans,
    seen_path,
    seen_polar_range,
    seen_sphere,
    simulate_scans,
    write_seen,
)

try:
    import open3d  # noqa: F401
except (ImportError, OSError) as exc:  # pragma: no cover - the test extra installs it
    pytest.fail(f"the reconstruct extra is missing: pip install -e '.[reconstruct]' ({exc})", pytrace=False)

BAND_M = 0.01
"""The band above the table plane where the open bottom's boundary lies (the mug is 13 cm tall)."""


def _low_boundary_edges(mesh, band: float = BAND_M) -> int:
    """Boundary edges (used by one face) of an upright reconstruction whose both ends lie below ``band`` (metres)."""
    edges = mesh.edges_sorted
    boundary = edges[group_rows(edges, require_count=1)]
    return int((mesh.vertices[boundary, 2].max(axis=1) <= band).sum()) if len(boundary) else 0


@pytest.fixture(scope="module")
def mug_scans(mug, renderer):
    settings = ScanSettings(size=160, noise=0.0005, outliers=0.01, table_offset=(0.01, -0.005), seed=1)
    return simulate_scans(mug, settings, renderer=renderer)


@pytest.fixture(scope="module")
def mug_open(mug_scans):
    return reconstruct_scans(list(mug_scans), ReconstructSettings(turntable_step_deg=24.0, close_bottom=False))


@pytest.fixture(scope="module")
def mug_closed(mug_scans, mug_open, tmp_path_factory):
    """The same registration, the bottom closed, written to a file (with its seen-directions sidecar)."""
    out = tmp_path_factory.mktemp("closed") / "mug_scan.ply"
    settings = ReconstructSettings(turntable_step_deg=24.0)  # close_bottom is the default
    return reconstruct_scans(list(mug_scans), settings, output=out, registration=mug_open.registration)


def test_closed_bottom_leaves_no_open_edge_where_the_table_was(mug_open, mug_closed):
    assert ReconstructSettings().close_bottom
    assert mug_open.report.bottom is None and mug_open.report.settings["close_bottom"] is False
    assert _low_boundary_edges(mug_open.mesh) > 100  # the bottom no scan saw stays open
    assert mug_open.mesh.vertices[:, 2].min() < -0.002  # and the trimmed membrane sags into the table
    assert _low_boundary_edges(mug_closed.mesh) == 0
    assert mug_closed.mesh.vertices[:, 2].min() >= 0.0  # nothing below the table plane
    bottom = mug_closed.report.bottom
    assert bottom["points"] > 500 and 0.003 < bottom["area_m2"] < 0.007  # the mug's base: about 8 cm across
    # the rest of the surface is the same: same height, about the same extent
    assert mug_closed.mesh.bounds[1, 2] == pytest.approx(mug_open.mesh.bounds[1, 2], abs=0.002)
    assert np.allclose(mug_closed.mesh.extents[:2], mug_open.mesh.extents[:2], atol=0.005)
    assert "bottom closed on the table plane" in mug_closed.report.text()


def test_footprint_fills_a_ring_but_keeps_separate_feet_apart():
    angles = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    ring = 0.04 * np.stack([np.cos(angles), np.sin(angles)], 1)
    mask, _ = footprint_mask(ring, 0.002)
    assert mask.sum() * 0.002**2 == pytest.approx(math.pi * 0.04**2, rel=0.1)  # the disc, filled
    feet = np.vstack([c + 0.005 * np.random.default_rng(0).random((50, 2)) for c in ((0, 0), (0.1, 0), (0, 0.1), (0.1, 0.1))])
    mask, _ = footprint_mask(feet, 0.002)
    assert mask.sum() * 0.002**2 < 4 * 0.01**2  # four small feet, nothing between them
    frame = np.eye(4)
    high = np.c_[ring, np.full(len(ring), 0.05)]
    assert bottom_cap(high, np.zeros((len(high), 3), np.uint8), frame, 0.002) is None  # nothing near the plane


def test_seen_directions_round_trip_through_the_file(mug_closed, tmp_path):
    record = mug_closed.seen
    assert isinstance(record, SeenDirections) and len(record.directions) == 15 and record.turntable
    # a turntable camera 30 deg above the table: polar angle 60 deg all round, every 24 deg
    assert np.allclose(record.polar_deg, 60.0, atol=2.0)
    assert record.max_azimuth_gap_deg() == pytest.approx(24.0, abs=1.0) and record.all_round()
    mesh_file = Path(mug_closed.report.output)
    sidecar = seen_path(mesh_file)
    assert sidecar.name == "mug_scan.seen.json" and mug_closed.report.seen_output == str(sidecar)
    assert read_seen(sidecar) == record
    assert find_seen(mesh_file) == (sidecar, record) and find_seen([str(mesh_file)]) == (sidecar, record)
    assert SeenDirections.from_dict(json.loads(json.dumps(record.to_dict()))) == record
    again = write_seen(record, tmp_path / "copy.seen.json")
    assert read_seen(again) == record
    assert mug_closed.report.to_dict()["seen"] == record.to_dict()


def test_seen_directions_refuse_bad_records(tmp_path):
    assert find_seen(tmp_path / "no_sidecar.ply") is None and find_seen(["a.obj", "b.obj"]) is None
    bad = tmp_path / "bad.seen.json"
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ModelLoadError, match=r"bad\.seen\.json"):
        read_seen(bad)
    bad.write_text(json.dumps({"format": "viewvote-seen-directions/1", "directions": [[1, 1, 1]], "center_m": [0, 0, 0]}))
    with pytest.raises(ModelLoadError, match="unit vectors"):
        read_seen(bad)
    with pytest.raises(SettingsError):
        SeenDirections(())


def _ring(polar_deg: float, n: int = 15) -> SeenDirections:
    p = math.radians(polar_deg)
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return SeenDirections(
        tuple(map(tuple, np.stack([math.sin(p) * np.cos(a), math.sin(p) * np.sin(a), np.full(n, math.cos(p))], 1)))
    )


def test_seen_sphere_keeps_the_rings_the_scans_support():
    sphere = ViewSphere(azimuth_step=30)  # 12 x 7 = 84 views
    above = _ring(60.0)
    assert seen_polar_range(above, 30.0) == pytest.approx((0.0, 90.0))
    restricted = seen_sphere(above, sphere)  # default margin 30 deg
    assert restricted.polars == [0.0, 30.0, 60.0, 90.0] and len(restricted) == 48 and restricted.azimuths == sphere.azimuths
    assert seen_sphere(above, sphere, 60.0).polars == [0.0, 30.0, 60.0, 90.0, 120.0]
    assert seen_sphere(_ring(120.0), sphere, 30.0).polars == [90.0, 120.0, 150.0, 180.0]  # cameras below: the top unseen
    assert seen_sphere(_ring(90.0), sphere, 0.0).polars == sphere.polars  # the equator sees every normal
    # cameras on one side only: their own polar range, widened by the margin
    one_side = SeenDirections(((math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))),))
    assert not one_side.all_round() and seen_polar_range(one_side, 30.0) == pytest.approx((30.0, 90.0))
    # ... unless they turned on a table: a symmetric object registered to one azimuth was still seen all round
    turned = SeenDirections(one_side.directions, turntable=True)
    assert turned.all_round() and seen_polar_range(turned, 30.0) == pytest.approx((0.0, 90.0))
    fibonacci = seen_sphere(above, ViewSphere(layout="fibonacci", n_views=400))
    assert (fibonacci.min_polar, fibonacci.max_polar) == (0.0, 90.0) and fibonacci.n_views == 200  # half the sphere's area
    with pytest.raises(SettingsError):
        seen_polar_range(above, -1.0)


def test_classify_uses_the_seen_views_of_a_reconstruction(mug_closed, tmp_path, capsys):
    mesh_file = mug_closed.report.output
    sphere = ["--azimuth-step", "90", "--polar-step", "45", "--runtime", "torch", "-q", "--json"]  # 4 x 5 = 20 views
    assert main(["classify", mesh_file, *sphere]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out[out.index("{") :])
    assert result["n_views"] == 12 and result["views"]["max_polar"] == 90.0  # polar 0, 45, 90: what the scans support
    assert "mug_scan.seen.json: the scans saw this model from polar 60-6" in err and "classifying 12 of 20 views" in err
    assert main(["classify", mesh_file, *sphere, "--all-views"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out[out.index("{") :])["n_views"] == 20 and "scans saw" not in err
    assert main(["classify", mesh_file, *sphere, "--up", "y"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out[out.index("{") :])["n_views"] == 20 and "not used" in err
