"""The app's catalogue of 3D models, negative image sets and scenes, kept on disk by id.

Clients name models, negative sets and scenes only by id: a bundled sample (``sample-frying_pan``,
a sample scene ``sample-table``),
an uploaded model or set (an unguessable ``secrets.token_urlsafe`` id), or the bundled photo
set (``bundled``). Ids are checked against :data:`ID_PATTERN` before they touch a path, and
every server-side path is built here, never taken from a request.

Layout under the upload folder::

    models/<id>/meta.json, files/...          an uploaded model (zip extracted, or one file)
    models/<id>/preview-<up>.glb              its normalised preview for three.js
    samples/<name>/preview-<up>.glb           previews of the bundled samples
    negatives/bundled/images/*.png            the bundled photos (written on first use)
    negatives/<id>/meta.json, images/NNNNN.*  an uploaded negative set
    scenes/<id>/meta.json, files/...          an uploaded scene (a cloud, a mesh, or a zip of scans)
    scene-samples/<name>/scene.ply            a sample scene, simulated by the first job that picks it
    scene-results/<id>/...                    a scene job's outputs (see :mod:`viewvote.app.scenes`)
    tmp/                                      request bodies while they arrive
"""

from __future__ import annotations

import json
import re
import secrets
import shutil
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from .._files import write_bytes_atomic, write_json_atomic
from ..errors import ViewvoteError
from ..model.examples import EXAMPLES
from ..model.model3d import Model3D, load_model, missing_textures
from ..model.photos import write_negative_folder
from ..model.pointcloud import POINT_SUFFIXES
from ..scene import load_scene
from ..scene.cloud import ply_has_no_faces
from ..settings import UP_AXES
from .glb import model_glb
from .scenes import SAMPLE_SCENES, SampleScene, sample_available
from .uploads import (
    MODEL_SUFFIXES,
    UploadError,
    UploadLimits,
    content_matches_suffix,
    display_name,
    is_zip,
    model_files_in,
    place_image,
    place_single_model,
    safe_extract,
    sniff_image,
)

ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
SAMPLE_PREFIX = "sample-"
BUNDLED_NEGATIVES = "bundled"
MAX_CONCURRENT_LOADS = 2
"""Most models the server loads (or turns into a preview GLB) at once; further requests wait."""


class NotFoundError(ViewvoteError):
    """An id that names nothing here (answered with 404)."""


def check_id(value: str, kind: str) -> str:
    """``value`` when it is a well-formed id, else :class:`NotFoundError` (never a path)."""
    if not isinstance(value, str) or not ID_PATTERN.fullmatch(value):
        raise NotFoundError(f"unknown {kind} id {value[:80]!r}" if isinstance(value, str) else f"unknown {kind} id")
    return value


def new_id() -> str:
    """An unguessable id (96 random bits, URL-safe)."""
    return secrets.token_urlsafe(12)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def default_up(paths: list[Path]) -> str:
    """glTF is Y-up by its specification; scans (OBJ, PLY, STL) are taken as Z-up like the CLI."""
    return "y" if paths and paths[0].suffix.lower() in (".glb", ".gltf") else "z"


def model_info(model: Model3D) -> dict[str, Any]:
    """Public facts about a loaded model."""
    return {
        "n_vertices": model.n_vertices,
        "n_faces": model.n_faces,
        "n_points": model.n_points,
        "n_parts": len(model.parts),
        "n_clouds": len(model.clouds),
        "textured": model.is_textured,
        "sha256": model.sha256,
    }


