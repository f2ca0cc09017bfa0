"""The study file: objects x networks x view spheres x render settings, read and checked before any work.

A study file is TOML (read with :mod:`tomllib`); paths are relative to the file. The smallest
useful one::

    networks = ["efficientnet_lite0", "efficientnet_lite1"]
    aggregations = ["majority", "soft"]
    [views]                      # or [[views]] tables for several spheres
    azimuth_step = 30
    max_polar = 120
    [negatives]                  # optional
    photos = ["photos/"]         # folders or files; "bundled": the photos bundled with installed packages
    models = ["duck.obj@y"]      # "path[@up]" or {name = "duck", files = ["duck.obj"], up = "y"}
    [categories]                 # optional: category word -> WordNet noun synset
    cup = "cup.n.01"
    [[objects]]
    name = "mug"
    files = ["mug/mug.obj"]
    up = "z"
    labels = ["coffee mug", "cup"]
    category = "cup"             # one of [categories]; an object with a category may have no labels

Beyond it: a network may be a table ``{name = "...", runtime = "torch", weights = "w.pt"}``; a
top-level ``runtime`` sets the default runtime; ``[render]`` / ``[[render]]`` tables hold
:class:`~viewvote.render.RenderSettings` fields as ``[views]`` holds
:class:`~viewvote.views.ViewSphere` fields; ``combinations = [{network = "...", views = 0,
render = 0}, ...]`` lists the combinations to run instead of their product (``views`` and
``render`` index the tables); ``[negatives] other_objects = true`` adds, to each object's
negatives, the views of the study's objects that share no accepted class with it; a
``[textures]`` table holds :class:`~viewvote.model.image_limits.ImageLimits` fields (``max_texture_mp =
16.8``, the largest texture of a model in megapixels, and ``oversize = "downscale"`` or
``"refuse"``: what a larger one gets when the model is loaded). A file may
be given as ``"pkg:<package>/<path>"``: a file inside an installed Python package (the
benchmark suites' models), ``"sh3f:<catalog>/<member>"`` a model of a Sweet Home 3D furniture
catalog on :func:`~viewvote.model.sh3f.catalog_dirs`, and ``"ARCHIVE!/MEMBER"`` a file inside a
zip archive (:mod:`viewvote.model.archive`).

An object's ``labels`` (accepted classes) are what its label accuracy is measured against; its
``category`` (a word of ``[categories]``) is what recognition by example is measured against. An
object with a category but no labels (ImageNet has no class for it) is rendered and classified
like the others, serves as a negative, and is left out of the label accuracy.

:func:`load_study` collects every problem (unknown network or class, missing file, duplicate name,
bad setting) and raises one :class:`StudyFileError` that lists them, one per line.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._checker import FileChecker
from ..aggregate.votes import VOTES
from ..errors import ViewvoteError, closest_names
from ..model.image_limits import DEFAULT_LIMITS, ImageLimits
from ..model.photos import bundled_photo_files, list_negative_files
from ..networks import get_network_spec, resolve_target
from ..networks.choice import NetworkChoice
from ..networks.wordnet import noun_synset
from ..references.library import BUNDLED, LibraryFileError, load_library
from ..render import RenderSettings
from ..settings import DEFAULT_RUNTIME, DEFAULT_UP, RUNTIMES, UP_AXES
from ..views import ViewSphere

BUNDLED_PHOTOS = "bundled"
"""The word that stands for the photos bundled with installed packages in ``[negatives] photos``."""


_TOP_KEYS = (
    "name",
    "description",
    "networks",
    "runtime",
    "aggregations",
    "views",
    "render",
    "combinations",
    "negatives",
    "categories",
    "objects",
    "references",
    "textures",
)
_OBJECT_KEYS = ("name", "files", "up", "labels", "category", "what", "source", "licence", "attribution")
_NEGATIVE_KEYS = ("photos", "models", "other_objects")


class StudyFileError(ViewvoteError):
    """A study file that cannot be run; ``problems`` lists every reason, each names the file."""

    def __init__(self, path: str | os.PathLike[str], problems: Sequence[str]) -> None:
        self.path = os.fspath(path)
        self.problems = list(problems)
        super().__init__("\n".join(f"{self.path}: {p}" for p in self.problems))


@dataclass(frozen=True)
class StudyModel:
    """One 3D model of a study (an object or a negative model).

    Attributes
    ----------
    name : str
        Unique among the study's objects (and among its negative models).
    files : tuple of str
        Absolute paths of the model's files (parts of one model).
    up : str
        The files' up axis.
    labels : tuple of str
        The accepted labels as written (class names, WNIDs or WordNet words); empty for negatives
        and for objects that have only a category.
    info : dict
        Free-text fields kept from the file (``what``, ``source``, ``licence``, ``attribution``).
    category : str or None
        The object's category (a key of :attr:`Study.categories`).
    """

    name: str
    files: tuple[str, ...]
    up: str = DEFAULT_UP
    labels: tuple[str, ...] = ()
    info: Mapping[str, str] = field(default_factory=dict)
    category: str | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {"name": self.name, "files": list(self.files), "up": self.up, "labels": list(self.labels)}
        if self.category is not None:
            out["category"] = self.category
        return {**out, **self.info}


@dataclass(frozen=True)
class StudyNetwork:
    """A network of a study with the runtime (and optionally the weights file) it runs with."""

    name: str
    runtime: str = DEFAULT_RUNTIME
    weights: str | None = None
    card: str | None = None
    """The absolute path of the model card (or model file or folder) of a user's own network."""

    @property
    def key(self) -> str:
        """What :func:`~viewvote.networks.get_network` takes in any process: the card's path, or the name."""
        return self.card or self.name

    def choice(self, weights: str | os.PathLike[str] | None = None) -> NetworkChoice:
        """The classifier choice that builds it in any process (``weights``: this process's copy of the weights file)."""
        return NetworkChoice(self.key, weights if weights is not None else self.weights, self.runtime)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "runtime": self.runtime, "weights": self.weights, "card": self.card}


