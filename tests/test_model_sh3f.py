"""Sweet Home 3D furniture catalogs: the Java properties reader, the installed catalogs, their up axes, bad files.

The properties reader is checked against the examples of ``java.util.Properties.load``'s own
documentation; the catalogs are Debian's ``sweethome3d-furniture`` (the README's install line),
whose item fields and model files are checked against each other: an item's height in the
catalog is the extent of its OBJ along the up axis that ``modelRotation`` gives.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from viewvote.model.archive import ArchiveError, materialize
from viewvote.model.sh3f import (
    CATALOG_FILE,
    DEFAULT_DIRS,
    PATH_VARIABLE,
    CatalogError,
    decode_properties,
    find_catalog,
    parse_properties,
    read_catalog,
    resolve_reference,
    up_axis,
)

CATALOG_DIR = Path(DEFAULT_DIRS[0])
"""Debian's sweethome3d-furniture, which the README's test command installs."""
CATALOG_SIZES = {"BlendSwap-CC-0": 175, "BlendSwap-CC-BY": 135, "KatorLegaz": 90, "Reallusion": 25, "Scopia": 395}
"""Items per catalog of sweethome3d-furniture 1.8 (its PluginFurnitureCatalog.properties files)."""


# -- the properties reader, against java.util.Properties.load's documented examples --------------------


def test_the_three_truth_lines_of_the_javadoc_give_one_key_and_value():
    for line in ("Truth = Beauty", " Truth:Beauty", "Truth                    :Beauty", "Truth\t=Beauty", "Truth Beauty"):
        assert parse_properties(line) == {"Truth": "Beauty"}, line


def test_continuation_lines_drop_their_leading_blanks():
    text = (
        "fruits                           apple, banana, pear, \\\n"
        "                                  cantaloupe, watermelon, \\\n"
        "    kiwi, mango\n"
    )
    assert parse_properties(text) == {"fruits": "apple, banana, pear, cantaloupe, watermelon, kiwi, mango"}


def test_a_key_alone_has_the_empty_value_and_escaped_separators_belong_to_the_key():
    assert parse_properties("cheeses\n") == {"cheeses": ""}
    assert parse_properties("\\:\\= = value") == {":=": "value"}
    assert parse_properties("key\\ with\\ blanks=v") == {"key with blanks": "v"}


def test_comments_escapes_and_line_ends():
    text = "# comment = no\r\n! also a comment\r  a=1\\t2\\n\\u00e9\\\\\rb : \\\\\\\nc\n=empty key\n"
    assert parse_properties(text) == {"a": "1\t2\né\\", "b": "\\c", "": "empty key"}
    assert parse_properties("a=1\na=2") == {"a": "2"}  # a later key replaces an earlier one
    assert parse_properties("# a comment ending in a backslash \\\nkey=v") == {"key": "v"}  # comments never continue
    assert parse_properties("a=b\\") == {"a": "b"}  # a continuation at the end of the file continues with nothing


def test_unicode_escapes_are_utf16_code_units():
    assert parse_properties("a=\\ud83d\\ude00") == {"a": "\U0001f600"}  # a surrogate pair is one character
    assert parse_properties("a=x\\ud83dy") == {"a": "x\ufffdy"}  # a lone half cannot be text


def test_a_malformed_unicode_escape_is_refused():
    with pytest.raises(ValueError, match="uxxxx"):
        parse_properties("a=\\u12G4")
    with pytest.raises(ValueError, match="uxxxx"):
        parse_properties("a=\\u12")


def test_properties_decode_as_utf8_else_latin1():
    assert decode_properties("name=Hôi An".encode()) == "name=Hôi An"
    assert decode_properties("name=Hôi An".encode("latin-1")) == "name=Hôi An"


def test_up_axis_of_model_rotations():
    assert up_axis(None) == "y" and up_axis("") == "y"
    assert up_axis("0 0 1 -1 0 0 0 -1 0") == "-x"  # the second row is where +Y comes from
    assert up_axis("1 0 0 0 0 1 0 -1 0") == "z"
    assert up_axis("0.99986255 0.016579868 0 -0.016579522 0.9998417 0.0064576734 0 -0.006456786 0.99997914") == "y"
    for bad in ("1 0 0", "1 0 0 0 nan 1 0 -1 0", "1 0 0 0 0 0 0 0 1"):
        with pytest.raises(ValueError):
            up_axis(bad)


# -- the installed catalogs ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def catalogs():
    return {stem: read_catalog(find_catalog(stem)) for stem in CATALOG_SIZES}


def test_every_installed_catalog_is_read_with_all_its_items(catalogs):
    assert {stem: len(c.items) for stem, c in catalogs.items()} == CATALOG_SIZES
    for catalog in catalogs.values():
        assert catalog.path.parent == CATALOG_DIR
        ids = [item.id for item in catalog.items]
        assert len(set(ids)) == len(ids)
        with zipfile.ZipFile(catalog.path) as archive:
            names = set(archive.namelist())
        assert all(item.model in names and item.model.endswith(".obj") for item in catalog.items)


def test_the_first_item_of_the_cc0_catalog_as_its_properties_file_writes_it(catalogs):
    catalog = catalogs["BlendSwap-CC-0"]
    assert catalog.name == "Blend Swap CC-0" and catalog.info["license"] == "Public domain"
    first = catalog.items[0]
    assert (first.index, first.id, first.name, first.category, first.creator) == (
        1,
        "Blend Swap CC-0#armchair",
        "Armchair",
        "Office",
        "Absfrm",
    )
    assert first.tags == ("Blend Swap", "Seat") and first.size_cm == (59.4, 62.7, 105.0) and first.up == "y"
    assert first.model == "blendswap-cc-0/armchair/armchair.obj" and not first.door_or_window
    assert catalog.item("Blend Swap CC-0#armchair") is first and catalog.item("/" + first.model) is first
    with pytest.raises(CatalogError, match=r"no item 'armchiar'.*did you mean"):
        catalog.item("armchiar")


def test_names_written_in_utf8_are_read_as_such(catalogs):
    names = {item.name for item in catalogs["Scopia"].items}
    assert "Frame Hôi An" in names and "Bill 10€" in names


def _extent_ratio(path: Path, up: str) -> float:
    """The OBJ's extent along ``up`` over its largest extent (parsed here, independently of trimesh)."""
    vertices = np.array(
        [line.split()[1:4] for line in path.read_text(errors="replace").splitlines() if line.startswith("v ")], float
    )
    extent = vertices.max(0) - vertices.min(0)
    return float(extent["xyz".index(up[-1])] / extent.max())