@dataclass
class ModelEntry:
    """A model the app can classify.

    Attributes
    ----------
    id : str
    name : str
        A label for people (the uploaded file's name, or the sample's).
    kind : {'sample', 'upload'}
    paths : list of Path
        The model file(s) on the server (never sent to clients).
    up : str
        Suggested up axis.
    folder : Path
        Where its previews are cached.
    """

    id: str
    name: str
    kind: str
    paths: list[Path]
    up: str
    folder: Path
    files: list[str] = field(default_factory=list)
    created: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    suggested_target: str | None = None
    credit: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """What clients see: no server paths (``files`` are relative to the model's own folder)."""
        return {
            "id": self.id,
            "name": self.name,
            "kind": self.kind,
            "up": self.up,
            "created": self.created,
            "files": self.files,
            "info": self.info,
            "suggested_target": self.suggested_target,
            "credit": self.credit,
        }


@dataclass
class NegativeSet:
    """A set of negative images (photos)."""

    id: str
    name: str
    kind: str
    folder: Path
    names: list[str] = field(default_factory=list)
    created: str = ""

    @property
    def images_dir(self) -> Path:
        return self.folder / "images"

    def files(self) -> list[Path]:
        """The image files, in order."""
        return (
            sorted(p for p in self.images_dir.iterdir() if p.is_file() and not p.name.startswith("."))
            if self.images_dir.is_dir()
            else []
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "name": self.name,
            "kind": self.kind,
            "n_images": len(self.files()),
            "names": self.names,
            "created": self.created,
        }


@dataclass
class SceneEntry:
    """A scene the app can label.

    Attributes
    ----------
    id : str
    name : str
    kind : {'sample', 'upload'}
    paths : list of Path
        The scene's file(s) on the server (never sent to clients); a sample's once generated.
    folder : Path
    sample : SampleScene or None
    available : bool
        False for a sample whose objects are not installed.
    """

    id: str
    name: str
    kind: str
    paths: list[Path]
    folder: Path
    files: list[str] = field(default_factory=list)
    created: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    sample: SampleScene | None = None
    available: bool = True

    def to_dict(self) -> dict[str, Any]:
        """What clients see: no server paths."""
        return {
            "id": self.id,
            "name": self.name,
            "kind": self.kind,
            "files": self.files,
            "created": self.created,
            "info": self.info,
            "available": self.available,
        }


def scene_files_in(files: list[Path], root: Path) -> list[Path]:
    """The scene file(s) of an extracted zip: one mesh or point cloud, or several point-cloud scans.

    Raises
    ------
    UploadError
        No scene file, a mix of meshes and scans or several meshes, or a file whose content is not its type.
    """
    candidates = sorted(f for f in files if f.suffix.lower() in MODEL_SUFFIXES)
    candidates = [f for f in candidates if f.suffix.lower() != ".txt" or content_matches_suffix(f)]  # a readme is no scan
    if not candidates:
        raise UploadError(f"the zip holds no scene ({', '.join(sorted(MODEL_SUFFIXES))})", 415)
    for f in candidates:
        if not content_matches_suffix(f):
            raise UploadError(f"{f.relative_to(root)}: the content is not a {f.suffix[1:].upper()} file", 415)
    if len(candidates) == 1:
        return candidates
    scans = [f for f in candidates if f.suffix.lower() in POINT_SUFFIXES or (f.suffix.lower() == ".ply" and ply_has_no_faces(f))]
    if len(scans) != len(candidates):
        names = ", ".join(str(f.relative_to(root)) for f in candidates[:5])
        raise UploadError(
            f"the zip holds several files of which some are meshes ({names}); upload one mesh, or point-cloud scans"
        )
    return scans


_Entry = TypeVar("_Entry", "ModelEntry", "SceneEntry")


def _read_meta(folder: Path, unknown: str) -> dict[str, Any]:
    """An upload folder's ``meta.json``; :class:`NotFoundError` with ``unknown`` where there is none."""
    meta_file = folder / "meta.json"
    if not meta_file.is_file():
        raise NotFoundError(unknown)
    meta: dict[str, Any] = json.loads(meta_file.read_text(encoding="utf-8"))
    return meta


