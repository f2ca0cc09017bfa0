"""3MF files read with lib3mf: a textured scan renders as its OBJ does, colours, transforms, the corpus box, broken files.

Two writers make the test files: lib3mf's own (the textured mug, checked in its zip and XML so
that the reader is not the only check of the writer) and :func:`write_package` below, a small
zip writer of hand-written model XML (colours, components, broken files, the 100k-triangle mesh).
"""

import ctypes
import io
import locale
import re
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import lib3mf
import numpy as np
import pytest
import trimesh
from PIL import Image

from viewvote import MissingTextureWarning, ModelLoadError, RenderSettings, ViewSphere, load_model, render_views
from viewvote.model.image_limits import ImageLimits, OversizeImageWarning
from viewvote.model.threemf import read_3mf

CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
MATERIAL = "http://schemas.microsoft.com/3dmanufacturing/material/2015/02"
TEXTURE_REL = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dtexture"
VIEWS = ViewSphere(azimuth_step=90, polar_step=60).views()  # 4 azimuths x 4 rings (0, 60, 120, 180 degrees)
DEFAULT = ImageLimits()

MUG_BOUND = 3.0
"""Largest mean absolute difference, grey levels (0-255) over every pixel of the 16 views at 128 px, between the
mug as 3MF and as OBJ. Measured: 0.22 (normals differ at the OBJ's UV seams: the 3MF has none, they are
computed); with the texture's v flipped: 15.1 (at least 11.2 in every view); untextured: 21.4."""


def _set_geometry(mesh, vertices: np.ndarray, faces: np.ndarray) -> None:
    """``mesh.SetGeometry`` from numpy arrays in one C call (the binding's method takes lists of structures)."""
    v = (lib3mf.Position * len(vertices)).from_buffer_copy(np.ascontiguousarray(vertices, "<f4").tobytes())
    f = (lib3mf.Triangle * len(faces)).from_buffer_copy(np.ascontiguousarray(faces, "<u4").tobytes())
    mesh._wrapper.checkError(mesh, mesh._wrapper.lib.lib3mf_meshobject_setgeometry(mesh._handle, len(v), v, len(f), f))


def write_textured_with_lib3mf(path: Path, mesh: trimesh.Trimesh, texture: Path, flip_v: bool = False) -> Path:
    """The textured ``mesh`` (one UV per vertex) as a 3MF written by lib3mf: a texture2d group, a tex2coord per vertex,
    each triangle's corners pointing at its vertices' tex2coords; ``texture`` (a PNG) as the package's texture."""
    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    obj = model.AddMeshObject()
    obj.SetName("mug")
    _set_geometry(obj, mesh.vertices, mesh.faces)
    attachment = model.AddAttachment("/3D/Textures/mug.png", TEXTURE_REL)
    attachment.ReadFromFile(str(texture))
    texture2d = model.AddTexture2DFromAttachment(attachment)
    texture2d.SetContentType(lib3mf.TextureType.PNG)
    group = model.AddTexture2DGroup(texture2d)
    uv = np.asarray(mesh.visual.uv, np.float64)
    ids = np.array([group.AddTex2Coord(lib3mf.Tex2Coord(float(u), float(1 - v if flip_v else v))) for u, v in uv])
    props = np.column_stack([np.full(len(mesh.faces), group.GetUniqueResourceID()), ids[mesh.faces]]).astype("<u4")
    buffer = (lib3mf.TriangleProperties * len(props)).from_buffer_copy(props.tobytes())
    obj._wrapper.checkError(obj, obj._wrapper.lib.lib3mf_meshobject_setalltriangleproperties(obj._handle, len(props), buffer))
    model.AddBuildItem(obj, wrapper.GetIdentityTransform())
    writer = model.QueryWriter("3mf")
    writer.SetDecimalPrecision(8)
    saved = locale.setlocale(locale.LC_ALL)
    try:
        writer.WriteToFile(str(path))
    finally:  # lib3mf's writer sets the process's locale to "C" (Python's text files would then default to ASCII)
        locale.setlocale(locale.LC_ALL, saved)
    return path


