"""Label sets of the networks, and resolving a user's target names to class indices.

A target is one or more names: a string holds several separated by commas
(``'coffee mug, cup'``), a sequence one per item. Each name is resolved on its own, by the first
rule that matches:

1. **exact** -- a class name, compared with underscores as spaces; a case-sensitive match wins
   (``'Cardigan'`` is the dog, ``'cardigan'`` the sweater), else case-insensitive. A name also
   matches the classes :func:`unique_labels` suffixed (``'crane'`` -> ``'crane [134]'``, ``'crane [517]'``).
2. **wnid** -- an ImageNet WNID (``'n03063599'``) of a class.
3. **synonym** -- a WordNet lemma of a class's synset (``'polar bear'`` -> ice bear,
   ``'Tinca tinca'`` -> tench); plurals work (``'polar bears'``).
4. **hyponym** -- every class below a WordNet sense of the name (or of a WNID that is not a class):
   ``'bear'`` -> the four bear species, ``'dog'`` -> the 118 breeds, ``'n02084071'`` -> the same.
   All noun senses count, so a name with several may match unrelated classes; give the WNID of one
   sense to pick it.

Exact class names win over the hierarchy: ``'pot'`` is the class pot (flowerpot). Prefix a name with
``all:`` to ask for the hierarchy as well: ``'all:pot'`` is pot plus caldron, coffeepot, teapot
(everything below any sense of "pot" and below the matched classes).

Rules 2-4 need the label set's WNIDs (:attr:`LabelSet.wnids`; ImageNet-1k's come from timm) and
3-4 WordNet 3.0 (:mod:`.wordnet`, Debian ``wordnet-base``); exact names work without either.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import itertools
import json
import re
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._extras import available, package_file
from .._files import cache_dir, write_npz_atomic
from ..errors import SettingsError, UnknownNameError, ViewvoteError, closest_names, unknown_name
from . import wordnet

if TYPE_CHECKING:
    from nltk.corpus.reader.wordnet import Synset

HIERARCHY_PREFIX = "all:"
"""Prefix of a target name that asks for the classes below it too, even when it is a class."""

_UNIQUE_SUFFIX = re.compile(r" \[\d+\]$")


def base_label(label: str) -> str:
    """A class name without the ``' [index]'`` that :func:`unique_labels` appends: ``'crane [134]'`` -> ``'crane'``."""
    return _UNIQUE_SUFFIX.sub("", label)


def unique_labels(names: Sequence[str]) -> tuple[str, ...]:
    """Make repeated class names unique by appending ``[index]`` to each repeat.

    Some published ImageNet lists repeat names (Keras: two "crane", two "maillot"); votes are counted
    per label, so two classes must not share a name.
    """
    counts = Counter(names)
    return tuple(f"{name} [{i}]" if counts[name] > 1 else name for i, name in enumerate(names))


def literal_assignment(path: Path, name: str) -> object:
    """The value of the module-level assignment ``name = <literal>`` in the Python file ``path``.

    Raises
    ------
    KeyError
        The file assigns no literal to ``name``.
    """
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise KeyError(f"{path} assigns no literal to {name}")


@cache
def imagenet_1k_labels() -> tuple[str, ...]:
    """The 1000 ImageNet-1k class names in index order, as torchvision ships them.

    Read from torchvision's ``models/_meta.py`` without importing torchvision (which imports torch:
    seconds of start-up for a network that runs on ONNX Runtime or OpenVINO).
    """
    source = package_file("torchvision", "models", "_meta.py")
    if source is not None:
        with contextlib.suppress(KeyError, SyntaxError, ValueError):
            names = literal_assignment(source, "_IMAGENET_CATEGORIES")
            if isinstance(names, list) and len(names) == 1000:
                return unique_labels([str(n) for n in names])
    from torchvision.models._meta import _IMAGENET_CATEGORIES

    return unique_labels(_IMAGENET_CATEGORIES)


@cache
def timm_imagenet_wnids(subset: str = "imagenet-1k") -> tuple[str, ...]:
    """WNIDs of an ImageNet subset in class-index order, from the lists timm ships.

    Parameters
    ----------
    subset : str
        A subset timm's :class:`~timm.data.ImageNetInfo` knows: ``'imagenet-1k'``,
        ``'imagenet-21k-goog'`` (21843), ``'imagenet-21k-miil'``, ``'imagenet-22k'``, ``'imagenet-12k'`` ...

    Raises
    ------
    ViewvoteError
        timm is not installed.
    """
    if not available("timm"):
        raise ViewvoteError(f"the WNIDs of {subset} come from timm, which is missing: pip install timm")
    synsets = package_file("timm", "data", "_info", "imagenet_synsets.txt") if subset == "imagenet-1k" else None
    if synsets is not None:  # the file ImageNetInfo reads, without importing timm (and torch)
        return tuple(synsets.read_text(encoding="utf-8").split())
    from timm.data import ImageNetInfo

    return tuple(ImageNetInfo(subset).label_names())


def imagenet_1k_wnids() -> tuple[str, ...]:
    """WNIDs of the 1000 ImageNet-1k classes in index order (``[0]`` is tench, ``n01440764``)."""
    return timm_imagenet_wnids("imagenet-1k")


@dataclass(frozen=True)
class LabelSet:
    """A named class list: what a network's output indices mean.

    Networks share label sets by value (:data:`IMAGENET_1K`, ``zoo.detectors.COCO``...); a
    :class:`~viewvote.networks.spec.NetworkSpec` carries its own (the registry's label sets are
    those of its networks). Frozen and compared by name: the caches of the matching rules are
    keyed by it.

    Attributes
    ----------
    name : str
        Its key, e.g. ``'imagenet-1k'``.
    load : callable
        ``load() -> tuple of str``: the class names in index order, unique (see :func:`unique_labels`).
    wnids : callable or None
        ``wnids() -> sequence of str``: the classes' WordNet IDs in index order; a label set with
        them gets WNID, synonym and hierarchy matching.
    """

    name: str
    load: Callable[[], tuple[str, ...]] = field(repr=False, compare=False)
    wnids: Callable[[], Sequence[str]] | None = field(default=None, repr=False, compare=False)

    @property
    def labels(self) -> tuple[str, ...]:
        """The class names (loaded on first use by ``load``)."""
        return self.load()


IMAGENET_1K = LabelSet("imagenet-1k", imagenet_1k_labels, imagenet_1k_wnids)
"""The 1000 ILSVRC-2012 classes: torchvision's names, timm's WNIDs (sorted-WNID order)."""


def label_set_of(labels: Sequence[str], known: Iterable[LabelSet]) -> LabelSet | None:
    """The label set of ``known`` with WNIDs whose class names are ``labels``, or ``None``.

    ``None`` when the labels carry no WNIDs (COCO, zero-shot prompts, an unknown list).
    """
    labels = tuple(labels)
    for label_set in known:
        if label_set.wnids is not None:
            try:
                if label_set.labels == labels:
                    return label_set
            except (ImportError, ViewvoteError):
                continue
    return None


@cache
def _wnid_index(label_set: LabelSet) -> dict[str, int]:
    """WNID -> class index of a label set with WNIDs."""
    assert label_set.wnids is not None
    return {wnid: i for i, wnid in enumerate(label_set.wnids())}


@dataclass(frozen=True)
class _Hierarchy:
    """A label set's classes within WordNet.

    Attributes
    ----------
    below : dict
        WNID of a class or of any of its hypernyms -> indices of the classes at or below it.
    words : tuple of str
        The lemmas of those synsets, for suggestions.
    """

    below: dict[str, tuple[int, ...]]
    words: tuple[str, ...]


@cache
def _hierarchy(label_set: LabelSet) -> _Hierarchy:
    """Build (once) the inverted hypernym index of a label set; reads WordNet."""
    with wordnet.READ_LOCK:
        return _build_hierarchy(label_set)


def _build_hierarchy(label_set: LabelSet) -> _Hierarchy:
    memo: dict[str, frozenset[str]] = {}
    seen: dict[str, Synset] = {}
    below: dict[str, list[int]] = {}
    for wnid, index in _wnid_index(label_set).items():
        synset = wordnet.synset_of_wnid(wnid)
        if synset is None:  # a few ImageNet-21k ids are not WordNet 3.0 synsets
            continue
        for ancestor in wordnet.hypernym_wnids(synset, memo, seen):
            below.setdefault(ancestor, []).append(index)
    words = dict.fromkeys(w for key in below for w in wordnet.lemma_names(seen[key]))
    return _Hierarchy({k: tuple(sorted(v)) for k, v in below.items()}, tuple(words))


@dataclass(frozen=True)
class ClassTree:
    """A label set's classes as the nodes of WordNet's hypernym graph, for answers at any level.

    One node per distinct set of classes: a class itself, or the most specific synset above
    exactly those classes (a chain of synsets with one class below collapses into the class).

    Attributes
    ----------
    names : tuple of str
        Each node's name: the class name, or the synset's first lemma (``'dog'``).
    wnids : tuple of str
        Each node's WNID.
    classes : tuple of tuple of int
        The class indices at or below each node.
    membership : (M, C) scipy.sparse.csr_matrix of float64
        ``membership[m, c] = 1`` where class ``c`` is at or below node ``m``.
    """

    names: tuple[str, ...]
    wnids: tuple[str, ...]
    classes: tuple[tuple[int, ...], ...]
    membership: Any = field(repr=False)


@cache
def class_tree(label_set: LabelSet) -> ClassTree:
    """The :class:`ClassTree` of a label set with WNIDs.

    Built once from WordNet (whose loading takes seconds) and kept in viewvote's cache
    (``$VIEWVOTE_CACHE/wordnet/``), keyed by the label set's WNIDs and the WordNet folder.

    Raises
    ------
    WordNetUnavailableError
        WordNet is not installed.
    """
    folder = wordnet.wordnet_dir()
    if folder is None:
        raise wordnet.WordNetUnavailableError(f"a class hierarchy needs WordNet ({wordnet.missing_reason()})")
    wnids = tuple(label_set.wnids()) if label_set.wnids is not None else ()
    key = hashlib.sha256(json.dumps([label_set.name, wnids, str(folder)]).encode()).hexdigest()[:16]
    path = cache_dir("wordnet") / f"{label_set.name}-{key}.npz"
    with contextlib.suppress(OSError, ValueError, KeyError):
        with np.load(path) as saved:
            return _tree(
                tuple(saved["names"].tolist()), tuple(saved["wnids"].tolist()), saved["sizes"], saved["members"], len(wnids)
            )
    with wordnet.READ_LOCK:
        names, node_wnids, sets = _build_tree(label_set, wnids)
    sizes, members = np.array([len(c) for c in sets], np.int64), np.array([c for s in sets for c in s], np.int64)
    write_npz_atomic(path, names=np.array(names), wnids=np.array(node_wnids), sizes=sizes, members=members)
    return _tree(names, node_wnids, sizes, members, len(wnids))


def _build_tree(label_set: LabelSet, wnids: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...], list[tuple[int, ...]]]:
    """(names, WNIDs, class sets) of the nodes, fewest classes first; reads WordNet."""
    hierarchy, labels = _hierarchy(label_set), label_set.labels
    best: dict[tuple[int, ...], tuple[int, str, str]] = {}  # classes -> (specificity, wnid, name)
    for wnid, below in hierarchy.below.items():
        if len(below) == 1 and wnids[below[0]] == wnid:
            candidate = (10_000, wnid, labels[below[0]])  # the class itself names its own set
        else:
            synset = wordnet.synset_of_wnid(wnid)
            if synset is None:
                continue
            candidate = (synset.max_depth(), wnid, wordnet.lemma_names(synset)[0])
        if below not in best or candidate[0] > best[below][0]:
            best[below] = candidate
    for index, wnid in enumerate(wnids):  # classes that are not WordNet 3.0 synsets
        best.setdefault((index,), (10_000, wnid, labels[index]))
    sets = sorted(best, key=lambda classes: (len(classes), classes))
    return tuple(best[s][2] for s in sets), tuple(best[s][1] for s in sets), sets


def _tree(
    names: tuple[str, ...], wnids: tuple[str, ...], sizes: NDArray[np.int64], members: NDArray[np.int64], n_classes: int
) -> ClassTree:
    from scipy.sparse import csr_matrix

    indptr = np.concatenate([[0], np.cumsum(sizes)])
    membership = csr_matrix((np.ones(len(members)), members, indptr), shape=(len(sizes), n_classes))
    classes = tuple(tuple(int(c) for c in members[a:b]) for a, b in itertools.pairwise(indptr))
    return ClassTree(names, wnids, classes, membership)


# --------------------------------------------------------------------------------------------
# Matching


@dataclass(frozen=True)
class Match:
    """One class a target name resolved to, and how.

    Attributes
    ----------
    name : str
        The name as given (without the ``all:`` prefix).
    index : int
        Class index.
    label : str
        Class name.
    how : str
        ``'exact'``, ``'wnid'``, ``'synonym'`` or ``'hyponym'``.
    via : str or None
        The WordNet synset it matched through (``'bear.n.01 (n02131653)'``), for synonyms and hyponyms.
    wnid : str or None
        The class's WNID, where the label set has them.
    """

    name: str
    index: int
    label: str
    how: str
    via: str | None = None
    wnid: str | None = None

    @property
    def text(self) -> str:
        """One line for the CLI: ``"'bear' -> brown bear (hyponym of bear.n.01 (n02131653))"``."""
        how = {
            "exact": "exact class name",
            "wnid": "WNID",
            "synonym": f"WordNet synonym: {self.via}",
            "hyponym": f"hyponym of {self.via}",
        }[self.how]
        return f"{self.name!r} -> {self.label} ({how})"


def _spaced(text: str) -> str:
    """Underscores as spaces, runs of white space as one space, stripped."""
    return " ".join(text.replace("_", " ").split())


def _exact_classes(name: str, labels: Sequence[str]) -> list[int]:
    """Classes named ``name``: case-sensitive matches if any, else case-insensitive ones."""
    forms = [(_spaced(label), _spaced(base_label(label))) for label in labels]
    key = _spaced(name)
    hits = [i for i, form in enumerate(forms) if key in form]
    if not hits:
        key = key.lower()
        hits = [i for i, (full, base) in enumerate(forms) if key in (full.lower(), base.lower())]
    return hits


def _target_names(target: str | Sequence[str], labels: Sequence[str]) -> list[str]:
    """Split a target into names: a string at commas (unless the whole string is a class name)."""
    if isinstance(target, str):
        names = [target] if _exact_classes(target, labels) else target.split(",")
    else:
        names = list(target)
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise SettingsError("empty target: give a class name, a WNID or several separated by commas")
    return names


def _split_prefix(name: str) -> tuple[str, bool]:
    """``'all:pot'`` -> ``('pot', True)``; ``'pot'`` -> ``('pot', False)``."""
    if name[: len(HIERARCHY_PREFIX)].lower() == HIERARCHY_PREFIX:
        return name[len(HIERARCHY_PREFIX) :].strip(), True
    return name, False


def _wordnet_missing_error(name: str, labels: Sequence[str]) -> UnknownNameError | None:
    """The error for a name that needs WordNet when WordNet is missing, else ``None``."""
    reason = wordnet.missing_reason()
    if reason is None:
        return None
    suggestions = closest_names(name, labels)
    hint = f"; did you mean {', '.join(repr(s) for s in suggestions)}?" if suggestions else ""
    return wordnet.WordNetUnavailableError(
        f"unknown class {name!r}: it is not a class name, and synonyms, WNIDs and hypernyms need WordNet ({reason}); "
        f"exact class names work without it{hint}"
    )


def _synsets_of(name: str) -> list[Synset]:
    """The WordNet noun synsets a name or WNID stands for."""
    if wordnet.is_wnid(name):
        synset = wordnet.synset_of_wnid(name)
        return [synset] if synset is not None else []
    return wordnet.noun_synsets(name)


def _synonyms(name: str, synsets: list[Synset], labels: Sequence[str], label_set: LabelSet, wnids: Sequence[str]) -> list[Match]:
    """Rule 3: the classes that are one of ``synsets``."""
    index_of = _wnid_index(label_set)
    hits = [(index_of[wordnet.wnid_of(s)], s) for s in synsets if wordnet.wnid_of(s) in index_of]
    return [Match(name, i, labels[i], "synonym", wordnet.synset_text(s), wnids[i]) for i, s in hits]


def _hyponyms(name: str, roots: list[Synset], labels: Sequence[str], label_set: LabelSet, wnids: Sequence[str]) -> list[Match]:
    """Rule 4: the classes strictly below any of the synsets ``roots``."""
    below = _hierarchy(label_set).below
    return [
        Match(name, i, labels[i], "hyponym", wordnet.synset_text(s), wnids[i])
        for s in roots
        for i in below.get(wordnet.wnid_of(s), ())
        if wnids[i] != wordnet.wnid_of(s)
    ]


def _wordnet_matches(
    name: str, exact: list[Match], labels: Sequence[str], label_set: LabelSet, wnids: Sequence[str], everything: bool
) -> list[Match]:
    """Rules 2-4 for one name (``wnids``: the label set's); with ``everything`` (``all:``) the classes below ``exact`` too."""
    index_of = _wnid_index(label_set)
    found = list(exact)
    if wordnet.is_wnid(name) and name.lower() in index_of:
        i = index_of[name.lower()]
        found.append(Match(name, i, labels[i], "wnid", wnid=wnids[i]))
        if not everything:
            return found
    error = _wordnet_missing_error(name, labels)
    if error is not None:
        if found:  # 'all:' without WordNet: the exact classes only
            return found
        raise error
    synsets = _synsets_of(name)
    if not wordnet.is_wnid(name):
        found += _synonyms(name, synsets, labels, label_set, wnids)
    if everything or not found:
        roots = synsets + [s for m in found if (s := wordnet.synset_of_wnid(wnids[m.index])) is not None]
        found += _hyponyms(name, roots, labels, label_set, wnids)
    if not found:
        raise _unknown_class(name, labels, label_set, synsets)
    return found


def _unknown_class(name: str, labels: Sequence[str], label_set: LabelSet, synsets: list[Synset]) -> UnknownNameError:
    """An unknown name, with the closest class names and WordNet words that lead to classes."""
    suggestions = closest_names(name, [*labels, *_hierarchy(label_set).words])
    hint = f"; did you mean {', '.join(repr(s) for s in suggestions)}?" if suggestions else ""
    if synsets:
        senses = ", ".join(wordnet.synset_text(s) for s in synsets[:3])
        known = f" (WordNet knows it as {senses}, but no class of {label_set.name} is one)"
    else:
        known = " (no WordNet 3.0 noun synset has this WNID)" if wordnet.is_wnid(name) else ""
    return UnknownNameError(f"unknown class {name!r}{known}{hint}")


def _dedupe(matches: list[Match]) -> list[Match]:
    """Keep the first (strongest) match of each class."""
    first: dict[int, Match] = {}
    for m in matches:
        first.setdefault(m.index, m)
    return list(first.values())


def match_name(name: str, labels: Sequence[str], label_set: LabelSet | None = None) -> list[Match]:
    """Resolve one target name (see the module docstring for the rules).

    Parameters
    ----------
    name : str
        A class name, a WNID or a WordNet word, optionally prefixed ``all:``.
    labels : sequence of str
        The network's class names.
    label_set : LabelSet, optional
        The label set ``labels`` are (``NetworkSpec.classes``); without one, or one without WNIDs,
        only exact class names match.

    Raises
    ------
    UnknownNameError
        The name matches no class (the message suggests the closest names);
        :class:`~.wordnet.WordNetUnavailableError` if it might with WordNet installed.
    """
    name, everything = _split_prefix(name.strip())
    exact = [] if wordnet.is_wnid(name) else [Match(name, i, labels[i], "exact") for i in _exact_classes(name, labels)]
    if exact and not everything:
        return exact
    try:
        wnids = label_set.wnids() if label_set is not None and label_set.wnids is not None else ()
    except ViewvoteError as error:  # timm missing
        if exact:
            return exact
        raise wordnet.WordNetUnavailableError(
            f"unknown class {name!r}: it is not a class name, and {error}; exact class names work without it"
        ) from None
    if label_set is None or label_set.wnids is None or len(wnids) != len(labels):  # no WNIDs, or labels not this set's
        if exact:
            return exact
        raise unknown_name("class", name, labels)
    exact = [Match(m.name, m.index, m.label, m.how, wnid=wnids[m.index]) for m in exact]
    with wordnet.READ_LOCK:
        found = _wordnet_matches(name, exact, labels, label_set, wnids, everything)
    return sorted(_dedupe(found), key=lambda m: (m.how != "exact", m.index))


def match_target(target: str | Sequence[str], labels: Sequence[str], label_set: LabelSet | None = None) -> list[Match]:
    """All matches of all names of ``target``, in the order of the names."""
    return [m for name in _target_names(target, labels) for m in match_name(name, labels, label_set)]


def resolve_target(target: str | Sequence[str], labels: Sequence[str], label_set: LabelSet | None = None) -> list[int]:
    """Class indices of one or more target names.

    Parameters
    ----------
    target : str or sequence of str
        Names, each a class name (case-insensitive), a WNID (``'n03063599'``), a WordNet synonym of
        a class or a word whose hyponyms are classes (``'dog'``); ``all:name`` adds the hierarchy
        below a class name. A string may hold several names separated by commas
        (``'coffee mug, cup'``). The rules are in this module's docstring.
    labels : sequence of str
        The network's class names.
    label_set : LabelSet, optional
        The label set ``labels`` are (``NetworkSpec.classes``); rules 2-4 need one with WNIDs.
        :func:`viewvote.networks.resolve_target` finds it among the registered networks' label sets
        when the caller has only the class names.

    Returns
    -------
    list of int, sorted and without repeats.

    Raises
    ------
    UnknownNameError
        A name matches no class; the message suggests the closest class names and WordNet words.
        :class:`~.wordnet.WordNetUnavailableError` (a subclass) when the name is not a class name
        and WordNet (Debian ``wordnet-base``) is missing.
    SettingsError
        The target holds no name.
    """
    return sorted({m.index for m in match_target(target, labels, label_set)})


def describe_target(target: str | Sequence[str], labels: Sequence[str], label_set: LabelSet | None = None) -> dict[str, object]:
    """What ``target`` resolves to and how each class was matched, for the CLI to print.

    Parameters
    ----------
    target, labels, label_set
        As for :func:`resolve_target`.

    Returns
    -------
    dict
        ``target`` (as given, a list joined by ", "), ``label_set`` (its name if it has WNIDs, else None),
        ``indices`` and ``classes`` (sorted by index, as :func:`resolve_target`), and ``matches``:
        one dict per (name, class) with ``name``, ``index``, ``label``, ``how`` (exact / wnid /
        synonym / hyponym), ``via`` (the synset), ``wnid`` and ``text`` (one printable line).
    """
    matches = match_target(target, labels, label_set)
    indices = sorted({m.index for m in matches})
    return {
        "target": target if isinstance(target, str) else ", ".join(target),
        "label_set": label_set.name if label_set is not None and label_set.wnids is not None else None,
        "indices": indices,
        "classes": [labels[i] for i in indices],
        "matches": [{**asdict(m), "text": m.text} for m in matches],
    }
