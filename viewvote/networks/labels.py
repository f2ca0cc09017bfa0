"""Label sets of the networks, and resolving a user's target names to class indices."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from functools import lru_cache

from ..errors import unknown_name


def unique_labels(names: Sequence[str]) -> tuple[str, ...]:
    """Make repeated class names unique by appending ``[index]`` to each repeat.

    Some published ImageNet lists repeat names (Keras: two "crane", two "maillot"); votes are counted
    per label, so two classes must not share a name.
    """
    counts = Counter(names)
    return tuple(f"{name} [{i}]" if counts[name] > 1 else name for i, name in enumerate(names))


@lru_cache(maxsize=None)
def imagenet_1k_labels() -> tuple[str, ...]:
    """The 1000 ImageNet-1k class names in index order, as torchvision ships them."""
    from torchvision.models._meta import _IMAGENET_CATEGORIES

    return unique_labels(_IMAGENET_CATEGORIES)


LABEL_SETS = {"imagenet-1k": imagenet_1k_labels}


def get_labels(label_set: str) -> tuple[str, ...]:
    """Class names of a named label set (e.g. ``'imagenet-1k'``)."""
    if label_set not in LABEL_SETS:
        raise unknown_name("label set", label_set, LABEL_SETS)
    return LABEL_SETS[label_set]()


def resolve_target(target: str | Sequence[str], labels: Sequence[str]) -> list[int]:
    """Class indices of one or more target names.

    Parameters
    ----------
    target : str or sequence of str
        Class names, matched case-insensitively; a string may hold several separated by
        commas (``'coffee mug, cup'``). A name matches a class exactly, or one of the
        comma-separated synonyms torchvision packs into some names.
    labels : sequence of str
        The network's class names.

    Returns
    -------
    list of int, sorted and without repeats.

    Raises
    ------
    UnknownNameError
        A name matches no class; the message suggests the closest class names.
    """
    names = [t.strip() for t in (target.split(",") if isinstance(target, str) else target)]
    names = [n for n in names if n]
    if not names:
        raise ValueError("empty target")
    lowered = [label.lower() for label in labels]
    found: set[int] = set()
    for name in names:
        key = name.lower()
        hits = [i for i, label in enumerate(lowered) if label == key or label.split(" [")[0] == key]
        if not hits:
            raise unknown_name("class", name, labels)
        found.update(hits)
    return sorted(found)
