"""The app's upload collections (issue 24): ids, listing, lookup and atomic creation, then models, scenes and negatives.

:class:`~viewvote.app.collection.Collection` is checked on a small kind of its own (notes), then
the library's three kinds on real files: the bundled frying pan scan (OBJ + MTL + texture, also as a
point cloud), real photos from scikit-image, and broken uploads that must leave nothing behind.
"""

from __future__ import annotations

import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from app_client import zip_bytes

from viewvote.app.catalogue import Catalogue
from viewvote.app.collection import ID_PATTERN, Collection, NotFoundError, check_id, new_id, read_meta, upload_label
from viewvote.app.uploads import UploadError, UploadLimits
from viewvote.errors import ViewvoteError
from viewvote.model.model3d import load_model
from viewvote.scans.scan_io import ply_bytes

# The frying pan's OBJ uploaded alone lacks its MTL: the loader warns, the upload records it.
pytestmark = pytest.mark.filterwarnings("ignore::viewvote.model.model3d.MissingTextureWarning")

# -- a kind of its own: the generic behaviour ----------------------------------------------------


@dataclass
class Note:
    id: str
    text: str
    kind: str
    created: str = ""


class Notes(Collection[Note]):
    """One sample note (``sample-hello``) and uploaded ones (``meta.json`` holds the text)."""

    kind = "note"

    def samples(self) -> list[Note]:
        return [Note("sample-hello", "hello", "sample")]

    def sample(self, entry_id: str) -> Note | None:
        return self.samples()[0] if entry_id == "sample-hello" else None

    def from_meta(self, entry_id: str, folder: Path, meta: dict[str, Any]) -> Note:
        return Note(entry_id, meta["text"], "upload", meta.get("created", ""))


@pytest.fixture
def notes(tmp_path: Path) -> Notes:
    (tmp_path / "tmp").mkdir()
    return Notes(tmp_path / "notes", tmp_path / "tmp", UploadLimits())


def _body(tmp_path: Path, data: bytes = b"body") -> Path:
    path = tmp_path / "tmp" / f"upload-{new_id()}"
    path.write_bytes(data)
    return path


def _write_note(notes: Notes, entry_id: str, meta: dict[str, Any] | str) -> None:
    folder = notes.folder / entry_id
    folder.mkdir(parents=True)
    (folder / "meta.json").write_text(meta if isinstance(meta, str) else json.dumps(meta), encoding="utf-8")


@pytest.mark.parametrize("good", ["a", "A-b_9", "x" * 64, new_id()])
def test_well_formed_ids_pass(good: str) -> None:
    assert check_id(good, "note") == good


@pytest.mark.parametrize("bad", ["", "../etc/passwd", "a/b", "a.b", ".", "..", "x" * 65, "caf\u00e9", "a b", "a\x00b"])
def test_malformed_ids_are_not_found_and_never_a_path(bad: str, notes: Notes) -> None:
    with pytest.raises(NotFoundError, match=r"^unknown note id '"):
        check_id(bad, "note")
    with pytest.raises(NotFoundError, match=r"^unknown note id"):
        notes.get(bad)


def test_the_message_of_a_malformed_id_is_bounded_and_a_non_string_has_none() -> None:
    with pytest.raises(NotFoundError) as caught:
        check_id("/" * 500, "model")
    assert str(caught.value) == f"unknown model id {'/' * 80!r}"
    with pytest.raises(NotFoundError, match=r"^unknown model id$"):
        check_id(5, "model")  # type: ignore[arg-type]


def test_new_ids_are_well_formed_and_distinct() -> None:
    ids = {new_id() for _ in range(1000)}
    assert len(ids) == 1000 and all(ID_PATTERN.fullmatch(i) and len(i) == 16 for i in ids)


def test_labels_lose_their_zip_ending() -> None:
    assert upload_label("mug.zip", "x") == "mug" and upload_label("MUG.ZIP", "x") == "MUG"
    assert upload_label(None, "model.obj") == "model.obj" and upload_label("../../a/b.ply", "x") == "b.ply"
    assert upload_label(".zip", "x") == ".zip" and upload_label(".zip", "x", "negatives") == "negatives"


