"""The household3d suite's manifest: it loads after the documented install, its labels and categories are
from fixed lists, duplicates are collapsed, and none of the models kept for independent checks is in it.

``viewvote/data/suites/household3d/suite.toml`` names models of Debian's sweethome3d-furniture
catalogs (the README's install line). The models kept out are found in the installed package and
compared with every member by name, by file hash and by geometry (the mesh signatures of
:mod:`viewvote.model.geometry`, which also collapse duplicate groups).
"""

from __future__ import annotations

import hashlib
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from kept_out import LEFT_OUT, REALSCAN_KEPT_OUT

from viewvote.model.archive import materialize
from viewvote.model.geometry import NEAR, MeshSignature, mesh_signature
from viewvote.model.model3d import model_sha256
from viewvote.model.sh3f import find_catalog, read_catalog
from viewvote.networks import get_network_spec, resolve_target
from viewvote.networks.wordnet import get_wordnet, noun_synset
from viewvote.study.spec import Study, load_study, suite_path

SUITE_DIR = Path(__file__).resolve().parent.parent / "viewvote" / "data" / "suites" / "household3d"
KEPT_OUT = (
    ("BlendSwap-CC-0", "Mailbox", "blendswap-cc-0/mofx_mailbox/mofx_mailbox.obj"),
    ("BlendSwap-CC-0", "Umbrella", "blendswap-cc-0/umbrella/umbrella.obj"),
    ("BlendSwap-CC-0", "Umbrella", "blendswap-cc-0/umbrellaFolded/umbrellaFolded.obj"),
    ("BlendSwap-CC-0", "Barrel", "blendswap-cc-0/barrel/barrel.obj"),
    ("BlendSwap-CC-0", "Basketball", "blendswap-cc-0/basketball/basketball.obj"),
)
"""The models kept for independent checks of the project: (catalog, its name in the catalog, its OBJ)."""


@pytest.fixture(scope="module")
def raw() -> dict[str, Any]:
    with (SUITE_DIR / "suite.toml").open("rb") as f:
        return tomllib.load(f)


@pytest.fixture(scope="module")
def study() -> Study:
    return load_study(suite_path("household3d"))


@pytest.fixture(scope="module")
def catalogs():
    return {stem: read_catalog(find_catalog(stem)) for stem in ("BlendSwap-CC-0", "BlendSwap-CC-BY", "KatorLegaz", "Scopia")}


def _item(catalogs, entry: dict[str, Any]):
    """The catalog and item of a member's ``sh3f:<catalog>/<member>`` file."""
    stem, _, member = entry["files"][0].removeprefix("sh3f:").partition("/")
    return stem, catalogs[stem].item(member)


@pytest.fixture(scope="module")
def signatures(study: Study) -> dict[str, MeshSignature]:
    return {o.name: mesh_signature(o.files) for o in study.objects}


def test_the_suite_loads_and_every_member_file_exists(study: Study, raw: dict[str, Any]):
    assert study.name == "household3d" and [n.name for n in study.networks] == raw["networks"]
    assert len(study.objects) == len(raw["objects"]) >= 150
    for obj, entry in zip(study.objects, raw["objects"], strict=True):
        assert obj.name == entry["name"]
        (reference,) = entry["files"]
        assert reference.startswith("sh3f:"), "members name their catalog, not a path of this machine"
        assert all(Path(f).is_file() for f in obj.files)
    assert study.negatives is not None and study.negatives.other_objects and study.negatives.photos


def test_at_least_20_categories_of_at_least_4_members_from_the_fixed_list(study: Study, raw: dict[str, Any]):
    counts = Counter(o.category for o in study.objects)
    assert set(counts) == set(study.categories) == set(raw["categories"])
    assert len(counts) >= 20 and min(counts.values()) >= 4, counts
    assert all(o.category in study.categories for o in study.objects)


def test_categories_are_wordnet_nouns_none_below_another(study: Study):
    get_wordnet()
    synsets = {word: noun_synset(name) for word, name in study.categories.items()}
    for word, synset in synsets.items():
        above = set(synset.closure(lambda s: s.hypernyms() + s.instance_hypernyms()))
        assert not [other for other, s in synsets.items() if other != word and s in above], word


