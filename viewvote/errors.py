"""Errors that viewvote raises for bad input.

Every error carries a one-line message that names the offending file or value and the
problem, so the CLI can print it as ``viewvote: error: <message>`` and exit non-zero
without a traceback.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class ViewvoteError(Exception):
    """Base class for errors caused by the user's input, not by a bug."""


class ModelLoadError(ViewvoteError):
    """A 3D model file that cannot be read, is empty or holds invalid numbers."""


class UnknownNameError(ViewvoteError, KeyError):
    """An unknown network or class name; the message suggests the closest names."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ImageDecodeError(ViewvoteError):
    """An image file that does not decode."""


class RenderError(ViewvoteError):
    """The OpenGL context cannot be created or a render fails."""


class WeightsUnavailableError(ViewvoteError):
    """Pre-trained weights that are neither on disk nor downloadable here."""


def closest_names(name: str, candidates: Iterable[str], n: int = 5) -> list[str]:
    """Return up to ``n`` candidates closest to ``name`` (case-insensitive).

    Candidates that contain ``name`` as a substring come first, then the
    ``difflib`` close matches.
    """
    candidates = list(candidates)
    lowered = {c.lower(): c for c in candidates}
    key = name.lower().strip()
    contained = [c for c in candidates if key and key in c.lower()]
    close = [lowered[c] for c in difflib.get_close_matches(key, list(lowered), n=n, cutoff=0.5)]
    ordered: list[str] = []
    for c in contained + close:
        if c not in ordered:
            ordered.append(c)
    return ordered[:n]


def unknown_name(kind: str, name: str, candidates: Iterable[str]) -> UnknownNameError:
    """Build an :class:`UnknownNameError` whose message suggests the closest names."""
    suggestions = closest_names(name, candidates)
    hint = f"; did you mean {', '.join(repr(s) for s in suggestions)}?" if suggestions else ""
    return UnknownNameError(f"unknown {kind} {name!r}{hint}")


class SettingsError(ViewvoteError, ValueError):
    """An invalid view, render or pipeline setting (angles, sizes, names of options)."""
