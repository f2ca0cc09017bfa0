"""One-line errors that name the problem in the file, on crafted files and on the assimp project's format corpus.

The corpus is Debian's ``assimp-testmodels`` (installed by the README's test command). Every mesh
file in it is loaded; each one that loads is classified from a few views, each one refused must
be refused for the reason written here (from what the file is, checked by reading it), in one
line that names the file. Nothing else may happen: no other exception, no hang.
"""

from __future__ import annotations

import json
import re
import signal
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from kept_out import LEFT_OUT, file_sha256, kept_out_hashes

from viewvote import ModelLoadError, ViewSphere, classify_model, load_model
from viewvote.model.file_checks import parse_error

CORPUS_SUFFIXES = (".3mf", ".dae", ".glb", ".gltf", ".obj", ".off", ".ply", ".stl")

REFUSED = {
    "Collada/box_nested_animation.dae": r"bound through a skin controller",
    "Collada/cameras.dae": r"holds no geometry \(its scene has only cameras",
    "Collada/cube_emptyTags.dae": r"binds the material '#Blue', which the file does not define",
    "Collada/earthCylindrical.DAE": r"<color> '0,000000 .*' on line 34 is not numbers \(a decimal comma\?\)",
    "Collada/library_animation_clips.dae": r"bound through a skin controller",
    "Collada/lights.dae": r"holds no geometry \(its scene has only cameras, lights",
    "OBJ/testline.obj": r"holds only lines",
    "OFF/invalid.off": r"its faces hold no triangle",
    "PLY/pond.0.ply": r"declares 70051 vertex elements, at least 2171581 bytes of data, but the file holds 2171512",
    "glTF/BoxTextured-glTF/BoxTextured.gltf": r"glTF 1\.0; only glTF 2\.0 is read",
    "glTF/BoxTextured-glTF-Binary/BoxTextured.glb": r"binary glTF version 1; only glTF 2\.0 is read",
    "glTF/BoxTextured-glTF-Embedded/BoxTextured.gltf": r"glTF 1\.0; only glTF 2\.0 is read",
    "glTF/BoxTextured-glTF-MaterialsCommon/BoxTextured.gltf": r"glTF 1\.0; only glTF 2\.0 is read",
    "glTF/IncorrectVertexArrays/Cube_v1.gltf": r"glTF 1\.0; only glTF 2\.0 is read",
    "glTF/TwoBoxes/TwoBoxes.gltf": r"glTF 1\.0; only glTF 2\.0 is read",
    "glTF2/BoxWithInfinites-glTF-Binary/BoxWithInfinites.glb": r"non-finite \(NaN or infinite\) vertex coordinates",
    "glTF2/IncorrectVertexArrays/Cube.gltf": r"bufferView 2 \(bytes 504-936\) ends past buffer 0 \(514 bytes\)",
    "glTF2/IndexOutOfRange/AllIndicesOutOfRange.gltf": r"faces that refer to vertices outside 0\.\.23",
    "glTF2/IndexOutOfRange/IndexOutOfRange.gltf": r"faces that refer to vertices outside 0\.\.23",
    "glTF2/MissingBin/BoxTextured.gltf": r"buffer 0 names the file 'BoxTextured0\.bin', which is not beside it",
    "glTF2/RecursiveNodes/RecursiveNodes.gltf": r"holds no meshes",
    "glTF2/SchemaFailures/sceneWrongType.gltf": r"'scene' is 'hello', not the index of one of its scenes",
    "glTF2/TestNoRootNode/NoScene.gltf": r"'scene' is 0, not the index of one of its scenes",
    "glTF2/TestNoRootNode/SceneWithoutNodes.gltf": r"holds no meshes",
    "glTF2/wrongTypes/badArray.gltf": r"mesh 0's primitives must be an array of objects",
    "glTF2/wrongTypes/badObject.gltf": r"material 0's pbrMetallicRoughness must be an object",
    "glTF2/wrongTypes/badUint.gltf": r"material 0's baseColorTexture is not a reference to one of its 1 textures",
    "invalid/OutOfMemory.off": r"OFF header declares 353535235358 vertices and 6 faces, more than its 309 bytes",
    "invalid/empty.obj": r"file is empty",
    "invalid/empty.off": r"file is empty",
    "invalid/empty.ply": r"file is empty",
    "invalid/malformed.obj": r"a face refers to a vertex, texture coordinate or normal the file does not define",
    **{
        f"glTF2/glTF-Asset-Generator/Mesh_PrimitiveMode/Mesh_PrimitiveMode_{n}.gltf": rf"holds only {what}, no triangles"
        for n, what in [*zip(("01", "02", "03", "08", "09", "10"), ("lines", "line loops", "line strips") * 2, strict=True)]
    },
    **{
        f"glTF2/glTF-Asset-Generator/Mesh_PrimitiveMode/Mesh_PrimitiveMode_{n}.gltf": r"triangle fans \(glTF mode 6\)"
        for n in ("05", "12")
    },
}
"""Every corpus file that is refused, and why (each reason read off the file itself)."""

FEW_VIEWS = ViewSphere(azimuth_step=180, polar_step=90)
"""2 azimuths x 3 rings: enough to show that a loaded file renders and classifies."""
GLTF = {"asset": {"version": "2.0"}}


