"""MJCF (MuJoCo's XML) models: every visual geom, posed at the model's default configuration.

:func:`read_mjcf` compiles the file with MuJoCo itself (the optional extra ``mjcf``), so that
defaults classes, includes, ``<frame>``, mesh scaling and re-centring all mean what they mean to
MuJoCo, then runs ``mj_forward`` at ``qpos0`` (the joints' reference configuration; keyframes are
ignored, a free body sits where the file puts it) and turns each visual geom into a triangle mesh
in world coordinates, file units. What only the dynamics use is relaxed for the compile
(:func:`compile_model`): object files without masses, flat visual meshes and
``discardvisual="true"`` compile; a missing texture file renders untextured with a warning (the
viewvote rule for OBJ files too), where MuJoCo would refuse the model.

Which geoms are rendered
------------------------
MuJoCo models (robosuite, LIBERO, MuJoCo Menagerie) often carry two copies of an object: visual
geoms, which do not collide (``contype="0" conaffinity="0"``, usually ``group="1"`` or ``2``), and
collision geoms (boxes, convex hulls, often half transparent, usually ``group="0"`` or ``3``). The
rule, decided from the model's data:

1. planes (floors), height fields and SDF geoms are not rendered, nor geoms whose colour has alpha 0
   (LIBERO hides some collision boxes so);
2. when some remaining geom is visual-only (``contype == 0 and conaffinity == 0``), only the
   visual-only geoms are rendered: the others are collision geometry;
3. of those, geoms in group 3 or above are dropped when some geom in groups 0-2 remains: MuJoCo's
   own viewer and renderer show groups 0-2 only by default (``mjvOption.geomgroup``), and
   Menagerie models put their collision geoms in group 3. A model whose geoms all sit in groups
   3-5 is rendered whole rather than not at all. (Among the LIBERO assets no geom uses a group
   above 1, so this step changes nothing there.)

Colours and textures
--------------------
As MuJoCo's visualiser does: a geom with a material takes the material's rgba unless the geom
sets an rgba of its own (anything but the default 0.5 0.5 0.5 1). A mesh geom with texture
coordinates and a 2D texture (the material's RGB role, else its RGBA role) is textured; the
material's ``texrepeat`` scales its texture coordinates. MuJoCo keeps texture rows top to bottom
and flips an OBJ's v on loading (v = 0 at the image's top), so ``uv = (u, 1 - v)`` gives the OBJ
convention the renderer expects. Primitives, meshes without texture coordinates and cube textures
(MuJoCo maps them procedurally) get the texture's mean colour times the rgba instead; skyboxes
belong to no material and are ignored. Flexes, skins and tendons are not rendered.

Texture size limits
-------------------
MuJoCo decodes a PNG texture whole. Before compiling, every texture file the model names (its
``<include>``\\ s too, resolved as MuJoCo does, see :mod:`viewvote.model.mjcf_assets`) is sized from
its header: one over :func:`~viewvote.model.image_limits.decode_cap` pixels is refused, and one over the
limit too when ``oversize='refuse'``; otherwise a 2D texture over the limit is downscaled after
compiling (:func:`~viewvote.model.image_limits.fit_size`, Lanczos), with an
:class:`~viewvote.model.image_limits.OversizeImageWarning` naming the file. Procedural textures
(``builtin=``) are refused beyond the decode cap from their declared size.
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._extras import require
from ..errors import ModelLoadError
from . import primitives
from .image_limits import ImageLimits, OversizeImageWarning, fit_size
from .mesh_files import MissingTextureWarning
from .mjcf_assets import Reference, Unreadable, check_builtin, check_files, exists, root_tag, scan

if TYPE_CHECKING:
    import trimesh
    from PIL import Image

DEFAULT_GEOM_RGBA = (0.5, 0.5, 0.5, 1.0)
"""A geom's rgba when the file sets none: the material's rgba then shows."""

VISIBLE_GROUPS = 3
"""Geom groups ``0 .. VISIBLE_GROUPS - 1`` are those MuJoCo's viewer shows by default."""

