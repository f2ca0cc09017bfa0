"""URDF robot and object descriptions: every link's visual geometry at its pose.

A URDF (the Unified Robot Description Format of ROS, also pybullet's object format) is a tree of
*links* joined by *joints*. Each link may carry ``<visual>`` geometry (what is drawn) and
``<collision>`` geometry (what a simulator collides); only the visual geometry is read. It is
placed in the root link's frame, in the file's units (metres), with every joint at its default
position: 0, clipped into ``[lower, upper]`` when the joint's limit excludes 0; a ``<mimic>`` joint
follows its joint (``multiplier * q + offset``, chains of mimics included).

Geometry: ``<mesh filename=... scale=...>`` (any mesh file :func:`~viewvote.model.mesh_files.read_geometry`
reads: OBJ, DAE, STL, PLY, GLB/glTF, OFF; its textures bounded by the same limits), ``<box>``,
``<cylinder>`` (along the link's Z axis) and ``<sphere>``, each at its ``<origin>``.

Colours follow rviz: a mesh file's own materials and textures are kept; the URDF's ``<material>``
colour (given in the visual, or by name from a material defined once for the robot) paints the
primitives and the meshes that have no material of their own. A ``<material><texture>`` is not
applied (primitives have no texture coordinates).

Mesh file names: ``package://NAME/REST``, ``file:///ABSOLUTE``, absolute paths and paths relative to
the URDF's folder (:func:`mesh_candidates` gives the search order). yourdfpy (the ``urdf`` extra)
parses the document after a check that names what is wrong in a broken one; the kinematic tree is
checked here (a joint naming a link that does not exist, a link with two parents, a cycle, more
than one root are refused, as ROS's urdfdom and pybullet refuse them).
"""

from __future__ import annotations

import io
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import unquote

import numpy as np
from numpy.typing import NDArray

from .._extras import require
from ..errors import ModelLoadError
from . import primitives
from .file_checks import parse_error, why_no_geometry
from .image_limits import ImageLimits
from .mesh_files import TRIMESH_SUFFIXES, FileGeometry, read_geometry, warn_missing_textures
from .textures import regular_file

if TYPE_CHECKING:
    import trimesh

ROS_PACKAGE_PATH = "ROS_PACKAGE_PATH"
"""Environment variable of folders (``os.pathsep``-separated) that ``package://`` URIs resolve against first."""

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar", "spherical")
"""Joint types read (``spherical`` is pybullet's ball joint); floating, planar and spherical joints are at rest."""
GEOMETRY_TAGS = ("box", "cylinder", "sphere", "mesh")
MAX_VISUALS = 10_000
"""Most ``<visual>`` elements read from one URDF (real robots have a few hundred at most)."""
MAX_FACES = 50_000_000
"""Most triangles all visuals together may place (a mesh file named many times counts each time)."""
XACRO_NAMESPACES = ("{http://www.ros.org/wiki/xacro}", "{http://ros.org/wiki/xacro}")

_NUMBERS: dict[str, dict[str, int]] = {
    "origin": {"xyz": 3, "rpy": 3},
    "axis": {"xyz": 3},
    "box": {"size": 3},
    "cylinder": {"radius": 1, "length": 1},
    "sphere": {"radius": 1},
    "mesh": {"scale": 3},
    "color": {"rgba": 4},
    "limit": {"lower": 1, "upper": 1, "effort": 1, "velocity": 1},
    "mimic": {"multiplier": 1, "offset": 1},
}
"""Element -> its numeric attributes and how many numbers each holds."""
_REQUIRED = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",), "mesh": ("filename",)}
_SIZES = {"size", "radius", "length"}


