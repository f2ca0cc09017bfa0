"""Write the seed corpus ``fuzz/corpus/<target>/`` from real assets (run once; the corpus is committed).

Point clouds are the bundled frying pan scan's vertices with the colours of its texture at their
UVs and its vertex normals; meshes are a patch of the same scan (with a crop of its real texture)
and the TurboSquid mug's MTL; zips pack those files; study files come from the shipped suites
and the shapes the tests use. Every seed starts with the format byte the harness reads
(:func:`fuzz._harness.pick`). Kept small: the whole corpus is well under 1 MB.

    python fuzz/make_corpus.py
"""

from __future__ import annotations

import io
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np

from viewvote.model.sh3f import decode_properties, find_catalog

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import fuzz_model3d  # noqa: E402
import fuzz_pointcloud  # noqa: E402
import fuzz_sh3f  # noqa: E402
import fuzz_spec  # noqa: E402
import fuzz_uploads  # noqa: E402

N_POINTS = 150


def _frypan() -> tuple[object, np.ndarray, np.ndarray]:
    import trimesh

    from viewvote.model.examples import get_example

    mesh = trimesh.load(get_example("frying_pan").path, process=False)
    texture = np.asarray(mesh.visual.material.image.convert("RGB"))
    uv = np.asarray(mesh.visual.uv)
    h, w = texture.shape[:2]
    colors = texture[
        ((1 - uv[:, 1]) * (h - 1)).round().astype(int).clip(0, h - 1), (uv[:, 0] * (w - 1)).round().astype(int).clip(0, w - 1)
    ]
    return mesh, colors, np.asarray(mesh.vertex_normals)


def _seed(target: str, name: str, fmt: str, formats: tuple[str, ...], content: bytes) -> None:
    folder = HERE / "corpus" / target
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(bytes([formats.index(fmt)]) + content)


def _pcd(points: np.ndarray, colors: np.ndarray, normals: np.ndarray, mode: str) -> bytes:
    rgb = ((colors[:, 0].astype(np.uint32) << 16) | (colors[:, 1].astype(np.uint32) << 8) | colors[:, 2]).view(np.float32)
    fields = "x y z rgb normal_x normal_y normal_z"
    header = (
        f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE 4 4 4 4 4 4 4\nTYPE F F F F F F F\n"
        f"COUNT 1 1 1 1 1 1 1\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(points)}\nDATA {mode}\n"
    )
    table = np.zeros(len(points), dtype=[(f, "f4") for f in fields.split()])
    for i, f in enumerate(("x", "y", "z")):
        table[f] = points[:, i]
        table[f"normal_{f}"] = normals[:, i]
    table["rgb"] = rgb
    if mode == "binary":
        return header.encode() + table.tobytes()
    rows = "\n".join(" ".join(f"{v:.6g}" for v in row) for row in table.tolist())
    return (header + rows + "\n").encode()


