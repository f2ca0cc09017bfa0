"""Atomic writes: an array streamed into an .npz a block of rows at a time."""

from __future__ import annotations

import resource

import numpy as np
import pytest

from viewvote._files import FileWriteError, NpzRowWriter, ensure_writable_folder, write_bytes_atomic, write_npz_atomic


def test_rows_streamed_into_an_npz_read_back_as_one_array(tmp_path):
    array = np.random.default_rng(0).integers(0, 256, (50, 6, 6, 3), dtype=np.uint8)
    path = tmp_path / "thumbs.npz"
    with NpzRowWriter(path, "thumbnails", array.shape, np.uint8) as writer:
        for start in range(0, 50, 8):
            writer.append(array[start : start + 8])
            assert not path.exists()  # nothing appears before the last row
    with np.load(path) as z:
        assert list(z) == ["thumbnails"]
        np.testing.assert_array_equal(z["thumbnails"], array)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thumbs.npz"]


def test_an_incomplete_or_failed_stream_leaves_no_file(tmp_path):
    path = tmp_path / "thumbs.npz"
    writer = NpzRowWriter(path, "thumbnails", (10, 2), np.float32)
    writer.append(np.ones((4, 2)))
    assert writer.close() is False and not path.exists()
    with pytest.raises(ValueError, match=r"do not fit"), NpzRowWriter(path, "x", (3, 2), np.float32) as w:
        w.append(np.ones((4, 2)))
    with pytest.raises(RuntimeError), NpzRowWriter(path, "x", (3, 2), np.float32) as w:
        w.append(np.ones((3, 2)))
        raise RuntimeError("the run stopped")
    assert list(tmp_path.iterdir()) == []  # no temporary file either


def test_a_write_that_fails_names_its_file_and_leaves_nothing(tmp_path):
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    with pytest.raises(FileWriteError, match=rf"^cannot write {blocker}/x.json: {blocker} is a file, not a folder$") as caught:
        write_bytes_atomic(blocker / "x.json", b"{}")
    assert isinstance(caught.value, OSError) and caught.value.filename == str(blocker / "x.json")
    with pytest.raises(FileWriteError, match=rf"^cannot write {blocker}/out: "):
        ensure_writable_folder(blocker / "out")
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))  # files beyond 4 kB fail with EFBIG, as on a full disk
    try:
        noise = np.random.default_rng(0).random((100, 100))
        with pytest.raises(FileWriteError, match=r"big.npz: File too large$"):
            write_npz_atomic(tmp_path / "big.npz", x=noise)
        with (
            pytest.raises(FileWriteError, match=r"rows.npz: File too large$"),
            NpzRowWriter(tmp_path / "rows.npz", "x", (100, 100), float) as w,
        ):
            for row in noise:
                w.append(row[None])
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a file"]  # no temporary file, no half file
