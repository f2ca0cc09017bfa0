"""Reference libraries: labelled 3D models or photos, described once by a frozen network, matched to queries.

A library is a TOML file::

    network = "efficientnet_lite0"     # the feature extractor (any registered classifier)
    [descriptor]                       # optional: ReferenceSettings fields
    match = "nearest"
    [views]                            # optional: the references' ViewSphere (default: 30 x 7 = 210 views)
    azimuth_step = 12
    [[references]]
    label = "coffee mug"
    files = ["mugs/red_mug.obj"]       # relative to the library file; pkg:, sh3f: and ARCHIVE!/MEMBER too
    up = "z"
    [[references]]
    label = "part 4711"
    photos = ["photos/4711_a.jpg", "photos/4711_b.jpg"]

:func:`load_library` reads and checks it (every problem, one line each, nothing computed);
:func:`build_library` describes every reference through a :class:`~viewvote.pipeline.classifier.ViewClassifier`
(so through its result store: a library is described once and read back after) and returns a
:class:`ReferenceLibrary`, which matches query descriptors (:meth:`ReferenceLibrary.match`).
``"bundled"`` names the library viewvote ships: the household3d and realscan suite members by
category, described with EfficientNet-Lite0 (:func:`bundled_library`).
"""

from __future__ import annotations

import functools
import os
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._checker import FileChecker
from .._files import write_npz_atomic
from ..errors import SettingsError, ViewvoteError
from ..networks import get_network_spec
from ..networks.cards import looks_like_path
from ..settings import DEFAULT_NETWORK, DEFAULT_UP, UP_AXES, check_options, setting
from ..views import ViewSphere
from .descriptors import DEFAULT_POOLING, POOLINGS, ViewFeatures, centred
from .features import DEFAULT_LAYER, FEATURE_LAYERS
from .match import (
    DEFAULT_MATCH,
    DEFAULT_UNKNOWN_SHARE,
    MATCHES,
    Match,
    calibrate_threshold,
    label_similarities,
    loo_scores,
    rank_labels,
)

BUNDLED = "bundled"
"""The name of the library viewvote ships (``--references bundled``)."""

BUNDLED_DIR = Path(__file__).resolve().parent.parent / "data" / "references"
"""Where the bundled library's descriptors are kept, one ``.npz`` per network."""

REFERENCE_SPHERE = ViewSphere(azimuth_step=12)
"""The references' default views: 30 azimuths x 7 polar rings = 210 (household3d's sphere)."""

STAGE = "references"
"""The progress stage of describing a library's references (counted in references)."""

CENTRES = ("base", "library", "none")
"""What descriptors are centred on: the bundled library's mean, the library's own, or nothing."""

MIN_OWN_MEAN = 20
"""A library's own mean centres its descriptors (when no bundled mean fits) only from this many references:
the mean of a few references is close to each of them, and centring on it makes them look unlike."""

_TOP_KEYS = ("network", "weights", "descriptor", "views", "references", "description")
_REFERENCE_KEYS = ("label", "name", "files", "up", "photos")


