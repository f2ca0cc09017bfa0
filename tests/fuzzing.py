"""Shared pieces of the fuzz tests: the property every parser must keep, and mutations of real files.

The property (issue #13): every input either loads (a valid object: finite vertices, sane
shapes) or raises :class:`~viewvote.errors.ViewvoteError` whose message is one line and names
the file; never another exception, never a hang (:data:`SECONDS` per input), never a memory
blow-up (a peak of traced allocations under :func:`memory_bound` of the input's size).

Both the hypothesis tests (``tests/test_fuzz_*.py``) and the atheris harnesses (``fuzz/``) call
the checkers here, so a crash the coverage-guided fuzzer finds is replayed by plain pytest.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
import tracemalloc
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from viewvote.errors import ViewvoteError

T = TypeVar("T")

SECONDS = 20.0
"""Most seconds one input may take (a real 1 MB scan loads in well under 2 s)."""

MiB = 1 << 20


class PropertyViolation(AssertionError):
    """An input broke the property: a foreign exception, a bad message, a hang, a blow-up or an invalid result."""


class InputTimeout(BaseException):
    """Raised by the alarm inside a parser that runs too long (a BaseException: ``except Exception`` cannot eat it)."""


def memory_bound(n_bytes: int) -> int:
    """The most bytes one input of ``n_bytes`` may allocate at its peak: a constant plus a multiple of its size.

    Parsing text into float64 tables costs some tens of bytes per input byte; a header that claims
    10^12 points asks for terabytes.
    """
    return 64 * MiB + 100 * n_bytes


@contextlib.contextmanager
def limits(label: str, seconds: float = SECONDS, max_bytes: int | None = None) -> Iterator[None]:
    """Run the body under a wall-clock alarm and (with ``max_bytes``) a traced-allocation cap.

    The alarm (SIGALRM, main thread only) raises :class:`InputTimeout` inside the parser; a parser
    that swallows it still fails, on the elapsed time. tracemalloc sees numpy's buffers too.
    """
    use_alarm = threading.current_thread() is threading.main_thread() and hasattr(signal, "SIGALRM")
    previous: Any = None

    def on_alarm(signum: int, frame: object) -> None:
        raise InputTimeout(f"{label}: more than {seconds:g} s")

    if use_alarm:
        previous = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
    tracing = max_bytes is not None and not tracemalloc.is_tracing()
    if tracing:
        tracemalloc.start()
    start = time.monotonic()
    try:
        yield
    except InputTimeout as exc:
        raise PropertyViolation(f"hang: {exc}") from None
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        peak = tracemalloc.get_traced_memory()[1] if tracing else 0
        if tracing:
            tracemalloc.stop()
    elapsed = time.monotonic() - start
    if elapsed > seconds:
        raise PropertyViolation(f"hang: {label} took {elapsed:.1f} s (limit {seconds:g} s)")
    if max_bytes is not None and peak > max_bytes:
        raise PropertyViolation(f"memory: {label} peaked at {peak / MiB:.0f} MiB (limit {max_bytes / MiB:.0f} MiB)")


def check_error(exc: ViewvoteError, name: str | None) -> None:
    """A ViewvoteError's message is one line and, when ``name`` is given, names the file."""
    message = str(exc)
    if "\n" in message or "\r" in message or not message.strip():
        raise PropertyViolation(f"{type(exc).__name__} message is not one line: {message!r}")
    if name is not None and name not in message:
        raise PropertyViolation(f"{type(exc).__name__} message does not name {name!r}: {message!r}")


