"""The reconstruction's errors: bad scans, failed registrations, a missing Open3D."""

from __future__ import annotations

from .._extras import MissingExtraError
from ..errors import ViewvoteError


class ReconstructionError(ViewvoteError):
    """Scans that cannot be turned into a mesh (missing Open3D, bad scans, failed registration)."""


class ScanError(ReconstructionError):
    """A scan that cannot be used: empty, too few points, planar or collinear."""


class MissingOpen3DError(ReconstructionError, MissingExtraError):
    """Open3D is not installed or does not import (both a reconstruction and a missing-extra error)."""


class RegistrationError(ReconstructionError):
    """Two scans that should overlap could not be aligned (fitness below the threshold).

    Attributes
    ----------
    scan : str
        The scan that failed to register.
    target : str
        The scan it was registered onto.
    fitness : float
        Share of the scan's points that found a partner within the correspondence distance.
    threshold : float
        The minimal fitness required.
    """

    def __init__(
        self, message: str, scan: str = "", target: str = "", fitness: float = float("nan"), threshold: float = float("nan")
    ) -> None:
        super().__init__(message)
        self.scan, self.target, self.fitness, self.threshold = scan, target, fitness, threshold