CONTENT_TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
<Default Extension="png" ContentType="image/png"/></Types>"""
ROOT_RELS = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>"""


def write_package(
    path: Path, resources: str, build: str, textures: dict[str, bytes] | None = None, unit: str = "millimeter"
) -> Path:
    """A 3MF written by hand: ``<resources>`` and ``<build>`` content as given, ``textures`` (part name -> bytes) added
    with the model's relationships to them."""
    model = (
        f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="{unit}" xmlns="{CORE}" xmlns:m="{MATERIAL}">'
        f"<resources>{resources}</resources><build>{build}</build></model>"
    )
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml", CONTENT_TYPES)
        z.writestr("_rels/.rels", ROOT_RELS)
        z.writestr("3D/3dmodel.model", model)
        if textures:
            rels = "".join(f'<Relationship Target="/{n}" Id="tex{i}" Type="{TEXTURE_REL}"/>' for i, n in enumerate(textures))
            z.writestr(
                "3D/_rels/3dmodel.model.rels",
                f'<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">{rels}</Relationships>',
            )
            for name, data in textures.items():
                z.writestr(name, data)
    return path


def mesh_xml(vertices: np.ndarray, faces: np.ndarray, corner_props: str | list[str] = "", attrs: str = "", oid: int = 1) -> str:
    """An ``<object>`` with a ``<mesh>``; ``corner_props`` is appended to every triangle (a str) or to each (a list)."""
    vs = "".join(f'<vertex x="{x:.9g}" y="{y:.9g}" z="{z:.9g}"/>' for x, y, z in vertices)
    extra = corner_props if isinstance(corner_props, list) else [corner_props] * len(faces)
    ts = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}" {p}/>' for (a, b, c), p in zip(faces, extra, strict=True))
    return f'<object id="{oid}" type="model" {attrs}><mesh><vertices>{vs}</vertices><triangles>{ts}</triangles></mesh></object>'


def transform_attr(matrix: np.ndarray) -> str:
    """A 4 x 4 row-vector matrix as 3MF's ``transform`` attribute (its 4 x 3 part, row by row)."""
    return 'transform="' + " ".join(f"{x:.9g}" for x in matrix[:, :3].ravel()) + '"'


def row_matrix(rotation: np.ndarray, translation: tuple[float, float, float]) -> np.ndarray:
    """4 x 4 for row vectors: ``[x y z 1] @ M`` = ``rotation @ x + translation``."""
    matrix = np.eye(4)
    matrix[:3, :3], matrix[3, :3] = rotation.T, translation
    return matrix


CUBE = trimesh.creation.box(extents=(1, 2, 3))


@pytest.fixture(scope="module")
def mug_3mf(tmp_path_factory: pytest.TempPathFactory, mug_path: Path) -> dict[str, Path]:
    """The mug written by lib3mf as 3MF with its texture, once as it is and once with the texture's v flipped."""
    folder = tmp_path_factory.mktemp("mug3mf")
    mesh = trimesh.load(mug_path, process=False)
    texture = mug_path.parent / "red_coffee_mug_texture.png"
    return {
        "mesh": mug_path,
        "texture": texture,
        "3mf": write_textured_with_lib3mf(folder / "mug.3mf", mesh, texture),
        "flipped": write_textured_with_lib3mf(folder / "mug_flipped.3mf", mesh, texture, flip_v=True),
    }


