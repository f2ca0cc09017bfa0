"""The app's catalogue of 3D models, negative image sets and scenes, kept on disk by id.

Clients name models, negative sets and scenes only by id: a bundled sample (``sample-frying_pan``,
a sample scene ``sample-table``), an uploaded model or set (an unguessable ``secrets.token_urlsafe``
id), or the bundled photo set (``bundled``). Ids are checked against
:data:`~viewvote.app.collection.ID_PATTERN` before they touch a path, and every server-side path
is built here, never taken from a request.

Each of the three is a :class:`~viewvote.app.collection.Collection` (:class:`Models`,
:class:`Scenes`, :class:`NegativeSets`): listing, lookup by id and the atomic creation of an
upload are shared there; this module gives what differs (the entries, the samples, how an upload
is checked). :class:`Catalogue` holds the three, the loaded models and the scene results.

Layout under the upload folder::

    models/<id>/meta.json, files/...          an uploaded model (zip extracted, or one file)
    models/<id>/preview-<up>.glb              its normalised preview for three.js
    samples/<name>/preview-<up>.glb           previews of the bundled samples
    negatives/bundled/images/*.png            the bundled photos (written on first use)
    negatives/<id>/meta.json, images/NNNNN.*  an uploaded negative set
    scenes/<id>/meta.json, files/...          an uploaded scene (a cloud, a mesh, or a zip of scans)
    scene-samples/<name>/scene.ply            a sample scene, simulated by the first job that picks it
    scene-results/<id>/...                    a scene job's outputs (see :mod:`viewvote.app.scenes`)
    tmp/                                      request bodies while they arrive, uploads while they are built
"""

from __future__ import annotations

import shutil
import threading
from abc import abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._files import write_json_atomic
from ..model.examples import EXAMPLES
from ..model.mesh_files import collada_up_axis, missing_textures
from ..model.photos import write_negative_folder
from ..model.pointcloud import POINT_SUFFIXES
from ..scene.cloud import ply_has_no_faces
from ..settings import UP_AXES
from . import offload
from .collection import META, SAMPLE_PREFIX, Collection, E, NotFoundError, check_id, new_id, upload_label
from .offload import Offload
from .scenes import SAMPLE_SCENES, SampleScene, sample_available
from .uploads import (
    MODEL_SUFFIXES,
    UploadError,
    UploadLimits,
    content_matches_suffix,
    display_name,
    is_3mf,
    is_zip,
    model_files_in,
    place_image,
    place_single_model,
    safe_extract,
    sniff_image,
)

BUNDLED_NEGATIVES = "bundled"


def default_up(paths: list[Path]) -> str:
    """glTF is Y-up by its specification, COLLADA says its axis; scans (OBJ, PLY, STL) and descriptions (URDF,
    MJCF: Z up in ROS, pybullet and MuJoCo) are taken as Z-up like the CLI."""
    suffix = paths[0].suffix.lower() if paths else ""
    if suffix == ".dae":
        return collada_up_axis(paths[0]) or "y"  # COLLADA's default is Y_UP
    return "y" if suffix in (".glb", ".gltf") else "z"


def check_up(up: str) -> str:
    """``up`` when it is an up axis (:data:`~viewvote.settings.UP_AXES`), else :class:`UploadError`."""
    if up not in UP_AXES:
        raise UploadError(f"unknown up axis {up!r}; use one of {', '.join(UP_AXES)}")
    return up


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


def _missing_textures(paths: list[Path]) -> list[str]:
    """``file.mtl: texture.png`` for every texture an MTL names that the upload lacks."""
    missing = []
    for path in paths:
        if path.suffix.lower() == ".obj":
            missing += [f"{Path(mtl).name}: {texture}" for mtl, texture in missing_textures(path)]
    return missing


