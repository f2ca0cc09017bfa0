"""Replay every fuzz regression (``fuzz/regressions/<target>/``) and the seed corpus (``fuzz/corpus/<target>/``).

Each file is an input that once crashed, hung or blew up a harness (the file's name says which and
how); the fixed parsers must keep the property on it. Plain Python: atheris is not needed.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzzing import FUZZ, harness

TARGETS = ("pointcloud", "model3d", "uploads", "spec", "sh3f")
CASES = [
    pytest.param(target, path, id=f"{kind}/{target}/{path.name}")
    for kind in ("regressions", "corpus")
    for target in TARGETS
    for path in sorted((FUZZ / kind / target).glob("*"))
    if path.is_file()
]


def test_there_are_regressions_and_seeds_for_every_target():
    kinds = {(p.values[1].parent.parent.name, p.values[0]) for p in CASES}  # type: ignore[union-attr]
    assert {("corpus", t) for t in TARGETS} <= kinds
    assert {("regressions", t) for t in ("pointcloud", "model3d", "uploads")} <= kinds
    assert sum(p.stat().st_size for p in (FUZZ / "corpus").rglob("*") if p.is_file()) < 5 << 20


@pytest.mark.parametrize(("target", "path"), CASES)
def test_fuzz_case_keeps_the_property(target: str, path: Path):
    harness(target).check(path.read_bytes())