def test_lib3mf_writes_the_mug_package_we_expect(mug_3mf, mug_path):
    """The writer checked without the reader: the zip's parts, the texture's bytes, the tex2coords and triangles' pids."""
    mesh = trimesh.load(mug_path, process=False)
    with zipfile.ZipFile(mug_3mf["3mf"]) as z:
        assert {"3D/3dmodel.model", "_rels/.rels", "3D/_rels/3dmodel.model.rels", "3D/Textures/mug.png"} <= set(z.namelist())
        assert z.read("3D/Textures/mug.png") == mug_3mf["texture"].read_bytes()
        assert "/3D/Textures/mug.png" in z.read("3D/_rels/3dmodel.model.rels").decode()
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    (texture,) = root.iter(f"{{{MATERIAL}}}texture2d")
    assert texture.get("path") == "/3D/Textures/mug.png" and texture.get("contenttype") == "image/png"
    (group,) = root.iter(f"{{{MATERIAL}}}texture2dgroup")
    assert group.get("texid") == texture.get("id")
    uv = np.array([[float(c.get("u")), float(c.get("v"))] for c in group.iter(f"{{{MATERIAL}}}tex2coord")])
    np.testing.assert_allclose(uv, mesh.visual.uv, atol=1e-7)
    triangles = list(root.iter(f"{{{CORE}}}triangle"))
    assert len(triangles) == 11224
    assert {t.get("pid") for t in triangles} == {group.get("id")}
    corners = np.array([[int(t.get(k)) for k in ("p1", "p2", "p3")] for t in triangles])
    np.testing.assert_array_equal(corners, mesh.faces)  # tex2coord i is vertex i's UV
    vertices = np.array([[float(v.get(k)) for k in "xyz"] for v in root.iter(f"{{{CORE}}}vertex")])
    np.testing.assert_allclose(vertices, mesh.vertices, atol=1e-7)


def test_textured_3mf_renders_like_the_same_model_as_obj(mug_3mf, mug, renderer):
    model = load_model(mug_3mf["3mf"])
    assert model.n_faces == mug.n_faces == 11224 and model.is_textured
    (part,) = model.parts
    assert part.texture.shape == (4096, 4096, 3) and part.uv.shape == (len(part.vertices), 2)
    np.testing.assert_allclose(model.all_vertices(), mug.all_vertices(), atol=1e-5)  # same vertices, same order
    settings = RenderSettings(size=128)
    obj_images = render_views(mug, VIEWS, settings, renderer=renderer).images.astype(np.float64)
    images = render_views(model, VIEWS, settings, renderer=renderer).images.astype(np.float64)
    flipped = render_views(load_model(mug_3mf["flipped"]), VIEWS, settings, renderer=renderer).images.astype(np.float64)
    same, wrong = np.abs(images - obj_images).mean(), np.abs(flipped - obj_images).mean()
    assert same < MUG_BOUND < wrong, (same, wrong)


def test_corpus_box_loads_with_its_size_in_millimetres(assimp_corpus):
    box = assimp_corpus / "3MF" / "box.3mf"
    (mesh,) = read_3mf(box, DEFAULT)
    assert len(mesh.faces) == 12 and mesh.metadata["unit"] == "millimeter"
    np.testing.assert_allclose(mesh.bounds, [[0, 0, 0], [10, 20, 30]])
    model = load_model(box)
    assert model.n_faces == 12 and model.scale == pytest.approx(1 / (np.linalg.norm([10, 20, 30]) / 2))


def _colour_classes(images: np.ndarray, masks: np.ndarray) -> dict[str, float]:
    """Fractions of the object's pixels that are red, blue, and grey-white (R, B dominant; all channels close)."""
    pixels = images[masks].astype(np.int64)
    r, g, b = pixels.T
    return {
        "red": float(((r > 2 * g + 20) & (r > 2 * b + 20)).mean()),
        "blue": float(((b > 2 * r + 20) & (b > 2 * g + 20)).mean()),
        "grey": float(((pixels.max(1) - pixels.min(1)) < 25).mean()),
    }