MIN_MASS = 1e-9
"""Lower bound on a body's mass the compile sets (kg), so that bodies left without mass still compile."""

MIN_INERTIA = 1e-15
"""Lower bound on a body's principal inertia the compile sets (kg m^2)."""

_OPENING = re.compile(r"(?:Error opening file|resource not found[^:]*:)\s*'(?P<file>[^']+)'", re.IGNORECASE)
_CONTEXT = re.compile(r"^(?:Element|Object)\b.*\bline \d+", re.IGNORECASE)


def _compile_error(path: Path, exc: Exception, found: list[Reference]) -> ModelLoadError:
    """MuJoCo's compiler message as one line about the file: a missing file named with what it is."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    first = re.sub(r"^(?:(?:XML )?Error:\s*)+", "", lines[0] if lines else type(exc).__name__)
    opening = _OPENING.search(first)
    if opening is not None:
        reported = opening.group("file")
        matches = [r for r in found if reported == r.name or reported.endswith("/" + r.name) or reported == str(r.path)]
        if matches:
            ref = max(matches, key=lambda r: len(r.name))
            return _missing(path, ref, "cannot be opened" if exists(ref.path) else "does not exist")
        return ModelLoadError(f"{path}: names the file {reported!r}, which cannot be opened")
    context = next((m for m in (_CONTEXT.match(line) for line in lines[1:]) if m), None)
    named = re.search(r"name '([^']+)'", context.group(0)) if context else None
    for ref in found:  # a compiler error about an element whose file is missing: the missing file is the problem
        if named and ref.element.attrib.get("name") == named.group(1) and not exists(ref.path):
            return _missing(path, ref, "does not exist")
    text = context.group(0).replace("name '', ", "") if context else ""
    where = f" ({text[0].lower()}{text[1:]})" if text else ""
    return ModelLoadError(f"{path}: MuJoCo cannot compile it: {first}{where} ({type(exc).__name__})")


def _missing(path: Path, ref: Reference, why: str) -> ModelLoadError:
    what = f" of {ref.element.tag} {ref.element.attrib['name']!r}" if "name" in ref.element.attrib else ""
    where = "" if ref.name == str(ref.path) else f" (looked for {ref.path})"
    return ModelLoadError(f"{path}: the {ref.kind} file {ref.name!r}{what} {why}{where}")


def read_mjcf(path: Path, limits: ImageLimits) -> list[trimesh.Trimesh]:
    """Every visual geom of an MJCF model as a triangle mesh, posed at the default configuration.

    Parameters
    ----------
    path : Path
        An MJCF ``.xml`` file (root element ``<mujoco>``).
    limits : ImageLimits
        Largest texture (see the module's docstring).

    Returns
    -------
    list of trimesh.Trimesh
        One per rendered geom (the rule is the module's docstring), vertices (V, 3) in world
        coordinates, file units (metres for most models). Textured meshes carry
        ``TextureVisuals`` (uv (V, 2), origin bottom-left; a ``PBRMaterial`` with the texture and
        the rgba as ``baseColorFactor``), the others ``ColorVisuals`` (face colours (F, 4) uint8).
        ``metadata['name']`` is the geom's name, else its mesh's, else ``'geom N'``.

    Raises
    ------
    ModelLoadError
        Not an MJCF file, not well-formed XML (the file or an included one), a texture too large,
        a missing or broken file it names, anything MuJoCo's compiler refuses (its first line), or
        no geom to render.
    viewvote._extras.MissingExtraError
        MuJoCo is not installed (``pip install 'viewvote[mjcf]'``).

    Warns
    -----
    OversizeImageWarning
        A 2D texture over the limit was downscaled (the file and both sizes named).
    MissingTextureWarning
        A texture file is missing: its materials render in their colour (MuJoCo itself would refuse the model).
    """
    try:
        tag = root_tag(path)
    except ET.ParseError as exc:
        raise ModelLoadError(f"{path}: not well-formed XML: {exc} (ParseError)") from None
    except (OSError, UnicodeError, LookupError) as exc:
        raise ModelLoadError(f"{path}: cannot be read as XML: {' '.join(str(exc).split())} ({type(exc).__name__})") from None
    if tag != "mujoco":
        raise ModelLoadError(f"{path}: not an MJCF file (its root element is <{tag}>, not <mujoco>)")
    try:
        found, textures = scan(path)
    except Unreadable as exc:
        where, why = exc.args
        raise ModelLoadError(f"{path}: {why}" if where == path else f"{path}: its included file {where} is {why}") from None
    check_files(path, found, limits)
    check_builtin(path, textures, limits)
    missing = [r for r in found if r.kind == "texture" and not exists(r.path)]
    for ref in missing:
        warnings.warn(
            f"{path}: texture file {ref.name!r} is missing (looked for {ref.path}); rendering untextured",
            MissingTextureWarning,
            stacklevel=2,
        )
    mujoco = require("mujoco", "mjcf", "reading MJCF")
    try:
        with _warnings_of(mujoco, path):
            model = compile_model(path, mujoco, missing)
    except Exception as exc:  # MuJoCo raises ValueError for every parse and compiler error
        raise _compile_error(path, exc, found) from None
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    meshes = _Geoms(model, data, limits, mujoco).meshes()
    if not meshes:
        raise ModelLoadError(
            f"{path}: no geom to render ({model.ngeom} geoms, none visible: planes, height fields and fully "
            "transparent geoms are not rendered)"
        )
    return meshes


class MuJoCoWarning(UserWarning):
    """A warning of MuJoCo's compiler (e.g. a NaN in the XML), passed on as a Python warning naming the file."""


@contextmanager
def _warnings_of(mujoco: Any, path: Path) -> Iterator[None]:
    """MuJoCo's warnings as :class:`MuJoCoWarning` while the block runs: by default MuJoCo prints them and appends
    them to ``MUJOCO_LOG.TXT`` in the working folder, a file the user never asked for."""
    previous = mujoco.get_mju_user_warning()

    def warn(message: str) -> None:
        warnings.warn(f"{path}: MuJoCo: {' '.join(str(message).split())}", MuJoCoWarning, stacklevel=2)

    mujoco.set_mju_user_warning(warn)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def compile_model(path: Path, mujoco: Any, missing: Sequence[Reference] = ()) -> Any:
    """``path`` compiled by MuJoCo for its geometry: as ``MjModel.from_xml_path`` would, a few settings changed.

    The textures whose files are ``missing`` are removed (with them, MuJoCo refuses the model;
    the viewvote rule for a missing texture is to render untextured), their materials kept.

    Nothing is simulated here, so what only the dynamics use is relaxed; no pose changes:

    - ``discardvisual`` is turned off (it would drop the visual geoms);
    - ``boundmass`` / ``boundinertia`` are raised to :data:`MIN_MASS` / :data:`MIN_INERTIA`: object
      files meant to be merged into a scene (LIBERO's articulated objects) compute inertia from a
      geom group they do not have, and MuJoCo refuses moving bodies without mass;
    - every mesh's inertia is computed as a shell, so that a flat visual mesh (a decal, a label)
      compiles (MuJoCo refuses its zero volume). A flat mesh that collides is still refused: MuJoCo
      needs its convex hull.

    Parameters
    ----------
    path : Path
    mujoco : module
    missing : sequence of Reference
        Texture files that do not exist (:func:`~viewvote.model.mjcf_assets.references`).

    Returns
    -------
    mujoco.MjModel

    Raises
    ------
    ValueError
        MuJoCo's parser or compiler refuses the file (the message is MuJoCo's).
    """
    spec = mujoco.MjSpec.from_file(str(path))
    spec.compiler.discardvisual = False
    spec.compiler.boundmass = max(float(spec.compiler.boundmass), MIN_MASS)
    spec.compiler.boundinertia = max(float(spec.compiler.boundinertia), MIN_INERTIA)
    for mesh in spec.meshes:
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    names = {r.element.attrib.get("name", "") for r in missing} - {""}
    files = {r.element.attrib.get("file", "") for r in missing if not r.element.attrib.get("name")} - {""}
    dropped: set[str] = set()
    for texture in list(spec.textures):
        if texture.name in names or (not texture.name and texture.file in files):
            dropped.add(texture.name)
            spec.delete(texture)
    for material in spec.materials if dropped else ():
        material.textures = ["" if t in dropped else t for t in material.textures]
    return spec.compile()


def visual_geoms(model: Any, rgba: NDArray[np.float32], mujoco: Any) -> list[int]:
    """The ids of the geoms to render, by the rule of the module's docstring.

    Parameters
    ----------
    model : mujoco.MjModel
    rgba : (ngeom, 4) float32
        Each geom's effective colour (:func:`geom_rgba`).
    mujoco : module

    Returns
    -------
    list of int
    """
    skipped = {int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD), int(mujoco.mjtGeom.mjGEOM_SDF)}
    kept = [g for g in range(model.ngeom) if int(model.geom_type[g]) not in skipped and rgba[g, 3] > 0]
    visual = [g for g in kept if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0]
    if visual:
        kept = visual
    shown = [g for g in kept if model.geom_group[g] < VISIBLE_GROUPS]
    return shown or kept


def geom_rgba(model: Any) -> NDArray[np.float32]:
    """Each geom's colour as MuJoCo's visualiser takes it: the material's rgba unless the geom sets its own.

    Returns
    -------
    (ngeom, 4) float32
        RGBA in [0, 1].
    """
    rgba = np.array(model.geom_rgba, dtype=np.float32).reshape(-1, 4)
    matid = np.asarray(model.geom_matid).ravel()
    default = np.all(np.isclose(rgba, DEFAULT_GEOM_RGBA), axis=1)
    use = (matid >= 0) & default
    rgba[use] = np.asarray(model.mat_rgba, dtype=np.float32).reshape(-1, 4)[matid[use]]
    return np.clip(rgba, 0.0, 1.0)


class _Geoms:
    """Turns a compiled model's visual geoms into posed trimesh meshes (textures decoded once each)."""

    def __init__(self, model: Any, data: Any, limits: ImageLimits, mujoco: Any) -> None:
        self.model, self.data, self.limits, self.mujoco = model, data, limits, mujoco
        self.images: dict[int, Image.Image] = {}
        self.means: dict[int, NDArray[np.float32]] = {}

    def meshes(self) -> list[trimesh.Trimesh]:
        rgba = geom_rgba(self.model)
        return [m for m in (self.geom(g, rgba[g]) for g in visual_geoms(self.model, rgba, self.mujoco)) if m is not None]

    def texture_id(self, matid: int) -> int:
        """The material's colour texture (RGB role, else RGBA), -1 if none."""
        if matid < 0:
            return -1
        texid = np.asarray(self.model.mat_texid).reshape(self.model.nmat, -1)[matid]
        roles = self.mujoco.mjtTextureRole
        rgb, rgba = int(texid[int(roles.mjTEXROLE_RGB)]), int(texid[int(roles.mjTEXROLE_RGBA)])
        return rgb if rgb >= 0 else rgba

    def pixels(self, texid: int) -> NDArray[np.uint8]:
        """Texture ``texid``'s pixels, (H, W, C) uint8, rows top to bottom (for a cube, its faces stacked)."""
        m = self.model
        width, height, channels = int(m.tex_width[texid]), int(m.tex_height[texid]), int(m.tex_nchannel[texid])
        start = int(m.tex_adr[texid])
        return np.asarray(m.tex_data[start : start + width * height * channels], dtype=np.uint8).reshape(height, width, channels)

    def image(self, texid: int) -> Image.Image:
        """A 2D texture as a PIL image, downscaled to the limit when over it (warns)."""
        if texid not in self.images:
            from PIL import Image

            pixels = self.pixels(texid)
            channels = pixels.shape[2]
            image = Image.fromarray(
                pixels[:, :, 0] if channels == 1 else pixels, {1: "L", 3: "RGB", 4: "RGBA"}.get(channels, "RGB")
            )
            if image.width * image.height > self.limits.max_pixels:
                target = fit_size(image.size, self.limits.max_pixels)
                name = self.texture_name(texid)
                warnings.warn(
                    f"{name}: texture of {image.width} x {image.height} pixels ({image.width * image.height / 1e6:.1f} MP) "
                    f"downscaled to {target[0]} x {target[1]} (limit max_texture_mp={self.limits.max_texture_mp:g})",
                    OversizeImageWarning,
                    stacklevel=6,
                )
                image = image.resize(target, Image.Resampling.LANCZOS)
            self.images[texid] = image
        return self.images[texid]

    def texture_name(self, texid: int) -> str:
        """The texture's file (MuJoCo's record of it), else its name."""
        m = self.model
        adr = int(m.tex_pathadr[texid]) if hasattr(m, "tex_pathadr") else -1
        if adr >= 0:
            return bytes(m.paths[adr:]).split(b"\0", 1)[0].decode("utf-8", "replace")
        return str(self.mujoco.mj_id2name(m, self.mujoco.mjtObj.mjOBJ_TEXTURE, texid) or f"texture {texid}")

    def mean_color(self, texid: int) -> NDArray[np.float32]:
        """A texture's mean RGBA in [0, 1], (4,) float32: the colour of what it cannot be mapped on."""
        if texid not in self.means:
            pixels = self.pixels(texid).reshape(-1, int(self.model.tex_nchannel[texid])).astype(np.float32)
            mean = np.ones(4, np.float32)
            channels = pixels.shape[1]
            mean[:3] = pixels[:, 0].mean() / 255.0 if channels < 3 else pixels[:, :3].mean(axis=0) / 255.0
            if channels in (2, 4):
                mean[3] = pixels[:, -1].mean() / 255.0
            self.means[texid] = mean
        return self.means[texid]

    def geom(self, g: int, rgba: NDArray[np.float32]) -> trimesh.Trimesh | None:
        """Geom ``g`` as a mesh in world coordinates with its colour or texture, None for a type not rendered."""
        import trimesh

        m, mj = self.model, self.mujoco
        kind = int(m.geom_type[g])
        matid = int(m.geom_matid[g])
        texid = self.texture_id(matid)
        is_2d = texid >= 0 and int(m.tex_type[texid]) == int(mj.mjtTexture.mjTEXTURE_2D)
        uv = normals = None
        if kind == int(mj.mjtGeom.mjGEOM_MESH):
            vertices, faces, uv, normals = self.mesh_data(int(m.geom_dataid[g]), with_uv=is_2d)
        else:
            primitive = _primitive(kind, np.asarray(m.geom_size[g], dtype=np.float64), mj)
            if primitive is None:
                return None
            vertices, faces = primitive
        rotation = np.asarray(self.data.geom_xmat[g], dtype=np.float64).reshape(3, 3)
        vertices = vertices @ rotation.T + np.asarray(self.data.geom_xpos[g], dtype=np.float64)
        if normals is not None:
            normals = normals @ rotation.T
        color = np.asarray(rgba, dtype=np.float32)
        if texid >= 0 and uv is None:
            color = color * self.mean_color(texid)
        color8 = np.round(np.clip(color, 0.0, 1.0) * 255).astype(np.uint8)
        visual: trimesh.visual.ColorVisuals | trimesh.visual.TextureVisuals
        if uv is not None:
            repeat = np.asarray(m.mat_texrepeat[matid], dtype=np.float64)
            repeat = np.where(repeat > 0, repeat, 1.0)
            uv_obj = np.column_stack([uv[:, 0] * repeat[0], 1.0 - uv[:, 1] * repeat[1]])
            material = trimesh.visual.material.PBRMaterial(baseColorTexture=self.image(texid), baseColorFactor=color8)
            visual = trimesh.visual.TextureVisuals(uv=uv_obj, material=material)
        else:
            visual = trimesh.visual.ColorVisuals(face_colors=np.broadcast_to(color8, (len(faces), 4)).copy())
        mesh = trimesh.Trimesh(vertices=vertices, faces=faces, vertex_normals=normals, visual=visual, process=False)
        mesh.metadata["name"] = self.geom_name(g)
        return mesh

    def geom_name(self, g: int) -> str:
        mj, m = self.mujoco, self.model
        name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g)
        if not name and int(m.geom_type[g]) == int(mj.mjtGeom.mjGEOM_MESH):
            name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_MESH, int(m.geom_dataid[g]))
        return str(name or f"geom {g}")

    def mesh_data(
        self, mesh_id: int, with_uv: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64] | None, NDArray[np.float64] | None]:
        """Mesh ``mesh_id`` in its geom's frame (MuJoCo's re-centred vertices), welded by corner.

        MuJoCo indexes positions, normals and texture coordinates separately for each face corner
        (``mesh_face``, ``mesh_facenormal``, ``mesh_facetexcoord``); a vertex here is one distinct
        (position, normal, texture coordinate) triple, so seams split and smooth regions stay shared.

        Returns
        -------
        vertices : (V, 3) float64
        faces : (F, 3) int64
        uv : (V, 2) float64 or None
            MuJoCo's texture coordinates (v = 0 at the image's top), when ``with_uv`` and the mesh has them.
        normals : (V, 3) float64 or None
            MuJoCo's normals, when the mesh has them.
        """
        m = self.model
        vadr, vnum = int(m.mesh_vertadr[mesh_id]), int(m.mesh_vertnum[mesh_id])
        fadr, fnum = int(m.mesh_faceadr[mesh_id]), int(m.mesh_facenum[mesh_id])
        positions = np.asarray(m.mesh_vert[vadr : vadr + vnum], dtype=np.float64)
        corners = [np.asarray(m.mesh_face[fadr : fadr + fnum], dtype=np.int64).ravel()]
        nadr, nnum = int(m.mesh_normaladr[mesh_id]), int(m.mesh_normalnum[mesh_id])
        has_normals = nadr >= 0 and nnum > 0
        if has_normals:
            corners.append(np.asarray(m.mesh_facenormal[fadr : fadr + fnum], dtype=np.int64).ravel())
        tadr, tnum = int(m.mesh_texcoordadr[mesh_id]), int(m.mesh_texcoordnum[mesh_id])
        has_uv = with_uv and tadr >= 0 and tnum > 0
        if has_uv:
            corners.append(np.asarray(m.mesh_facetexcoord[fadr : fadr + fnum], dtype=np.int64).ravel())
        unique, inverse = np.unique(np.stack(corners, axis=1), axis=0, return_inverse=True)
        faces = inverse.reshape(-1, 3)
        normals = np.asarray(m.mesh_normal[nadr : nadr + nnum], dtype=np.float64)[unique[:, 1]] if has_normals else None
        uv = np.asarray(m.mesh_texcoord[tadr : tadr + tnum], dtype=np.float64)[unique[:, -1]] if has_uv else None
        return positions[unique[:, 0]], faces, uv, normals


def _primitive(kind: int, size: NDArray[np.float64], mujoco: Any) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """A primitive geom's triangles in its own frame from ``geom_size`` (metres): (V, 3) vertices, (F, 3) faces.

    Box: half-extents; sphere: radius; capsule and cylinder: radius, half-length along z;
    ellipsoid: the three radii (:mod:`.primitives`). None for another type.
    """
    geom = mujoco.mjtGeom
    shapes = {
        int(geom.mjGEOM_BOX): lambda: primitives.box(2 * size[:3]),
        int(geom.mjGEOM_SPHERE): lambda: primitives.sphere(size[0]),
        int(geom.mjGEOM_ELLIPSOID): lambda: primitives.ellipsoid(size[:3]),
        int(geom.mjGEOM_CAPSULE): lambda: primitives.capsule(size[0], 2 * size[1]),
        int(geom.mjGEOM_CYLINDER): lambda: primitives.cylinder(size[0], 2 * size[1]),
    }
    if kind not in shapes:
        return None
    made = shapes[kind]()
    return np.asarray(made.vertices, dtype=np.float64), np.asarray(made.faces, dtype=np.int64)
