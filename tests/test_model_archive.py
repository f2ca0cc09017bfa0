"""Models inside zip archives: ``ARCHIVE!/MEMBER`` loads exactly as the unzipped files do, once, and bad archives fail cleanly.

The archives are written here from the bundled real scan (OBJ + MTL + 4096 px texture); the
Sweet Home 3D catalogs of Debian's sweethome3d-furniture are zips of the same kind.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

from viewvote import load_model
from viewvote.model import archive as archive_module
from viewvote.model.archive import (
    ArchiveError,
    ArchiveLimits,
    archive_member_path,
    materialize,
    split_archive_path,
)
from viewvote.model.model3d import model_sha256, source_files
from viewvote.model.sh3f import find_catalog


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A private viewvote cache, so every test extracts afresh."""
    monkeypatch.setenv("VIEWVOTE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def zipped_frypan(tmp_path, frypan_path) -> Path:
    """The bundled scan's files in a zip under ``scans/pan/`` beside an unrelated folder."""
    path = tmp_path / "models.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for file in source_files([frypan_path]):
            archive.write(file, f"scans/pan/{file.name}")
        archive.writestr("other/readme.txt", "not part of the pan")
    return path


def test_split_and_join_archive_paths(tmp_path):
    assert split_archive_path("a/b.zip!/x/y.obj") == (Path("a/b.zip"), "x/y.obj")
    assert split_archive_path("/c/Catalog.SH3F!/m.obj") == (Path("/c/Catalog.SH3F"), "m.obj")
    assert split_archive_path("plain/file.obj") is None
    assert split_archive_path("odd!/name.obj") is None  # no archive before the separator
    odd = tmp_path / "odd!name"
    odd.write_bytes(b"")
    assert split_archive_path(f"{odd}!/m.obj") == (odd, "m.obj")  # an existing file counts, whatever its name
    assert archive_member_path("a.zip", "/x/y.obj") == "a.zip!/x/y.obj"


def test_a_zipped_model_loads_exactly_as_its_files(cache, zipped_frypan, frypan_path):
    reference = archive_member_path(zipped_frypan, f"scans/pan/{frypan_path.name}")
    zipped, plain = load_model(reference, up="z"), load_model(frypan_path, up="z")
    assert zipped.sha256 == plain.sha256 == model_sha256(reference) == model_sha256(frypan_path)
    assert zipped.is_textured and len(zipped.parts) == len(plain.parts)
    for a, b in zip(zipped.parts, plain.parts, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.texture, b.texture)
    extracted = materialize(reference)
    assert extracted.is_relative_to(cache / "archives")
    assert sorted(p.name for p in extracted.parent.iterdir()) == sorted(p.name for p in source_files([frypan_path]))
    assert not (extracted.parent.parent.parent / "other").exists()  # only the member's folder is extracted


def test_the_member_is_extracted_once_and_anew_when_the_archive_changes(cache, zipped_frypan, frypan_path, monkeypatch):
    reference = archive_member_path(zipped_frypan, f"scans/pan/{frypan_path.name}")
    first = materialize(reference)

    def fail(*args, **kwargs):
        raise AssertionError("extracted again")

    monkeypatch.setattr(archive_module, "_extract_once", fail)
    assert materialize(reference) == first
    monkeypatch.undo()
    monkeypatch.setenv("VIEWVOTE_CACHE", str(cache))
    with zipfile.ZipFile(zipped_frypan, "a") as archive:
        archive.writestr("scans/pan/notes.txt", "a new file beside the model")
    second = materialize(reference)
    assert second != first and (second.parent / "notes.txt").is_file() and first.is_file()


def test_concurrent_first_extractions_agree(cache, zipped_frypan, frypan_path):
    reference = archive_member_path(zipped_frypan, f"scans/pan/{frypan_path.name}")
    found: list[Path] = []
    errors: list[BaseException] = []

    def extract() -> None:
        try:
            found.append(materialize(reference))
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=extract) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(set(found)) == 1
    assert [p.name for p in (cache / "archives").iterdir()] == [found[0].parts[-4]]  # no scratch folder left


def test_an_sh3f_member_loads_from_the_installed_catalog(cache):
    model = load_model(archive_member_path(find_catalog("Scopia"), "scopia/cup/cup.obj"), up="y")
    assert model.is_textured and model.n_faces > 100


@pytest.mark.parametrize(
    ("member", "message"),
    [
        ("scans/pan/missing.obj", "holds no file 'scans/pan/missing.obj' \\(1 .obj files\\); did you mean"),
        ("scans/pan", "holds no file 'scans/pan'"),
    ],
)
def test_a_missing_member_is_one_line_naming_the_archive(cache, zipped_frypan, member, message):
    with pytest.raises(ArchiveError, match=message) as info:
        load_model(archive_member_path(zipped_frypan, member))
    assert str(zipped_frypan) in str(info.value) and "\n" not in str(info.value)