@dataclass(frozen=True)
class ReferenceSettings:
    """How descriptors are made and matched (a library's ``[descriptor]`` table).

    Parameters
    ----------
    layer : {'penultimate', 'logits'}
        The classifier head's input features or its logits.
    pooling : {'mean', 'max'}
        View pooling (the mean is weighted by the solid angle of each view).
    centre : {'base', 'library', 'none'}
        What is subtracted before normalising (SimpleShot's CL2N): ``'base'``, the mean descriptor
        of the bundled library for the network (SimpleShot's base-class mean; a library's own mean
        when there is none and it has at least :data:`MIN_OWN_MEAN` references), ``'library'``, the
        library's own mean, or nothing.
    match : {'nearest', 'centroid'}
        A label's score: its most similar reference, or its references' centroid.
    unknown_share : float
        The leave-one-label-out share of library queries below the calibrated threshold.
    threshold : float or None
        A fixed similarity threshold for ``unknown`` instead of the calibrated one.
    """

    layer: str = setting(DEFAULT_LAYER, "the features a descriptor is made of", choices=FEATURE_LAYERS)
    pooling: str = setting(DEFAULT_POOLING, "how the views' features become one descriptor", choices=POOLINGS)
    centre: str = setting("base", "what descriptors are centred on before normalising", choices=CENTRES)
    match: str = setting(DEFAULT_MATCH, "a label's score: its nearest reference or its centroid", choices=MATCHES)
    unknown_share: float = setting(DEFAULT_UNKNOWN_SHARE, "share of leave-one-label-out queries marked unknown", ge=0, le=1)
    threshold: float | None = setting(None, "fixed similarity below which a query is unknown (default: calibrated)", ge=-1, le=1)

    def __post_init__(self) -> None:
        check_options(self)

    def to_dict(self) -> dict[str, object]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Reference:
    """One labelled reference of a library: a 3D model (its files and up axis) or photos.

    Attributes
    ----------
    label : str
        Free text ('refrigerator', 'part 4711').
    name : str
        Unique in the library.
    files : tuple of str
        Absolute paths of the model's files (empty for photos).
    up : str
    photos : tuple of str
        Absolute paths of photos (empty for a model).
    """

    label: str
    name: str
    files: tuple[str, ...] = ()
    up: str = DEFAULT_UP
    photos: tuple[str, ...] = ()


@dataclass(frozen=True)
class LibrarySpec:
    """A checked library file (:func:`load_library`): what to describe and how."""

    path: str
    network: str
    references: tuple[Reference, ...]
    views: ViewSphere = REFERENCE_SPHERE
    settings: ReferenceSettings = field(default_factory=ReferenceSettings)
    weights: str | None = None
    description: str = ""


class LibraryFileError(ViewvoteError):
    """A library file that cannot be used; ``problems`` lists every reason, each line names the file."""

    def __init__(self, path: str | os.PathLike[str], problems: Sequence[str]) -> None:
        self.path = os.fspath(path)
        self.problems = list(problems)
        super().__init__("\n".join(f"{self.path}: {p}" for p in self.problems))


def label_key(label: str) -> str:
    """A label compared case- and space-insensitively ('Coffee  Mug' and 'coffee mug' are one)."""
    return " ".join(label.casefold().split())


def load_library(path: str | os.PathLike[str]) -> LibrarySpec:
    """Read and check a library file; nothing is rendered or computed.

    Raises
    ------
    LibraryFileError
        Every problem, one line each: unreadable TOML, unknown keys, a missing file, an unknown
        network or one without features, a label spelled two ways, one reference listed twice.
    """

    file = Path(path)
    try:
        data = tomllib.loads(file.read_text("utf-8"))
    except FileNotFoundError:
        raise LibraryFileError(file, ["no such library file"]) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise LibraryFileError(file, [f"not a readable TOML file: {' '.join(str(exc).split())}"]) from None
    check = FileChecker(file)
    check.unknown_keys(data, _TOP_KEYS, "library")
    network = data.get("network", DEFAULT_NETWORK)
    if not isinstance(network, str):
        check.problem(f"network: expected a network name or a model card, got {network!r}")
        network = DEFAULT_NETWORK
    elif looks_like_path(network):  # a model card, relative to the library file
        network = os.fspath((file.parent / network).resolve())
    try:
        spec = get_network_spec(network)
        if spec.kind != "classifier":
            check.problem(f"network: {network!r} is a {spec.kind}, which gives no features; choose a classifier")
    except ViewvoteError as exc:
        check.problem(f"network: {exc}")
    weights = data.get("weights")
    weights_path = check.file(weights, "weights") if weights is not None else None
    descriptor = check.settings(ReferenceSettings, data.get("descriptor"), "descriptor")
    views = check.settings(ViewSphere, data.get("views"), "views")
    references = _references(check, data.get("references"))
    check.finish()
    if check.problems:
        raise LibraryFileError(file, check.problems)
    return LibrarySpec(
        os.fspath(file),
        get_network_spec(network).name,
        tuple(references),
        views[0] if data.get("views") is not None else REFERENCE_SPHERE,
        descriptor[0],
        weights_path,
        str(data.get("description", "")),
    )


