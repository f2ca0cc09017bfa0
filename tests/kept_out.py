"""The real objects kept for independent checks of the project: no suite, library, test or tuning may use them.

The realscan suite's issue and the household3d issue name them; they are found by name and, since
a copy may sit under another name, by file hash (:func:`kept_out_hashes`).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable
from pathlib import Path

REALSCAN_KEPT_OUT = re.compile(r"milk|ketchup|bbq|barbecue|moka|white_yellow_mug|panda|teapot|soccer", re.IGNORECASE)
"""What the realscan suite keeps out (its issue's list)."""
LEFT_OUT = re.compile(rf"mailbox|umbrella|barrel|basketball|{REALSCAN_KEPT_OUT.pattern}", re.IGNORECASE)
"""The household3d suite's four and everything the realscan suite keeps out."""


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def kept_out_hashes(
    roots: Iterable[Path], suffixes: tuple[str, ...] = (".obj", ".dae", ".stl", ".urdf", ".xml", ".png", ".jpg")
) -> set[str]:
    """SHA-256 of every file under ``roots`` whose path (relative to its root) names a kept-out object."""
    return {
        file_sha256(p)
        for root in roots
        for p in root.rglob("*")
        if p.suffix.lower() in suffixes and p.is_file() and LEFT_OUT.search(p.relative_to(root).as_posix())
    }