def _memory_error(exc: BaseException) -> bool:
    """Whether a MemoryError is in the exception's cause chain (a wrapped blow-up is still a blow-up)."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, MemoryError):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def run_property(
    label: str,
    call: Callable[[], T],
    *,
    name: str | None,
    n_bytes: int | None = None,
    seconds: float = SECONDS,
    guarded: bool = True,
) -> T | None:
    """Call ``call()`` under :func:`limits`; return its result, or None when it raised a proper ViewvoteError.

    Any other exception is wrapped in :class:`PropertyViolation` (so hypothesis and atheris both
    report it, with the original as its cause), and so is a ViewvoteError caused by a MemoryError.
    ``n_bytes`` turns on the memory cap; ``guarded=False`` (under atheris, whose libFuzzer owns
    SIGALRM and watches the RSS itself) turns off the alarm and the tracing.
    """
    max_bytes = None if n_bytes is None or not guarded else memory_bound(n_bytes)
    guard = limits(label, seconds, max_bytes) if guarded else contextlib.nullcontext()
    try:
        with guard, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # warnings (dropped points, missing textures) are allowed
            return call()
    except ViewvoteError as exc:
        if _memory_error(exc):
            raise PropertyViolation(f"memory: {label}: {exc}") from exc
        check_error(exc, name)
        return None
    except PropertyViolation:
        raise
    except Exception as exc:
        raise PropertyViolation(f"{label}: {type(exc).__name__} escaped: {exc}") from exc


# -- what a valid result is ---------------------------------------------------------------------------


def check_cloud(cloud: Any) -> None:
    """A :class:`~viewvote.model.pointcloud.PointCloud`: (N, 3) finite float32 points, (N, 4) uint8 colours, N > 0."""
    points, colors = cloud.points, cloud.colors
    if not (isinstance(points, np.ndarray) and points.dtype == np.float32 and points.ndim == 2 and points.shape[1] == 3):
        raise PropertyViolation(f"points: {getattr(points, 'dtype', type(points))} {getattr(points, 'shape', '')}")
    if len(points) == 0 or not np.isfinite(points).all():
        raise PropertyViolation(f"points: {len(points)} points, finite: {bool(np.isfinite(points).all())}")
    if not (isinstance(colors, np.ndarray) and colors.dtype == np.uint8 and colors.shape == (len(points), 4)):
        raise PropertyViolation(f"colors: {colors.dtype} {colors.shape} for {len(points)} points")
    if cloud.normals is not None and (cloud.normals.shape != points.shape or not np.isfinite(cloud.normals).all()):
        raise PropertyViolation(f"normals: {cloud.normals.shape}, finite: {bool(np.isfinite(cloud.normals).all())}")


def check_model(model: Any) -> None:
    """A :class:`~viewvote.model.model3d.Model3D`: parts and clouds of sane shapes, finite, inside the unit sphere."""
    if not model.parts and not model.clouds:
        raise PropertyViolation("a model without parts or clouds")
    for part in model.parts:
        v, f = part.vertices, part.faces
        if v.dtype != np.float32 or v.ndim != 2 or v.shape[1] != 3 or len(v) == 0 or not np.isfinite(v).all():
            raise PropertyViolation(f"part {part.name!r}: vertices {v.dtype} {v.shape}")
        if np.abs(v).max() > 1.0 + 1e-3 * max(1.0, math.log10(len(v))):
            raise PropertyViolation(f"part {part.name!r}: vertices outside the unit sphere ({np.abs(v).max()})")
        if f.dtype != np.uint32 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or int(f.max()) >= len(v):
            raise PropertyViolation(f"part {part.name!r}: faces {f.dtype} {f.shape} for {len(v)} vertices")
        if part.normals.shape != v.shape:
            raise PropertyViolation(f"part {part.name!r}: normals {part.normals.shape} for vertices {v.shape}")
        if part.uv is not None and part.uv.shape != (len(v), 2):
            raise PropertyViolation(f"part {part.name!r}: uv {part.uv.shape} for {len(v)} vertices")
        if part.texture is not None and (
            part.texture.dtype != np.uint8 or part.texture.ndim != 3 or part.texture.shape[2] not in (3, 4)
        ):
            raise PropertyViolation(f"part {part.name!r}: texture {part.texture.dtype} {part.texture.shape}")
        if part.vertex_colors is not None and part.vertex_colors.shape[0] != len(v):
            raise PropertyViolation(f"part {part.name!r}: vertex colours {part.vertex_colors.shape} for {len(v)} vertices")
    for cloud in model.clouds:
        check_cloud(cloud)
    if not (math.isfinite(model.scale) and model.scale > 0 and np.isfinite(model.offset).all()):
        raise PropertyViolation(f"scale {model.scale}, offset {model.offset}")


# -- mutations of real bytes ----------------------------------------------------------------------------

HUGE_COUNTS = (b"0", b"-1", b"1000000000000", b"99999999999999999999", b"4294967296", b"2147483648", b"nan", b"1e12")
NASTY_NUMBERS = (b"nan", b"-nan", b"inf", b"-inf", b"1e39", b"-1e309", b"3.4e38", b"1e-320", b"0x10", b"1_0", b"--1", b"")
NASTY_TEXT = ("\x00", "\r", "\u2028", "\ufeff", "\u202e", "é", "\U0001f600", "\x1b[2J", "\t", " " * 300, "\\", "%s%n")


def mutate(data: bytes, ops: list[tuple[int, int, int, bytes]]) -> bytes:
    """Apply mutations ``(kind, position, length, payload)`` to ``data``.

    kinds: 0 truncate at position; 1 flip the bits of one byte; 2 insert payload; 3 delete ``length``
    bytes; 4 overwrite with payload; 5 duplicate a slice; 6 replace a number-looking token with payload.
    Positions are taken modulo the current length, so any list of operations applies to any data.
    """
    buf = bytearray(data)
    for kind, position, length, payload in ops:
        at = position % (len(buf) + 1)
        if kind == 0:
            del buf[at:]
        elif kind == 1 and buf:
            buf[at % len(buf)] ^= 1 << (length % 8)
        elif kind == 2:
            buf[at:at] = payload
        elif kind == 3:
            del buf[at : at + length]
        elif kind == 4:
            buf[at : at + len(payload)] = payload
        elif kind == 5:
            buf[at:at] = buf[at : at + length % 4096]
        elif kind == 6:
            buf = bytearray(replace_token(bytes(buf), position, payload))
    return bytes(buf)


def replace_token(data: bytes, index: int, payload: bytes) -> bytes:
    """Replace the ``index``-th (modulo their count) whitespace-separated number in ``data`` by ``payload``."""
    import re

    tokens = [m.span() for m in re.finditer(rb"[-+]?[0-9][0-9.eE+-]*", data[:200_000])]
    if not tokens:
        return data
    start, end = tokens[index % len(tokens)]
    return data[:start] + payload + data[end:]


def write_input(folder: Path, name: str, data: bytes) -> Path:
    """Write ``data`` to ``folder/name`` (replacing a previous input) and return the path."""
    path = folder / name
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    path.write_bytes(data)
    return path


# -- hypothesis strategies and the harnesses ---------------------------------------------------------------

FUZZ = Path(__file__).resolve().parent.parent / "fuzz"


def harness(target: str) -> Any:
    """The module ``fuzz/fuzz_<target>.py`` (its ``check``, ``FORMATS``...), imported by path."""
    import importlib.util
    import sys

    name = f"fuzz_{target}"
    if name in sys.modules:
        return sys.modules[name]
    if str(FUZZ) not in sys.path:
        sys.path.insert(0, str(FUZZ))
    spec = importlib.util.spec_from_file_location(name, FUZZ / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def seeds(target: str) -> dict[str, bytes]:
    """The seed corpus of a target (``fuzz/corpus/<target>/``, made from real scans by ``fuzz/make_corpus.py``)."""
    return {p.name: p.read_bytes() for p in sorted((FUZZ / "corpus" / target).iterdir()) if p.is_file()}


def fuzz_settings(max_examples: int) -> Any:
    """Repeatable hypothesis settings for CI: no example database, derandomized, a deadline per input."""
    from hypothesis import HealthCheck, settings

    return settings(
        max_examples=max_examples,
        deadline=int(SECONDS * 1000),
        database=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


def mutations(payloads: tuple[bytes, ...] = ()) -> Any:
    """A strategy of mutation lists for :func:`mutate`: byte-level edits, inserted tokens, nasty numbers and counts."""
    from hypothesis import strategies as st

    words = st.sampled_from(HUGE_COUNTS + NASTY_NUMBERS + tuple(t.encode() for t in NASTY_TEXT) + payloads)
    payload = st.one_of(words, st.binary(max_size=24))
    op = st.tuples(st.integers(0, 6), st.integers(0, 1 << 20), st.integers(0, 512), payload)
    return st.lists(op, min_size=1, max_size=5)