def _uploaded(root: Path, entry: Callable[[str], _Entry]) -> list[_Entry]:
    """The entries of the upload folders under ``root``, newest first (half-removed, broken or foreign folders left out)."""
    entries = []
    for meta in sorted(root.glob("*/meta.json")):
        try:
            entries.append(entry(meta.parent.name))
        except (NotFoundError, OSError, ValueError, KeyError, TypeError):
            continue
    return sorted(entries, key=lambda e: e.created, reverse=True)


class Library:
    """Models, negative sets and scenes under one folder (see the module docstring)."""

    def __init__(self, root: str | Path, limits: UploadLimits | None = None) -> None:
        self.root = Path(root)
        self.limits = limits or UploadLimits()
        self.models_dir = self.root / "models"
        self.negatives_dir = self.root / "negatives"
        self.tmp_dir = self.root / "tmp"
        self.scenes_dir = self.root / "scenes"
        self.scene_samples_dir = self.root / "scene-samples"
        self.scene_results_dir = self.root / "scene-results"
        for folder in (self.models_dir, self.negatives_dir, self.tmp_dir, self.scenes_dir, self.scene_results_dir):
            folder.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._loaded: OrderedDict[tuple[str, str], Model3D] = OrderedDict()
        # One load or preview build per model at a time, and few at once: concurrent first requests
        # for a 4096 px scan each loaded it (the load benchmark saw the server grow to 3.3 GB).
        self._building: dict[tuple[str, str], threading.Lock] = {}
        self._build_slots = threading.BoundedSemaphore(MAX_CONCURRENT_LOADS)

    # -- models ----------------------------------------------------------------------------------

    def samples(self) -> list[ModelEntry]:
        return [self._sample(name) for name in EXAMPLES]

    def _sample(self, name: str) -> ModelEntry:
        example = EXAMPLES[name]
        return ModelEntry(
            f"{SAMPLE_PREFIX}{name}",
            name.replace("_", " "),
            "sample",
            [example.path],
            example.up,
            self.root / "samples" / name,
            [example.path.name],
            suggested_target=example.imagenet_class,
            credit=example.credit,
        )

    def uploads(self) -> list[ModelEntry]:
        return _uploaded(self.models_dir, self._upload_entry)

    def list_models(self) -> list[ModelEntry]:
        return self.samples() + self.uploads()

    def get_model(self, model_id: str) -> ModelEntry:
        """The model ``model_id``; :class:`NotFoundError` for anything else."""
        check_id(model_id, "model")
        if model_id.startswith(SAMPLE_PREFIX) and model_id[len(SAMPLE_PREFIX) :] in EXAMPLES:
            return self._sample(model_id[len(SAMPLE_PREFIX) :])
        return self._upload_entry(model_id)

    def _upload_entry(self, model_id: str) -> ModelEntry:
        folder = self.models_dir / model_id
        meta = _read_meta(folder, f"unknown model id {model_id!r}")
        files = folder / "files"
        return ModelEntry(
            model_id,
            meta["name"],
            "upload",
            [files / p for p in meta["files"]],
            meta["up"],
            folder,
            list(meta["files"]),
            meta.get("created", ""),
            meta.get("info", {}),
        )

    def add_model(self, upload: Path, name: str | None) -> ModelEntry:
        """Turn a received body (a zip or one model file) into a model entry.

        The file type is read from the content; the model is loaded once to prove that it
        parses. On any failure nothing is kept.

        Raises
        ------
        UploadError
            Unsupported content, an unsafe or oversized zip.
        ModelLoadError
            The file has a model's signature but does not load.
        """
        model_id = new_id()
        folder = self.models_dir / model_id
        files_dir = folder / "files"
        try:
            if is_zip(upload):
                paths = model_files_in(safe_extract(upload, files_dir, self.limits), files_dir)
            else:
                paths = [place_single_model(upload, files_dir, name or "")]
            up = default_up(paths)
            with self._build_slots:
                model = load_model(paths, up=up)
            info = {**model_info(model), "missing_textures": self._missing_textures(paths)}
            label = display_name(name, paths[0].name)
            if label.lower().endswith(".zip") and len(label) > 4:
                label = label[:-4]
            meta = {
                "id": model_id,
                "name": label,
                "files": [str(p.relative_to(files_dir)) for p in paths],
                "up": up,
                "created": _now(),
                "info": info,
            }
            write_json_atomic(folder / "meta.json", meta)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        finally:
            upload.unlink(missing_ok=True)
        return self._upload_entry(model_id)

    @staticmethod
    def _missing_textures(paths: list[Path]) -> list[str]:
        """``file.mtl: texture.png`` for every texture an MTL names that the upload lacks."""
        missing = []
        for path in paths:
            if path.suffix.lower() == ".obj":
                missing += [f"{Path(mtl).name}: {texture}" for mtl, texture in missing_textures(path)]
        return missing

    def load(self, entry: ModelEntry, up: str) -> Model3D:
        """The normalised model (a few are kept in memory for previews)."""
        if up not in UP_AXES:
            raise UploadError(f"unknown up axis {up!r}; use one of {', '.join(UP_AXES)}")
        key = (entry.id, up)
        with self._building_lock(key):
            with self._lock:
                if key in self._loaded:
                    self._loaded.move_to_end(key)
                    return self._loaded[key]
            with self._build_slots:
                model = load_model(entry.paths, up=up)
            with self._lock:
                self._loaded[key] = model
                while len(self._loaded) > 3:
                    self._loaded.popitem(last=False)
        return model

    def _building_lock(self, key: tuple[str, str]) -> threading.Lock:
        with self._lock:
            return self._building.setdefault(key, threading.Lock())

    def preview_glb(self, entry: ModelEntry, up: str) -> Path:
        """A GLB of the normalised model (Z up, inside the unit sphere) for the 3D preview, cached."""
        target = entry.folder / f"preview-{up}.glb"
        with self._building_lock((entry.id, f"glb-{up}")):
            if not target.is_file():
                model = self.load(entry, up)
                with self._build_slots:
                    data = model_glb(model)
                write_bytes_atomic(target, data)
        return target

    def id_for_path(self, path: str) -> str | None:
        """The id of the model (sample or upload) a server path found in the store belongs to, or None."""
        p = Path(path.split(", ")[0])
        for sample in self.samples():
            if p == sample.paths[0]:
                return sample.id
        try:
            model_id = p.relative_to(self.models_dir).parts[0]
            return self._upload_entry(model_id).id
        except (ValueError, IndexError, NotFoundError, OSError):
            return None

    def name_for_path(self, path: str) -> str:
        """A people's name for a server path found in the store (the model or negative set it belongs to)."""
        p = Path(path.split(", ")[0])
        try:
            relative = p.relative_to(self.models_dir)
            return self._upload_entry(relative.parts[0]).name
        except (ValueError, IndexError, NotFoundError, OSError):
            pass
        for sample in self.samples():
            if p == sample.paths[0]:
                return sample.name
        try:
            relative = p.relative_to(self.negatives_dir)
            entry = self.get_negative_set(relative.parts[0])
        except (ValueError, IndexError, NotFoundError, OSError):
            return p.name
        if len(relative.parts) == 3 and relative.parts[1] == "images":  # one image of the set
            if entry.kind == "bundled":
                return p.stem
            index = int(p.stem) if p.stem.isdigit() else -1
            return entry.names[index] if 0 <= index < len(entry.names) else p.name
        return entry.name

    # -- scenes ----------------------------------------------------------------------------------

    def scene_samples(self) -> list[SceneEntry]:
        return [self._scene_sample(sample) for sample in SAMPLE_SCENES]

    def _scene_sample(self, sample: SampleScene) -> SceneEntry:
        folder = self.scene_samples_dir / sample.name
        cloud = folder / "scene.ply"
        return SceneEntry(
            f"{SAMPLE_PREFIX}{sample.name}",
            sample.title,
            "sample",
            [cloud] if cloud.is_file() else [],
            folder,
            ["scene.ply"],
            sample=sample,
            available=sample_available(sample),
        )

    def list_scenes(self) -> list[SceneEntry]:
        """The sample scenes, then the uploaded ones (newest first)."""
        return self.scene_samples() + _uploaded(self.scenes_dir, self._scene_upload)

    def get_scene(self, scene_id: str) -> SceneEntry:
        """The scene ``scene_id``; :class:`NotFoundError` for anything else."""
        check_id(scene_id, "scene")
        for sample in SAMPLE_SCENES:
            if scene_id == f"{SAMPLE_PREFIX}{sample.name}":
                return self._scene_sample(sample)
        return self._scene_upload(scene_id)

    def _scene_upload(self, scene_id: str) -> SceneEntry:
        folder = self.scenes_dir / scene_id
        meta = _read_meta(folder, f"unknown scene id {scene_id!r}")
        files = folder / "files"
        return SceneEntry(
            scene_id,
            meta["name"],
            "upload",
            [files / p for p in meta["files"]],
            folder,
            list(meta["files"]),
            meta.get("created", ""),
            meta.get("info", {}),
        )

    def add_scene(self, upload: Path, name: str | None) -> SceneEntry:
        """Turn a received body (a point cloud, a mesh, or a zip of one of them or of several scans) into a scene.

        The file type is read from the content; the scene is read once
        (:func:`viewvote.scene.load_scene`, default settings) to prove that it loads. On any
        failure nothing is kept.

        Raises
        ------
        UploadError
            Unsupported content, an unsafe or oversized zip.
        ModelLoadError, SceneError
            A file that has a signature but does not load, scans that do not register.
        """

        scene_id = new_id()
        folder = self.scenes_dir / scene_id
        files_dir = folder / "files"
        try:
            if is_zip(upload):
                paths = scene_files_in(safe_extract(upload, files_dir, self.limits), files_dir)
            else:
                paths = [place_single_model(upload, files_dir, name or "")]
            with self._build_slots:
                try:
                    cloud = load_scene(paths if len(paths) > 1 else paths[0])
                except ViewvoteError:
                    raise
                except Exception as exc:  # a reader's own error about a malformed file
                    reason = " ".join(str(exc).split())[:200] or type(exc).__name__
                    raise UploadError(f"the scene does not load ({type(exc).__name__}: {reason})", 422) from exc
            if len(cloud) == 0:
                raise UploadError("the scene holds no points", 422)
            extent = cloud.points.max(axis=0) - cloud.points.min(axis=0)
            info = {
                "n_points": len(cloud),
                "n_files": len(paths),
                "extent": [round(float(x), 4) for x in extent],
                "viewpoint": cloud.viewpoint is not None,
            }
            label = display_name(name, paths[0].name)
            if label.lower().endswith(".zip") and len(label) > 4:
                label = label[:-4]
            meta = {
                "id": scene_id,
                "name": label,
                "files": [str(p.relative_to(files_dir)) for p in paths],
                "created": _now(),
                "info": info,
            }
            write_json_atomic(folder / "meta.json", meta)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        finally:
            upload.unlink(missing_ok=True)
        return self._scene_upload(scene_id)

    def scene_result_dir(self, result_id: str) -> Path:
        """The folder of a scene result (:class:`NotFoundError` when there is none)."""
        check_id(result_id, "scene result")
        folder = self.scene_results_dir / result_id
        if not (folder / "scene.json").is_file():
            raise NotFoundError(f"unknown scene result {result_id!r}")
        return folder

    # -- negatives -------------------------------------------------------------------------------

    def bundled_negatives(self) -> NegativeSet:
        """The photos shipped inside installed packages, written to disk once."""
        entry = NegativeSet(BUNDLED_NEGATIVES, "Bundled photos", "bundled", self.negatives_dir / BUNDLED_NEGATIVES)
        with self._lock:
            if not entry.files():
                write_negative_folder(entry.images_dir)
        entry.names = [p.stem for p in entry.files()]
        entry.name = f"Bundled photos ({len(entry.names)})"
        return entry

    def list_negative_sets(self) -> list[NegativeSet]:
        sets = []
        for meta in sorted(self.negatives_dir.glob("*/meta.json")):
            try:
                sets.append(self.get_negative_set(meta.parent.name))
            except (NotFoundError, OSError, ValueError, KeyError):
                continue
        return [self.bundled_negatives(), *sorted(sets, key=lambda s: s.created, reverse=True)]

    def get_negative_set(self, set_id: str) -> NegativeSet:
        check_id(set_id, "negative set")
        if set_id == BUNDLED_NEGATIVES:
            return self.bundled_negatives()
        folder = self.negatives_dir / set_id
        meta_file = folder / "meta.json"
        if not meta_file.is_file():
            raise NotFoundError(f"unknown negative set id {set_id!r}")
        meta = json.loads(meta_file.read_text(encoding="utf-8"))
        return NegativeSet(set_id, meta["name"], "upload", folder, list(meta.get("names", [])), meta.get("created", ""))

    def add_negatives(self, upload: Path, name: str | None, set_id: str | None = None) -> tuple[NegativeSet, list[str]]:
        """Add an uploaded image, or the images of an uploaded zip, to a new or existing set.

        Returns
        -------
        (NegativeSet, list of str)
            The set and the names of zip members skipped because they are not images.
        """
        try:
            with self._lock:
                entry = self._new_set(name) if set_id is None else self.get_negative_set(set_id)
                if entry.kind != "upload":
                    raise UploadError("the bundled photo set cannot be changed; upload into a new set", 403)
                try:
                    skipped = self._add_images(entry, upload, name)
                except BaseException:
                    if set_id is None:  # nothing of a new set is kept
                        shutil.rmtree(entry.folder, ignore_errors=True)
                    raise
                write_json_atomic(
                    entry.folder / "meta.json",
                    {"id": entry.id, "name": entry.name, "names": entry.names, "created": entry.created},
                )
        finally:
            upload.unlink(missing_ok=True)
        return entry, skipped

    def _new_set(self, name: str | None) -> NegativeSet:
        set_id = new_id()
        label = display_name(name, "negatives")
        if label.lower().endswith(".zip"):
            label = label[:-4] or "negatives"
        return NegativeSet(set_id, label, "upload", self.negatives_dir / set_id, [], _now())

    def _add_images(self, entry: NegativeSet, upload: Path, name: str | None) -> list[str]:
        if not is_zip(upload):
            self._check_room(entry, 1)
            place_image(upload, entry.images_dir, len(entry.names), self.limits)
            entry.names.append(display_name(name, f"image {len(entry.names) + 1}"))
            return []
        unpacked = self.tmp_dir / f"unzip-{new_id()}"
        try:
            files = safe_extract(upload, unpacked, self.limits)
            images = [f for f in sorted(files) if sniff_image(f) is not None]
            if not images:
                raise UploadError("the zip holds no PNG, JPEG, WebP or BMP image (checked by content)", 415)
            self._check_room(entry, len(images))
            for f in images:
                place_image(f, entry.images_dir, len(entry.names), self.limits)
                entry.names.append(display_name(str(f.relative_to(unpacked))))
            return [str(f.relative_to(unpacked)) for f in sorted(files) if f not in images]
        finally:
            shutil.rmtree(unpacked, ignore_errors=True)

    def _check_room(self, entry: NegativeSet, n: int) -> None:
        if len(entry.names) + n > self.limits.max_negative_images:
            raise UploadError(f"a negative set holds at most {self.limits.max_negative_images} images", 413)