def test_samples_come_first_then_uploads_newest_first_and_broken_folders_are_left_out(notes: Notes) -> None:
    _write_note(notes, "old", {"text": "old", "created": "2024-01-01T00:00:00+00:00"})
    _write_note(notes, "new", {"text": "new", "created": "2025-06-01T00:00:00+00:00"})
    _write_note(notes, "mid", {"text": "mid", "created": "2024-06-01T00:00:00+00:00"})
    _write_note(notes, "no-text", {"created": "2030-01-01T00:00:00+00:00"})  # a record without its field
    _write_note(notes, "not-json", "{")
    _write_note(notes, "wrong-type", "[1, 2]")
    (notes.folder / "half-removed" / "files").mkdir(parents=True)  # no meta.json
    (notes.folder / "stray.txt").write_text("x")
    assert [n.id for n in notes.entries()] == ["sample-hello", "new", "mid", "old"]
    assert [n.id for n in notes.uploads()] == ["new", "mid", "old"]
    assert notes.get("mid") == Note("mid", "mid", "upload", "2024-06-01T00:00:00+00:00")
    assert notes.get("sample-hello").kind == "sample"
    for missing in ("half-removed", "nothing-here", "sample-bye"):
        with pytest.raises(NotFoundError, match=rf"^unknown note id '{missing}'$"):
            notes.get(missing)
    with pytest.raises(KeyError):  # a broken record is an error when asked for by id (an internal error, 500)
        notes.get("no-text")


def test_read_meta_of_a_folder_without_one_is_not_found(tmp_path: Path) -> None:
    with pytest.raises(NotFoundError, match=r"^gone$"):
        read_meta(tmp_path, "gone")
    (tmp_path / "meta.json").write_text('{"a": 1}')
    assert read_meta(tmp_path, "gone") == {"a": 1}


def test_create_builds_aside_and_moves_the_entry_into_place_when_complete(notes: Notes, tmp_path: Path) -> None:
    upload = _body(tmp_path, b"some text")
    seen: dict[str, Any] = {}

    def build(folder: Path) -> dict[str, Any]:
        (folder / "files").mkdir(parents=True)
        (folder / "files" / "text.txt").write_bytes(upload.read_bytes())
        (folder / "meta.json").write_text('{"text": "early"}')  # even a meta.json here is not seen
        seen["listed"] = notes.uploads()
        seen["in place"] = list(notes.folder.iterdir())
        seen["folder"] = folder
        return {"text": "some text"}

    entry = notes.create(upload, build)
    assert seen["listed"] == [] and seen["in place"] == []
    assert seen["folder"].parent == notes.staging and not seen["folder"].exists()
    assert entry.text == "some text" and entry.kind == "upload" and ID_PATTERN.fullmatch(entry.id)
    assert notes.get(entry.id) == entry and notes.uploads() == [entry]
    meta = json.loads((notes.folder / entry.id / "meta.json").read_text())
    assert meta == {"id": entry.id, "text": "some text", "created": entry.created} and entry.created.startswith("20")
    assert (notes.folder / entry.id / "files" / "text.txt").read_bytes() == b"some text"
    assert not upload.exists() and list(notes.staging.iterdir()) == []


@pytest.mark.parametrize("error", [UploadError("refused", 415), KeyboardInterrupt()])
def test_a_failed_create_keeps_nothing(notes: Notes, tmp_path: Path, error: BaseException) -> None:
    _write_note(notes, "kept", {"text": "kept"})
    upload = _body(tmp_path)

    def build(folder: Path) -> dict[str, Any]:
        (folder / "files").mkdir(parents=True)
        (folder / "files" / "half.txt").write_text("half")
        raise error

    with pytest.raises(type(error)):
        notes.create(upload, build)
    assert [p.name for p in notes.folder.iterdir()] == ["kept"] and [n.id for n in notes.uploads()] == ["kept"]
    assert list(notes.staging.iterdir()) == [] and not upload.exists()


# -- the library's models, scenes and negative sets, on real files ---------------------------------


@pytest.fixture
def library(tmp_path: Path) -> Catalogue:
    return Catalogue(tmp_path / "uploads")


def _upload(library: Catalogue, data: bytes) -> Path:
    path = library.tmp_dir / f"upload-{new_id()}"
    path.write_bytes(data)
    return path


def _image(array: np.ndarray, fmt: str) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, fmt)
    return buffer.getvalue()


def _nothing_pending(library: Catalogue) -> bool:
    return list(library.tmp_dir.iterdir()) == []


def test_a_real_model_upload_its_listing_and_lookup(library: Catalogue, frypan_path: Path) -> None:
    entry = library.models.add(_upload(library, frypan_path.read_bytes()), "../pan.obj")
    assert entry.kind == "upload" and entry.name == "pan.obj" and entry.up == "z" and entry.files == ["pan.obj"]
    assert (
        entry.paths == [library.models_dir / entry.id / "files" / "pan.obj"]
        and entry.paths[0].read_bytes() == frypan_path.read_bytes()
    )
    assert entry.info["n_faces"] > 1000 and entry.info["missing_textures"] == ["pan.obj: chefmate_8_frypan.mtl"]
    meta = json.loads((library.models_dir / entry.id / "meta.json").read_text())
    assert set(meta) == {"id", "name", "files", "up", "created", "info"} and meta["id"] == entry.id
    models = library.models.entries()
    assert [m.kind for m in models] == ["sample"] * len(library.samples()) + ["upload"] and models[-1] == entry
    assert library.models.get(entry.id) == entry and library.models.get("sample-frying_pan").kind == "sample"
    assert library.id_for_path(str(entry.paths[0])) == entry.id and library.name_for_path(str(entry.paths[0])) == "pan.obj"
    assert _nothing_pending(library)


