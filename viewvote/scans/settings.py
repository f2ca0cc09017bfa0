"""How turntable scans are registered: :class:`RegistrationSettings` (shared by ``reconstruct`` and ``scene``).

Every field is declared with :func:`viewvote.settings.setting`, so that the CLI options are derived
from the dataclass (fields with ``cli=False`` are left to the Python API). ``turntable_step_deg`` is
``--turntable-step``; ``turntable`` (default True) is the switch ``--no-turntable``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Self

from ..errors import SettingsError
from ..settings import check_options, replace_fields, setting


def _vector(value: Iterable[float] | None, name: str) -> tuple[float, float, float] | None:
    if value is None:
        return None
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"{name} must be 3 numbers, got {value!r}") from exc
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise SettingsError(f"{name} must be 3 finite numbers, got {value!r}")
    return v[0], v[1], v[2]


@dataclass(frozen=True)
class RegistrationSettings:
    """How turntable scans are registered (:func:`~viewvote.scans.register.register_scans`).

    Sequences given as lists or arrays are stored as tuples of float.

    Attributes
    ----------
    turntable_step_deg : float or None
        Table angle between consecutive scans, degrees (scan i at ``i * step``; the sign gives the
        direction); None and no ``table_angles_deg``: unknown angles, global registration.
    table_angles_deg : tuple of float or None
        The table angle of every scan (degrees) instead of a fixed step.
    table_axis, table_point : 3 floats or None
        The table's up axis and a point of it in the camera frame (metres; a scanner calibration,
        ``poses.json``'s ``calibration``); estimated from the scans when not given.
    turntable : bool
        The scans were taken on a rotary table (one fixed axis); registrations are checked against
        turns about it, which stops ICP from sliding along an object's symmetry. False for hand-held scans.
    voxel_size : float or None
        Registration voxel, metres (ICP at 2 voxels, then 1); None: 1/100 of the scans' median
        bounding-box diagonal.
    min_fitness : float
        Minimal registration fitness (share of points with a partner within 1.5 voxels) of neighbouring scans.
    loop_closures : bool
        Add ``i -> i + 2`` and last -> first edges to the pose graph.
    prior_tolerance_deg : float
        An ICP result that turns more than this (degrees) away from its turntable prior slid along a
        symmetry of the object; the best turn about the axis near the prior is used instead.
    seed : int
        Seed of the RANSAC of global registration.
    """

    turntable_step_deg: float | None = setting(
        None, "table angle between consecutive scans, degrees; omit when unknown", metavar="DEG", flag="--turntable-step"
    )
    table_angles_deg: tuple[float, ...] | None = setting(None, "the table angle of every scan, degrees", cli=False)
    table_axis: tuple[float, float, float] | None = setting(
        None, "the table's up axis in the camera frame (calibration)", cli=False
    )
    table_point: tuple[float, float, float] | None = setting(
        None, "a point of the table axis in the camera frame, metres", cli=False
    )
    turntable: bool = setting(
        True,
        "the scans were taken on a rotary table; turn off for hand-held scans (global registration only, experimental)",
        flag="--no-turntable",
    )
    voxel_size: float | None = setting(
        None, "registration voxel, metres (default: 1/100 of the scans' median diagonal)", metavar="M", gt=0
    )
    min_fitness: float = setting(0.3, "registration fitness below this is a failure", ge=0, le=1)
    loop_closures: bool = setting(True, "add loop closures (scan i -> i + 2, last -> first) to the pose graph", cli=False)
    prior_tolerance_deg: float = setting(
        5.0, "ICP turns farther from the turntable prior than this (degrees) are replaced by a turn search", cli=False, gt=0
    )
    seed: int = setting(0, "seed of the global registration's RANSAC", cli=False)

    def __post_init__(self) -> None:
        check_options(self)  # every field's choices and bounds, a subclass's fields too
        step, angles = self.turntable_step_deg, self.table_angles_deg
        if step is not None and angles is not None:
            raise SettingsError("give either turntable_step_deg or table_angles_deg, not both")
        if step is not None and (not math.isfinite(step) or not 0 < abs(step) < 360):
            raise SettingsError(f"turntable step must be within (0, 360) degrees (sign: direction), got {step}")
        if angles is not None:
            object.__setattr__(self, "table_angles_deg", tuple(float(a) for a in angles))
        object.__setattr__(self, "table_axis", _vector(self.table_axis, "table_axis"))
        object.__setattr__(self, "table_point", _vector(self.table_point, "table_point"))
        if (self.table_axis is None) != (self.table_point is None):
            raise SettingsError("give both table_axis and table_point, or neither")
        if self.table_axis is not None and not any(self.table_axis):
            raise SettingsError("table_axis must not be the zero vector")

    def table_angles(self, n: int) -> list[float] | None:
        """The nominal table angle (degrees) of each of ``n`` scans, or None when unknown."""
        if self.table_angles_deg is not None:
            if len(self.table_angles_deg) != n:
                raise SettingsError(f"{len(self.table_angles_deg)} table angles for {n} scans")
            return list(self.table_angles_deg)
        if self.turntable_step_deg is not None:
            return [i * float(self.turntable_step_deg) for i in range(n)]
        return None

    def with_changes(self, **changes: Any) -> Self:
        """A copy with some fields changed (unknown names raise :class:`SettingsError`)."""
        return replace_fields(self, **changes)
