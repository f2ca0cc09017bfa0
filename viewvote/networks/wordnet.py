"""WordNet 3.0, read lazily from Debian's ``wordnet-base`` through nltk's reader.

ImageNet names its classes by WordNet 3.0 noun synsets: a WNID is ``'n'`` followed by the
synset's 8-digit byte offset in ``data.noun`` (``n03063599`` is ``coffee_mug.n.01``). This module
turns names and WNIDs into synsets and walks the hypernym hierarchy; :mod:`.labels` uses it to
resolve targets such as ``'dog'`` to the dog breeds of a label set.

The database is the one Debian's ``wordnet-base`` installs in ``/usr/share/wordnet`` (or the
folder named by WordNet's own ``WNSEARCHDIR`` variable); nltk's :class:`WordNetCorpusReader` reads
it directly, no ``nltk.download`` needed. Nothing is read at import time; the reader is built on
first use (about 2 s) and cached. nltk's reader shares its open files and caches between threads, so
every read holds :data:`READ_LOCK` (the app resolves targets in several threads at once).
"""

from __future__ import annotations

import io
import os
import re
import threading
import warnings
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._extras import available
from ..errors import UnknownNameError

if TYPE_CHECKING:
    from nltk.corpus.reader.wordnet import Synset, WordNetCorpusReader

WORDNET_DIRS: tuple[str, ...] = ("/usr/share/wordnet",)
READ_LOCK = threading.RLock()
"""Held by every read of WordNet: concurrent reads through nltk's reader misread its files."""
"""Where to look for the database when ``WNSEARCHDIR`` is not set (Debian's ``wordnet-base``)."""

INSTALL_HINT = "apt-get install wordnet-base"

WNID_PATTERN = re.compile(r"^n\d{8}$")

# The 45 lexicographer files of WordNet 3.0 (lexnames(5WN)), in file-number order. nltk's reader
# needs them as a ``lexnames`` file, which Debian's wordnet-base does not install; they are part of
# the database format, not data about words.
LEXNAMES: tuple[str, ...] = (
    "adj.all",
    "adj.pert",
    "adv.all",
    "noun.Tops",
    "noun.act",
    "noun.animal",
    "noun.artifact",
    "noun.attribute",
    "noun.body",
    "noun.cognition",
    "noun.communication",
    "noun.event",
    "noun.feeling",
    "noun.food",
    "noun.group",
    "noun.location",
    "noun.motive",
    "noun.object",
    "noun.person",
    "noun.phenomenon",
    "noun.plant",
    "noun.possession",
    "noun.process",
    "noun.quantity",
    "noun.relation",
    "noun.shape",
    "noun.state",
    "noun.substance",
    "noun.time",
    "verb.body",
    "verb.change",
    "verb.cognition",
    "verb.communication",
    "verb.competition",
    "verb.consumption",
    "verb.contact",
    "verb.creation",
    "verb.emotion",
    "verb.motion",
    "verb.perception",
    "verb.possession",
    "verb.social",
    "verb.stative",
    "verb.weather",
    "adj.ppl",
)
_POS_NUMBERS = {"noun": 1, "verb": 2, "adj": 3, "adv": 4}


class WordNetUnavailableError(UnknownNameError):
    """WordNet (Debian ``wordnet-base``, read with nltk) is missing.

    Raised for a target that is not an exact class name, since synonyms, WNIDs of non-class
    synsets and hypernyms all need WordNet. It is an :class:`UnknownNameError`, so callers that
    report unknown names report this one too.
    """


def lexnames_text() -> str:
    """The ``lexnames`` file of WordNet 3.0 (``'NN\\tname\\tpos'`` lines), as nltk reads it."""
    return "".join(f"{i:02d}\t{name}\t{_POS_NUMBERS[name.split('.')[0]]}\n" for i, name in enumerate(LEXNAMES))


def wordnet_dir() -> Path | None:
    """The WordNet database folder: ``$WNSEARCHDIR`` if set, else the first of :data:`WORDNET_DIRS`
    holding ``data.noun``; ``None`` when there is none."""
    env = os.environ.get("WNSEARCHDIR")
    for folder in [env] if env else WORDNET_DIRS:
        if (Path(folder) / "data.noun").is_file() and (Path(folder) / "index.noun").is_file():
            return Path(folder).resolve()
    return None


def missing_reason() -> str | None:
    """Why WordNet cannot be read (one line with the fix), or ``None`` when it can."""
    if not available("nltk"):
        return "WordNet needs the Python package nltk: pip install nltk"
    if wordnet_dir() is None:
        where = os.environ.get("WNSEARCHDIR") or ", ".join(WORDNET_DIRS)
        return f"WordNet 3.0 is not installed (no data.noun in {where}): {INSTALL_HINT}"
    return None


def get_wordnet() -> WordNetCorpusReader:
    """The cached nltk reader of the WordNet 3.0 database.

    Raises
    ------
    WordNetUnavailableError
        nltk or the database is missing, or the database is not WordNet 3.0.
    """
    reason = missing_reason()
    if reason is not None:
        raise WordNetUnavailableError(f"{reason}; exact class names work without it")
    with READ_LOCK:
        return _reader(str(wordnet_dir()))