def test_a_missing_or_broken_archive_and_a_whole_archive_are_refused(cache, tmp_path, zipped_frypan):
    with pytest.raises(ArchiveError, match=r"nothere\.zip: no such file"):
        load_model(f"{tmp_path}/nothere.zip!/a.obj")
    (tmp_path / "broken.zip").write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(ArchiveError, match=r"broken\.zip: not a readable zip archive"):
        load_model(f"{tmp_path}/broken.zip!/a.obj")
    with pytest.raises(
        ArchiveError,
        match=r"models\.zip: a zip archive; name the model inside it, as .*models\.zip!/scans/pan/.*\.obj \(it holds ",
    ):
        load_model(zipped_frypan)


def _zip_with(path: Path, infos: list[tuple[zipfile.ZipInfo, bytes]]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for info, data in infos:
            archive.writestr(info, data)
    return path


def test_hostile_members_are_refused_before_anything_is_written(cache, tmp_path):
    link = zipfile.ZipInfo("m/texture.png")
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    cases = {
        "link.zip": [(zipfile.ZipInfo("m/model.obj"), b"v 0 0 0\n"), (link, b"/etc/passwd")],
        "escape.zip": [(zipfile.ZipInfo("m/model.obj"), b"v 0 0 0\n"), (zipfile.ZipInfo("m/../../evil.txt"), b"x")],
    }
    messages = {"link.zip": "is a symbolic link", "escape.zip": "'..' and '.' components are not allowed"}
    for name, infos in cases.items():
        path = _zip_with(tmp_path / name, infos)
        with pytest.raises(ArchiveError, match=messages[name]):
            materialize(archive_member_path(path, "m/model.obj"))
    assert not [p for p in tmp_path.rglob("*") if p.name in ("evil.txt", "texture.png")]


def test_a_hidden_member_is_refused(cache, tmp_path):
    path = _zip_with(tmp_path / "hidden.zip", [(zipfile.ZipInfo("m/.model.obj"), b"v 0 0 0\n")])
    with pytest.raises(ArchiveError, match=r"'m/\.model\.obj' is a hidden file or a resource fork"):
        materialize(archive_member_path(path, "m/.model.obj"))


def test_a_zip_bomb_is_refused_by_its_ratio_and_by_the_size_limit(cache, tmp_path):
    path = tmp_path / "bomb.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("m/model.obj", b"v 0 0 0\n")
        archive.writestr("m/texture.png", b"\0" * (64 << 20))
    with pytest.raises(ArchiveError, match=r"inflates .*x \(limit 200x\): refusing a possible zip bomb") as info:
        materialize(archive_member_path(path, "m/model.obj"))
    assert info.value.too_large
    with pytest.raises(ArchiveError, match="inflates to more than 1 MiB"):
        materialize(archive_member_path(path, "m/model.obj"), ArchiveLimits(max_compression_ratio=1e9, max_bytes=1 << 20))
    assert not any((cache / "archives").glob("*/m/model.obj"))


def test_a_cache_that_cannot_be_written_is_one_line(tmp_path, monkeypatch, zipped_frypan, frypan_path):
    blocker = tmp_path / "cache-is-a-file"
    blocker.write_text("")
    monkeypatch.setenv("VIEWVOTE_CACHE", str(blocker))
    with pytest.raises(OSError, match=f"cannot write {blocker}/archives/"):
        materialize(archive_member_path(zipped_frypan, f"scans/pan/{frypan_path.name}"))


def test_render_takes_an_archive_member_on_the_command_line(cache, zipped_frypan, frypan_path, tmp_path):
    reference = archive_member_path(zipped_frypan, f"scans/pan/{frypan_path.name}")
    out = tmp_path / "views"
    result = subprocess.run(
        [sys.executable, "-m", "viewvote", "render", reference, "--up", "z", "--azimuth-step", "120", "--out", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "VIEWVOTE_CACHE": str(cache)},
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert (out / "contact_sheet.png").is_file() and len(list((out / "views").glob("*.png"))) == 3 * 7
    missing = subprocess.run(
        [sys.executable, "-m", "viewvote", "render", f"{zipped_frypan}!/nope.obj", "--out", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "VIEWVOTE_CACHE": str(cache)},
        timeout=300,
    )
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [
        f"viewvote: error: {zipped_frypan}: holds no file 'nope.obj' (1 .obj files); did you mean 'scans/pan/{frypan_path.name}'?"
    ]