class FileUploads(Collection[E]):
    """Uploads that are files (a model's, a scene's): one file, or those :meth:`files_in` picks from a zip.

    Each upload is ``<id>/files/...`` with the ``files``, ``name`` and ``info`` of its kind in
    ``meta.json``; it is read once (:meth:`check`, in a helper process of ``offload``) to prove
    that it loads.

    Parameters
    ----------
    folder, staging : Path
    limits : UploadLimits
        See :class:`~viewvote.app.collection.Collection`.
    samples_dir : Path
        The samples' folders (``<samples_dir>/<name>/``).
    offload : Offload
        Where uploads are read (never in the server process).
    """

    def __init__(self, folder: Path, staging: Path, limits: UploadLimits, samples_dir: Path, offload: Offload) -> None:
        super().__init__(folder, staging, limits)
        self.samples_dir = samples_dir
        self.offload = offload

    @abstractmethod
    def files_in(self, files: list[Path], root: Path) -> list[Path]:
        """The file(s) of the kind among a zip's ``files``, extracted under ``root`` (:class:`UploadError` if none)."""

    @abstractmethod
    def check(self, paths: list[Path], root: Path) -> dict[str, Any]:
        """Read the upload's ``paths`` (inside ``root``, the upload's files) once; the fields of its ``meta.json``
        beyond its name and files."""

    @staticmethod
    def fields(entry_id: str, folder: Path, meta: dict[str, Any]) -> dict[str, Any]:
        """The fields of an upload's entry that models and scenes share, from its ``meta.json``."""
        return {
            "id": entry_id,
            "name": meta["name"],
            "kind": "upload",
            "paths": [folder / "files" / p for p in meta["files"]],
            "folder": folder,
            "files": list(meta["files"]),
            "created": meta.get("created", ""),
            "info": meta.get("info", {}),
        }

    def add(self, upload: Path, name: str | None) -> E:
        """Turn a received body (one file, or a zip) into an entry; on any failure nothing is kept.

        The file type is read from the content, and the upload is read once (:meth:`check`).

        Parameters
        ----------
        upload : Path
            The received body (removed in any case).
        name : str or None
            The client's name for it (a label only).

        Returns
        -------
        ModelEntry or SceneEntry

        Raises
        ------
        UploadError
            Unsupported content, an unsafe or oversized zip.
        ModelLoadError, SceneError
            A file that has a signature but does not load, scans that do not register.
        """

        def build(folder: Path) -> dict[str, Any]:
            files_dir = folder / "files"
            if is_zip(upload) and not is_3mf(upload):
                paths = self.files_in(safe_extract(upload, files_dir, self.limits), files_dir)
            else:
                paths = [place_single_model(upload, files_dir, name or "")]
            fields = self.check(paths, files_dir)
            return {"name": upload_label(name, paths[0].name), "files": [str(p.relative_to(files_dir)) for p in paths], **fields}

        return self.create(upload, build)


class Models(FileUploads[ModelEntry]):
    """The bundled sample models (:data:`~viewvote.model.examples.EXAMPLES`) and the uploaded ones (see :class:`FileUploads`)."""

    kind = "model"

    def samples(self) -> list[ModelEntry]:
        return [self._sample(name) for name in EXAMPLES]

    def sample(self, entry_id: str) -> ModelEntry | None:
        name = entry_id[len(SAMPLE_PREFIX) :]
        return self._sample(name) if entry_id.startswith(SAMPLE_PREFIX) and name in EXAMPLES else None

    def _sample(self, name: str) -> ModelEntry:
        example = EXAMPLES[name]
        return ModelEntry(
            f"{SAMPLE_PREFIX}{name}",
            name.replace("_", " "),
            "sample",
            [example.path],
            example.up,
            self.samples_dir / name,
            [example.path.name],
            suggested_target=example.imagenet_class,
            credit=example.credit,
        )

    def from_meta(self, entry_id: str, folder: Path, meta: dict[str, Any]) -> ModelEntry:
        return ModelEntry(**self.fields(entry_id, folder, meta), up=meta["up"])

    def files_in(self, files: list[Path], root: Path) -> list[Path]:
        return model_files_in(files, root)

    def check(self, paths: list[Path], root: Path) -> dict[str, Any]:
        """The suggested up axis and the model's facts; :class:`ModelLoadError` when it does not load, or reads a file
        outside ``root`` (a URDF's mesh, an MJCF's texture)."""
        up = default_up(paths)
        info = self.offload.call(offload.check_model, [str(p) for p in paths], up, str(root))
        return {"up": up, "info": {**info, "missing_textures": _missing_textures(paths)}}