def test_a_zipped_model_keeps_its_textures_and_loses_the_zip_ending(library: Catalogue, frypan_path: Path) -> None:
    folder = frypan_path.parent
    members = {f"pan/{p.name}": p.read_bytes() for p in sorted(folder.iterdir()) if p.suffix in (".obj", ".mtl", ".png")}
    entry = library.models.add(_upload(library, zip_bytes(members)), "pan.zip")
    assert entry.name == "pan" and entry.files == ["pan/chefmate_8_frypan.obj"] and entry.info["missing_textures"] == []
    assert entry.info["textured"] and (library.models_dir / entry.id / "files" / "pan" / "texture.png").is_file()
    assert _nothing_pending(library)


@pytest.mark.parametrize(
    "data, error, status",
    [
        (b"v 0 0 0\nv nan 1 1\nf 1 2 3\n", "ModelLoadError", None),  # an OBJ's signature, but it does not load
        (b"just some text", "UploadError", 415),
        (zip_bytes({"readme.txt": b"no model here"}), "UploadError", 415),
        (b"PK\x03\x04" + b"\0" * 100, "UploadError", 415),
    ],
)
def test_a_refused_model_keeps_nothing(library: Catalogue, data: bytes, error: str, status: int | None) -> None:
    upload = _upload(library, data)
    with pytest.raises(ViewvoteError) as caught:
        library.models.add(upload, "bad.obj")
    assert type(caught.value).__name__ == error and getattr(caught.value, "status", None) == status
    assert list(library.models_dir.iterdir()) == [] and library.models.uploads() == [] and _nothing_pending(library)


def test_a_store_written_before_the_collections_is_read(library: Catalogue, frypan_path: Path) -> None:
    """Folders as the earlier code wrote them (same layout, same meta.json) are listed and found."""
    files = library.models_dir / "OldModel_1" / "files"
    files.mkdir(parents=True)
    shutil.copy(frypan_path, files / "model.obj")
    legacy = {"id": "OldModel_1", "name": "old pan", "files": ["model.obj"], "up": "z", "created": "2024-05-01T10:00:00+00:00"}
    (files.parent / "meta.json").write_text(json.dumps({**legacy, "info": {"n_faces": 3}}))
    scene = library.scenes_dir / "OldScene_1"
    (scene / "files").mkdir(parents=True)
    (scene / "meta.json").write_text(
        json.dumps({"id": "OldScene_1", "name": "s.ply", "files": ["s.ply"], "created": "x", "info": {}})
    )
    images = library.negatives_dir / "OldSet_1" / "images"
    images.mkdir(parents=True)
    (images / "00000.png").write_bytes(_image(np.zeros((8, 8, 3), np.uint8), "PNG"))
    (images.parent / "meta.json").write_text(json.dumps({"id": "OldSet_1", "name": "mine", "names": ["black"], "created": "y"}))

    model = library.models.get("OldModel_1")
    assert model.to_dict() == {
        "id": "OldModel_1",
        "name": "old pan",
        "kind": "upload",
        "up": "z",
        "created": "2024-05-01T10:00:00+00:00",
        "files": ["model.obj"],
        "info": {"n_faces": 3},
        "suggested_target": None,
        "credit": None,
    }
    assert library.models.entries()[-1] == model and load_model(model.paths, up=model.up).n_faces > 1000
    assert library.scenes.get("OldScene_1").paths == [scene / "files" / "s.ply"]
    negatives = library.negatives.get("OldSet_1")
    assert negatives.to_dict()["n_images"] == 1 and library.name_for_path(str(images / "00000.png")) == "black"
    assert [s.id for s in library.negatives.entries()] == ["bundled", "OldSet_1"]