@dataclass(frozen=True)
class Combination:
    """One (network, view sphere, render settings) combination, as indices into the study's lists."""

    network: int
    views: int
    render: int


@dataclass(frozen=True)
class StudyNegatives:
    """The negatives of a study: photo files, other models, and whether other objects count."""

    photos: tuple[str, ...] = ()
    models: tuple[StudyModel, ...] = ()
    other_objects: bool = False
    photo_sources: tuple[str, ...] = ()
    """The ``photos`` entries as written (folders, files or ``'bundled'``)."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "photos": list(self.photo_sources),
            "n_photos": len(self.photos),
            "models": [m.to_dict() for m in self.models],
            "other_objects": self.other_objects,
        }


@dataclass(frozen=True)
class Study:
    """A checked study: every name resolved, every file found (see :func:`load_study`)."""

    name: str
    path: str
    objects: tuple[StudyModel, ...]
    networks: tuple[StudyNetwork, ...]
    views: tuple[ViewSphere, ...]
    renders: tuple[RenderSettings, ...]
    combinations: tuple[Combination, ...]
    aggregations: tuple[str, ...]
    negatives: StudyNegatives | None = None
    description: str = ""
    categories: Mapping[str, str] = field(default_factory=dict)
    """Category word -> WordNet noun synset name (``'chair'`` -> ``'chair.n.01'``)."""
    references: str | None = None
    """A reference library (its absolute path, or ``'bundled'``): every object is also recognised by
    example with each classifier of the study, and scored against its category (or its labels)."""
    textures: ImageLimits = DEFAULT_LIMITS
    """The largest texture of a model and what a larger one gets (the ``[textures]`` table)."""

    @property
    def labelled(self) -> tuple[StudyModel, ...]:
        """The objects with accepted labels: those the label accuracy counts."""
        return tuple(o for o in self.objects if o.labels)

    def to_dict(self) -> dict[str, Any]:
        """The study's settings as plain JSON types (``study.json``'s ``study``)."""
        return {
            "name": self.name,
            "file": self.path,
            "description": self.description,
            "networks": [n.to_dict() for n in self.networks],
            "aggregations": list(self.aggregations),
            "views": [v.to_dict() for v in self.views],
            "renders": [r.to_dict() for r in self.renders],
            "combinations": [{"network": c.network, "views": c.views, "render": c.render} for c in self.combinations],
            "objects": [o.to_dict() for o in self.objects],
            "negatives": None if self.negatives is None else self.negatives.to_dict(),
            "categories": dict(self.categories),
            "references": self.references,
            **({} if self.textures == DEFAULT_LIMITS else {"textures": dataclasses.asdict(self.textures)}),
        }


SUITES_DIR = Path(__file__).resolve().parent.parent / "data" / "suites"


def suite_names() -> list[str]:
    """The benchmark suites shipped with viewvote (``data/suites/<name>/suite.toml``), sorted."""
    return sorted(p.parent.name for p in SUITES_DIR.glob("*/suite.toml"))


def suite_path(name: str) -> Path:
    """The study file of the benchmark suite ``name`` shipped with viewvote (``data/suites/<name>/suite.toml``)."""
    path = SUITES_DIR / name / "suite.toml"
    if not path.is_file():
        known = suite_names()
        hint = f"; known suites: {', '.join(known)}" if known else ""
        raise ViewvoteError(f"unknown benchmark suite {name!r}{hint}")
    return path


def load_study(path: str | os.PathLike[str]) -> Study:
    """Read and check a study file.

    Parameters
    ----------
    path : path
        The TOML file (see this module's docstring).

    Returns
    -------
    Study

    Raises
    ------
    StudyFileError
        Listing every problem found, one per line, each naming the file.
    """
    file = Path(path)
    check = FileChecker(file.resolve())
    try:
        data = tomllib.loads(file.read_text("utf-8"))
    except FileNotFoundError:
        raise StudyFileError(file, ["no such study file"]) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise StudyFileError(file, [f"not a readable TOML file: {' '.join(str(exc).split())}"]) from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise StudyFileError(file, ["not a readable TOML file: arrays or tables nested too deeply"]) from None
    check.unknown_keys(data, _TOP_KEYS, "top level")
    default_runtime = data.get("runtime", DEFAULT_RUNTIME)
    if default_runtime not in RUNTIMES:
        check.problem(f"runtime: unknown runtime {default_runtime!r}; expected one of {', '.join(RUNTIMES)}")
        default_runtime = DEFAULT_RUNTIME
    networks = _networks(check, data.get("networks"), default_runtime)
    aggregations = _aggregations(check, data.get("aggregations"))
    views = check.settings(ViewSphere, data.get("views"), "views")
    renders = check.settings(RenderSettings, data.get("render"), "render")
    categories = _categories(check, data.get("categories"))
    objects = _models(check, data.get("objects"), "objects", networks, need_labels=True, categories=categories)
    negatives = _negatives(check, data.get("negatives"), networks, {o.name for o in objects})
    combinations = _combinations(check, data.get("combinations"), networks, len(views), len(renders))
    references = _references(check, data.get("references"))
    textures = _textures(check, data.get("textures"))
    check.finish()
    if check.problems:
        raise StudyFileError(file, check.problems)
    return Study(
        name=str(data.get("name") or file.stem),
        path=os.fspath(file.resolve()),
        objects=tuple(objects),
        networks=tuple(networks),
        views=tuple(views),
        renders=tuple(renders),
        combinations=tuple(combinations),
        aggregations=tuple(aggregations),
        negatives=negatives,
        description=str(data.get("description", "")),
        categories=categories,
        references=references,
        textures=textures,
    )


def _textures(check: FileChecker, value: object) -> ImageLimits:
    """``[textures]``: one table of :class:`~viewvote.model.image_limits.ImageLimits` fields (none: the defaults)."""
    if isinstance(value, list):
        check.problem(f"textures: expected one table, got {len(value)}")
        return DEFAULT_LIMITS
    made = check.settings(ImageLimits, value, "textures")
    return made[0] if made else DEFAULT_LIMITS


def _references(check: FileChecker, value: object) -> str | None:
    """``references``: ``'bundled'`` or a library file (relative to the study file), checked now."""
    if value is None:
        return None
    if value == BUNDLED:
        return BUNDLED
    path = check.file(value, "references")
    if path is None:
        return None
    try:
        load_library(path)
    except LibraryFileError as exc:
        for problem in exc.problems:
            check.problem(f"references: {exc.path}: {problem}")
        return None
    return path


def _networks(check: FileChecker, value: object, default_runtime: str) -> list[StudyNetwork]:
    entries = [value] if isinstance(value, (str, dict)) else value
    if not isinstance(entries, list) or not entries:
        check.problem("networks: list at least one network")
        return []
    networks: list[StudyNetwork] = []
    for i, entry in enumerate(entries):
        table = {"name": entry} if isinstance(entry, str) else entry
        if not isinstance(table, dict) or not isinstance(table.get("name", table.get("card")), str):
            check.problem(f"networks[{i}]: expected a name or a table with a name or a card, got {entry!r}")
            continue
        check.unknown_keys(table, ("name", "card", "runtime", "weights"), f"networks[{i}]")
        card = os.fspath((check.base / table["card"]).resolve()) if isinstance(table.get("card"), str) else None
        try:
            name = get_network_spec(card or table["name"]).name
        except ViewvoteError as exc:
            check.problem(f"networks[{i}]: {exc}")
            continue
        if card is not None and "name" in table and table["name"] != name:
            check.problem(f"networks[{i}]: name {table['name']!r} but the card names its network {name!r}; leave 'name' out")
            continue
        runtime = table.get("runtime", default_runtime)
        if runtime not in RUNTIMES:
            check.problem(f"networks[{i}]: unknown runtime {runtime!r}; expected one of {', '.join(RUNTIMES)}")
            continue
        weights = check.file(table["weights"], f"networks[{i}].weights") if "weights" in table else None
        network = StudyNetwork(name, runtime, weights, card)
        if network in networks:
            check.problem(f"networks[{i}]: {name} ({runtime}) is listed twice")
            continue
        networks.append(network)
    return networks


def _aggregations(check: FileChecker, value: object) -> list[str]:
    if value is None:
        return list(VOTES)
    names = check.strings(value, "aggregations")
    for name in names:
        if name not in VOTES:
            hint = closest_names(name, VOTES, 1)
            check.problem(
                f"aggregations: unknown aggregation {name!r}; expected one of {', '.join(VOTES)}"
                + (f" (did you mean {hint[0]!r}?)" if hint else "")
            )
    if not names:
        check.problem("aggregations: list at least one aggregation")
    return [n for n in dict.fromkeys(names) if n in VOTES]


def _categories(check: FileChecker, value: object) -> dict[str, str]:
    """``[categories]``: word -> WordNet noun synset (``'chair.n.01'``), each synset checked in WordNet."""
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        check.problem(f'categories: expected a table of word = "synset.n.NN" strings, got {value!r}')
        return {}
    found: dict[str, str] = {}
    for word, synset in value.items():
        try:
            found[word] = noun_synset(synset).name()
        except ViewvoteError as exc:
            check.problem(f"categories.{word}: {exc}")
    return found


def _models(
    check: FileChecker,
    value: object,
    where: str,
    networks: Sequence[StudyNetwork],
    *,
    need_labels: bool,
    categories: Mapping[str, str] | None = None,
) -> list[StudyModel]:
    if value is None and not need_labels:
        return []
    if not isinstance(value, list) or (need_labels and not value):
        check.problem(f"{where}: list at least one [[{where}]] table" if need_labels else f"{where}: expected a list")
        return []
    models: list[StudyModel] = []
    seen: set[str] = set()
    for i, entry in enumerate(value):
        entry = _model_table(entry)
        label = f"{where}[{i}]"
        if not isinstance(entry, dict):
            check.problem(f"{label}: expected a table or 'path[@up]', got {entry!r}")
            continue
        check.unknown_keys(entry, _OBJECT_KEYS, label)
        name = entry.get("name")
        files = [check.file(f, label) for f in check.strings(entry.get("files", []), f"{label}.files")]
        if not files:
            check.problem(f"{label}: no files")
        if not isinstance(name, str) or not name.strip():
            name = Path(files[0]).stem if files and files[0] else f"{where}{i}"
            if need_labels:
                check.problem(f"{label}: every object needs a name")
        label = f"{where} {name!r}"
        if name in seen:
            check.problem(f"{label}: duplicate name")
        seen.add(name)
        up = entry.get("up", DEFAULT_UP)
        if up not in UP_AXES:
            check.problem(f"{label}: unknown up axis {up!r}; expected one of {', '.join(UP_AXES)}")
        labels = check.strings(entry.get("labels", []), f"{label}.labels") if need_labels else []
        category = entry.get("category")
        if category is not None and not isinstance(category, str):
            check.problem(f"{label}.category: expected a string, got {category!r}")
            category = None
        if category is not None and category not in (categories or {}):
            known = list(categories or {})
            hint = closest_names(category, known, 1)
            check.problem(
                f"{label}: category {category!r} is not one of [categories]"
                + (f" (did you mean {hint[0]!r}?)" if hint else "" if known else " (the file has no [categories] table)")
            )
        if need_labels and not labels and category is None:
            check.problem(f"{label}: no accepted labels (and no category)")
        for network in networks if labels else ():
            try:
                resolve_target(labels, get_network_spec(network.key).labels)
            except ViewvoteError as exc:
                check.problem(f"{label}: {exc} (in {network.name}'s classes)")
        info = {k: str(entry[k]) for k in ("what", "source", "licence", "attribution") if k in entry}
        models.append(StudyModel(name, tuple(f for f in files if f), up, tuple(labels), info, category))
    return models


def _model_table(entry: object) -> object:
    """A negative model written as ``'path[@up]'`` as the table it stands for."""
    if not isinstance(entry, str):
        return entry
    path, _, up = entry.rpartition("@")
    return {"files": [path], "up": up} if path and up in UP_AXES else {"files": [entry]}


def _negatives(
    check: FileChecker, value: object, networks: Sequence[StudyNetwork], object_names: set[str]
) -> StudyNegatives | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        check.problem(f"negatives: expected a table, got {value!r}")
        return None
    check.unknown_keys(value, _NEGATIVE_KEYS, "negatives")
    sources = check.strings(value.get("photos", []), "negatives.photos")
    photos: list[str] = []
    for source in sources:
        if source == BUNDLED_PHOTOS:
            bundled = bundled_photo_files()
            if not bundled:
                check.problem("negatives.photos: no bundled photos are installed (pip install scikit-image scikit-learn)")
            photos += map(os.fspath, bundled)
            continue
        try:
            photos += map(os.fspath, list_negative_files(check.base / source))
        except ViewvoteError as exc:
            check.problem(f"negatives.photos: {exc}")
        except (OSError, ValueError) as exc:  # a NUL byte, too long a name
            check.problem(f"negatives.photos: unusable path {source[:80]!r} ({' '.join(str(exc).split())[:80]})")
    models = _models(check, value.get("models"), "negatives.models", networks, need_labels=False)
    for model in models:
        if model.name in object_names:
            check.problem(f"negatives.models {model.name!r}: the name of an object too")
    other = value.get("other_objects", False)
    if not isinstance(other, bool):
        check.problem(f"negatives.other_objects: expected true or false, got {other!r}")
    if not photos and not models and other is not True:
        check.problem("negatives: no photos, models or other_objects: nothing to evaluate against")
    return StudyNegatives(tuple(dict.fromkeys(photos)), tuple(models), other is True, tuple(sources))


def _combinations(
    check: FileChecker, value: object, networks: Sequence[StudyNetwork], n_views: int, n_renders: int
) -> list[Combination]:
    if value is None:
        return [Combination(n, v, r) for n in range(len(networks)) for v in range(n_views) for r in range(n_renders)]
    if not isinstance(value, list) or not value:
        check.problem("combinations: expected a non-empty list of {network, views, render} tables")
        return []
    names = [n.name for n in networks]
    made: list[Combination] = []
    for i, entry in enumerate(value):
        if not isinstance(entry, dict):
            check.problem(f"combinations[{i}]: expected a table, got {entry!r}")
            continue
        check.unknown_keys(entry, ("network", "views", "render"), f"combinations[{i}]")
        network = entry.get("network", 0)
        index = names.index(network) if isinstance(network, str) and network in names else network
        views, render = entry.get("views", 0), entry.get("render", 0)
        if not isinstance(index, int) or not 0 <= index < len(networks):
            check.problem(f"combinations[{i}]: network {network!r} is not one of the study's networks")
        elif not isinstance(views, int) or not 0 <= views < n_views:
            check.problem(f"combinations[{i}]: views {views!r} is not an index of the [[views]] tables (0..{n_views - 1})")
        elif not isinstance(render, int) or not 0 <= render < n_renders:
            check.problem(f"combinations[{i}]: render {render!r} is not an index of the [[render]] tables (0..{n_renders - 1})")
        elif (combination := Combination(index, views, render)) not in made:
            made.append(combination)
    return made