def _references(check: FileChecker, value: object) -> list[Reference]:
    """The ``[[references]]`` entries, checked (see :func:`load_library`)."""
    if not isinstance(value, list) or not value or not all(isinstance(v, dict) for v in value):
        check.problem("references: expected one or more [[references]] tables")
        return []
    out: list[Reference] = []
    spellings: dict[str, str] = {}
    names: dict[str, str] = {}
    sources: dict[tuple[str, ...], str] = {}
    for i, entry in enumerate(value):
        where = f"references[{i}]"
        check.unknown_keys(entry, _REFERENCE_KEYS, where)
        label = entry.get("label")
        if not isinstance(label, str) or not label.strip():
            check.problem(f"{where}: label must be a non-empty string, got {label!r}")
            continue
        label = label.strip()
        key = label_key(label)
        if key in spellings and spellings[key] != label:
            check.problem(f"{where}: label {label!r} is {spellings[key]!r} spelled another way; write one label one way")
        spellings.setdefault(key, label)
        has_files, has_photos = "files" in entry, "photos" in entry
        if has_files == has_photos:
            check.problem(
                f"{where} ({label}): give either files (a 3D model) or photos, not {'both' if has_files else 'neither'}"
            )
            continue
        items = check.strings(entry["files" if has_files else "photos"], f"{where}.{'files' if has_files else 'photos'}")
        if not items:
            check.problem(f"{where} ({label}): no {'files' if has_files else 'photos'} listed")
            continue
        resolved = [check.file(item, f"{where}.{'files' if has_files else 'photos'}") for item in items]
        up = entry.get("up", DEFAULT_UP)
        if up not in UP_AXES:
            check.problem(f"{where}: up must be one of {', '.join(UP_AXES)}, got {up!r}")
        if None in resolved:
            continue
        paths = tuple(p for p in resolved if p is not None)
        if paths in sources:
            check.problem(f"{where}: lists the same {'files' if has_files else 'photos'} as {sources[paths]}")
            continue
        sources[paths] = where
        name = entry.get("name", f"{label} ({Path(paths[0]).name})")
        if not isinstance(name, str) or not name:
            check.problem(f"{where}: name must be a non-empty string, got {name!r}")
            continue
        if name in names:
            check.problem(f"{where}: name {name!r} is already {names[name]}'s")
        names.setdefault(name, where)
        out.append(Reference(label, name, paths if has_files else (), str(up), () if has_files else paths))
    return out


# ------------------------------------------------------------------------------------------------
# A built library