def test_a_real_point_cloud_scene_and_the_sample_scenes(library: Catalogue, frypan_path: Path) -> None:
    from viewvote import load_model

    points = np.asarray(load_model(frypan_path).parts[0].vertices, dtype=np.float64)
    entry = library.scenes.add(_upload(library, ply_bytes(points)), "pan cloud.ply")
    assert entry.kind == "upload" and entry.name == "pan cloud.ply" and entry.files == ["pan_cloud.ply"]
    assert entry.info["n_points"] == len(points) and entry.info["n_files"] == 1 and entry.info["viewpoint"] is False
    assert library.scenes.get(entry.id) == entry and library.scenes.uploads() == [entry]
    assert [s.id for s in library.scenes.samples()] == ["sample-frying_pans", "sample-table", "sample-bin"]
    assert [s.id for s in library.scenes.entries()][-1] == entry.id
    sample = library.scenes.get("sample-frying_pans")
    assert sample.kind == "sample" and sample.folder == library.scene_samples_dir / "frying_pans"
    assert _nothing_pending(library)


def test_a_scene_with_no_points_keeps_nothing(library: Catalogue) -> None:
    empty = ply_bytes(np.zeros((0, 3)))
    with pytest.raises(ViewvoteError):
        library.scenes.add(_upload(library, empty), "empty.ply")
    assert list(library.scenes_dir.iterdir()) == [] and _nothing_pending(library)


def test_negative_sets_of_real_photos(library: Catalogue, photos: dict[str, np.ndarray]) -> None:
    cat = _image(photos["chelsea"], "JPEG")
    coffee = _image(photos["coffee"], "PNG")
    first, skipped = library.negatives.add(_upload(library, cat), "cat.jpg")
    assert skipped == [] and first.kind == "upload" and first.name == "cat.jpg" and first.names == ["cat.jpg"]
    assert [p.name for p in first.files()] == ["00000.jpg"] and first.folder == library.negatives_dir / first.id
    grown, skipped = library.negatives.add(
        _upload(library, zip_bytes({"b/coffee.png": coffee, "readme.txt": b"hi"})), None, first.id
    )
    assert skipped == ["readme.txt"] and grown.names == ["cat.jpg", "coffee.png"] and grown.created == first.created
    assert library.negatives.get(first.id).to_dict() == {**grown.to_dict(), "n_images": 2}
    assert library.name_for_path(str(grown.files()[1])) == "coffee.png"
    zipped, _ = library.negatives.add(_upload(library, zip_bytes({"coffee.png": coffee})), "mine.zip")
    assert zipped.name == "mine" and zipped.names == ["coffee.png"]
    sets = library.negatives.entries()
    assert sets[0].kind == "bundled" and sets[0].to_dict()["n_images"] > 0 and {s.id for s in sets[1:]} == {first.id, zipped.id}
    assert _nothing_pending(library)


def test_refused_negatives_keep_nothing_and_leave_a_set_as_it_was(library: Catalogue, photos: dict[str, np.ndarray]) -> None:
    cat = _image(photos["chelsea"], "PNG")
    entry, _ = library.negatives.add(_upload(library, cat), "cat.png")
    before = (library.negatives_dir / entry.id / "meta.json").read_text(), [p.name for p in entry.files()]
    broken = b"\x89PNG\r\n\x1a\n" + b"\0" * 64  # a PNG's signature, then nothing that decodes
    with pytest.raises(UploadError, match="does not decode"):
        library.negatives.add(_upload(library, zip_bytes({"a.png": cat, "b.png": broken})), None, entry.id)
    after = library.negatives.get(entry.id)
    assert ((library.negatives_dir / entry.id / "meta.json").read_text(), [p.name for p in after.files()]) == before
    with pytest.raises(UploadError) as caught:
        library.negatives.add(_upload(library, cat), "x.png", "bundled")
    assert caught.value.status == 403 and "cannot be changed" in str(caught.value)
    with pytest.raises(NotFoundError, match=r"^unknown negative set id 'nope'$"):
        library.negatives.add(_upload(library, cat), None, "nope")
    with pytest.raises(UploadError, match="no PNG, JPEG"):
        library.negatives.add(_upload(library, zip_bytes({"readme.txt": b"hi"})), "x")
    assert [p.name for p in library.negatives_dir.iterdir() if p.name != "bundled"] == [entry.id]
    assert _nothing_pending(library)


def test_the_image_limit_of_a_set_holds_for_new_and_existing_sets(tmp_path: Path, photos: dict[str, np.ndarray]) -> None:
    library = Catalogue(tmp_path / "uploads", UploadLimits(max_negative_images=1))
    cat = _image(photos["chelsea"], "PNG")
    with pytest.raises(UploadError, match="at most 1 images") as caught:
        library.negatives.add(_upload(library, zip_bytes({"a.png": cat, "b.png": cat})), "two")
    assert caught.value.status == 413 and list(library.negatives_dir.iterdir()) == []
    entry, _ = library.negatives.add(_upload(library, cat), "one")
    with pytest.raises(UploadError, match="at most 1 images"):
        library.negatives.add(_upload(library, cat), "another", entry.id)
    assert library.negatives.get(entry.id).names == ["one"] and _nothing_pending(library)
