"""Fuzz viewvote's point-cloud readers (PCD ascii/binary, XYZ/TXT/PTS columns, NPY, PLY without faces).

The first byte of an input picks the file type, the rest is the file. Property: :func:`load_model`
returns a valid model or raises a one-line ViewvoteError naming the file (``tests/fuzzing.py``).

    python fuzz/fuzz_pointcloud.py CORPUS_DIR [libFuzzer flags]     (or: python fuzz/run.py --target pointcloud)
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harness

FORMATS = (".pcd", ".xyz", ".pts", ".txt", ".npy", ".ply")


def check(data: bytes) -> None:
    """Write ``data[1:]`` as a point cloud of the type ``data[0]`` picks; load it; enforce the property."""
    if not data:
        return
    from fuzzing import check_cloud, check_model, run_property, write_input

    from viewvote.model.model3d import load_model
    from viewvote.model.pointcloud import read_point_cloud

    _harness.warm_up("pointcloud", check)
    suffix, content = _harness.pick(data, FORMATS)
    path = write_input(_harness.work_dir(), f"cloud{suffix}", content)
    cloud = run_property(
        f"read_point_cloud {path.name}",
        lambda: read_point_cloud(path),
        name=path.name,
        n_bytes=len(content),
        guarded=_harness.GUARDED,
    )
    if cloud is not None:
        check_cloud(cloud)
    model = run_property(
        f"load_model {path.name}",
        lambda: load_model(path, max_points=5000),
        name=path.name,
        n_bytes=len(content),
        guarded=_harness.GUARDED,
    )
    if model is not None:
        check_model(model)


def main() -> None:
    _harness.main("pointcloud", check, ["viewvote.model", "trimesh"])


if __name__ == "__main__":
    main()