def corpus_files(root: Path, kept_roots: list[Path]) -> list[Path]:
    """The corpus's mesh files, less those that name a kept-out object (teapots, the milk truck) or are byte copies of
    one in the corpus or under ``kept_roots`` (the asset wheels, pybullet's data)."""
    kept = kept_out_hashes([root, *kept_roots])
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in CORPUS_SUFFIXES and p.is_file())
    return [p for p in files if not LEFT_OUT.search(p.relative_to(root).as_posix()) and file_sha256(p) not in kept]


@contextmanager
def deadline(seconds: int, what: str) -> Iterator[None]:
    """Fail (not hang) when the block runs longer than ``seconds``."""

    def expired(signum: int, frame: object) -> None:
        raise TimeoutError(f"{what} took over {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_every_file_of_the_assimp_corpus_classifies_or_is_refused_for_its_reason(assimp_corpus, assets, renderer, lite0):
    import pybullet_data

    files = corpus_files(assimp_corpus, [assets, Path(pybullet_data.getDataPath())])
    assert len(files) == 123  # 126 mesh files, less two teapots and the milk truck
    refused: dict[str, str] = {}
    labels: dict[str, str] = {}
    for path in files:
        name = path.relative_to(assimp_corpus).as_posix()
        with deadline(60, name), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                model = load_model(path)
            except ModelLoadError as exc:
                refused[name] = str(exc)
                continue
            labels[name] = classify_model(model, lite0, FEW_VIEWS, renderer=renderer).label
    assert sorted(refused) == sorted(REFUSED)
    for name, message in refused.items():
        assert message.startswith(f"{assimp_corpus / name}: ") and "\n" not in message, message
        assert re.search(REFUSED[name], message), message
    assert len(labels) == 123 - len(REFUSED) == 83 and all(labels.values())
    assert {"Collada/duck.dae", "3MF/box.3mf", "OBJ/testpoints.obj", "OBJ/point_cloud.obj"} <= set(labels)


@pytest.mark.parametrize(
    ("document", "message"),
    [
        (GLTF | {"meshes": {"a": 1}}, r"'meshes' must be an array of objects"),
        (
            GLTF | {"buffers": [{"byteLength": 8, "uri": "nowhere.bin"}]},
            r"'nowhere\.bin', which is not beside",
        ),
        (
            {
                "asset": {"version": "2.0"},
                "buffers": [{"byteLength": 4, "uri": "data:,"}],
                "bufferViews": [{"buffer": 1, "byteLength": 4}],
            },
            r"bufferView 0 has no valid buffer",
        ),
        (
            {
                "asset": {"version": "2.0"},
                "buffers": [{"byteLength": 12, "uri": "data:application/octet-stream;base64,AAAAAAAAAAAAAAAA"}],
                "bufferViews": [{"buffer": 0, "byteLength": 12}],
                "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
            },
            r"accessor 0 \(3 x VEC3\) needs 36 bytes of bufferView 0, which has 12",
        ),
        (GLTF | {"nodes": [{"children": [5]}]}, r"node 0 has children that are not nodes"),
        (
            GLTF | {"meshes": [{"primitives": [{"attributes": {"POSITION": 3}}]}]},
            r"mesh 0 refers to an accessor",
        ),
        (GLTF | {"extensionsRequired": ["EXT_meshopt_compression"]}, r"EXT_meshopt_compression"),
    ],
)
def test_a_broken_gltf_is_refused_naming_what_is_broken(tmp_path, document, message):
    path = tmp_path / "broken.gltf"
    path.write_text(json.dumps(document))
    with pytest.raises(ModelLoadError, match=message) as caught:
        load_model(path)
    assert str(caught.value).startswith(f"{path}: ") and "\n" not in str(caught.value)


def test_a_gltf_whose_json_does_not_parse_says_where(tmp_path):
    path = tmp_path / "cut.gltf"
    path.write_text('{"asset": {"version": "2.0"},\n "meshes": [')
    with pytest.raises(ModelLoadError, match=r"cut\.gltf: not a glTF file: its JSON does not parse at line 2"):
        load_model(path)


def test_an_off_file_that_claims_more_than_it_holds_is_refused_before_reading(tmp_path):
    path = tmp_path / "big.off"
    path.write_text("OFF\n1000000 1 0\n0 0 0\n")
    with pytest.raises(ModelLoadError, match=r"OFF header declares 1000000 vertices and 1 faces, more than its 22 bytes"):
        load_model(path)


def test_a_reader_exception_becomes_the_problem_then_its_type(tmp_path):
    path = tmp_path / "x.obj"
    try:
        np.zeros(3)[5]
    except IndexError as exc:
        message = str(parse_error(path, exc))
    assert message.startswith(f"{path}: a face refers to a vertex") and message.endswith("(IndexError)")
    try:
        raise AssertionError
    except AssertionError as exc:
        bare = str(parse_error(tmp_path / "x.gltf", exc))
    assert "fails a consistency check of the glTF reader at test_model_file_checks.py:" in bare and bare.endswith(
        "(AssertionError)"
    )
    assert "no such thing" in str(parse_error(tmp_path / "x.dae", FileNotFoundError(2, "x", "no such thing")))
