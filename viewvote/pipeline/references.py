"""Reference libraries described through a :class:`~viewvote.pipeline.classifier.ViewClassifier` (and its store).

:func:`build_library` turns a checked library file (:func:`viewvote.references.library.load_library`) into
a :class:`~viewvote.references.library.ReferenceLibrary`: each reference's views (or photos) are
described by the library's network, read back from the store when it holds them.
"""

from __future__ import annotations

import os

import numpy as np

from .._files import files_sha256
from ..errors import ViewvoteError
from ..networks.choice import NetworkChoice, NetworkInput
from ..references.descriptors import ViewFeatures
from ..references.library import BUNDLED, STAGE, LibrarySpec, Reference, ReferenceLibrary, bundled_library, load_library
from ..settings import DEFAULT_NETWORK, ProgressCallback
from ..views import ViewSphere
from .classifier import ModelSource, ViewClassifier
from .describe import describe, describe_photos


def describe_reference(
    reference: Reference, classifier: ViewClassifier, network: NetworkInput, views: ViewSphere, layer: str
) -> tuple[ViewFeatures, str]:
    """``(features, sha256)`` of one reference's views (a model) or photos, through the classifier's store."""
    if reference.photos:
        return describe_photos(classifier, reference.photos, network, layer=layer), files_sha256(reference.photos)
    source = ModelSource(reference.files, reference.up)
    return describe(classifier, source, network, views, layer=layer, stage=STAGE), source.sha256


def build_library(spec: LibrarySpec, classifier: ViewClassifier, progress: ProgressCallback | None = None) -> ReferenceLibrary:
    """Describe every reference of ``spec`` (read back from the classifier's store where it holds them).

    Parameters
    ----------
    spec : LibrarySpec
        From :func:`load_library`.
    classifier : ViewClassifier
        Its store keeps the descriptors; its weights mapping may name the library's weights file
        (else the library's own ``weights`` are used).
    progress : callable, optional
        ``progress('references', done, total)`` after each reference.

    Raises
    ------
    ViewvoteError
        A reference's model or photo does not load (the message names the reference).
    """
    choice = classifier.choice(spec.network)
    if spec.weights is not None and choice.weights is None:
        choice = NetworkChoice(spec.network, spec.weights, choice.runtime)
    descriptors, sha256 = [], []
    for i, reference in enumerate(spec.references):
        try:
            features, digest = describe_reference(reference, classifier, choice, spec.views, spec.settings.layer)
        except ViewvoteError as exc:
            raise type(exc)(f"{spec.path}: reference {reference.name!r}: {exc}") from exc
        descriptors.append(features.descriptor(spec.settings.pooling))  # a photo's NaN polar angles: equal weights
        sha256.append(digest)
        if progress:
            progress(STAGE, i + 1, len(spec.references))
    return ReferenceLibrary(
        [r.name for r in spec.references],
        [r.label for r in spec.references],
        np.stack(descriptors),
        spec.network,
        choice.weights_id,
        spec.settings,
        spec.views,
        sha256,
        path=spec.path,
    )


LibraryInput = str | os.PathLike[str] | LibrarySpec | ReferenceLibrary
"""A library file, ``'bundled'``, a checked spec or a built library."""


def resolve_library(
    library: LibraryInput, classifier: ViewClassifier, progress: ProgressCallback | None = None, network: str | None = None
) -> ReferenceLibrary:
    """A built library from any :data:`LibraryInput` (a file is checked, then described through ``classifier``)."""
    if isinstance(library, ReferenceLibrary):
        return library
    if isinstance(library, str) and library == BUNDLED:
        return bundled_library(network or DEFAULT_NETWORK)
    spec = library if isinstance(library, LibrarySpec) else load_library(library)
    return build_library(spec, classifier, progress)
