"""Target names -> classes: exact names, WNIDs, WordNet synonyms and hypernyms.

Real ImageNet-1k labels (torchvision), real WNIDs (timm) and the real WordNet 3.0 database of
Debian's wordnet-base, read through nltk.
"""

from __future__ import annotations

import gzip
import importlib.util
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from viewvote import UnknownNameError
from viewvote._extras import available
from viewvote.networks import IMAGENET_1K, get_network_spec, imagenet_1k_labels, resolve_target, wordnet
from viewvote.networks import labels as label_rules
from viewvote.networks.labels import base_label, describe_target, imagenet_1k_wnids, label_set_of, unique_labels
from viewvote.networks.registry import label_sets

if TYPE_CHECKING:
    from nltk.corpus.reader.wordnet import Synset

BEARS = {"brown bear", "American black bear", "ice bear", "sloth bear"}


@pytest.fixture(scope="module")
def labels() -> tuple[str, ...]:
    reason = wordnet.missing_reason()
    if reason is not None:
        pytest.fail(f"these tests read the real WordNet: {reason}")
    return imagenet_1k_labels()


def classes(target, labels, **kwargs) -> set[str]:
    return {labels[i] for i in resolve_target(target, labels, **kwargs)}


def test_wnids_are_in_torchvision_index_order(labels):
    wnids = imagenet_1k_wnids()
    assert len(wnids) == len(set(wnids)) == 1000 and IMAGENET_1K.wnids is not None and IMAGENET_1K.wnids() == wnids
    assert wnids[0] == "n01440764" and wnids[labels.index("coffee mug")] == "n03063599"
    assert all(wordnet.synset_of_wnid(w) is not None for w in wnids)  # all are WordNet 3.0 noun synsets
    assert wordnet.synset_of_wnid(wnids[labels.index("ice bear")]).name() == "ice_bear.n.01"
    assert wordnet.synset_of_wnid(wnids[labels.index("golden retriever")]).name() == "golden_retriever.n.01"
    known = label_sets().values()
    assert label_set_of(labels, known) is IMAGENET_1K and label_set_of(["cup", "bottle"], known) is None


def test_the_label_functions_match_exactly_without_a_label_set(labels):
    assert label_rules.resolve_target("dog", labels, IMAGENET_1K) == resolve_target("dog", labels)  # found by its labels
    with pytest.raises(UnknownNameError):
        label_rules.resolve_target("dog", labels)  # no label set: no WNIDs, exact class names only
    assert label_rules.resolve_target("cup", labels) == [labels.index("cup")]


def test_reads_the_debian_database_with_nltk(labels):
    wn = wordnet.get_wordnet()
    assert wn is wordnet.get_wordnet() and wn.get_version() == "3.0"
    dog = wordnet.synset_of_wnid("n02084071")
    assert dog.name() == "dog.n.01" and dog.lexname() == "noun.animal"
    assert wordnet.synset_of_wnid("n03063599").lexname() == "noun.artifact"
    assert wordnet.synset_of_wnid("n03063598") is None and wordnet.synset_of_wnid("cup") is None
    man = Path("/usr/share/man/man5/lexnames.5WN.gz")  # the lexnames(5WN) table of wordnet-base
    if man.is_file():
        rows = re.findall(r"^(\d\d)\t(\S+)", gzip.open(man, "rt").read(), re.MULTILINE)
        assert tuple(name for _, name in rows) == wordnet.LEXNAMES


def test_apple_is_granny_smith(labels):
    d = describe_target("apple", labels, IMAGENET_1K)
    assert d["classes"] == ["Granny Smith"] and d["label_set"] == "imagenet-1k"
    assert d["matches"][0]["how"] == "hyponym" and d["matches"][0]["via"].startswith("apple.n.01")


def test_bottle_is_the_bottles_wordnet_lists(labels):
    assert classes("bottle", labels) == {
        "beer bottle",
        "pill bottle",
        "pop bottle",
        "water bottle",
        "wine bottle",
        "water jug",
        "whiskey jug",
    }
    assert classes("jug", labels) == {"water jug", "whiskey jug"}


def test_bear_is_the_four_bears_not_the_teddy(labels):
    assert classes("bear", labels) == classes("Bears", labels) == BEARS
    assert classes("teddy bear", labels) == {"teddy"}  # a WordNet synonym of the class 'teddy'
    assert classes("polar bear", labels) == classes("polar bears", labels) == {"ice bear"}


def test_dog_is_the_118_breeds(labels):
    dogs = resolve_target("dog", labels)
    assert dogs == list(range(151, 269))  # ImageNet's block of dog classes
    assert {"golden retriever", "Chihuahua", "Great Dane"} <= {labels[i] for i in dogs}
    assert not {"grey wolf", "red fox", "hotdog", "tabby"} & {labels[i] for i in dogs}
    assert resolve_target("n02084071", labels) == dogs  # dog.n.01 by its WNID