def test_base_materials_and_a_color_group_render_in_their_colours(tmp_path, renderer):
    """Cube 1: red from the object's default base material (its triangles carry no pid); cube 2: blue from a colour group."""
    resources = (
        '<basematerials id="10"><base name="white" displaycolor="#FFFFFF"/>'
        '<base name="red" displaycolor="#E01010"/></basematerials>'
        '<m:colorgroup id="11"><m:color color="#1010E0"/><m:color color="#10E010"/></m:colorgroup>'
        + mesh_xml(CUBE.vertices, CUBE.faces, attrs='pid="10" pindex="1"', oid=1)
        + mesh_xml(CUBE.vertices, CUBE.faces, 'pid="11" p1="0"', oid=2)
    )
    build = '<item objectid="1" transform="1 0 0 0 1 0 0 0 1 -1 0 0"/><item objectid="2" transform="1 0 0 0 1 0 0 0 1 1 0 0"/>'
    path = write_package(tmp_path / "colours.3mf", resources, build)
    red, blue = read_3mf(path, DEFAULT)
    assert red.visual.kind == blue.visual.kind == "vertex"
    assert (red.visual.vertex_colors == [224, 16, 16, 255]).all() and (blue.visual.vertex_colors == [16, 16, 224, 255]).all()
    batch = render_views(load_model(path), VIEWS[4:12], RenderSettings(size=96), mask=True, renderer=renderer)
    classes = _colour_classes(batch.images, batch.masks)
    assert classes["red"] > 0.25 and classes["blue"] > 0.25 and classes["grey"] < 0.1, classes


def test_corner_colours_split_vertices_and_composites_and_multiproperties_mix(tmp_path):
    """A colour per corner splits the shared vertices (not averaged); composites mix base colours; a multiproperties
    group shows its colour layer over its base material."""
    tetra_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    tetra_f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    resources = (
        '<basematerials id="5"><base name="red" displaycolor="#FF0000"/>'
        '<base name="blue" displaycolor="#0000FF"/></basematerials>'
        '<m:colorgroup id="6"><m:color color="#FF0000"/><m:color color="#00FF00"/><m:color color="#0000FF"/></m:colorgroup>'
        '<m:compositematerials id="7" matid="5" matindices="0 1"><m:composite values="1 1"/><m:composite values="0.75 0.25"/>'
        "</m:compositematerials>"
        '<m:multiproperties id="8" pids="5 6"><m:multi pindices="0 1"/></m:multiproperties>'
        + mesh_xml(tetra_v, tetra_f, 'pid="6" p1="0" p2="1" p3="2"', oid=1)
        + mesh_xml(tetra_v, tetra_f, ['pid="7" p1="0"', 'pid="7" p1="1"', 'pid="7" p1="0"', 'pid="7" p1="1"'], oid=2)
        + mesh_xml(tetra_v, tetra_f, 'pid="8" p1="0"', oid=3)
    )
    build = '<item objectid="1"/><item objectid="2"/><item objectid="3"/>'
    corners, composite, multi = read_3mf(write_package(tmp_path / "mixed.3mf", resources, build), DEFAULT)
    assert len(corners.vertices) == 8  # one per (vertex, colour) pair its corners use: 1 + 3 + 2 + 2
    colours = corners.visual.vertex_colors[corners.faces]  # (F, 3, 4) per corner
    np.testing.assert_array_equal(colours[:, :, :3], np.broadcast_to([[255, 0, 0], [0, 255, 0], [0, 0, 255]], (4, 3, 3)))
    assert {tuple(c[:3]) for c in composite.visual.vertex_colors} == {(128, 0, 128), (191, 0, 64)}
    assert {tuple(c[:3]) for c in multi.visual.vertex_colors} == {(0, 255, 0)}
    model = load_model(tmp_path / "mixed.3mf")
    assert model.parts[0].vertex_colors is not None and len(model.parts[0].vertex_colors) == 8


