"""Atomic writes: an array streamed into an .npz a block of rows at a time."""

from __future__ import annotations

import numpy as np
import pytest

from viewvote._files import NpzRowWriter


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