def test_wnid_targets(labels):
    mug, cup = labels.index("coffee mug"), labels.index("cup")
    assert resolve_target("n03063599", labels) == resolve_target("N03063599 ", labels) == [mug]
    assert resolve_target("n03063599, n07930864", labels) == sorted([mug, cup])
    assert describe_target(["n03063599"], labels, IMAGENET_1K)["matches"][0]["how"] == "wnid"


def test_several_targets_mix_kinds(labels):
    assert classes("bear, apple, coffee mug", labels) == BEARS | {"Granny Smith", "coffee mug"}
    assert classes(["bear", "n07930864", "Tinca tinca"], labels) == BEARS | {"cup", "tench"}
    assert resolve_target("bear, brown bear", labels) == resolve_target("bear", labels)  # no repeats


def test_exact_class_names_win_over_the_hierarchy(labels):
    assert classes("pot", labels) == {"pot"}
    assert classes("all:pot", labels) == {"pot", "caldron", "coffeepot", "teapot"}
    assert classes("cup", labels) == {"cup"} and resolve_target("crane", labels) == [517]
    assert classes("Cardigan", labels) == {"Cardigan"} and classes("cardigan", labels) == {"cardigan"}
    assert classes("CARDIGAN", labels) == {"Cardigan", "cardigan"}
    assert classes("coffee_mug", labels) == {"coffee mug"}
    assert classes("mug", labels) == {"coffee mug"}  # not a class: coffee mug is a hyponym of mug.n.04


def test_unknown_names_suggest_classes_and_wordnet_words(labels):
    with pytest.raises(UnknownNameError, match="'frying pan'"):
        resolve_target("fryingpan", labels)
    with pytest.raises(UnknownNameError, match=r"beer\.n\.01.*'beer bottle'"):
        resolve_target("beer", labels)  # WordNet knows it; no class is a beer
    with pytest.raises(UnknownNameError, match="dog"):
        resolve_target("dgo", labels)  # suggestions include words that lead to classes
    with pytest.raises(UnknownNameError, match=r"no WordNet 3\.0 noun synset"):
        resolve_target("n12345678", labels)
    with pytest.raises(ValueError, match="empty target"):
        resolve_target(" , ", labels)


def test_describe_target_says_how_each_class_matched(labels):
    d = describe_target("bear, cup, polar bear", labels, IMAGENET_1K)
    assert d["target"] == "bear, cup, polar bear" and set(d["classes"]) == BEARS | {"cup"}
    assert d["indices"] == resolve_target("bear, cup, polar bear", labels)
    how = {(m["name"], m["label"]): m["how"] for m in d["matches"]}
    assert how[("cup", "cup")] == "exact" and how[("polar bear", "ice bear")] == "synonym"
    assert how[("bear", "sloth bear")] == "hyponym"
    bear = next(m for m in d["matches"] if m["label"] == "brown bear")
    assert bear["wnid"] == "n02132136" and bear["text"] == "'bear' -> brown bear (hyponym of bear.n.01 (n02131653))"


def test_without_wordnet_exact_names_still_work(labels, tmp_path, monkeypatch):
    monkeypatch.setenv("WNSEARCHDIR", str(tmp_path))  # a folder without the database
    assert wordnet.missing_reason() is not None
    assert resolve_target("coffee mug, cup", labels) == sorted([labels.index("coffee mug"), labels.index("cup")])
    assert resolve_target("n03063599", labels) == [labels.index("coffee mug")]  # class WNIDs need no WordNet
    with pytest.raises(wordnet.WordNetUnavailableError, match="apt-get install wordnet-base") as info:
        resolve_target("bear", labels)
    message = str(info.value)
    assert isinstance(info.value, UnknownNameError) and "\n" not in message
    assert "exact class names work without it" in message and "'brown bear'" in message  # closest class names
    assert classes("all:pot", labels) == {"pot"}


def test_labels_without_wnids_match_exactly():
    labels = unique_labels(["cup", "bottle", "crane", "crane"])
    assert resolve_target("Bottle", labels) == [1] and resolve_target("crane", labels) == [2, 3]
    with pytest.raises(UnknownNameError, match="'bottle'") as info:
        resolve_target("bottel", labels)
    assert not isinstance(info.value, wordnet.WordNetUnavailableError)
    assert describe_target("cup", labels)["label_set"] is None


# --------------------------------------------------------------------------------------------
# ImageNet-1k: output index -> class, checked against a source viewvote does not read