def read_urdf(path: Path, limits: ImageLimits, package_paths: Sequence[Path] = ()) -> list[trimesh.Trimesh]:
    """Every link's visual geometry as triangle meshes in the URDF's root frame, joints at their defaults.

    Parameters
    ----------
    path : Path
        The ``.urdf`` file.
    limits : ImageLimits
        Limits for the textures of the mesh files it names.
    package_paths : sequence of Path
        Folders that ``package://NAME/...`` URIs resolve against, after ``$ROS_PACKAGE_PATH``
        (:func:`mesh_candidates`).

    Returns
    -------
    list of trimesh.Trimesh
        File units (metres), in the root link's frame. ``metadata['name']`` is the link's name,
        ``LINK/VISUAL`` where the visual has a name. A URDF colour is a ``ColorVisuals`` of face colours.

    Raises
    ------
    ModelLoadError
        One line naming the file and the problem: not XML, no ``<robot>``, a broken element (naming
        its link or joint), a broken kinematic tree, a mesh file that is not found (its name as
        written and where it was looked for) or that does not load, no visual geometry at all.
    """
    yourdfpy = require("yourdfpy", "urdf", "reading URDF")
    root = _document(path)
    _check_and_clean(path, root)
    try:
        robot = yourdfpy.URDF.load(io.BytesIO(ET.tostring(root)), build_scene_graph=False, load_meshes=False).robot
    except Exception as exc:  # the checks above name the problems met in practice; this is the rest
        raise parse_error(path, exc) from exc
    poses = link_poses(path, robot)
    colors = _named_colors(robot)
    meshes: list[trimesh.Trimesh] = []
    files: dict[Path, FileGeometry] = {}
    n_faces = 0
    for link in robot.links:
        for visual in link.visuals:
            for mesh in _visual_meshes(path, link.name, visual, poses[link.name], colors, limits, package_paths, files):
                n_faces += len(mesh.faces)
                if n_faces > MAX_FACES:
                    raise ModelLoadError(
                        f"{path}: its visuals place more than {MAX_FACES} triangles, the most read from one URDF"
                    )
                meshes.append(mesh)
    if not robot.links:
        raise ModelLoadError(f"{path}: has no <link>, so nothing to draw")
    if not meshes:
        n_links = len(robot.links)
        raise ModelLoadError(
            f"{path}: none of its {n_links} link{'s' if n_links != 1 else ''} has <visual> geometry (collisions are not drawn)"
        )
    return meshes


def urdf_files(path: Path, package_paths: Sequence[Path] = ()) -> list[Path]:
    """The URDF and every mesh file its visuals name that exists, in the order they are named, each once.

    Collision meshes are left out: they are not drawn. A URDF that does not parse gives itself
    alone (:func:`read_urdf` reports what is wrong). Needs no yourdfpy.
    """
    files = [path]
    try:
        root = _document(path)
    except ModelLoadError:
        return files
    for mesh in root.iterfind("link/visual/geometry/mesh"):
        found = _find_mesh(path, mesh.get("filename", "").strip(), package_paths)[0]
        if found is not None and found not in files:
            files.append(found)
    return files


def mesh_candidates(path: Path, filename: str, package_paths: Sequence[Path] = ()) -> list[Path]:
    """Where a mesh ``filename`` of the URDF ``path`` may be, in the order they are tried.

    ``package://NAME/REST``: for each folder P of ``$ROS_PACKAGE_PATH`` then of ``package_paths``,
    ``P/NAME/REST``, and ``P/REST`` when P is named NAME; then for the URDF's folder and each folder
    above it, ``A/REST`` when A is named NAME, and ``A/NAME/REST``; last ``URDF_FOLDER/REST`` (many
    object URDFs keep their meshes beside them). ``file:///ABS`` and absolute paths as they are;
    a relative path (or ``file://REL``) against the URDF's folder.

    Raises
    ------
    ValueError
        A URI of another scheme (``http://``, ``model://``...), or a ``package://`` URI without a
        file after the package name.
    """
    folder = path.absolute().parent
    if filename.startswith("package://"):
        name, _, rest = filename.removeprefix("package://").partition("/")
        rest = rest.lstrip("/")
        if not name or not rest:
            raise ValueError("a package:// URI needs a package name and a file after it")
        candidates: list[Path] = []
        env = [Path(p) for p in os.environ.get(ROS_PACKAGE_PATH, "").split(os.pathsep) if p]
        for package in [*env, *package_paths]:
            candidates.append(package / name / rest)
            if package.name == name:
                candidates.append(package / rest)
        for ancestor in (folder, *folder.parents):
            if ancestor.name == name:
                candidates.append(ancestor / rest)
            candidates.append(ancestor / name / rest)
        candidates.append(folder / rest)
        return list(dict.fromkeys(candidates))
    if filename.startswith("file://"):
        filename = unquote(filename.removeprefix("file://"))
    elif "://" in filename:
        raise ValueError(f"its URI scheme {filename.split('://')[0]}:// is not one viewvote reads (package://, file://)")
    return [folder / filename] if filename else []


