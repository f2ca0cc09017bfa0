"""Class names of the ImageNet-21k / -22k networks, from the WordNet lists that timm ships.

timm keeps, under ``timm/data/_info/``, the synset (WordNet ID) order of each ImageNet variant and
a synset -> lemmas table. A class is named by its first lemma (``'n03400231'`` -> ``'frying pan'``
of ``'frying pan, frypan, skillet'``); names that several classes share get their index appended
by :func:`~viewvote.networks.labels.unique_labels` (``'crane [1932]'``, ``'crane [6017]'``).

Label sets (:class:`~viewvote.networks.labels.LabelSet` values, registered with the networks
that use them):

- :data:`IMAGENET_21K`, ``'imagenet-21k'``: 21843 classes, Google's ImageNet-21k (fall 2011 plus two synsets), the
  head of timm's ``*.goog_in21k``, ``*.augreg_in21k`` and ``*.in21k`` weights;
- :data:`IMAGENET_22K`, ``'imagenet-22k'``: 21841 classes, the fall 2011 release (``fall11_whole.tar``), the head of
  timm's ``*.fb_in22k`` and ``*.ms_in22k`` weights.

The files are read without importing timm, only from its installed package folder.
"""

from __future__ import annotations

import csv
import importlib.util
from functools import cache
from pathlib import Path

from ..labels import LabelSet, unique_labels

SYNSET_FILES = {  # label set: synset list in timm/data/_info
    "imagenet-21k": "imagenet21k_goog_synsets.txt",
    "imagenet-22k": "imagenet22k_synsets.txt",
}
LEMMA_FILE = "imagenet_synset_to_lemma.txt"


def timm_info_dir() -> Path:
    """``timm/data/_info`` of the installed timm.

    Raises
    ------
    ModuleNotFoundError
        timm is not installed.
    """
    spec = importlib.util.find_spec("timm")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("the ImageNet-21k class names come with timm: pip install timm")
    return Path(next(iter(spec.submodule_search_locations))) / "data" / "_info"


@cache
def synsets(label_set: str) -> tuple[str, ...]:
    """WordNet IDs of a label set's classes in index order (``'n00004475'``, ...).

    Parameters
    ----------
    label_set : {'imagenet-21k', 'imagenet-22k'}
    """
    return tuple((timm_info_dir() / SYNSET_FILES[label_set]).read_text().split())


@cache
def synset_lemmas() -> dict[str, str]:
    """WordNet ID -> its comma-separated lemmas (``'n03400231'`` -> ``'frying pan, frypan, skillet'``)."""
    with open(timm_info_dir() / LEMMA_FILE, newline="", encoding="utf-8") as table:
        return {row[0]: row[1] for row in csv.reader(table, delimiter="\t") if len(row) >= 2}


def first_lemma(synset: str) -> str:
    """The first lemma of a synset, its most common name."""
    return synset_lemmas()[synset].split(",")[0].strip()


@cache
def imagenet_labels(label_set: str) -> tuple[str, ...]:
    """Unique class names of ``label_set`` in index order (first lemmas; shared ones get ``' [index]'``)."""
    return unique_labels([first_lemma(s) for s in synsets(label_set)])


def imagenet_21k_labels() -> tuple[str, ...]:
    """The 21843 ImageNet-21k (Google) class names."""
    return imagenet_labels("imagenet-21k")


def imagenet_22k_labels() -> tuple[str, ...]:
    """The 21841 ImageNet-22k (fall 2011) class names."""
    return imagenet_labels("imagenet-22k")


IMAGENET_21K = LabelSet("imagenet-21k", imagenet_21k_labels)
"""Google's ImageNet-21k (21843 classes)."""

IMAGENET_22K = LabelSet("imagenet-22k", imagenet_22k_labels)
"""The ImageNet fall 2011 release (21841 classes)."""