@dataclass
class ReferenceLibrary:
    """Descriptors of labelled references from one network, ready to match queries.

    Attributes
    ----------
    names, labels : list of str
        Per reference (R).
    descriptors : (R, D) float64
        Pooled view features, not normalised.
    network, weights_id : str
        The feature extractor.
    settings : ReferenceSettings
    views : ViewSphere
        The references' views (queries are described on their own sphere).
    sha256 : list of str
        Each reference's model files' (or photos') hash: a query with the same hash is not matched to it.
    groups : list of str
        Copies of one object share a group (left out together in calibration); default the name.
    path : str
        The library file, or ``'bundled'``.
    """

    names: list[str]
    labels: list[str]
    descriptors: NDArray[np.float64]
    network: str
    weights_id: str
    settings: ReferenceSettings = field(default_factory=ReferenceSettings)
    views: ViewSphere = REFERENCE_SPHERE
    sha256: list[str] = field(default_factory=list)
    groups: list[str] = field(default_factory=list)
    signatures: NDArray[np.float64] | None = None
    path: str = ""
    _threshold: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.descriptors = np.asarray(self.descriptors, np.float64)
        if self.descriptors.ndim != 2 or len(self.descriptors) != len(self.labels) or not len(self.labels):
            raise SettingsError(f"a library needs (R, D) descriptors for its R >= 1 labels, got {self.descriptors.shape}")
        self.sha256 = list(self.sha256) or [""] * len(self.labels)
        self.groups = list(self.groups) or list(self.names)
        self.mean = centring_mean(self.network, self.settings, self.descriptors)
        self.unit = centred(self.descriptors, self.mean)

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def distinct_labels(self) -> list[str]:
        return sorted(set(self.labels))

    @property
    def threshold(self) -> float:
        """The similarity below which a query is ``unknown``: fixed, or calibrated (once).

        Calibrated by leave-one-out: each reference with its own label left out is a query of a
        label the library lacks. A library of fewer than :data:`MIN_OWN_MEAN` references gives too
        few such scores; the bundled library's references (other objects than this library's,
        by hash) are added to them as queries the library does not hold, when their descriptors
        are made like this library's.
        """
        if self.settings.threshold is not None:
            return float(self.settings.threshold)
        if self._threshold is None:
            _, unknown = loo_scores(self.unit, self.labels, self.groups, self.settings.match)
            if len(self) < MIN_OWN_MEAN:
                unknown = np.concatenate([unknown, self.background_scores()])
            self._threshold = calibrate_threshold(unknown, self.settings.unknown_share)
        return self._threshold

    def background_scores(self) -> NDArray[np.float64]:
        """The best similarity of each bundled reference (not one of this library's files) to this library's labels."""
        path = bundled_path(self.network)
        if not fits_bundled(self.settings) or not path.is_file() or self.path == BUNDLED:
            return np.zeros(0)
        with np.load(path, allow_pickle=False) as z:
            others = np.asarray(z["descriptors"], np.float64)[~np.isin(z["sha256"], self.sha256)]
        if not len(others) or others.shape[1] != self.descriptors.shape[1]:
            return np.zeros(0)
        query = centred(others, self.mean)
        labels = self.distinct_labels
        return label_similarities(query, self.unit, self.labels, labels, self.settings.match).max(axis=1)

    def without(self, keep: NDArray[np.bool_] | Sequence[bool]) -> ReferenceLibrary:
        """The library of the references where ``keep`` is True (centred and calibrated anew)."""
        mask = np.asarray(keep, bool)
        if not mask.any():
            raise SettingsError("no reference is left in the library")
        pick = np.flatnonzero(mask)
        return ReferenceLibrary(
            [self.names[i] for i in pick],
            [self.labels[i] for i in pick],
            self.descriptors[mask],
            self.network,
            self.weights_id,
            self.settings,
            self.views,
            [self.sha256[i] for i in pick],
            [self.groups[i] for i in pick],
            None if self.signatures is None else self.signatures[mask],
            self.path,
        )

    def query_descriptor(self, features: ViewFeatures) -> NDArray[np.float64]:
        """(D,) the pooled descriptor of a query's view (or photo) features, made like the references'."""
        if features.layer != self.settings.layer:
            raise SettingsError(f"the query's features are {features.layer!r}, the library's {self.settings.layer!r}")
        return features.descriptor(self.settings.pooling)

    def match(self, descriptor: NDArray[np.floating], exclude_sha256: Iterable[str] = ()) -> Match:
        """The library's answer for one query descriptor (:meth:`query_descriptor`).

        Parameters
        ----------
        descriptor : (D,) float
        exclude_sha256 : iterable of str
            References with these hashes are left out (the query itself, when it is a reference).
        """
        excluded = set(exclude_sha256) - {""}
        library = self.without([s not in excluded for s in self.sha256]) if excluded & set(self.sha256) else self
        return library._match(np.asarray(descriptor, np.float64))

    def _match(self, descriptor: NDArray[np.float64]) -> Match:
        query = np.atleast_2d(descriptor - self.mean if self.mean is not None else descriptor)
        query = query / max(float(np.linalg.norm(query)), 1e-12)
        labels = self.distinct_labels
        scores = label_similarities(query, self.unit, self.labels, labels, self.settings.match)[0]
        ranking = rank_labels(scores, labels)
        best, similarity = ranking[0]
        own = [i for i, label in enumerate(self.labels) if label == best]
        nearest = own[int(np.argmax(self.unit[own] @ query[0]))]
        threshold = self.threshold
        return Match(best, similarity, similarity < threshold, threshold, self.names[nearest], ranking)

    def summary(self) -> dict[str, object]:
        """What ``result.json`` says of the library: its file, network, size, settings and threshold."""
        return {
            "library": self.path,
            "network": self.network,
            "weights": self.weights_id,
            "n_references": len(self),
            "n_labels": len(self.distinct_labels),
            "settings": self.settings.to_dict(),
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the library's descriptors and facts as one ``.npz`` (atomically)."""
        write_npz_atomic(
            path,
            names=np.array(self.names),
            labels=np.array(self.labels),
            descriptors=self.descriptors.astype(np.float32),
            sha256=np.array(self.sha256),
            groups=np.array(self.groups),
            signatures=np.zeros((len(self), 0)) if self.signatures is None else self.signatures,
            network=np.array(self.network),
            weights_id=np.array(self.weights_id),
            views=np.array(repr(self.views.to_dict())),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str], settings: ReferenceSettings | None = None) -> ReferenceLibrary:
        """Read a library written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as z:
            signatures = z["signatures"]
            return cls(
                [str(s) for s in z["names"]],
                [str(s) for s in z["labels"]],
                z["descriptors"].astype(np.float64),
                str(z["network"]),
                str(z["weights_id"]),
                settings or ReferenceSettings(),
                REFERENCE_SPHERE,
                [str(s) for s in z["sha256"]],
                [str(s) for s in z["groups"]],
                signatures if signatures.shape[1] else None,
                os.fspath(path),
            )


BUNDLED_SETTINGS = {"layer": DEFAULT_LAYER, "pooling": DEFAULT_POOLING}
"""How the bundled descriptors were made (a library made otherwise cannot use their mean)."""


@functools.cache
def bundled_mean(network: str) -> NDArray[np.float64] | None:
    """(D,) the mean of the bundled library's descriptors for ``network``, or None when there are none."""
    path = bundled_path(network)
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        return np.asarray(z["descriptors"], np.float64).mean(axis=0)