def link_poses(path: Path, robot: Any) -> dict[str, NDArray[np.float64]]:
    """Each link's pose (4, 4) in the root link's frame, every joint at its :func:`joint_positions` value.

    Parameters
    ----------
    path : Path
        The URDF, for messages.
    robot : yourdfpy.Robot
        The parsed document.

    Raises
    ------
    ModelLoadError
        A joint naming a link that does not exist, a link that is the child of two joints, a
        cycle, more than one root link, a joint that moves along a zero axis.
    """
    names = [link.name for link in robot.links]
    known = set(names)
    parent_joint: dict[str, Any] = {}
    for joint in robot.joints:
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in known:
                raise ModelLoadError(
                    f"{path}: joint {joint.name!r} names the {role} link {link!r}, which the file does not define"
                )
        if joint.child in parent_joint:
            other = parent_joint[joint.child].name
            raise ModelLoadError(f"{path}: link {joint.child!r} is the child of two joints, {other!r} and {joint.name!r}")
        parent_joint[joint.child] = joint
    roots = [name for name in names if name not in parent_joint]
    if len(roots) > 1:
        shown = ", ".join(repr(r) for r in roots[:4]) + (f" and {len(roots) - 4} more" if len(roots) > 4 else "")
        raise ModelLoadError(
            f"{path}: {len(roots)} root links ({shown}): a URDF is one tree, every other link the child of a joint"
        )
    children: dict[str, list[Any]] = {}
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint)
    positions = joint_positions(path, robot)
    poses: dict[str, NDArray[np.float64]] = {roots[0]: np.eye(4)} if roots else {}
    stack = list(poses)
    while stack:
        parent = stack.pop()
        for joint in children.get(parent, []):
            poses[joint.child] = poses[parent] @ _joint_transform(path, joint, positions[joint.name])
            stack.append(joint.child)
    unplaced = [name for name in names if name not in poses]
    if unplaced:
        loop = _cycle(unplaced[0], parent_joint)
        raise ModelLoadError(f"{path}: its joints form a cycle ({' -> '.join(repr(n) for n in loop)}); a URDF is a tree")
    return poses


def joint_positions(path: Path, robot: Any) -> dict[str, float]:
    """Each joint's default position (radians or metres): 0 clipped into its limits; a mimic joint's
    ``multiplier * q + offset`` of the joint it follows.

    Raises
    ------
    ModelLoadError
        A mimic of a joint that does not exist, or mimics that follow each other in a circle.
    """
    joints = {joint.name: joint for joint in robot.joints}
    values: dict[str, float] = {}
    for name in joints:
        chain = [name]
        while chain[-1] not in values and joints[chain[-1]].mimic is not None:
            followed = joints[chain[-1]].mimic.joint
            if followed not in joints:
                raise ModelLoadError(f"{path}: joint {chain[-1]!r} mimics the joint {followed!r}, which the file does not define")
            if followed in chain:
                loop = [*chain[chain.index(followed) :], followed]
                raise ModelLoadError(f"{path}: mimic joints follow each other in a circle ({' -> '.join(repr(n) for n in loop)})")
            chain.append(followed)
        q = values[chain[-1]] if chain[-1] in values else _default_position(joints[chain[-1]])
        values[chain[-1]] = q
        for follower in reversed(chain[:-1]):
            mimic = joints[follower].mimic
            q = q * (1.0 if mimic.multiplier is None else mimic.multiplier) + (mimic.offset or 0.0)
            values[follower] = q
    return values


def _default_position(joint: Any) -> float:
    """0, clipped into a revolute or prismatic joint's ``[lower, upper]`` (a bound not given does not bound)."""
    q = 0.0
    if joint.type in ("revolute", "prismatic") and joint.limit is not None:
        if joint.limit.lower is not None and q < joint.limit.lower:
            q = float(joint.limit.lower)
        if joint.limit.upper is not None and q > joint.limit.upper:
            q = float(joint.limit.upper)
    return q


def _joint_transform(path: Path, joint: Any, q: float) -> NDArray[np.float64]:
    """The child link's pose (4, 4) in its parent's frame: the joint's origin, then its motion by ``q`` along its axis."""
    import trimesh.transformations as tra

    origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, np.float64)
    if q == 0 or joint.type not in ("revolute", "continuous", "prismatic"):
        return origin
    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), np.float64)
    length = float(np.linalg.norm(axis))
    if not length > 0:
        raise ModelLoadError(f"{path}: joint {joint.name!r} has the zero axis, along which it cannot move to its position {q:g}")
    axis = axis / length  # as ROS (KDL) does: a joint moves along the unit axis
    motion = tra.translation_matrix(q * axis) if joint.type == "prismatic" else tra.rotation_matrix(q, axis)
    return origin @ motion