def test_the_catalog_height_is_the_extent_along_the_up_axis(catalogs):
    """Every item with a modelRotation and every 12th other one: height / largest size = up extent / largest extent."""
    checked, agree = 0, 0
    for catalog in catalogs.values():
        for item in catalog.items:
            if "modelRotation" not in item.properties and item.index % 12:
                continue
            width, depth, height = item.size_cm
            path = materialize(catalog.member_path(item))
            checked += 1
            agree += abs(_extent_ratio(path, item.up) - height / max(width, depth, height)) < 0.02
    assert checked >= 90
    assert agree >= 0.95 * checked, f"{agree} of {checked} items have their height along the up axis"


def test_a_reference_resolves_on_the_catalog_path(monkeypatch, tmp_path, catalogs):
    assert resolve_reference("sh3f:Scopia/scopia/cup/cup.obj") == f"{CATALOG_DIR}/Scopia.sh3f!/scopia/cup/cup.obj"
    mine = tmp_path / "Mine.sh3f"
    mine.write_bytes(catalogs["KatorLegaz"].path.read_bytes())
    monkeypatch.setenv(PATH_VARIABLE, f"/nonexistent:{tmp_path}")
    assert find_catalog("Mine") == mine
    for bad, message in (
        ("sh3f:Nowhere/a/b.obj", "no furniture catalog Nowhere.sh3f in /nonexistent, .*sweethome3d-furniture"),
        ("sh3f:Scopia", "expected sh3f:<catalog>/<path"),
        ("pkg:Scopia/a.obj", "expected sh3f:"),
    ):
        with pytest.raises(CatalogError, match=message):
            resolve_reference(bad)


# -- bad catalogs: one line naming the file -------------------------------------------------------------


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


@pytest.mark.parametrize(
    ("members", "message"),
    [
        ({"readme.txt": b"no catalog"}, f"not a Sweet Home 3D furniture catalog \\(no {CATALOG_FILE}\\)"),
        ({CATALOG_FILE: b"name#1=Chair\nid#1=x\n"}, "item #1 \\('Chair'\\) has no model"),
        ({CATALOG_FILE: b"model#1=/a.obj\nname#1=\\u00zz\n"}, "does not parse \\(malformed \\\\uxxxx"),
        ({CATALOG_FILE: b"model#3=/a.obj\nmodelRotation#3=1 0 0\n"}, "item #3: modelRotation must be 9 finite numbers"),
    ],
)
def test_bad_catalogs_give_one_line_naming_the_file(tmp_path, members, message):
    path = _zip(tmp_path / "bad.sh3f", members)
    with pytest.raises(CatalogError, match=message) as info:
        read_catalog(path)
    assert str(path.resolve()) in str(info.value) and "\n" not in str(info.value)


def test_a_file_that_is_no_zip_or_missing_is_refused(tmp_path):
    (tmp_path / "text.sh3f").write_text("not a zip")
    with pytest.raises(ArchiveError, match=r"text\.sh3f: not a readable zip archive"):
        read_catalog(tmp_path / "text.sh3f")
    with pytest.raises(CatalogError, match=r"missing\.sh3f: no such catalog"):
        read_catalog(tmp_path / "missing.sh3f")


def test_a_changed_catalog_is_read_anew(tmp_path):
    path = _zip(tmp_path / "c.sh3f", {CATALOG_FILE: b"model#1=/a.obj\nname#1=One\n"})
    assert read_catalog(path).items[0].name == "One"
    _zip(path, {CATALOG_FILE: b"model#1=/a.obj\nname#1=Another name\n"})
    assert read_catalog(path).items[0].name == "Another name"