def fits_bundled(settings: ReferenceSettings) -> bool:
    """Whether descriptors made with ``settings`` compare with the bundled library's (same layer, pooling, ...)."""
    return all(getattr(settings, k) == v for k, v in BUNDLED_SETTINGS.items())


def centring_mean(network: str, settings: ReferenceSettings, descriptors: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The (D,) mean a library's descriptors are centred on (see :attr:`ReferenceSettings.centre`), or None."""
    if settings.centre == "none":
        return None
    base = bundled_mean(network) if settings.centre == "base" and fits_bundled(settings) else None
    if base is not None and base.shape == descriptors.shape[1:]:
        return base
    if settings.centre == "library" or len(descriptors) >= MIN_OWN_MEAN:
        return descriptors.mean(axis=0)
    return None


def bundled_path(network: str = DEFAULT_NETWORK) -> Path:
    """The bundled library's descriptors for ``network`` (``data/references/bundled-<network>.npz``)."""
    return BUNDLED_DIR / f"bundled-{network}.npz"


def bundled_library(network: str = DEFAULT_NETWORK, settings: ReferenceSettings | None = None) -> ReferenceLibrary:
    """The library viewvote ships: the household3d and realscan members by category.

    Raises
    ------
    SettingsError
        No bundled descriptors for ``network`` (the message lists the networks that have them).
    """
    path = bundled_path(network)
    if not path.is_file():
        have = sorted(p.stem.removeprefix("bundled-") for p in BUNDLED_DIR.glob("bundled-*.npz"))
        raise SettingsError(f"the bundled library has descriptors for {', '.join(have) or 'no network'}, not {network!r}")
    library = ReferenceLibrary.load(path, settings)
    library.path = BUNDLED
    return library
