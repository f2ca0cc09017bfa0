"""The ``viewvote`` command line: a thin layer over the Python API.

- :mod:`.main`: the parser and the commands (classify, render, demo, networks, evaluate, runs,
  report, simulate-scans, reconstruct, app) and :func:`main`.
- :mod:`.options`: the options the commands share, derived from the settings dataclasses, and
  the progress bar.
- :mod:`.study_command`, :mod:`.scene_command`: ``viewvote study`` and ``viewvote scene``.
"""

from __future__ import annotations

from .main import build_parser, main

__all__ = ["build_parser", "main"]
