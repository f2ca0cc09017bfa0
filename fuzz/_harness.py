"""What the harnesses share: the work folder, the format byte, and the atheris entry point.

A harness is ``fuzz/fuzz_<target>.py`` with ``check(data: bytes) -> None`` (raises on a property
violation, returns otherwise) and ``main()``. ``check`` runs with plain Python (the tests replay
the seed corpus and every regression file through it); ``main`` runs it under atheris, where
libFuzzer's ``-timeout`` and ``-rss_limit_mb`` take over from the in-process alarm and
allocation tracing (:data:`GUARDED` false).
"""

from __future__ import annotations

import os
import resource
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT / "tests") not in sys.path:
    sys.path.insert(0, str(ROOT / "tests"))

GUARDED = True
"""Whether :func:`fuzzing.run_property` enforces the time and memory limits in-process (plain Python: yes)."""

_WORK: Path | None = None


def work_dir() -> Path:
    """A private temporary folder for the inputs of this process (made once, removed at exit by the OS's tmp cleaning)."""
    global _WORK
    if _WORK is None or not _WORK.is_dir():
        _WORK = Path(tempfile.mkdtemp(prefix="viewvote-fuzz-"))
    return _WORK


def fresh_folder(name: str) -> Path:
    """An empty folder ``name`` in :func:`work_dir` (what the previous input left there removed)."""
    folder = work_dir() / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    return folder


_WARMED: set[str] = set()


def warm_up(target: str, check: Callable[[bytes], None]) -> None:
    """Run ``check`` once over the target's seed corpus, untimed, before the first timed input.

    The first load of a kind pays one-time costs that are no property of the input: trimesh's
    and Pillow's lazy imports, WordNet's index (seconds). Errors here are left to the timed runs.
    """
    global GUARDED
    if target in _WARMED:
        return
    _WARMED.add(target)
    from fuzzing import limits

    seconds = float(os.environ.get("VIEWVOTE_FUZZ_WARMUP_S", "120"))
    guarded, GUARDED = GUARDED, False
    try:
        for seed in sorted((ROOT / "fuzz" / "corpus" / target).glob("*")):
            try:
                with limits(f"warm-up {seed.name}", seconds=seconds):  # a seed that hangs must not hang the warm-up
                    check(seed.read_bytes())
            except Exception:
                continue
    finally:
        GUARDED = guarded


def pick(data: bytes, choices: tuple[str, ...]) -> tuple[str, bytes]:
    """The first byte chooses one of ``choices`` (a file suffix); the rest is the file's content."""
    return choices[data[0] % len(choices)], data[1:]


def main(target: str, check: Callable[[bytes], None], instrument: Iterable[str]) -> None:
    """Fuzz ``check`` with atheris; libFuzzer flags come from ``sys.argv`` (see ``fuzz/run.py``)."""
    import atheris

    global GUARDED
    GUARDED = False
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = 8 << 30  # an allocation beyond this raises MemoryError, which the property counts as a blow-up
    if soft == resource.RLIM_INFINITY or soft > cap:
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    with atheris.instrument_imports(include=list(instrument)):
        for module in instrument:
            __import__(module)
    os.environ.setdefault("VIEWVOTE_FUZZ_TARGET", target)
    warm_up(target, check)  # before libFuzzer starts its per-input clock

    def one_input(data: bytes) -> None:
        check(data)

    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
