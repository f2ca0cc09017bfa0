"""Fuzzing the point-cloud readers: mutations of real clouds (the bundled scan's points, colours and normals).

Every input loads as a valid cloud or raises a one-line ModelLoadError naming the file, within
time and memory bounds (``tests/fuzzing.py``); the same ``check`` runs under atheris in ``fuzz/``.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from fuzzing import FUZZ, fuzz_settings, harness, mutate, mutations, seeds
from hypothesis import given
from hypothesis import strategies as st

from viewvote import ModelLoadError
from viewvote.model.pointcloud import read_point_cloud

H = harness("pointcloud")
SEEDS = seeds("pointcloud")
PCD_WORDS = (b"POINTS", b"COUNT", b"SIZE", b"TYPE", b"FIELDS", b"DATA", b"binary", b"ascii", b"binary_compressed", b"rgb", b"x")


def _real_cloud(frypan_path, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.load(frypan_path, process=False)
    pick = np.random.default_rng(1).choice(len(mesh.vertices), n, replace=False)
    colors = mesh.visual.to_color().vertex_colors[pick]
    return np.asarray(mesh.vertices)[pick], np.asarray(colors, np.uint8)


@fuzz_settings(400)
@given(seed=st.sampled_from(sorted(SEEDS)), ops=mutations(PCD_WORDS))
def test_mutated_real_clouds_load_or_fail_cleanly(seed, ops):
    data = SEEDS[seed]
    H.check(data[:1] + mutate(data[1:], ops))


@fuzz_settings(60)
@given(
    seed=st.sampled_from([s for s in SEEDS if s.startswith("pcd")]),
    key=st.sampled_from([b"POINTS", b"WIDTH", b"COUNT", b"SIZE"]),
    value=st.sampled_from(
        (b"0", b"-1", b"1000000000000", b"99999999999999999999", b"1 1 1 100000000", b"4 4 4 0 4 4 4", b"1e3", b"")
    ),
)
def test_pcd_header_counts_are_checked_against_the_file_size(seed, key, value):
    data = SEEDS[seed]
    lines = data[1:].split(b"\n")
    lines = [key + b" " + value if line.startswith(key + b" ") else line for line in lines]
    H.check(data[:1] + b"\n".join(lines))


@pytest.mark.parametrize(
    "shape", ["(1000000000000, 3)", "(100000000, 100000000)", "(-1, 3)", "(3,)", "()", "(0, 3)", "(5, 0)", "(2, 3, 4)"]
)
def test_npy_header_shapes_never_allocate_what_the_file_lacks(tmp_path, shape):
    buf = io.BytesIO()
    np.save(buf, np.ones((5, 3), np.float32))
    raw = buf.getvalue()
    header_end = raw.index(b"\n") + 1
    header = raw[:header_end].replace(b"(5, 3)", shape.encode())
    header = header[: header_end - 1].ljust(header_end - 1) + b"\n" if len(header) <= header_end else header
    H.check(bytes([H.FORMATS.index(".npy")]) + header + raw[header_end:])


def test_a_claimed_trillion_points_is_refused_without_allocating(tmp_path, frypan_path):
    points, colors = _real_cloud(frypan_path)
    table = np.hstack([points, colors[:, :3]]).astype(np.float32)
    header = "VERSION 0.7\nFIELDS x y z r g b\nSIZE 4 4 4 4 4 4\nTYPE F F F F F F\nCOUNT 1 1 1 1 1 1\nPOINTS {}\nDATA binary\n"
    path = tmp_path / "scan.pcd"
    path.write_bytes(header.format(len(table)).encode() + table.tobytes())
    assert len(read_point_cloud(path)) == len(table)
    path.write_bytes(header.format(10**12).encode() + table.tobytes())
    with pytest.raises(ModelLoadError, match=r"scan\.pcd: PCD header declares 1000000000000 points"):
        read_point_cloud(path)
    H.check(bytes([H.FORMATS.index(".pcd")]) + path.read_bytes())


@fuzz_settings(60)
@given(
    token=st.integers(0, 10_000),
    value=st.sampled_from(
        (b"nan", b"inf", b"-inf", b"1e39", b"-1e309", b"3.4e38", b"1e-320", b"0x1p3", b"1,5", b"\x00", b"\xff\xfe", "é".encode())
    ),
)
def test_nan_inf_and_odd_numbers_in_text_clouds(frypan_path, tmp_path_factory, token, value):
    from fuzzing import replace_token

    for name in ("xyz_rgb", "xyz_normals", "pts", "pcd_ascii", "ply_ascii"):
        data = SEEDS[name]
        H.check(data[:1] + replace_token(data[1:], token, value))


def test_real_scan_clouds_still_load_unchanged(frypan_path, tmp_path):
    points, colors = _real_cloud(frypan_path)
    path = tmp_path / "scan.xyz"
    np.savetxt(path, np.hstack([points, colors[:, :3]]), fmt="%.6f")
    cloud = read_point_cloud(path)
    np.testing.assert_allclose(cloud.points, points, atol=1e-5)
    np.testing.assert_array_equal(cloud.colors[:, :3], colors[:, :3])
    for seed in SEEDS.values():
        H.check(seed)
    assert (FUZZ / "corpus" / "pointcloud").is_dir()
