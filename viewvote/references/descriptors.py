"""Multi-view descriptors: per-view features pooled into one vector, centred and L2-normalised.

The math of recognition by example, as small pure functions over arrays:

* :func:`pool_views`: (V, D) per-view features -> (D,) one descriptor per object (MVCNN's view
  pooling: a mean, area-weighted on the view sphere, or an element-wise max);
* :func:`l2_normalise` and :func:`centred`: SimpleShot's "CL2N" (subtract the library's mean
  descriptor, then scale to unit length), after which a dot product is a cosine similarity;
* :func:`similarities`: (Q, D) queries x (R, D) references -> (Q, R) cosine similarities.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..aggregate.votes import solid_angle_weights

POOLINGS = ("mean", "max")
"""How a model's views become one descriptor: the (area-weighted) mean or the element-wise max."""

DEFAULT_POOLING = "mean"

EPS = 1e-12


def l2_normalise(x: NDArray[np.floating], axis: int = -1) -> NDArray[np.float64]:
    """``x`` scaled to unit L2 norm along ``axis`` (zero vectors stay zero).

    Parameters
    ----------
    x : (..., D) float
    axis : int

    Returns
    -------
    (..., D) float64
    """
    x = np.asarray(x, np.float64)
    norm = np.linalg.norm(x, axis=axis, keepdims=True)
    return x / np.maximum(norm, EPS)


def pool_views(
    features: NDArray[np.floating],
    weights: NDArray[np.floating] | None = None,
    how: str = DEFAULT_POOLING,
    *,
    normalise_views: bool = True,
) -> NDArray[np.float64]:
    """One descriptor from the features of a model's views.

    Parameters
    ----------
    features : (V, D) float
        One row per view (or photo).
    weights : (V,) float, optional
        Each view's share of the mean, e.g. the solid angle it stands for
        (:func:`viewvote.aggregate.solid_angle_weights`); default equal. Ignored by ``'max'``.
    how : {'mean', 'max'}
        Weighted mean of the rows, or their element-wise maximum (MVCNN's view pooling).
    normalise_views : bool
        Scale every view's features to unit length first, so that no view outweighs another by
        the size of its activations.

    Returns
    -------
    (D,) float64
        Not normalised (see :func:`l2_normalise`).
    """
    x = np.asarray(features, np.float64)
    if x.ndim != 2 or not len(x):
        raise ValueError(f"features must be (V, D) with V >= 1, got shape {x.shape}")
    if normalise_views:
        x = l2_normalise(x)
    if how == "max":
        return x.max(axis=0)
    if how != "mean":
        raise ValueError(f"unknown pooling {how!r}; use one of {', '.join(POOLINGS)}")
    w = np.ones(len(x)) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (len(x),) or (w < 0).any() or w.sum() <= 0:
        raise ValueError(f"weights must be (V,) non-negative with a positive sum, got shape {w.shape}")
    return (w[:, None] * x).sum(axis=0) / w.sum()


def centred(descriptors: NDArray[np.floating], mean: NDArray[np.floating] | None) -> NDArray[np.float64]:
    """SimpleShot's CL2N: ``descriptors - mean``, each row scaled to unit length.

    Parameters
    ----------
    descriptors : (N, D) or (D,) float
    mean : (D,) float, optional
        The library's mean descriptor; None: only L2-normalise.
    """
    x = np.asarray(descriptors, np.float64)
    if mean is not None:
        x = x - np.asarray(mean, np.float64)
    return l2_normalise(x)


def similarities(queries: NDArray[np.floating], references: NDArray[np.floating]) -> NDArray[np.float64]:
    """(Q, R) cosine similarities of unit-length rows: ``queries @ references.T``, in [-1, 1]."""
    return np.clip(np.atleast_2d(queries) @ np.atleast_2d(references).T, -1.0, 1.0)


def label_scores(sim: NDArray[np.floating], reference_labels: list[str], labels: list[str]) -> NDArray[np.float64]:
    """(Q, L) best similarity of each query to any reference of each label (nearest neighbour per label).

    Parameters
    ----------
    sim : (Q, R) float
        :func:`similarities` to the R references.
    reference_labels : list of str
        The label of each reference (R).
    labels : list of str
        The L distinct labels, in the order of the columns returned.
    """
    sim = np.atleast_2d(np.asarray(sim, np.float64))
    index = {label: i for i, label in enumerate(labels)}
    out = np.full((len(sim), len(labels)), -np.inf)
    for r, label in enumerate(reference_labels):
        column = index[label]
        np.maximum(out[:, column], sim[:, r], out=out[:, column])
    return out


@dataclass(frozen=True)
class ViewFeatures:
    """The features of a model's views (or of a set of photos) from one network.

    Attributes
    ----------
    features : (V, D) float32
    polar, azimuth : (V,) float64
        View angles, degrees (NaN for photos).
    network, weights_id, layer : str
    """

    features: NDArray[np.float32]
    polar: NDArray[np.float64]
    azimuth: NDArray[np.float64]
    network: str
    weights_id: str
    layer: str

    def __len__(self) -> int:
        return len(self.features)

    def descriptor(self, how: str = DEFAULT_POOLING, area_weighted: bool = True) -> NDArray[np.float64]:
        """(D,) float64 :func:`pool_views` of these views, area-weighted on the sphere by default."""
        weights = solid_angle_weights(self.polar) if area_weighted else None
        return pool_views(self.features, weights, how)