class Scenes(FileUploads[SceneEntry]):
    """The sample scenes (:data:`~viewvote.app.scenes.SAMPLE_SCENES`) and the uploaded ones (see :class:`FileUploads`).

    A sample scene is simulated into ``<samples_dir>/<name>/scene.ply`` by the first job that picks it.
    """

    kind = "scene"

    def samples(self) -> list[SceneEntry]:
        return [self._sample(sample) for sample in SAMPLE_SCENES]

    def sample(self, entry_id: str) -> SceneEntry | None:
        return next((self._sample(s) for s in SAMPLE_SCENES if entry_id == f"{SAMPLE_PREFIX}{s.name}"), None)

    def _sample(self, sample: SampleScene) -> SceneEntry:
        folder = self.samples_dir / sample.name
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

    def from_meta(self, entry_id: str, folder: Path, meta: dict[str, Any]) -> SceneEntry:
        return SceneEntry(**self.fields(entry_id, folder, meta))

    def files_in(self, files: list[Path], root: Path) -> list[Path]:
        return scene_files_in(files, root)

    def check(self, paths: list[Path], root: Path) -> dict[str, Any]:
        """The scene's facts (:func:`~viewvote.app.offload.check_scene`); :class:`UploadError` when it does not load."""
        return {"info": self.offload.call(offload.check_scene, [str(p) for p in paths])}


class NegativeSets(Collection[NegativeSet]):
    """The bundled photo set (``bundled``) and the uploaded negative sets, which uploads can grow."""

    kind = "negative set"

    def bundled(self) -> NegativeSet:
        """The photos shipped inside installed packages, written to disk once."""
        entry = NegativeSet(BUNDLED_NEGATIVES, "Bundled photos", "bundled", self.folder / BUNDLED_NEGATIVES)
        with self.lock:
            if not entry.files():
                write_negative_folder(entry.images_dir)
        entry.names = [p.stem for p in entry.files()]
        entry.name = f"Bundled photos ({len(entry.names)})"
        return entry

    def samples(self) -> list[NegativeSet]:
        return [self.bundled()]

    def sample(self, entry_id: str) -> NegativeSet | None:
        return self.bundled() if entry_id == BUNDLED_NEGATIVES else None

    def from_meta(self, entry_id: str, folder: Path, meta: dict[str, Any]) -> NegativeSet:
        return NegativeSet(entry_id, meta["name"], "upload", folder, list(meta.get("names", [])), meta.get("created", ""))

    def add(self, upload: Path, name: str | None, set_id: str | None = None) -> tuple[NegativeSet, list[str]]:
        """Add an uploaded image, or the images of an uploaded zip, to a new or existing set.

        A new set is created atomically (:meth:`~viewvote.app.collection.Collection.create`); an
        existing one grows in place under ``lock``, and keeps none of the images of an upload
        that fails.

        Parameters
        ----------
        upload : Path
            The received body (removed in any case).
        name : str or None
            The client's name: the new set's, or the one image's.
        set_id : str, optional
            The set to add to; a new set by default.

        Returns
        -------
        (NegativeSet, list of str)
            The set and the names of zip members skipped because they are not images.

        Raises
        ------
        UploadError
            No image, too many images, a broken or huge one; 403 for the bundled set.
        NotFoundError
            An unknown ``set_id``.
        """
        skipped: list[str] = []

        def build(folder: Path) -> dict[str, Any]:
            entry = NegativeSet("", upload_label(name, "negatives", "negatives"), "upload", folder)
            skipped.extend(self._add_images(entry, upload, name))
            return {"name": entry.name, "names": entry.names}

        try:
            with self.lock:
                if set_id is None:
                    return self.create(upload, build), skipped
                entry = self.get(set_id)
                if entry.kind != "upload":
                    raise UploadError("the bundled photo set cannot be changed; upload into a new set", 403)
                before = set(entry.files())
                try:
                    skipped = self._add_images(entry, upload, name)
                except BaseException:
                    for added in set(entry.files()) - before:
                        added.unlink(missing_ok=True)
                    raise
                write_json_atomic(
                    entry.folder / META, {"id": entry.id, "name": entry.name, "names": entry.names, "created": entry.created}
                )
        finally:
            upload.unlink(missing_ok=True)
        return entry, skipped

    def _add_images(self, entry: NegativeSet, upload: Path, name: str | None) -> list[str]:
        if not is_zip(upload):
            self._check_room(entry, 1)
            place_image(upload, entry.images_dir, len(entry.names), self.limits)
            entry.names.append(display_name(name, f"image {len(entry.names) + 1}"))
            return []
        unpacked = self.staging / f"unzip-{new_id()}"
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