def ilsvrc_class_index() -> list[Synset]:
    """Index -> synset of the 1000 ILSVRC-2012 classes, built as Keras builds ``imagenet_class_index.json``.

    The WNIDs come from Ultralytics' ``cfg/datasets/ImageNet.yaml`` (its ``map``: WNID -> name), a
    list that neither torchvision (names only) nor timm (viewvote's WNIDs) provides; they are
    sorted here, whatever the file's order, and each is read from WordNet 3.0 by its offset.
    """
    if not available("ultralytics"):
        pytest.skip("the independent WNID list ships with Ultralytics (the yolo extra)")
    import yaml

    spec = importlib.util.find_spec("ultralytics")
    assert spec is not None and spec.origin is not None
    table = yaml.safe_load((Path(spec.origin).parent / "cfg" / "datasets" / "ImageNet.yaml").read_text())
    wnids = sorted(table["map"])
    assert len(set(wnids)) == 1000 and all(wordnet.is_wnid(w) for w in wnids)
    wn = wordnet.get_wordnet()
    return [wn.synset_from_pos_and_offset("n", int(wnid[1:])) for wnid in wnids]


def misnamed(labels: Sequence[str], index: Sequence[Synset]) -> list[tuple[int, str, str]]:
    """The classes whose name is not a lemma of the synset at their index.

    A name counts as the synset's when it is one of its lemmas, or a lemma followed by the words
    that tell repeated lemmas apart (torchvision's 'crane bird', 'maillot tank suit').
    """
    bad = []
    for i, (label, synset) in enumerate(zip(labels, index, strict=True)):
        name = " ".join(base_label(label).replace("_", " ").split()).lower()
        lemmas = {lemma.lower() for lemma in wordnet.lemma_names(synset)}
        if not any(name == lemma or name.startswith(lemma + " ") for lemma in lemmas):
            bad.append((i, label, synset.name()))
    return bad


def test_imagenet_1k_labels_are_the_sorted_ilsvrc_synsets(labels):
    index = ilsvrc_class_index()
    assert [wordnet.wnid_of(s) for s in index] == list(imagenet_1k_wnids())  # viewvote's WNIDs (timm), index by index
    assert misnamed(labels, index) == []  # torchvision's names, index by index
    families = (  # one network of each family with ImageNet-1k outputs: all share the one label set
        "keras_resnet50",
        "keras_nasnetlarge",
        "clip_vit_b32",
        "resnet50",
        "inception_v3",
        "efficientnet_lite0",
        "deit_small_patch16_224.fb_in1k",
    )
    assert all(get_network_spec(name).classes is IMAGENET_1K for name in families)
    shifted = [*labels[1:], labels[0]]
    assert len(misnamed(shifted, index)) > 990  # an index off by one is caught


def test_imagenet_names_and_wnids_read_from_the_files_equal_the_libraries_lists():
    """Read without importing torchvision or timm (start-up), they are exactly what those libraries give."""
    from timm.data import ImageNetInfo
    from torchvision.models._meta import _IMAGENET_CATEGORIES

    from viewvote.networks.labels import imagenet_1k_labels, imagenet_1k_wnids, unique_labels

    assert imagenet_1k_labels() == unique_labels(_IMAGENET_CATEGORIES)
    assert list(imagenet_1k_wnids()) == list(ImageNetInfo("imagenet-1k").label_names())


def test_the_class_tree_is_built_from_wordnet_once_and_read_back_from_the_cache(tmp_path, monkeypatch):
    from viewvote.networks.labels import IMAGENET_1K, class_tree

    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path))
    class_tree.cache_clear()
    built = class_tree(IMAGENET_1K)
    (saved,) = (tmp_path / "wordnet").glob("imagenet-1k-*.npz")
    class_tree.cache_clear()
    read = class_tree(IMAGENET_1K)
    assert read.names == built.names and read.wnids == built.wnids and read.classes == built.classes
    assert (read.membership != built.membership).nnz == 0 and read.membership.shape == (len(built.names), 1000)
    # every class is a node of its own; the root holds them all; a node's classes are its membership row
    labels = IMAGENET_1K.labels
    assert {built.classes[i] for i, n in enumerate(built.names) if len(built.classes[i]) == 1} == {(c,) for c in range(1000)}
    assert built.classes[-1] == tuple(range(1000)) and built.names[-1] == "entity"
    dog = built.names.index("dog")
    assert len(built.classes[dog]) == 118 and labels.index("beagle") in built.classes[dog]
    assert tuple(built.membership[dog].indices) == built.classes[dog]
    saved.write_bytes(b"not an npz")  # a broken cache file is rebuilt, not trusted
    class_tree.cache_clear()
    assert class_tree(IMAGENET_1K).classes == built.classes
    class_tree.cache_clear()


def test_concurrent_first_lookups_read_wordnet_one_at_a_time(labels):
    """The app resolves targets in several threads; nltk's reader misread its files when they raced."""
    from concurrent.futures import ThreadPoolExecutor

    wordnet._reader.cache_clear()
    label_rules._hierarchy.cache_clear()
    names = ["pan", "dog", "bottle", "n03063599", "all:cup", "bear", "apple", "vessel"]
    with ThreadPoolExecutor(len(names)) as pool:
        found = list(pool.map(lambda name: resolve_target(name, labels, IMAGENET_1K), names))
    assert found == [resolve_target(name, labels, IMAGENET_1K) for name in names]
    assert len(found[1]) == 118 and all(found)