def _cycle(start: str, parent_joint: dict[str, Any]) -> list[str]:
    """The links of the cycle reached from ``start`` by going up parent joints, the first repeated at the end."""
    seen = [start]
    while True:
        parent = parent_joint[seen[-1]].parent
        if parent in seen:
            return [*seen[seen.index(parent) :], parent][::-1]
        seen.append(parent)


def _document(path: Path) -> ET.Element:
    """The ``<robot>`` element of ``path``; a file that is not XML, not a URDF, or a xacro file is refused.

    Python's expat parser reads it: it takes pybullet's ``<?xml version="0.0"?>`` (which libxml2
    refuses), expands no external entities and bounds entity expansion.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelLoadError(f"{path}: cannot be read ({type(exc).__name__})") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        try:  # as pybullet: blank lines before the XML declaration, a NUL byte after the end (its humanoid.urdf)
            root = ET.fromstring(data.strip(b"\0 \t\r\n"))
        except ET.ParseError:
            raise ModelLoadError(f"{path}: not well-formed XML: {' '.join(str(exc).split())} (ParseError)") from None
    if any(str(e.tag).startswith(XACRO_NAMESPACES) or any(_is_xacro(v) for v in e.attrib.values()) for e in root.iter()):
        raise ModelLoadError(
            f"{path}: holds xacro macros or ${{...}}/$(...) expressions; expand it into plain URDF with xacro first"
        )
    if root.tag != "robot":
        raise ModelLoadError(f"{path}: its root element is <{root.tag}>, not <robot>: not a URDF")
    return root


def _is_xacro(text: str) -> bool:
    """Whether an attribute holds a xacro expression ``${...}`` or a substitution argument ``$(arg ...)``."""
    return "${" in text or "$(" in text


def _check_and_clean(path: Path, root: ET.Element) -> None:
    """Check the elements read from ``root`` (in place) and prepare it for yourdfpy's parser.

    Collision and inertial elements are removed (never drawn, so never a reason to refuse); numbers
    are rewritten space-separated, a scale of one number as three, a colour of three with alpha 1.

    Raises
    ------
    ModelLoadError
        What yourdfpy would fail on with a bare exception, said with the link or joint it is in:
        a link or joint without a name, two links or joints of one name, a ``<visual>`` whose
        geometry's first element is no box, cylinder, sphere or mesh (the rest is ignored, as by
        urdfdom and pybullet), a missing attribute, a number that does not parse, is not finite, is
        negative where a size is meant, or too few (more are ignored, as by pybullet), an unknown
        joint type, a joint without a parent or child link, a mimic without its joint.
    """
    if not root.get("name"):
        root.set("name", path.stem)
    links: set[str] = set()
    n_visuals = 0
    for i, link in enumerate(root.findall("link")):
        name = link.get("name")
        if not name:
            raise ModelLoadError(f"{path}: <link> number {i + 1} has no name")
        if name in links:
            raise ModelLoadError(f"{path}: two links are named {name!r}")
        links.add(name)
        for child in link.findall("collision") + link.findall("inertial"):
            link.remove(child)
        for visual in link.findall("visual"):
            n_visuals += 1
            _check_visual(path, f"link {name!r}", visual)
    if n_visuals > MAX_VISUALS:
        raise ModelLoadError(f"{path}: holds {n_visuals} <visual> elements; at most {MAX_VISUALS} are read from one URDF")
    joints: set[str] = set()
    for i, joint in enumerate(root.findall("joint")):
        name = joint.get("name")
        where = f"joint {name!r}" if name else f"<joint> number {i + 1}"
        if not name:
            raise ModelLoadError(f"{path}: {where} has no name")
        if name in joints:
            raise ModelLoadError(f"{path}: two joints are named {name!r}")
        joints.add(name)
        if joint.get("type") not in JOINT_TYPES:
            raise ModelLoadError(f"{path}: {where} has the type {joint.get('type')!r}, not one of {', '.join(JOINT_TYPES)}")
        for role in ("parent", "child"):
            end = joint.find(role)
            if end is None or not end.get("link"):
                raise ModelLoadError(f"{path}: {where} has no <{role} link=...>")
        mimic = joint.find("mimic")
        if mimic is not None and not mimic.get("joint"):
            raise ModelLoadError(f"{path}: {where} has a <mimic> without the joint it follows")
        for tag in ("origin", "axis", "limit", "mimic"):
            for element in joint.findall(tag):
                _check_numbers(path, where, element)
    for material in root.findall("material"):
        _check_material(path, f"material {material.get('name')!r}", material)


def _check_visual(path: Path, where: str, visual: ET.Element) -> None:
    geometry = visual.find("geometry")
    shapes = [] if geometry is None else list(geometry)
    if geometry is None or not shapes or shapes[0].tag not in GEOMETRY_TAGS:
        found = f"<{shapes[0].tag}>" if shapes else "nothing"
        raise ModelLoadError(f"{path}: {where} has a <visual> whose <geometry> holds {found}, not box, cylinder, sphere or mesh")
    shape = shapes[0]  # as urdfdom and pybullet: the first element is the shape, the rest is ignored
    for extra in shapes[1:]:
        geometry.remove(extra)
    for attribute in _REQUIRED[shape.tag]:
        if not (shape.get(attribute) or "").strip():
            raise ModelLoadError(f"{path}: {where} has a <{shape.tag}> without its {attribute}")
    if shape.tag == "mesh":
        shape.set("filename", str(shape.get("filename")).strip())
    _check_numbers(path, where, shape)
    for origin in visual.findall("origin"):
        _check_numbers(path, where, origin)
    for material in visual.findall("material"):
        _check_material(path, where, material)


def _check_material(path: Path, where: str, material: ET.Element) -> None:
    for color in material.findall("color"):
        _check_numbers(path, where, color)


def _check_numbers(path: Path, where: str, element: ET.Element) -> None:
    """Check ``element``'s numeric attributes (:data:`_NUMBERS`) and write them back space-separated."""
    for attribute, count in _NUMBERS.get(str(element.tag), {}).items():
        text = element.get(attribute)
        if text is None:
            continue
        try:
            values = [float(token) for token in text.replace(",", " ").split()]
        except ValueError:
            raise ModelLoadError(f"{path}: {where} has <{element.tag} {attribute}={text!r}>, which is not numbers") from None
        if attribute == "scale" and len(values) == 1:
            values *= 3
        if attribute == "rgba" and len(values) == 3:
            values.append(1.0)
        if len(values) < count:
            raise ModelLoadError(f"{path}: {where} has <{element.tag} {attribute}={text!r}>, which needs {count} number(s)")
        values = values[:count]  # more are ignored, as pybullet does (its microtaur.urdf has an rpy of 4)
        if not all(math.isfinite(v) for v in values):
            raise ModelLoadError(f"{path}: {where} has <{element.tag} {attribute}={text!r}>, which is not finite")
        if attribute in _SIZES and min(values) < 0:
            raise ModelLoadError(f"{path}: {where} has <{element.tag} {attribute}={text!r}>: a size cannot be negative")
        element.set(attribute, " ".join(repr(v) for v in values))


