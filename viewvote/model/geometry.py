"""Whether two models are copies of one mesh: recoloured, rescaled or re-ordered copies share a signature.

Datasets of real objects hold many copies of one mesh under other names (``red_``, ``bigger_``
folders, one scan filed twice); the names do not tell them apart, the vertices do.
:func:`mesh_signature` gives the union of a model's files

* an exact *key*: vertex and face counts and a hash of the distinct vertex positions after
  centring on the bounding-box centre and scaling the largest extent to 1, rounded to
  :data:`ROUND` decimals, so recolours and rescaled copies share it whatever their vertex order;
* a rotation-invariant *descriptor*: the histogram of vertex distances from the centroid (in
  units of their RMS) and the ratios of the principal axes, whose L1 distance
  (:meth:`MeshSignature.distance`) flags near copies (re-exports, rotated copies) that the exact
  key misses.

The benchmark suites are built with it (``tools/realscan_geometry.py``) and their tests check it.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

ROUND = 4
"""Decimals of the normalised vertex positions that are hashed."""

NEAR = 0.06
"""Descriptor distance below which two models count as near copies."""

_BINS = 32


@dataclass(frozen=True)
class MeshSignature:
    """The exact key and the shape descriptor of a model's geometry (see the module docstring).

    Attributes
    ----------
    n_vertices, n_faces : int
        Of the union of the model's files (vertices as stored, not merged).
    digest : str
        16 hex characters: sha256 of the distinct normalised vertex positions.
    descriptor : (34,) float64
        32 histogram bins of the centroid distances (fractions of the vertices) and 2 axis ratios.
    """

    n_vertices: int
    n_faces: int
    digest: str
    descriptor: NDArray[np.float64]

    @property
    def key(self) -> tuple[int, int, str]:
        """Equal for exact copies of one mesh."""
        return (self.n_vertices, self.n_faces, self.digest)

    def distance(self, other: MeshSignature) -> float:
        """L1 distance of the shape descriptors (0 for copies; below :data:`NEAR`: a near copy)."""
        return float(np.abs(self.descriptor - other.descriptor).sum())

    def is_copy_of(self, other: MeshSignature) -> bool:
        """An exact copy, or a near one."""
        return self.key == other.key or self.distance(other) < NEAR


def mesh_signature(paths: Sequence[str | os.PathLike[str]]) -> MeshSignature:
    """The signature of the union of a model's mesh files (read with trimesh, materials skipped).

    Parameters
    ----------
    paths : sequence of path
        The files of one model (parts).
    """
    import trimesh

    vertices, n_faces = [], 0
    for path in paths:
        mesh = trimesh.load(os.fspath(path), force="mesh", process=False, skip_materials=True)
        assert isinstance(mesh, trimesh.Trimesh)  # force="mesh"
        vertices.append(np.asarray(mesh.vertices, np.float64))
        n_faces += len(mesh.faces)
    v = np.concatenate(vertices)
    lo, hi = v.min(0), v.max(0)
    v = (v - (lo + hi) / 2) / max(float((hi - lo).max()), 1e-12)
    distinct = np.unique(np.round(v, ROUND) + 0.0, axis=0)  # + 0.0 turns -0.0 into 0.0
    digest = hashlib.sha256(np.ascontiguousarray(distinct).tobytes()).hexdigest()[:16]
    centred = distinct - distinct.mean(0)
    r = np.linalg.norm(centred, axis=1)
    r = r / max(float(np.sqrt((r**2).mean())), 1e-12)
    histogram = np.histogram(r, bins=_BINS, range=(0.0, 3.0))[0] / len(r)
    eig = np.sort(np.linalg.eigvalsh(np.cov(centred.T)))[::-1]
    ratios = np.sqrt(eig[1:] / max(eig[0], 1e-12))
    return MeshSignature(len(v), n_faces, digest, np.concatenate([histogram, ratios]))
