"""Geometry quality of a reconstruction against the true surface (numpy + scipy KD-trees).

Both surfaces are compared as point sets: meshes are sampled uniformly by area
(:func:`sample_surface`, seeded). For point sets ``A`` (reconstruction) and ``B`` (ground truth),
with ``d(a, B)`` the distance from ``a`` to its nearest neighbour in ``B``:

* **accuracy** ``mean_a d(a, B)`` and **completeness** ``mean_b d(b, A)``;
* **Chamfer distance** ``(accuracy + completeness) / 2``, the symmetric mean of the nearest-neighbour
  distances, in the input's units (metres), **not squared** (a copy shifted by ``s`` along the
  surface normal has Chamfer distance ``s``). ``squared=True`` gives the mean of the squared
  distances instead, ``(mean_a d(a, B)^2 + mean_b d(b, A)^2) / 2`` (units squared);
* **precision** at tolerance ``tau``: the share of ``A`` within ``tau`` of ``B``; **recall**: the
  share of ``B`` within ``tau`` of ``A``; **F-score** ``2 P R / (P + R)`` (0 when both are 0);
* **Hausdorff** ``max(max_a d(a, B), max_b d(b, A))``.

Also :func:`relative_pose_errors` for registration: the rotation (degrees) and translation
(metres) error of each estimated pose relative to the first scan, against the truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError
from ..scans.turntable import rotation_angle_deg

DEFAULT_SAMPLES = 100_000


def sample_surface(mesh: object, n: int = DEFAULT_SAMPLES, seed: int = 0) -> NDArray[np.float64]:
    """Points (n, 3) drawn uniformly by area from a triangle mesh (a ``trimesh.Trimesh``), seeded."""
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise SettingsError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise SettingsError("cannot sample a mesh without area")
    points, _ = trimesh.sample.sample_surface(mesh, int(n), seed=seed)
    return np.asarray(points, np.float64)


def as_points(geometry: object, n: int = DEFAULT_SAMPLES, seed: int = 0) -> NDArray[np.float64]:
    """A point array (N, 3): a mesh is sampled with :func:`sample_surface`, an array is checked and returned."""
    if hasattr(geometry, "faces") and hasattr(geometry, "vertices"):
        return sample_surface(geometry, n, seed)
    points = np.asarray(geometry, np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise SettingsError(f"expected points of shape (N, 3), got {points.shape}")
    if len(points) == 0:
        raise SettingsError("cannot compare an empty point set")
    if not np.isfinite(points).all():
        raise SettingsError("points contain NaN or infinite coordinates")
    return points


def nearest_distances(source: NDArray[np.floating], target: NDArray[np.floating]) -> NDArray[np.float64]:
    """Distance (N,) from each point of ``source`` (N, 3) to its nearest neighbour in ``target`` (M, 3)."""
    from scipy.spatial import cKDTree

    distances, _ = cKDTree(np.asarray(target, np.float64)).query(np.asarray(source, np.float64), k=1)
    return np.asarray(distances, np.float64)


def chamfer_distance(a: object, b: object, *, squared: bool = False, n: int = DEFAULT_SAMPLES, seed: int = 0) -> float:
    """Symmetric Chamfer distance between two point sets or meshes (see the module docstring).

    Parameters
    ----------
    a, b : (N, 3) / (M, 3) arrays or trimesh.Trimesh
        Meshes are sampled with ``n`` points (seeds ``seed`` and ``seed + 1``).
    squared : bool
        Mean of squared distances (units^2) instead of distances.

    Returns
    -------
    float
        ``(mean_a d(a, B) + mean_b d(b, A)) / 2``, the input's units.
    """
    pa, pb = as_points(a, n, seed), as_points(b, n, seed + 1)
    da, db = nearest_distances(pa, pb), nearest_distances(pb, pa)
    if squared:
        da, db = da**2, db**2
    return float((da.mean() + db.mean()) / 2)


def fscore(a: object, b: object, tau: float, *, n: int = DEFAULT_SAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """F-score of reconstruction ``a`` against ground truth ``b`` at tolerance ``tau``.

    Returns
    -------
    (fscore, precision, recall) : floats in [0, 1]
    """
    if not tau > 0:
        raise SettingsError(f"F-score tolerance must be positive, got {tau}")
    pa, pb = as_points(a, n, seed), as_points(b, n, seed + 1)
    precision = float((nearest_distances(pa, pb) <= tau).mean())
    recall = float((nearest_distances(pb, pa) <= tau).mean())
    return _f(precision, recall), precision, recall


def _f(precision: float, recall: float) -> float:
    return 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)


@dataclass(frozen=True)
class SurfaceMetrics:
    """Reconstruction ``A`` against ground truth ``B`` (units of the input, metres for scans).

    Attributes
    ----------
    chamfer : float
        ``(accuracy + completeness) / 2``, not squared.
    chamfer_squared : float
        Mean squared nearest-neighbour distance, symmetric, units^2.
    accuracy, completeness : float
        ``mean_a d(a, B)`` and ``mean_b d(b, A)``.
    hausdorff : float
    tau : float
        F-score tolerance.
    precision, recall, fscore : float
    n_a, n_b : int
        Points compared.
    """

    chamfer: float
    chamfer_squared: float
    accuracy: float
    completeness: float
    hausdorff: float
    tau: float
    precision: float
    recall: float
    fscore: float
    n_a: int
    n_b: int

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def text(self, unit: str = "mm", factor: float = 1000.0) -> str:
        """One line, distances in ``unit`` (``factor`` per input unit)."""
        return (
            f"chamfer {self.chamfer * factor:.3g} {unit} (accuracy {self.accuracy * factor:.3g}, completeness "
            f"{self.completeness * factor:.3g}), F@{self.tau * factor:.3g}{unit} {self.fscore:.3f} "
            f"(precision {self.precision:.3f}, recall {self.recall:.3f}), Hausdorff {self.hausdorff * factor:.3g} {unit}"
        )


def surface_metrics(
    reconstruction: object, ground_truth: object, tau: float, *, n: int = DEFAULT_SAMPLES, seed: int = 0
) -> SurfaceMetrics:
    """All of :class:`SurfaceMetrics` with one pair of KD-tree queries."""
    if not tau > 0:
        raise SettingsError(f"F-score tolerance must be positive, got {tau}")
    pa, pb = as_points(reconstruction, n, seed), as_points(ground_truth, n, seed + 1)
    da, db = nearest_distances(pa, pb), nearest_distances(pb, pa)
    precision, recall = float((da <= tau).mean()), float((db <= tau).mean())
    return SurfaceMetrics(
        float((da.mean() + db.mean()) / 2),
        float(((da**2).mean() + (db**2).mean()) / 2),
        float(da.mean()),
        float(db.mean()),
        float(max(da.max(), db.max())),
        float(tau),
        precision,
        recall,
        _f(precision, recall),
        len(pa),
        len(pb),
    )


@dataclass(frozen=True)
class PoseErrors:
    """Errors of estimated scan poses relative to the first scan.

    Attributes
    ----------
    rotation_deg : (N,) float64
        Angle of the residual ``inv(E_0^-1 E_i) (T_0^-1 T_i)`` per scan, degrees (0 for scan 0).
    translation : (N,) float64
        Norm of the residual's translation, metres (in the camera frame: a small turn about the object
        moves the camera's origin far, so prefer ``displacement``).
    displacement : (N,) float64 or None
        RMS distance that the residual moves the scan's own points, metres: the misplacement on the object.
    """

    rotation_deg: NDArray[np.float64]
    translation: NDArray[np.float64]
    displacement: NDArray[np.float64] | None = None

    @property
    def max_rotation_deg(self) -> float:
        return float(self.rotation_deg.max())

    @property
    def max_translation(self) -> float:
        return float(self.translation.max())

    @property
    def max_displacement(self) -> float:
        return float("nan") if self.displacement is None else float(self.displacement.max())

    def to_dict(self) -> dict[str, object]:
        return {
            "rotation_deg": self.rotation_deg.tolist(),
            "translation_m": self.translation.tolist(),
            "displacement_m": None if self.displacement is None else self.displacement.tolist(),
            "max_rotation_deg": self.max_rotation_deg,
            "max_translation_m": self.max_translation,
            "max_displacement_m": self.max_displacement,
        }


def relative_pose_errors(
    estimated: Sequence[NDArray[np.float64]],
    truth: Sequence[NDArray[np.float64]],
    points: Sequence[NDArray[np.floating]] | None = None,
) -> PoseErrors:
    """Compare poses (camera i -> any common frame, 4x4 each) up to the choice of that frame.

    Both sets are expressed relative to their first pose, ``E_0^-1 E_i`` and ``T_0^-1 T_i`` (scan i
    -> scan 0), and the residual transform between them is measured.

    Parameters
    ----------
    estimated, truth : sequences of (4, 4)
    points : sequence of (N_i, 3), optional
        Each scan's points in its own frame, metres: adds the RMS displacement of those points.
    """
    if len(estimated) != len(truth) or not len(truth):
        raise SettingsError(f"need equally many estimated and true poses, got {len(estimated)} and {len(truth)}")
    if points is not None and len(points) != len(truth):
        raise SettingsError(f"need one point set per pose, got {len(points)} for {len(truth)} poses")
    e0, t0 = np.linalg.inv(estimated[0]), np.linalg.inv(truth[0])
    rot, trans, disp = [], [], []
    for i, (e, t) in enumerate(zip(estimated, truth, strict=True)):
        residual = np.linalg.inv(e0 @ e) @ (t0 @ t)
        rot.append(rotation_angle_deg(residual[:3, :3]))
        trans.append(float(np.linalg.norm(residual[:3, 3])))
        if points is not None:
            p = np.asarray(points[i], np.float64)
            moved = p @ residual[:3, :3].T + residual[:3, 3]
            disp.append(float(np.sqrt(np.mean(np.sum((moved - p) ** 2, axis=1)))))
    return PoseErrors(np.array(rot), np.array(trans), np.array(disp) if points is not None else None)