def _named_colors(robot: Any) -> dict[str, NDArray[np.float64]]:
    """Material name -> RGBA (4,) in [0, 1]: the robot's materials, then those defined (with a colour) inside visuals."""
    colors: dict[str, NDArray[np.float64]] = {}
    visual_materials = [v.material for link in robot.links for v in link.visuals if v.material is not None]
    for material in [*robot.materials, *visual_materials]:
        if material.name and material.color is not None and material.name not in colors:
            colors[material.name] = np.asarray(material.color.rgba, np.float64)
    return colors


def _visual_color(visual: Any, colors: dict[str, NDArray[np.float64]]) -> NDArray[np.uint8] | None:
    """The RGBA (4,) uint8 of a visual's material: its own ``<color>``, else the named material's, else None."""
    material = visual.material
    if material is None:
        return None
    rgba = material.color.rgba if material.color is not None else colors.get(material.name or "")
    if rgba is None:
        return None
    return np.round(np.clip(np.asarray(rgba, np.float64), 0, 1) * 255).astype(np.uint8)


def _visual_meshes(
    path: Path,
    link: str,
    visual: Any,
    pose: NDArray[np.float64],
    colors: dict[str, NDArray[np.float64]],
    limits: ImageLimits,
    package_paths: Sequence[Path],
    files: dict[Path, FileGeometry],
) -> list[trimesh.Trimesh]:
    """One visual's triangle meshes, placed by ``pose @ origin`` (and the mesh's scale), coloured, named.

    ``files`` keeps the mesh files read so far: one named by several visuals is read once.
    """
    import trimesh

    geometry = visual.geometry
    transform = pose @ (np.eye(4) if visual.origin is None else np.asarray(visual.origin, np.float64))
    color = _visual_color(visual, colors)
    if geometry.mesh is not None:
        meshes = _mesh_file(path, link, geometry.mesh.filename, limits, package_paths, files)
        scale = np.ones(3) if geometry.mesh.scale is None else np.broadcast_to(np.asarray(geometry.mesh.scale, np.float64), (3,))
        transform = transform @ np.diag([*scale, 1.0])
    else:
        meshes = [_primitive(geometry)]
    name = f"{link}/{visual.name}" if visual.name else link
    for mesh in meshes:
        mesh.apply_transform(transform)  # a mirroring scale flips the winding with it
        if color is not None and not has_own_material(mesh):
            mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=color)
        mesh.metadata["name"] = name
    return meshes