def test_labels_are_classes_of_every_network_and_most_members_have_some(study: Study, raw: dict[str, Any]):
    for network in raw["networks"]:
        classes = get_network_spec(network).labels
        for obj in study.objects:
            assert len(set(obj.labels)) == len(obj.labels), obj.name
            if obj.labels:
                assert resolve_target(list(obj.labels), classes), obj.name
    labelled = len(study.labelled)
    assert labelled >= 150 and labelled == sum(1 for o in raw["objects"] if o["labels"])


def test_no_member_is_a_model_kept_for_independent_checks(study: Study, raw: dict[str, Any], catalogs, signatures):
    kept = []
    for stem, name, model in KEPT_OUT:
        item = catalogs[stem].item(model)
        assert item.name == name, f"{model} is not the catalog's {name!r}: the kept-out list is stale"
        path = materialize(catalogs[stem].member_path(item))
        kept.append((model, hashlib.sha256(path.read_bytes()).hexdigest(), model_sha256(path), mesh_signature([path])))
    for obj, entry in zip(study.objects, raw["objects"], strict=True):
        _, item = _item(catalogs, entry)
        for text in (obj.name, *entry["files"], entry["what"], item.name, item.id, *item.tags):
            assert not LEFT_OUT.search(text), f"{obj.name}: {text}"
        file_hash = hashlib.sha256(Path(obj.files[0]).read_bytes()).hexdigest()
        for model, kept_file, kept_model, kept_signature in kept:
            assert file_hash != kept_file and model_sha256(obj.files) != kept_model, f"{obj.name} is {model}"
            assert not signatures[obj.name].is_copy_of(kept_signature), f"{obj.name} has the geometry of {model}"


def test_no_member_is_a_copy_of_what_the_realscan_suite_keeps_out(study: Study, signatures, assets: Path):
    """The realscan suite's kept-out objects, found in the installed asset wheels and pybullet, by file hash and geometry."""
    import importlib.util

    spec = importlib.util.find_spec("pybullet_data")
    assert spec is not None and spec.submodule_search_locations, "pybullet is missing: pip install -e '.[test]'"
    roots = [assets, Path(next(iter(spec.submodule_search_locations)))]
    kept = [
        p
        for root in roots
        for p in root.rglob("*.obj")
        if REALSCAN_KEPT_OUT.search(p.relative_to(root).as_posix()) and "collision" not in p.parts
    ]
    assert len(kept) >= 20, "the realscan suite's kept-out objects are not where the asset wheels put them"
    member_hashes = {hashlib.sha256(Path(f).read_bytes()).hexdigest(): o.name for o in study.objects for f in o.files}
    for path in kept:
        assert hashlib.sha256(path.read_bytes()).hexdigest() not in member_hashes, path
        signature = mesh_signature([path])
        assert not [name for name, s in signatures.items() if s.is_copy_of(signature)], path


def test_duplicate_groups_are_collapsed(signatures: dict[str, MeshSignature]):
    keys = Counter(s.key for s in signatures.values())
    assert [name for name, s in signatures.items() if keys[s.key] > 1] == []
    names = list(signatures)
    near = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :] if signatures[a].distance(signatures[b]) < NEAR]
    assert near == [], "near copies (same mesh re-exported or rotated)"


def test_provenance_and_attribution(raw: dict[str, Any], catalogs):
    text = (SUITE_DIR / "ATTRIBUTION.md").read_text("utf-8")
    for entry in raw["objects"]:
        stem, item = _item(catalogs, entry)
        assert entry["up"] == item.up and entry["source"] == f"sweethome3d-furniture 1.8 ({stem}.sh3f)"
        assert f"`{entry['name']}`" in text and entry["attribution"] in text
        if stem == "BlendSwap-CC-BY":  # CC BY: the author is named
            assert entry["licence"] == "CC BY 3.0" and f"by {item.creator}" in entry["attribution"]
        for key in ("what", "licence", "attribution"):
            assert isinstance(entry[key], str) and len(entry[key]) >= 5


def test_the_readme_installs_the_catalogs():
    readme = (SUITE_DIR.parents[3] / "README.md").read_text("utf-8")
    test_command = next(line for line in readme.splitlines() if "pip install -e '.[test]'" in line)
    assert "sweethome3d-furniture" in test_command
    assert "viewvote study --suite household3d" in readme