def test_build_item_and_nested_component_transforms_are_applied(tmp_path):
    """Object 1 (a 1 x 2 x 3 box) is placed in object 2 by a turn and a shift, object 2 in object 3 by a shift, and
    object 3 by the build item scaled; a second item mirrors object 1 (its winding is reversed to face outward)."""
    turn = (
        trimesh.transformations.rotation_matrix(np.pi / 3, [0, 0, 1])[:3, :3]
        @ trimesh.transformations.rotation_matrix(np.pi / 5, [1, 0, 0])[:3, :3]
    )
    component = row_matrix(turn, (5, 0, 0))
    outer = row_matrix(np.eye(3), (0, -2, 1))
    item = row_matrix(np.diag([2.0, 2.0, 2.0]), (0, 0, 10))
    mirror = row_matrix(np.diag([-1.0, 1.0, 1.0]), (0, 0, 0))
    resources = (
        mesh_xml(CUBE.vertices, CUBE.faces, oid=1)
        + f'<object id="2" type="model"><components><component objectid="1" {transform_attr(component)}/></components></object>'
        + f'<object id="3" type="model"><components><component objectid="2" {transform_attr(outer)}/></components></object>'
    )
    build = f'<item objectid="3" {transform_attr(item)}/><item objectid="1" {transform_attr(mirror)}/>'
    placed, mirrored = read_3mf(write_package(tmp_path / "placed.3mf", resources, build), DEFAULT)
    homogeneous = np.column_stack([CUBE.vertices, np.ones(len(CUBE.vertices))])
    expected = (homogeneous @ component @ outer @ item)[:, :3]
    np.testing.assert_allclose(placed.bounds, [expected.min(0), expected.max(0)], atol=1e-5)
    np.testing.assert_allclose(placed.vertices, expected, atol=1e-5)
    assert placed.volume == pytest.approx(6 * 8, rel=1e-5)  # scaled by 2: 8x the box's 6
    np.testing.assert_allclose(mirrored.vertices, CUBE.vertices * [-1, 1, 1], atol=1e-6)
    assert mirrored.volume == pytest.approx(6, rel=1e-5)  # positive: outward-facing after the mirror


def _png(size: tuple[int, int]) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", size, (200, 30, 30)).save(out, format="PNG")
    return out.getvalue()


def _textured_square(tmp_path: Path, name: str, texture: bytes, with_part: bool = True) -> Path:
    resources = (
        '<m:texture2d id="20" path="/3D/Textures/t.png" contenttype="image/png"/>'
        '<m:texture2dgroup id="21" texid="20"><m:tex2coord u="0" v="0"/><m:tex2coord u="1" v="0"/>'
        '<m:tex2coord u="1" v="1"/><m:tex2coord u="0" v="1"/></m:texture2dgroup>'
        + mesh_xml(
            np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
            np.array([[0, 1, 2], [0, 2, 3]]),
            ['pid="21" p1="0" p2="1" p3="2"', 'pid="21" p1="0" p2="2" p3="3"'],
        )
    )
    path = write_package(tmp_path / name, resources, '<item objectid="1"/>', {"3D/Textures/t.png": texture})
    if not with_part:  # the same package without the texture part (its relationship kept)
        with zipfile.ZipFile(path) as z:
            kept = {n: z.read(n) for n in z.namelist() if not n.endswith("t.png")}
        with zipfile.ZipFile(path, "w") as z:
            for n, data in kept.items():
                z.writestr(n, data)
    return path


def test_texture_limits_are_checked_before_decoding(tmp_path):
    path = _textured_square(tmp_path, "big.3mf", _png((200, 100)))  # 0.02 MP
    (mesh,) = read_3mf(path, DEFAULT)
    assert mesh.visual.kind == "texture" and mesh.visual.material.baseColorTexture.size == (200, 100)
    np.testing.assert_allclose(mesh.visual.uv[mesh.faces[0]], [[0, 0], [1, 0], [1, 1]])
    with pytest.warns(OversizeImageWarning, match="downscaled"):
        (small,) = read_3mf(path, ImageLimits(max_texture_mp=0.01))
    assert small.visual.material.baseColorTexture.width * small.visual.material.baseColorTexture.height <= 10_000
    with pytest.raises(ModelLoadError) as info:
        read_3mf(path, ImageLimits(max_texture_mp=0.01, oversize="refuse"))
    _assert_one_line(info.value, path, "larger than the limit of 0.01 MP")
    assert "/3D/Textures/t.png" in str(info.value)
    with pytest.raises(ModelLoadError, match="larger than the limit"):
        load_model(path, max_texture_mp=0.01, oversize="refuse")