@lru_cache(maxsize=4)
def _reader(folder: str) -> WordNetCorpusReader:
    """Build nltk's reader for ``folder`` (a bare WordNet database such as Debian's)."""
    import nltk.data
    from nltk.corpus.reader.wordnet import WordNetCorpusReader

    class _FolderReader(WordNetCorpusReader):
        """nltk's reader, given the ``lexnames`` file when the folder lacks it and no OMW mapping."""

        def open(self, file: str) -> Any:
            if file == "lexnames" and not (Path(folder) / file).is_file():
                return io.StringIO(lexnames_text())
            return super().open(file)

        def map_wn(self, version: str = "wordnet") -> None:
            # Maps Open Multilingual Wordnet data between WordNet versions; it would load nltk's
            # downloadable 'wordnet' corpus, and viewvote uses English WordNet 3.0 only.
            return None

    if folder not in nltk.data.path:  # nltk reads only folders on its data path
        nltk.data.path.append(folder)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The multilingual functions are not available")
        reader = _FolderReader(folder, None)
    if reader.get_version() != "3.0":
        raise WordNetUnavailableError(
            f"{folder} holds WordNet {reader.get_version()}, but ImageNet's WNIDs are WordNet 3.0 offsets: {INSTALL_HINT}"
        )
    return reader


def wnid_of(synset: Synset) -> str:
    """The WNID of a noun synset (``'n'`` + 8-digit offset), e.g. ``'n02084071'`` for dog.n.01."""
    return f"n{synset.offset():08d}"


def is_wnid(text: str) -> bool:
    """Whether ``text`` has the form of a noun WNID (``n`` and 8 digits, any case)."""
    return bool(WNID_PATTERN.match(text.strip().lower()))


def synset_of_wnid(wnid: str) -> Synset | None:
    """The noun synset of a WNID, or ``None`` if no synset starts at that offset."""
    if not is_wnid(wnid):
        return None
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No WordNet synset found")
        return get_wordnet().synset_from_pos_and_offset("n", int(wnid.strip()[1:]))


SYNSET_NAME = re.compile(r"^[a-z0-9_.'-]+\.n\.\d{2}$")


def noun_synset(name: str) -> Synset:
    """The noun synset named ``name`` (``'chair.n.01'``).

    Raises
    ------
    UnknownNameError
        Not of the form ``lemma.n.NN``, or WordNet has no such synset (the message lists the word's senses).
    WordNetUnavailableError
        WordNet is not installed.
    """
    text = name.strip().lower()
    if not SYNSET_NAME.match(text):
        raise UnknownNameError(f"{name!r} is not a WordNet noun synset name such as 'chair.n.01'")
    wn = get_wordnet()
    with READ_LOCK:
        try:
            return wn.synset(text)
        except Exception:  # nltk raises WordNetError (or ValueError) for an unknown lemma or sense
            senses = [s.name() for s in wn.synsets(text.rsplit(".", 2)[0], "n")]
    hint = f"; its senses: {', '.join(senses[:8])}" if senses else ""
    raise UnknownNameError(f"WordNet has no noun synset {name!r}{hint}")


def noun_synsets(name: str) -> list[Synset]:
    """The noun senses of ``name`` (case-insensitive; spaces or underscores; plurals via morphy).

    For a collocation that WordNet does not know as given, the last word is reduced to its base
    form too (``'polar bears'`` -> polar_bear).
    """
    wn = get_wordnet()
    words = name.strip().replace("_", " ").split()
    if not words:
        return []
    found = wn.synsets("_".join(words), "n")
    if not found and len(words) > 1:
        base = wn.morphy(words[-1].lower(), "n")
        if base:
            found = wn.synsets("_".join([*words[:-1], base]), "n")
    return found


def hypernym_wnids(synset: Synset, memo: dict[str, frozenset[str]], seen: dict[str, Synset]) -> frozenset[str]:
    """WNIDs of ``synset`` and all its hypernyms (instance hypernyms included).

    ``memo`` caches the answer per WNID and ``seen`` collects every synset visited, so a whole
    label set's hierarchy costs one visit per synset.
    """
    key = wnid_of(synset)
    if key not in memo:
        seen[key] = synset
        parents = synset.hypernyms() + synset.instance_hypernyms()
        memo[key] = frozenset({key}).union(*(hypernym_wnids(p, memo, seen) for p in parents))
    return memo[key]


def lemma_names(synset: Synset) -> list[str]:
    """The synset's lemmas as words (``'coffee_mug'`` -> ``'coffee mug'``)."""
    return [name.replace("_", " ") for name in synset.lemma_names()]


def synset_text(synset: Synset) -> str:
    """Short description for messages: ``"bear.n.01 (n02131653)"``."""
    return f"{synset.name()} ({wnid_of(synset)})"