def pointclouds(mesh: object, colors: np.ndarray, normals: np.ndarray) -> None:
    import trimesh

    formats = fuzz_pointcloud.FORMATS
    rng = np.random.default_rng(0)
    pick = rng.choice(len(mesh.vertices), N_POINTS, replace=False)
    p, c, n = np.asarray(mesh.vertices)[pick], colors[pick], normals[pick]
    _seed("pointcloud", "pcd_binary", ".pcd", formats, _pcd(p, c, n, "binary"))
    _seed("pointcloud", "pcd_ascii", ".pcd", formats, _pcd(p[:60], c[:60], n[:60], "ascii"))
    _seed(
        "pointcloud",
        "xyz_rgb",
        ".xyz",
        formats,
        "".join(f"{x:.5f} {y:.5f} {z:.5f} {r} {g} {b}\n" for (x, y, z), (r, g, b) in zip(p[:80], c[:80], strict=True)).encode(),
    )
    _seed(
        "pointcloud",
        "xyz_normals",
        ".xyz",
        formats,
        "".join(
            f"{x:.5f},{y:.5f},{z:.5f},{a:.4f},{b:.4f},{d:.4f}\n" for (x, y, z), (a, b, d) in zip(p[:80], n[:80], strict=True)
        ).encode(),
    )
    _seed(
        "pointcloud",
        "pts",
        ".pts",
        formats,
        (
            f"{60}\n"
            + "".join(f"{x:.5f} {y:.5f} {z:.5f} 0.5 {r} {g} {b}\n" for (x, y, z), (r, g, b) in zip(p[:60], c[:60], strict=True))
        ).encode(),
    )
    _seed(
        "pointcloud",
        "txt_comments",
        ".txt",
        formats,
        ("# x y z\n// scan\n" + "".join(f"{x:.5f};{y:.5f};{z:.5f}\n" for x, y, z in p[:50])).encode(),
    )
    buf = io.BytesIO()
    np.save(buf, np.hstack([p, c / 255.0]).astype(np.float32))
    _seed("pointcloud", "npy_columns", ".npy", formats, buf.getvalue())
    table = np.zeros(N_POINTS, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    table["x"], table["y"], table["z"] = p.T
    table["red"], table["green"], table["blue"] = c.T
    buf = io.BytesIO()
    np.save(buf, table)
    _seed("pointcloud", "npy_structured", ".npy", formats, buf.getvalue())
    for encoding in ("binary_little_endian", "ascii"):
        cloud = trimesh.PointCloud(p[:80], colors=np.hstack([c[:80], np.full((80, 1), 255, np.uint8)]))
        data = trimesh.exchange.ply.export_ply(cloud, encoding="binary" if encoding != "ascii" else "ascii")
        _seed("pointcloud", f"ply_{encoding}", ".ply", formats, data)


def _patch(mesh: object, n_faces: int = 120) -> object:
    """The first ``n_faces`` of the scan with their UVs and a 64 px crop of the real texture."""
    import trimesh
    from PIL import Image

    sub = mesh.submesh([np.arange(n_faces)], append=True)
    image = mesh.visual.material.image.convert("RGB").resize((64, 64), Image.Resampling.LANCZOS)
    sub.visual = trimesh.visual.TextureVisuals(uv=sub.visual.uv, image=image)
    return sub


URDF = """<?xml version="1.0"?>
<robot name="two_links">
  <material name="red"><color rgba="0.8 0.1 0.1 1"/></material>
  <link name="base">
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><box size="0.3 0.2 0.1"/></geometry><material name="red"/></visual>
    <collision><geometry><box size="3 3 3"/></geometry></collision>
  </link>
  <link name="arm">
    <visual><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.02" length="0.2"/></geometry>
      <material name="blue"><color rgba="0.1 0.1 0.8 1"/></material></visual>
    <visual><origin xyz="0 0 0.22"/><geometry><sphere radius="0.03"/></geometry></visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0.1 0 0.1" rpy="0 0.3 0"/><axis xyz="0 1 0"/>
    <limit lower="0.5" upper="1.0" effort="1" velocity="1"/>
  </joint>
</robot>
"""
"""A URDF of two links, primitives and materials, a limited revolute joint, a collision box to ignore."""

URDF_MESH = """<?xml version="1.0"?>
<robot name="mesh"><link name="base"><visual><geometry><mesh filename="{mesh}" scale="1 1 1"/></geometry></visual>
<visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link></robot>
"""
"""A URDF whose mesh is a trap of the model folder (a FIFO, a folder, a link out, a device)."""

MJCF = """<mujoco model="two bodies">
  <asset>
    <texture name="grid" type="2d" file="{texture}"/>
    <material name="textured" texture="grid" rgba="1 1 1 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="block" pos="0 0 0.1" euler="0 0 30">
      <geom type="box" size="0.1 0.05 0.05" material="textured" contype="0" conaffinity="0" group="1"/>
      <geom type="box" size="0.1 0.05 0.05" group="0" rgba="1 0 0 0.5"/>
      <body name="ball" pos="0.2 0 0"><geom type="sphere" size="0.04" rgba="0.1 0.8 0.1 1" contype="0" conaffinity="0"/></body>
      <body name="rod" pos="-0.2 0 0"><geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.02" contype="0" conaffinity="0"/></body>
    </body>
  </worldbody>
</mujoco>
"""
"""An MJCF of bodies at offsets: visual-only geoms beside a collision box, a floor, a material with a texture file."""

TEXTURED_DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><up_axis>Z_UP</up_axis></asset>
  <library_images><image id="img"><init_from>texture.png</init_from></image></library_images>
  <library_effects><effect id="fx"><profile_COMMON>
    <newparam sid="surf"><surface type="2D"><init_from>img</init_from></surface></newparam>
    <newparam sid="samp"><sampler2D><source>surf</source></sampler2D></newparam>
    <technique sid="common"><lambert><diffuse><texture texture="samp" texcoord="UV0"/></diffuse></lambert></technique>
  </profile_COMMON></effect></library_effects>
  <library_materials><material id="mat"><instance_effect url="#fx"/></material></library_materials>
  <library_geometries><geometry id="tri"><mesh>
    <source id="pos"><float_array id="pos-a" count="12">0 0 0 1 0 0 1 1 0 0 1 0.5</float_array>
      <technique_common><accessor source="#pos-a" count="4" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <source id="uv"><float_array id="uv-a" count="8">0 0 1 0 1 1 0 1</float_array>
      <technique_common><accessor source="#uv-a" count="4" stride="2">
        <param name="S" type="float"/><param name="T" type="float"/></accessor></technique_common></source>
    <vertices id="verts"><input semantic="POSITION" source="#pos"/></vertices>
    <triangles count="2" material="m"><input semantic="VERTEX" source="#verts" offset="0"/>
      <input semantic="TEXCOORD" source="#uv" offset="0" set="0"/><p>0 1 2 0 2 3</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="scene"><node id="n"><matrix>1 0 0 0.1 0 1 0 0 0 0 1 0 0 0 0 1</matrix>
    <instance_geometry url="#tri"><bind_material><technique_common>
      <instance_material symbol="m" target="#mat"><bind_vertex_input semantic="UV0" input_semantic="TEXCOORD" input_set="0"/>
      </instance_material></technique_common></bind_material></instance_geometry></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>
"""
"""Two textured triangles at a node's matrix: the COLLADA chain of image, surface, sampler, effect and material."""


def models(mesh: object, colors: np.ndarray) -> None:
    import trimesh

    formats = fuzz_model3d.FORMATS
    patch = _patch(mesh)
    obj, files = trimesh.exchange.obj.export_obj(patch, include_texture=True, mtl_name="material.mtl", return_texture=True)
    mtl = files["material.mtl"].decode()
    texture_name = next(line.split()[-1] for line in mtl.splitlines() if line.startswith("map_Kd"))
    mtl = mtl.replace(texture_name, "texture.png")
    (HERE / "corpus" / "texture.png").write_bytes(files[texture_name])
    _seed("model3d", "obj_textured", ".obj", formats, obj.encode() + fuzz_model3d.MTL_SEPARATOR + mtl.encode())
    for trick in ("../../../../etc/passwd", "/dev/zero", "pipe.png", "folder.png", "link.png", "C:\\Users\\scan\\texture.png"):
        name = "".join(ch if ch.isalnum() else "_" for ch in trick)[:24]
        _seed(
            "model3d",
            f"obj_map_{name}",
            ".obj",
            formats,
            obj.encode() + fuzz_model3d.MTL_SEPARATOR + mtl.replace("texture.png", trick).encode(),
        )
    from viewvote.model.examples import get_example

    real_mtl = (
        (get_example("frying_pan").path.parent / "chefmate_8_frypan.mtl")
        .read_bytes()
        .replace(b"texture.png", b"-s 1 1 1 texture.png")
    )
    _seed("model3d", "obj_frypan_mtl", ".obj", formats, obj.encode() + fuzz_model3d.MTL_SEPARATOR + real_mtl)
    small = mesh.submesh([np.arange(60)], append=True)
    small.visual = trimesh.visual.ColorVisuals(
        small, vertex_colors=np.hstack([colors[: len(small.vertices)], np.full((len(small.vertices), 1), 255, np.uint8)])
    )
    _seed("model3d", "ply_binary", ".ply", formats, trimesh.exchange.ply.export_ply(small, encoding="binary"))
    _seed("model3d", "ply_ascii", ".ply", formats, trimesh.exchange.ply.export_ply(small, encoding="ascii"))
    _seed("model3d", "stl_binary", ".stl", formats, trimesh.exchange.stl.export_stl(small))
    _seed("model3d", "stl_ascii", ".stl", formats, trimesh.exchange.stl.export_stl_ascii(small).encode())
    _seed("model3d", "off", ".off", formats, trimesh.exchange.off.export_off(small).encode())
    tiny = _patch(mesh, 40)
    _seed("model3d", "glb", ".glb", formats, trimesh.exchange.gltf.export_glb(trimesh.Scene(tiny)))
    gltf = trimesh.exchange.gltf.export_gltf(trimesh.Scene(tiny), embed_buffers=True)
    _seed("model3d", "gltf_embedded", ".gltf", formats, gltf["model.gltf"])
    _seed("model3d", "dae", ".dae", formats, trimesh.exchange.dae.export_collada(tiny))
    _seed("model3d", "dae_textured", ".dae", formats, TEXTURED_DAE.encode())
    _seed("model3d", "3mf", ".3mf", formats, trimesh.exchange.threemf.export_3MF(small))
    _seed("model3d", "urdf_primitives", ".urdf", formats, URDF.encode())
    for trick in ("pipe.png", "folder.png", "link.png", "/dev/zero", "package://x/../../../etc/hostname"):
        name = "".join(ch if ch.isalnum() else "_" for ch in trick)[:24]
        _seed("model3d", f"urdf_mesh_{name}", ".urdf", formats, URDF_MESH.format(mesh=trick).encode())
    _seed("model3d", "mjcf_primitives", ".xml", formats, MJCF.format(texture="texture.png").encode())
    for trick in ("pipe.png", "folder.png", "/dev/zero"):
        name = "".join(ch if ch.isalnum() else "_" for ch in trick)[:24]
        _seed("model3d", f"mjcf_texture_{name}", ".xml", formats, MJCF.format(texture=trick).encode())


def uploads() -> None:
    corpus = HERE / "corpus"
    formats = fuzz_uploads.FORMATS
    model = (corpus / "model3d" / "obj_textured").read_bytes()[1:]
    obj, mtl = model.split(fuzz_model3d.MTL_SEPARATOR)
    texture = (corpus / "texture.png").read_bytes()

    def pack(name: str, members: list[tuple[str, bytes]], method: int = zipfile.ZIP_DEFLATED) -> None:
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", method) as z:
            for member, data in members:
                z.writestr(member, data)
        _seed("uploads", name, ".zip", formats, buf.getvalue())

    pack("zip_obj", [("scan/model.obj", obj), ("scan/material.mtl", mtl), ("scan/texture.png", texture)])
    pack("zip_stored", [("model.obj", obj), ("material.mtl", mtl)], zipfile.ZIP_STORED)
    pack(
        "zip_tricky_names",
        [("a/../../evil.obj", obj), ("/abs.obj", obj), ("__MACOSX/._model.obj", b"x"), (".hidden", b"x"), ("ok.obj", obj)],
    )
    pack("zip_cloud", [("cloud.xyz", (corpus / "pointcloud" / "xyz_rgb").read_bytes()[1:]), ("readme.txt", b"a scan\n")])
    for seed in ("ply_binary", "stl_binary", "off", "glb"):
        _seed("uploads", f"single_{seed}", ".bin", formats, (corpus / "model3d" / seed).read_bytes()[1:])
    _seed("uploads", "single_pcd", ".bin", formats, (corpus / "pointcloud" / "pcd_ascii").read_bytes()[1:])
    _seed("uploads", "single_npy", ".bin", formats, (corpus / "pointcloud" / "npy_columns").read_bytes()[1:])


def studies() -> None:
    formats = fuzz_spec.FORMATS
    suites = HERE.parent / "viewvote" / "data" / "suites"
    for suite in sorted(suites.glob("*/suite.toml"))[:3]:
        _seed("spec", f"suite_{suite.parent.name}", ".toml", formats, suite.read_bytes()[:20_000])
    _seed("spec", "small", ".toml", formats, fuzz_spec.EXAMPLE.encode())


def _catalog_text(stem: str, models: tuple[str, ...]) -> tuple[bytes, list[str]]:
    """The header and the blocks of the items whose ``model`` is in ``models``, verbatim, and those items' folders."""
    with zipfile.ZipFile(find_catalog(stem)) as archive:
        data = archive.read("PluginFurnitureCatalog.properties")
    encoding = "utf-8" if decode_properties(data) == data.decode("utf-8", "replace") else "latin-1"
    lines = data.decode(encoding).splitlines()
    header = [line for line in lines if "#" not in line.split("=", 1)[0] or line.startswith("#")][:20]
    wanted = {
        line.split("=", 1)[0].split("#")[1] for line in lines if line.startswith("model#") and line.split("=", 1)[1] in models
    }
    items = [line for line in lines if "#" in line.split("=", 1)[0] and line.split("=", 1)[0].split("#")[1] in wanted]
    folders = [m.strip("/").rsplit("/", 1)[0] + "/" for m in models]
    return "\n".join([*header, *items]).encode(encoding) + b"\n", folders


def catalogs() -> None:
    """Seeds of real Sweet Home 3D catalogs (Debian's sweethome3d-furniture): two small Scopia items with their files."""
    formats = fuzz_sh3f.FORMATS
    models = ("/scopia/fleche-tout-droit/fleche-tout-droit.obj", "/scopia/billet-10-euros/billet-10-euros.obj")
    text, folders = _catalog_text("Scopia", models)
    buf = io.BytesIO()
    with zipfile.ZipFile(find_catalog("Scopia")) as source, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as out:
        out.writestr("PluginFurnitureCatalog.properties", text)
        for info in source.infolist():
            if any(info.filename.startswith(folder) for folder in folders) and not info.is_dir():
                out.writestr(info.filename, source.read(info))
    _seed("sh3f", "catalog_two_items", ".sh3f", formats, buf.getvalue())
    _seed("sh3f", "properties_scopia", ".properties", formats, text)
    rotated, _ = _catalog_text(
        "BlendSwap-CC-0", ("/blendswap-cc-0/headphones/headphones.obj", "/blendswap-cc-0/iphone/iphone.obj")
    )
    _seed("sh3f", "properties_rotations", ".properties", formats, rotated)


def main() -> None:
    shutil.rmtree(HERE / "corpus", ignore_errors=True)
    (HERE / "corpus").mkdir()
    mesh, colors, normals = _frypan()
    pointclouds(mesh, colors, normals)
    models(mesh, colors)
    uploads()
    studies()
    catalogs()
    total = sum(f.stat().st_size for f in (HERE / "corpus").rglob("*") if f.is_file())
    print(f"corpus: {sum(1 for f in (HERE / 'corpus').rglob('*') if f.is_file())} files, {total / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