def test_a_texture_that_does_not_decode_warns_and_renders_untextured(tmp_path):
    path = _textured_square(tmp_path, "garbage.3mf", b"not a png at all")
    with pytest.warns(MissingTextureWarning, match=r"t\.png.*does not decode"):
        model = load_model(path)
    assert not model.is_textured and model.n_faces == 2


def _assert_one_line(error: BaseException, path: Path, words: str) -> None:
    message = str(error)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    assert words in message, message


def _zip(path: Path, members: dict[str, bytes | str]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def test_broken_files_give_one_line_errors_naming_the_problem(tmp_path, mug_3mf):
    whole = mug_3mf["3mf"].read_bytes()
    (tmp_path / "text.3mf").write_text("solid cube\nfacet normal 0 0 1\n")
    (tmp_path / "truncated.3mf").write_bytes(whole[: len(whole) // 2])
    plain = write_package(tmp_path / "plain.3mf", mesh_xml(CUBE.vertices, CUBE.faces), '<item objectid="1"/>')
    with zipfile.ZipFile(plain) as z:
        package = {n: z.read(n) for n in z.namelist()}
    model_xml = package["3D/3dmodel.model"]
    cases = {
        "text.3mf": "not a 3MF file (not a zip archive)",
        "truncated.3mf": "a truncated 3MF file",
        _zip(tmp_path / "no_model.3mf", {"readme.txt": "hello"}).name: "a zip archive without a 3D model",
        _zip(
            tmp_path / "rels_only.3mf", {"_rels/.rels": ROOT_RELS}
        ).name: "without its 3D model: _rels/.rels names /3D/3dmodel.model",
        _textured_square(tmp_path, "no_texture.3mf", _png((4, 4)), with_part=False).name: (
            "the model references a texture that is not in the package (/3D/Textures/t.png)"
        ),
        _zip(
            tmp_path / "bad_index.3mf",
            {**package, "3D/3dmodel.model": re.sub(rb'v2="\d+"', b'v2="99"', model_xml, count=1)},
        ).name: "a triangle refers to a vertex that its mesh does not have",
        _zip(tmp_path / "bad_xml.3mf", {**package, "3D/3dmodel.model": model_xml[: len(model_xml) // 2]}).name: "its 3D model",
        _zip(tmp_path / "no_types.3mf", {k: v for k, v in package.items() if "Content_Types" not in k}).name: (
            "without [Content_Types].xml"
        ),
    }
    for name, words in cases.items():
        path = tmp_path / name
        with pytest.raises(ModelLoadError) as info:
            read_3mf(path, DEFAULT)
        _assert_one_line(info.value, path, words)
    with pytest.raises(ModelLoadError) as info:
        load_model(tmp_path / "truncated.3mf")
    _assert_one_line(info.value, tmp_path / "truncated.3mf", "a truncated 3MF file")


def test_components_that_multiply_instances_are_refused_before_any_is_read(tmp_path):
    """Ten copies of ten copies of ... of a cube, eight levels deep (2 KB): 10^8 cubes, refused at once."""
    levels = [mesh_xml(CUBE.vertices, CUBE.faces, oid=1)]
    for oid in range(2, 10):
        copies = "".join(f'<component objectid="{oid - 1}" transform="1 0 0 0 1 0 0 0 1 {i} 0 0"/>' for i in range(10))
        levels.append(f'<object id="{oid}" type="model"><components>{copies}</components></object>')
    path = write_package(tmp_path / "bomb.3mf", "".join(levels), '<item objectid="9"/>')
    start = time.perf_counter()
    with pytest.raises(ModelLoadError) as info:
        read_3mf(path, DEFAULT)
    assert time.perf_counter() - start < 1.0
    _assert_one_line(info.value, path, "its components place 100,000,000 mesh instances (object 9 alone)")
    nine = write_package(tmp_path / "nine.3mf", "".join(levels[:3]), '<item objectid="3"/>' * 91 + '<item objectid="2"/>' * 100)
    with pytest.raises(ModelLoadError) as info:  # under the limit in each object, over it in the build
        read_3mf(nine, DEFAULT)
    _assert_one_line(info.value, nine, "its build places 10,100 meshes with 121,200 triangles")


def test_a_100k_triangle_3mf_with_vertex_colours_loads_fast(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=6)  # 81,920 triangles: with a second copy, 163,840 placed
    sphere = trimesh.util.concatenate([sphere, sphere.copy().apply_translation([3, 0, 0])])
    sphere = trimesh.Trimesh(sphere.vertices, sphere.faces[:100_000], process=False)
    expected = np.clip(sphere.vertices * 50 + 128, 0, 255).astype(int)
    colours = "".join(f'<m:color color="#{r:02X}{g:02X}{b:02X}"/>' for r, g, b in expected)
    triangles = [f'pid="2" p1="{a}" p2="{b}" p3="{c}"' for a, b, c in sphere.faces]
    resources = f'<m:colorgroup id="2">{colours}</m:colorgroup>' + mesh_xml(sphere.vertices, sphere.faces, triangles, oid=1)
    path = write_package(tmp_path / "sphere.3mf", resources, '<item objectid="1"/>')
    read_3mf(path, DEFAULT)  # warm: imports
    start = time.perf_counter()
    (mesh,) = read_3mf(path, DEFAULT)
    elapsed = time.perf_counter() - start
    assert len(mesh.faces) == 100_000 and mesh.visual.kind == "vertex"
    np.testing.assert_array_equal(mesh.visual.vertex_colors[:, :3], expected[np.unique(sphere.faces)])
    assert elapsed < 1.5, f"{elapsed:.2f} s"  # measured 0.36 s on 2 cores (0.2 s of it lib3mf's XML parse)


def test_bulk_reads_match_the_bindings_own_methods(tmp_path):
    """The reader's straight C calls read what lib3mf's Python methods return (its structures' layout as assumed)."""
    from viewvote.model.threemf import _array

    resources = '<m:colorgroup id="3"><m:color color="#FF0000"/><m:color color="#00FF00"/></m:colorgroup>'
    resources += mesh_xml(CUBE.vertices, CUBE.faces, 'pid="3" p1="1" p2="0" p3="1"')
    path = write_package(tmp_path / "box.3mf", resources, '<item objectid="1"/>')
    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    model.QueryReader("3mf").ReadFromFile(str(path))
    (obj,) = _mesh_objects(model)
    vertices = _array(obj, "lib3mf_meshobject_getvertices", lib3mf.Position, "<f4", 3)
    np.testing.assert_array_equal(vertices, [list(p.Coordinates) for p in obj.GetVertices()])
    faces = _array(obj, "lib3mf_meshobject_gettriangleindices", lib3mf.Triangle, "<u4", 3)
    np.testing.assert_array_equal(faces, [list(t.Indices) for t in obj.GetTriangleIndices()])
    props = _array(obj, "lib3mf_meshobject_getalltriangleproperties", lib3mf.TriangleProperties, "<u4", 4)
    np.testing.assert_array_equal(props, [[p.ResourceID, *p.PropertyIDs] for p in obj.GetAllTriangleProperties()])
    assert ctypes.sizeof(lib3mf.Tex2Coord) == 16 and ctypes.sizeof(lib3mf.Color) == 4


def _mesh_objects(model) -> list:
    found, iterator = [], model.GetMeshObjects()
    while iterator.MoveNext():
        found.append(iterator.GetCurrentMeshObject())
    return found
