"""What a reconstruction did: the points kept per stage and the report of :func:`~.pipeline.reconstruct_scans`.

Kept apart from :mod:`.pipeline` (which imports them from here) to keep that module short.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np


@dataclass
class StageCounts:
    """Points kept after each stage, all scans together."""

    input: int = 0
    """In the scans as given."""
    downsampled: int = 0
    """After dropping non-finite points and downsampling huge scans."""
    statistical: int = 0
    """After each scan's statistical outlier filter."""
    consistent: int = 0
    """Confirmed by other scans."""
    fused: int = 0
    """Voxels of the fused cloud."""
    radius: int = 0
    """After the radius outlier filter (the points that are meshed)."""


@dataclass
class ReconstructionReport:
    """What :func:`reconstruct` did.

    Attributes
    ----------
    scans : list of dict
        Per scan: ``name``, ``points`` (input), ``used`` (after downsampling), ``statistical``,
        ``consistent``, ``fitness`` and ``rmse_m`` of its registration onto the previous scan
        (at the final poses; None for the first scan).
    pairs : list of dict
        Every registered pair: ``source``, ``target``, ``kind``, ``method``, ``fitness``, ``rmse_m``, ``accepted``.
    stages : StageCounts
    mode : str
        How the scans were aligned.
    up : str
        How the output's up axis was found.
    settings : dict
    mesh : dict
        ``vertices``, ``faces``, ``method``, ``area_m2``, ``extent_m``.
    frame : (4, 4) list
        Scan 0's camera frame -> output frame.
    poses : list of (4, 4) lists
        Each scan's camera frame -> output frame.
    timings : dict
        Seconds per stage and ``total_s``.
    notes : list of str
    output : str or None
        The written mesh file.
    bottom : dict or None
        The points that closed the bottom (``points``, ``area_m2``, ``band_m``, ``spacing_m``); None when it was left open.
    seen : dict
        The directions the scans saw the object from (:meth:`SeenDirections.to_dict`).
    seen_output : str or None
        The written seen-directions file.
    """

    scans: list[dict[str, Any]] = field(default_factory=list)
    pairs: list[dict[str, Any]] = field(default_factory=list)
    stages: StageCounts = field(default_factory=StageCounts)
    mode: str = ""
    up: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    mesh: dict[str, Any] = field(default_factory=dict)
    frame: list[list[float]] = field(default_factory=list)
    poses: list[list[list[float]]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    output: str | None = None
    bottom: dict[str, Any] | None = None
    seen: dict[str, Any] = field(default_factory=dict)
    seen_output: str | None = None

    def to_dict(self) -> dict[str, object]:
        """Plain JSON types."""
        return asdict(self)

    def text(self) -> str:
        """A printable summary."""
        s = self.stages
        lines = [
            f"reconstructed {len(self.scans)} scans ({self.mode}); up: {self.up}",
            (
                f"points: {s.input} input -> {s.downsampled} used -> {s.statistical} after statistical filter -> "
                f"{s.consistent} confirmed by other scans -> {s.fused} fused -> {s.radius} after radius filter"
            ),
        ]
        fit = [scan["fitness"] for scan in self.scans if scan["fitness"] is not None]
        rmse = [scan["rmse_m"] for scan in self.scans if scan["rmse_m"] is not None]
        if fit:
            loops = sum(p["kind"] == "loop" and p["accepted"] for p in self.pairs)
            lines.append(
                f"registration: fitness min {min(fit):.3f} / mean {np.mean(fit):.3f}, inlier RMSE max "
                f"{max(rmse) * 1000:.3g} mm; {loops} loop closures"
            )
        for scan in self.scans:
            f = "-" if scan["fitness"] is None else f"{scan['fitness']:.3f}"
            r = "-" if scan["rmse_m"] is None else f"{scan['rmse_m'] * 1000:.3g} mm"
            lines.append(
                f"  {scan['name']}: {scan['points']} points, {scan['used']} used, {scan['consistent']} kept; "
                f"fitness {f}, RMSE {r}"
            )
        m = self.mesh
        if m:
            lines.append(
                f"mesh ({m['method']}): {m['vertices']} vertices, {m['faces']} faces, "
                f"extent {' x '.join(f'{e * 1000:.0f}' for e in m['extent_m'])} mm"
            )
        if self.bottom:
            lines.append(
                f"bottom closed on the table plane: {self.bottom['points']} points, {self.bottom['area_m2'] * 1e4:.3g} cm^2"
            )
        if self.seen:
            p = self.seen["polar_deg"]
            lines.append(
                f"seen from polar {p['min']:.0f}-{p['max']:.0f} deg, "
                f"largest azimuth gap {self.seen['max_azimuth_gap_deg']:.0f} deg"
            )
        lines.append("time: " + ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in self.timings.items()))
        lines += [f"note: {n}" for n in self.notes]
        if self.output:
            lines.append(f"wrote {self.output}")
        if self.seen_output:
            lines.append(f"wrote {self.seen_output}")
        return "\n".join(lines)