class Catalogue:
    """Models, negative sets and scenes under one folder (see the module docstring).

    Parameters
    ----------
    root : str or Path
        The upload folder.
    limits : UploadLimits, optional
        The bounds on uploads; :class:`~viewvote.app.uploads.UploadLimits`'s defaults by default.
    offload : Offload, optional
        Where models and scenes are read (helper processes; a fresh :class:`Offload` by default).

    Attributes
    ----------
    models : Models
    scenes : Scenes
    negatives : NegativeSets
    """

    def __init__(self, root: str | Path, limits: UploadLimits | None = None, offload: Offload | None = None) -> None:
        self.root = Path(root)
        self.limits = limits or UploadLimits()
        self.models_dir = self.root / "models"
        self.negatives_dir = self.root / "negatives"
        self.tmp_dir = self.root / "tmp"
        self.scenes_dir = self.root / "scenes"
        self.scene_samples_dir = self.root / "scene-samples"
        self.scene_results_dir = self.root / "scene-results"
        for folder in (self.tmp_dir, self.scene_results_dir):
            folder.mkdir(parents=True, exist_ok=True)
        self.offload = offload or Offload()
        self._lock = threading.Lock()
        # One preview build per model at a time: concurrent first requests for a 4096 px scan
        # each built it (the load benchmark saw the server grow to 3.3 GB).
        self._building: dict[tuple[str, str], threading.Lock] = {}
        self.models = Models(self.models_dir, self.tmp_dir, self.limits, self.root / "samples", self.offload)
        self.negatives = NegativeSets(self.negatives_dir, self.tmp_dir, self.limits)
        self.scenes = Scenes(self.scenes_dir, self.tmp_dir, self.limits, self.scene_samples_dir, self.offload)

    def samples(self) -> list[ModelEntry]:
        """The bundled sample models (:meth:`Models.samples`)."""
        return self.models.samples()

    def _building_lock(self, key: tuple[str, str]) -> threading.Lock:
        with self._lock:
            return self._building.setdefault(key, threading.Lock())

    def preview_glb(self, entry: ModelEntry, up: str) -> Path:
        """A GLB of the normalised model (Z up, inside the unit sphere) for the 3D preview, cached."""
        check_up(up)
        target = entry.folder / f"preview-{up}.glb"
        with self._building_lock((entry.id, f"glb-{up}")):
            if not target.is_file():
                self.offload.call(offload.write_preview_glb, [str(p) for p in entry.paths], up, str(target))
        return target

    def id_for_path(self, path: str) -> str | None:
        """The id of the model (sample or upload) a server path found in the store belongs to, or None."""
        p = Path(path.split(", ")[0])
        for sample in self.samples():
            if p == sample.paths[0]:
                return sample.id
        try:
            return self.models.upload(p.relative_to(self.models_dir).parts[0]).id
        except (ValueError, IndexError, NotFoundError, OSError):
            return None

    def name_for_path(self, path: str) -> str:
        """A people's name for a server path found in the store (the model or negative set it belongs to)."""
        p = Path(path.split(", ")[0])
        try:
            return self.models.upload(p.relative_to(self.models_dir).parts[0]).name
        except (ValueError, IndexError, NotFoundError, OSError):
            pass
        for sample in self.samples():
            if p == sample.paths[0]:
                return sample.name
        try:
            relative = p.relative_to(self.negatives_dir)
            entry = self.negatives.get(relative.parts[0])
        except (ValueError, IndexError, NotFoundError, OSError):
            return p.name
        if len(relative.parts) == 3 and relative.parts[1] == "images":  # one image of the set
            if entry.kind == "bundled":
                return p.stem
            index = int(p.stem) if p.stem.isdigit() else -1
            return entry.names[index] if 0 <= index < len(entry.names) else p.name
        return entry.name

    def scene_result_dir(self, result_id: str) -> Path:
        """The folder of a scene result (:class:`NotFoundError` when there is none)."""
        check_id(result_id, "scene result")
        folder = self.scene_results_dir / result_id
        if not (folder / "scene.json").is_file():
            raise NotFoundError(f"unknown scene result {result_id!r}")
        return folder
