"""Fuzz the upload checks of the web app: zip extraction (``safe_extract``, ``model_files_in``) and telling types by content.

The first byte picks what the rest is: ``.zip`` (an uploaded archive: extracted under small limits,
then its model found) or ``.bin`` (a single uploaded file: its type sniffed, then placed).
Property: a list of regular files inside the upload folder, or an :class:`UploadError` with a
one-line message; never another exception, a hang or a blow-up; a file outside the folder never.

    python fuzz/fuzz_uploads.py CORPUS_DIR [libFuzzer flags]     (or: python fuzz/run.py --target uploads)
"""

from __future__ import annotations

import stat
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harness

FORMATS = (".zip", ".bin")


def _extract(path: Path, dest: Path) -> list[Path]:
    from fuzzing import PropertyViolation

    from viewvote.app.uploads import MiB, UploadLimits, model_files_in, safe_extract

    limits = UploadLimits(max_upload_bytes=4 * MiB, max_zip_files=64, max_unzipped_bytes=16 * MiB, max_compression_ratio=200.0)
    files = safe_extract(path, dest, limits)
    root = dest.resolve()
    for f in files:
        mode = f.lstat().st_mode
        if not f.resolve().is_relative_to(root) or not stat.S_ISREG(mode):
            raise PropertyViolation(f"extracted {f} is outside {root} or not a regular file")
    outside = [p for p in dest.parent.iterdir() if p.name not in (dest.name, path.name)]
    if outside:
        raise PropertyViolation(f"extraction wrote beside the upload folder: {outside}")
    return model_files_in(files, dest)


def _single(path: Path) -> str | None:
    from fuzzing import PropertyViolation

    from viewvote.app.uploads import content_matches_suffix, place_single_model, sniff_image, sniff_model
    from viewvote.model.model3d import SUFFIXES

    suffix = sniff_model(path)
    if suffix is not None and suffix not in SUFFIXES:
        raise PropertyViolation(f"sniff_model gave {suffix!r}")
    sniff_image(path)
    for named in (".obj", ".gltf", ".xyz", ".txt", ".pcd", ".stl"):
        content_matches_suffix(path.with_suffix(named) if path.with_suffix(named).exists() else path)
    if suffix is not None:
        placed = place_single_model(path, path.parent / "placed", "client\x00name/../../x.obj")
        if placed.suffix != suffix or placed.parent != path.parent / "placed":
            raise PropertyViolation(f"placed as {placed}")
    return suffix


def check(data: bytes) -> None:
    """Treat ``data[1:]`` as an uploaded zip or file; enforce the property."""
    if not data:
        return
    from fuzzing import run_property, write_input

    _harness.warm_up("uploads", check)
    suffix, content = _harness.pick(data, FORMATS)
    folder = _harness.fresh_folder("upload")
    path = write_input(folder, f"upload{suffix}", content)
    if suffix == ".zip":
        run_property(
            "safe_extract",
            lambda: _extract(path, folder / "files"),
            name=None,
            n_bytes=len(content) + (16 << 20),
            guarded=_harness.GUARDED,
        )
    else:
        run_property("sniff_model", lambda: _single(path), name=None, n_bytes=len(content), guarded=_harness.GUARDED)


def main() -> None:
    _harness.main("uploads", check, ["viewvote.app.uploads", "zipfile"])


if __name__ == "__main__":
    main()