def _primitive(geometry: Any) -> trimesh.Trimesh:
    """A ``<box>``, ``<cylinder>`` (along Z) or ``<sphere>`` centred on the origin (:mod:`.primitives`)."""
    if geometry.sphere is not None:
        return primitives.sphere(geometry.sphere.radius)
    if geometry.box is not None:
        return primitives.box(geometry.box.size)
    return primitives.cylinder(geometry.cylinder.radius, geometry.cylinder.length)


def _find_mesh(path: Path, filename: str, package_paths: Sequence[Path]) -> tuple[Path | None, list[Path]]:
    """The regular file a mesh ``filename`` names (None when none is found) and the candidates tried."""
    try:
        candidates = mesh_candidates(path, filename, package_paths)
    except ValueError:
        return None, []
    return next((c for c in candidates if regular_file(c)), None), candidates


def _mesh_file(
    path: Path, link: str, filename: str, limits: ImageLimits, package_paths: Sequence[Path], files: dict[Path, FileGeometry]
) -> list[trimesh.Trimesh]:
    """Copies of the triangle meshes of the mesh file ``filename`` names (file units, its own transforms applied)."""
    where = f"{path}: link {link!r} names the mesh {filename!r}"
    try:
        candidates = mesh_candidates(path, filename, package_paths)
    except ValueError as exc:
        raise ModelLoadError(f"{where}, which cannot be found: {exc}") from None
    found = next((c for c in candidates if regular_file(c)), None)
    if found is None:
        shown = ", ".join(str(c) for c in candidates[:3]) + (f" and {len(candidates) - 3} more" if len(candidates) > 3 else "")
        hint = "; add its package's parent folder with --package-path (package_paths=) or $ROS_PACKAGE_PATH"
        hint = hint if filename.startswith("package://") else ""
        raise ModelLoadError(f"{where}, which was not found (looked in: {shown}){hint}")
    if found.suffix.lower() not in TRIMESH_SUFFIXES:
        raise ModelLoadError(
            f"{where}, a {found.suffix or 'suffix-less'} file, not a mesh format it reads ({', '.join(TRIMESH_SUFFIXES)})"
        )
    if found not in files:
        if found.suffix.lower() == ".obj":
            warn_missing_textures(found, stacklevel=4)
        try:
            files[found] = read_geometry(found, limits)
        except ModelLoadError as exc:
            raise ModelLoadError(f"{where}, which does not load: {exc}") from None
    geometry = files[found]
    if not geometry.meshes:
        raise ModelLoadError(f"{where} ({found}), which gives nothing to draw: it {why_no_geometry(found, geometry.n_lines)}")
    return [mesh.copy() for mesh in geometry.meshes]


def has_own_material(mesh: trimesh.Trimesh) -> bool:
    """Whether a mesh file gave ``mesh`` colours of its own: a texture, vertex or face colours, a material colour
    other than trimesh's default grey (which it gives an OBJ without MTL, an STL)."""
    import trimesh

    visual: Any = mesh.visual
    if visual.kind in ("vertex", "face"):
        return True
    material = getattr(visual, "material", None)
    if material is None:
        return False
    if getattr(material, "image", None) is not None or getattr(material, "baseColorTexture", None) is not None:
        return True
    if hasattr(material, "baseColorFactor"):
        return material.baseColorFactor is not None
    diffuse = getattr(material, "diffuse", None)
    return diffuse is not None and not np.array_equal(np.asarray(diffuse), trimesh.visual.color.DEFAULT_COLOR)
