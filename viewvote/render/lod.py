"""Level of detail: fewer triangles for meshes much denser than the rendered view.

llvmpipe sets up every triangle it is given (about 0.5 us each with 4x MSAA), also the many
that cover less than a pixel of a 224 px view. :func:`level_of_detail` simplifies such a model to
a budget of :data:`TRIANGLES_PER_PIXEL` triangles per pixel of the view (quadric edge collapse,
``fast-simplification``) and caches the result per model content and view size.

Texture coordinates, vertex colours and normals are kept. A loaded part has one vertex per
position *and* attribute set (a UV seam or a hard edge has two vertices at one position), so it
is simplified with its vertices welded by position: the surface stays closed and seams cannot
tear. Afterwards each corner of a remaining triangle takes its attributes from the original
vertex that lies on its side of any seam (:func:`simplify_part`).
"""

from __future__ import annotations

import hashlib
import math
import weakref
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._files import cache_dir, write_npz_atomic
from ..errors import ViewvoteError
from ..model.model3d import MeshPart, Model3D, model_sha256
from ..settings import DEFAULT_FILL

LOD_FORMAT_VERSION = 1
"""Version of the simplification and of its cache entries; a change makes every entry stale."""

TRIANGLES_PER_PIXEL = 0.5
"""Triangle budget of a model per pixel of the square view (``K``: budget = K x size^2).

At the default fill (the bounding sphere spans 90 % of the frame) an object covers about
30-60 % of a view and faces it with about half its triangles, so K = 0.5 leaves one visible
triangle per 1-2.5 covered pixels (5-10 samples of 4x MSAA): what is dropped is detail below a
pixel. Measured (``benchmarks/bench_lod.py``, ``benchmarks/results/lod.json``) on the 33 suite
members over this budget at 224 px: their views rendered in 0.67x (realscan, 420 views) and
0.62x (household3d, 210 views) of the full models' time, each view within a mean absolute
difference of 4.1 (0-255) of the full render, with no more top-1 changes than a 1 % zoom of
the full model makes (realscan 8.6 % of views against 11.6 %, household3d 17 % against 14 %);
2 of 33 majority labels changed, both near-ties (one flips under the 1 % zoom too). K = 1
saved little on the scans (0.75-0.95x); K = 0.25 made their texture differences 2-5 times as
large (bowl 1.3 -> 6.0, basket 3.1 -> 5.2) for 0.3-0.6x.
"""

MIN_PART_FACES = 256
"""Parts with at most this many triangles are never simplified (a logo, a knob): too little to gain."""

QUADRIC_ERROR_LIMIT = 10.0
"""The largest quadric error a collapse may have, in squared pixels of the view (:func:`error_limit`).

A quadric error sums the squared distances to the planes of all triangles merged into a
vertex (about ten), so 10 px^2 is about 1 px RMS. Without a limit (``fast-simplification``'s
default aggressiveness 7 reaches 1e5) thin tubes collapsed into lines and vanished: the frame
of household3d's bunk bed (32 % of its inside torn, majority label changed). With it the
bunk bed tore 0.1 % and the realscan scans differed less from the full renders (basket: mean
absolute difference 3.1 instead of 3.4); a part that cannot reach its share within the limit
keeps more triangles.
"""

_CACHE_FOLDER = "lod"

_MEMO: dict[tuple[int, int], tuple[weakref.ref[Model3D], Model3D]] = {}
"""(id of a model, triangle budget) -> (the model, its level of detail) while the model lives."""

_ROUNDS = 3
"""Times :func:`simplified_parts` asks a part that overshot its share for fewer triangles."""

_FLEXIBLE = 1.1
"""A part that kept at most this many times the triangles asked for is asked again for fewer."""


def triangle_budget(size: int) -> int:
    """The most triangles worth drawing into a ``size`` x ``size`` view: ``ceil(K * size**2)``."""
    if size <= 0:
        raise ValueError(f"view size must be positive, got {size}")
    return math.ceil(TRIANGLES_PER_PIXEL * size * size)


def error_limit(size: int) -> float:
    """:data:`QUADRIC_ERROR_LIMIT` in normalised model units squared for a ``size`` px view.

    The model fits the unit sphere, which spans 90 % of the frame at the default
    ``RenderSettings.fill``: a pixel is ``2 / (0.9 * size)`` units.
    """
    pixel = 2.0 / (DEFAULT_FILL * size)
    return QUADRIC_ERROR_LIMIT * pixel * pixel


def _aggressiveness(limit: float) -> float:
    """``fast_simplification.simplify``'s ``agg`` whose last threshold is ``limit``.

    It collapses, in at most 100 passes, the edges whose quadric error is below
    ``1e-9 * (pass + 3) ** agg``, and stops once the target is reached; the last pass's
    threshold is ``1e-9 * 102 ** agg``.
    """
    return math.log(limit / 1e-9) / math.log(102.0)


def needs_lod(model: Model3D, size: int) -> bool:
    """Whether ``model`` has more triangles than :func:`triangle_budget` of the view size."""
    return model.n_faces > triangle_budget(size)


def part_budgets(face_counts: list[int], budget: int) -> list[int]:
    """Spread a model's triangle ``budget`` over its parts in proportion to their triangle counts.

    Parameters
    ----------
    face_counts : list of int
        Triangles of each part.
    budget : int
        Triangles the whole model may keep.

    Returns
    -------
    list of int
        Target triangles of each part. A part keeps all it has when the model is within the
        budget or when it has at most :data:`MIN_PART_FACES`; the others share what is left
        (at least ``MIN_PART_FACES`` each, so their sum exceeds ``budget`` only when the small
        parts alone use it up).
    """
    total = sum(face_counts)
    if total <= budget:
        return list(face_counts)
    small = sum(n for n in face_counts if n <= MIN_PART_FACES)
    large = total - small
    left = max(budget - small, 0)
    return [n if n <= MIN_PART_FACES else min(n, max(MIN_PART_FACES, left * n // large)) for n in face_counts]


@dataclass(frozen=True)
class PartLod:
    """A simplified part as indices into the original part: what the cache stores.

    Attributes
    ----------
    faces : (F, 3) uint32
        Triangles of the simplified part, indices into ``anchor`` / ``source``.
    anchor : (V,) int32
        For each new vertex, the original vertex whose position it takes.
    source : (V,) int32
        For each new vertex, the original vertex whose normal, UV and colour it takes (the
        anchor itself, or another vertex at the anchor's position on the triangle's side of a
        seam, or rarely a vertex nearby; see :func:`simplify_part`).
    """

    faces: NDArray[np.uint32]
    anchor: NDArray[np.int32]
    source: NDArray[np.int32]

    def valid_for(self, part: MeshPart) -> bool:
        """Whether the arrays fit ``part``: shapes, and every index within range."""
        n = len(self.source)
        return bool(
            self.faces.ndim == 2
            and self.faces.shape[1] == 3
            and self.source.shape == (n,)
            and self.anchor.shape == (n,)
            and (self.faces.size == 0 or int(self.faces.max()) < n)
            and all(n == 0 or (int(a.min()) >= 0 and int(a.max()) < len(part.vertices)) for a in (self.source, self.anchor))
        )

    def apply(self, part: MeshPart) -> MeshPart:
        """The simplified :class:`MeshPart`; its texture and base colour are ``part``'s own (not copied)."""
        source = self.source.astype(np.intp)
        return replace(
            part,
            vertices=part.vertices[self.anchor.astype(np.intp)],
            normals=part.normals[source],
            faces=self.faces,
            uv=None if part.uv is None else part.uv[source],
            vertex_colors=None if part.vertex_colors is None else part.vertex_colors[source],
        )


def _weld(vertices: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.intp]]:
    """Vertices merged at equal positions: the unique positions (U, 3) and each vertex's index into them (V,)."""
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return unique, inverse.reshape(-1).astype(np.intp)


def _roots(n: int, collapses: NDArray[np.integer]) -> NDArray[np.intp]:
    """For each of ``n`` welded vertices, the vertex it was finally collapsed into (itself if it stayed).

    ``collapses[i] = (i0, i1)``: the i-th collapse moved ``i1`` into ``i0``. Each vertex is
    collapsed away at most once and only into a vertex alive at that time, so following the
    links to their ends (pointer jumping) gives the surviving vertex.
    """
    parent = np.arange(n, dtype=np.intp)
    if len(collapses):
        parent[np.asarray(collapses[:, 1], np.intp)] = np.asarray(collapses[:, 0], np.intp)
    while True:
        jumped = parent[parent]
        if np.array_equal(jumped, parent):
            return parent
        parent = jumped


def _charts(part: MeshPart, faces: NDArray[np.intp]) -> NDArray[np.intp]:
    """Connected regions of continuous texture coordinates and colours: a label per vertex (V,).

    Vertices at one position with equal UV and colour are one (their normals may differ: the
    exporter's rounding), and the triangles join them into regions; a UV seam separates two.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(part.vertices)
    columns = [part.vertices.view(np.uint32)]
    if part.uv is not None:
        columns.append(part.uv.view(np.uint32))
    if part.vertex_colors is not None:
        columns.append(part.vertex_colors.astype(np.uint32))
    _, wedge = np.unique(np.hstack(columns), axis=0, return_inverse=True)
    wedge = wedge.reshape(-1)
    edges = wedge[np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])]
    graph = coo_matrix((np.ones(len(edges), np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return np.asarray(labels, np.intp)[wedge]


def _uv_rates(part: MeshPart, faces: NDArray[np.intp]) -> NDArray[np.float32]:
    """How fast the texture coordinates change at each vertex (V,): the largest UV length per unit length of its edges."""
    rates = np.zeros(len(part.vertices), np.float32)
    if part.uv is None:
        return rates
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    duv = np.linalg.norm(part.uv[edges[:, 0]] - part.uv[edges[:, 1]], axis=1)
    length = np.linalg.norm(part.vertices[edges[:, 0]] - part.vertices[edges[:, 1]], axis=1)
    rate = (duv / np.maximum(length, 1e-12)).astype(np.float32)
    np.maximum.at(rates, edges[:, 0], rate)
    np.maximum.at(rates, edges[:, 1], rate)
    return rates


UV_SLACK = 3.0
"""A vertex continues a corner's texture when its UV is within this many times the corner's
UV rate (:func:`_uv_rates`) times their distance; farther, it lies across a seam or a cut."""

NORMAL_CONTINUITY = 0.5
"""A vertex continues a corner's shading when their normals' dot product is at least this (60 degrees)."""


def _corner_sources(
    part: MeshPart, faces: NDArray[np.intp], weld: NDArray[np.intp], root_of: NDArray[np.intp]
) -> NDArray[np.intp]:
    """The original vertex whose attributes each corner of the remaining triangles takes, (F, 3).

    A corner whose vertex stayed keeps it. A corner whose vertex was collapsed into another
    position takes, among the original vertices at that position, one on its own side of
    every seam: in its chart (:func:`_charts`), with a UV within :data:`UV_SLACK` of what the
    distance allows (one texture island can meet itself along a cut, at far-apart UVs) and a
    normal within :data:`NORMAL_CONTINUITY` (a hard edge); the closest of those. Where the
    position has none (the collapse crossed a seam) the corner keeps its own attributes at the
    new position: the texture stretches a little there but never jumps.
    """
    corners = faces.reshape(-1)
    target = root_of[weld[corners]]
    sources = corners.copy()
    moved = np.flatnonzero(weld[corners] != target)
    if len(moved) == 0:
        return sources.reshape(faces.shape)
    order = np.argsort(weld, kind="stable")
    starts = np.searchsorted(weld[order], np.arange(int(weld.max()) + 2))
    counts = starts[1:] - starts[:-1]
    charts = _charts(part, faces)
    own, tgt = corners[moved], target[moved]
    distance_3d = np.linalg.norm(part.vertices[order[starts[tgt]]] - part.vertices[own], axis=1)
    uv_reach = UV_SLACK * _uv_rates(part, faces)[own] * distance_3d + 1e-6
    best = np.full(len(moved), -1, np.intp)
    best_distance = np.full(len(moved), np.inf, np.float32)
    for k in range(int(counts[tgt].max())):
        has = counts[tgt] > k
        candidate = np.where(has, order[np.minimum(starts[tgt] + k, len(order) - 1)], 0)
        dot = (part.normals[candidate] * part.normals[own]).sum(axis=1)
        ok = has & (charts[candidate] == charts[own]) & (dot >= NORMAL_CONTINUITY)
        distance = 1.0 - dot
        if part.uv is not None:
            duv = np.linalg.norm(part.uv[candidate] - part.uv[own], axis=1)
            ok &= duv <= uv_reach
            distance = distance + (duv / uv_reach) ** 2
        if part.vertex_colors is not None:
            colour = part.vertex_colors.astype(np.float32) / 255.0
            distance = distance + np.abs(colour[candidate] - colour[own]).sum(axis=1)
        distance = np.where(ok, distance, np.inf)
        closer = distance < best_distance
        best[closer], best_distance[closer] = candidate[closer], distance[closer]
    sources[moved] = np.where(best >= 0, best, own)
    return sources.reshape(faces.shape)


def simplify_part(part: MeshPart, target: int, size: int) -> PartLod:
    """Simplify one part to about ``target`` triangles, keeping its texture coordinates and colours.

    The vertices are welded by position and the welded mesh is simplified by quadric edge
    collapse (``fast_simplification.simplify``, which also returns its collapses), with the
    collapses that broke the manifold undone (:func:`_restore_manifold`). Each cluster of
    collapsed vertices is then represented by its original vertex nearest the simplifier's
    point (:func:`_anchors`), so the remaining triangles are original triangles whose corners
    moved to anchors. All vertices at an anchor share its position, so the surface has no
    gaps; each corner takes the normal, UV and colour of a vertex on its own side of every
    seam (:func:`_corner_sources`).

    Parameters
    ----------
    part : MeshPart
        Vertices (V, 3), faces (F, 3), optional uv (V, 2) and vertex_colors (V, 4).
    target : int
        Triangles to keep. The simplifier stops above it where further collapses would flip
        triangles, pull an open border inwards or err by more than :func:`error_limit`.
    size : int
        Side of the views, pixels (sets the error limit).

    Returns
    -------
    PartLod
    """
    import fast_simplification

    faces = part.faces.astype(np.intp)
    unique, weld = _weld(part.vertices)
    welded = weld[faces]
    proper = (welded[:, 0] != welded[:, 1]) & (welded[:, 1] != welded[:, 2]) & (welded[:, 2] != welded[:, 0])
    faces, welded = faces[proper], welded[proper]
    if len(faces) <= target:
        return _as_lod(part, faces)
    points, _, collapses = fast_simplification.simplify(
        unique.astype(np.float64),
        welded.astype(np.int32),
        target_count=target,
        return_collapses=True,
        agg=_aggressiveness(error_limit(size)),
    )
    root_of = _roots(len(unique), np.asarray(collapses).reshape(-1, 2))
    roots = np.unique(root_of[welded][_alive(root_of[welded])])
    optimal = unique.astype(np.float64)
    if len(roots) == len(points):  # the simplifier keeps the surviving vertices in index order
        optimal[roots] = points  # else (never seen) each cluster keeps the vertex it collapsed into
    _restore_manifold(welded, root_of)
    optimal[root_of == np.arange(len(root_of))] = unique[root_of == np.arange(len(root_of))]
    anchor_of = _anchors(unique, optimal, root_of)
    mapped = anchor_of[welded]
    alive = _alive(mapped)
    faces, mapped = faces[alive], mapped[alive]
    sources = _corner_sources(part, faces, weld, anchor_of)
    # one new vertex per (anchor position, attribute source)
    pairs = np.stack([mapped.reshape(-1), sources.reshape(-1)], axis=1)
    unique_pairs, corner_vertex = np.unique(pairs, axis=0, return_inverse=True)
    first_copy = np.zeros(len(unique), np.intp)
    first_copy[weld[::-1]] = np.arange(len(weld))[::-1]  # a vertex of the part at each welded position
    return PartLod(
        faces=corner_vertex.reshape(-1, 3).astype(np.uint32),
        anchor=first_copy[unique_pairs[:, 0]].astype(np.int32),
        source=unique_pairs[:, 1].astype(np.int32),
    )


def _anchors(unique: NDArray[np.floating], optimal: NDArray[np.floating], root_of: NDArray[np.intp]) -> NDArray[np.intp]:
    """For each welded vertex, the member of its cluster nearest the point the simplifier moved the cluster to.

    The simplified surface keeps original vertices only (at the anchors): a kept vertex's
    texture coordinates are exact, where the simplifier's quadric-optimal points would shift
    the texture under them by up to a pixel (measured on the realscan bowl: mean pixel
    difference 3.3 with optimal points, 1.6 with anchors).
    """
    distance = np.linalg.norm(unique - optimal[root_of], axis=1)
    order = np.lexsort((distance, root_of))
    first = np.ones(len(order), bool)
    first[1:] = root_of[order][1:] != root_of[order][:-1]
    anchor_of_root = np.arange(len(root_of))
    anchor_of_root[root_of[order][first]] = order[first]
    return anchor_of_root[root_of]


def _alive(mapped: NDArray[np.intp]) -> NDArray[np.bool_]:
    """Which triangles (F, 3) of welded vertex indices still have three distinct corners."""
    return (mapped[:, 0] != mapped[:, 1]) & (mapped[:, 1] != mapped[:, 2]) & (mapped[:, 2] != mapped[:, 0])


def _edge_counts(faces: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The undirected edges (E, 2) of triangles (F, 3) and how many triangles share each (E,)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique, counts


def _restore_manifold(welded: NDArray[np.intp], root_of: NDArray[np.intp]) -> None:
    """Keep a closed surface closed: undo the collapses that put an edge into more than two triangles.

    Quadric edge collapse does not check the link condition: now and then it folds two
    triangles back to back or pinches two sheets of the surface along an edge (about 70 edges
    of the realscan basket at 25k triangles). The surface is then no longer a closed manifold
    and the renderer stops culling its back faces, which cost more than the simplification
    saved. Where every edge of ``welded`` has two triangles, each cluster of collapsed vertices
    at an end of such an edge is split up again (its vertices back where they were) until
    none is left. ``root_of`` is changed in place; an open surface is left as it is (it is
    never culled, and splitting clusters there spread over whole thin sheets).
    """
    _, original_counts = _edge_counts(welded)
    if len(original_counts) == 0 or original_counts.min() != 2 or original_counts.max() != 2:
        return
    for _ in range(64):
        mapped = root_of[welded]
        edges, counts = _edge_counts(mapped[_alive(mapped)])
        clusters = np.flatnonzero(np.isin(root_of, edges[counts > 2]))
        if not (root_of[clusters] != clusters).any():
            return
        root_of[clusters] = clusters


def _as_lod(part: MeshPart, faces: NDArray[np.intp]) -> PartLod:
    """``faces`` of ``part`` as a :class:`PartLod` of the vertices they use (nothing simplified)."""
    used, inverse = np.unique(faces, return_inverse=True)
    return PartLod(inverse.reshape(-1, 3).astype(np.uint32), used.astype(np.int32), used.astype(np.int32))


def _part_fingerprint(part: MeshPart) -> str:
    """What a cache entry checks a part by: a hash of its vertex count, faces and positions."""
    digest = hashlib.sha256(f"{len(part.vertices)}:{len(part.faces)}:".encode())
    digest.update(np.ascontiguousarray(part.faces).tobytes())
    digest.update(np.ascontiguousarray(part.vertices).tobytes())
    return digest.hexdigest()


def cache_key(model: Model3D, size: int) -> str | None:
    """The cache entry's name: a hash of the model's content, up axis, view size, LOD version and constants.

    None for a model with neither :attr:`~Model3D.sha256` nor source files (built in memory).
    """
    content = model.sha256
    if not content:
        try:
            content = model_sha256(list(model.source)) if model.source else ""
        except (OSError, ViewvoteError):  # the files are gone or unreadable: no cache
            content = ""
    if not content:
        return None
    settings = f"v{LOD_FORMAT_VERSION}|K={TRIANGLES_PER_PIXEL!r}|err={QUADRIC_ERROR_LIMIT!r}|min={MIN_PART_FACES}"
    text = f"{content}|{model.up}|{size}|{settings}"
    return hashlib.sha256(text.encode()).hexdigest()


def cache_path(model: Model3D, size: int) -> Path | None:
    """The cache file of ``model``'s level of detail for views of ``size`` px, or None (no content hash)."""
    key = cache_key(model, size)
    return None if key is None else cache_dir(_CACHE_FOLDER) / f"{key[:40]}.npz"


def _read_entry(path: Path, model: Model3D) -> list[PartLod | None] | None:
    """The cached parts (None: a part left as it is), or None for an entry that is missing, corrupt or does not fit."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if int(data["version"]) != LOD_FORMAT_VERSION or int(data["n_parts"]) != len(model.parts):
                return None
            lods: list[PartLod | None] = []
            for i, part in enumerate(model.parts):
                if str(data[f"fingerprint_{i}"]) != _part_fingerprint(part):
                    return None
                if f"faces_{i}" not in data:
                    lods.append(None)
                    continue
                lod = PartLod(
                    np.asarray(data[f"faces_{i}"], np.uint32),
                    np.asarray(data[f"anchor_{i}"], np.int32),
                    np.asarray(data[f"source_{i}"], np.int32),
                )
                if not lod.valid_for(part):
                    return None
                lods.append(lod)
            return lods
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, TypeError):
        return None


def _write_entry(path: Path, model: Model3D, lods: list[PartLod | None]) -> None:
    """Store ``lods`` at ``path`` atomically: per simplified part its faces, anchors and sources (indices only)."""
    arrays: dict[str, NDArray[np.generic]] = {
        "version": np.array(LOD_FORMAT_VERSION),
        "n_parts": np.array(len(model.parts)),
    }
    for i, (part, lod) in enumerate(zip(model.parts, lods, strict=True)):
        arrays[f"fingerprint_{i}"] = np.array(_part_fingerprint(part))
        if lod is not None:
            arrays[f"faces_{i}"], arrays[f"anchor_{i}"], arrays[f"source_{i}"] = lod.faces, lod.anchor, lod.source
    write_npz_atomic(path, **arrays)


def simplified_parts(model: Model3D, size: int) -> list[PartLod | None]:
    """Simplify the parts of ``model`` to :func:`triangle_budget` (no cache); None for a part left as it is.

    Each part gets its share (:func:`part_budgets`). Where the collapses that
    :func:`simplify_part` undid to keep the surface manifold overshoot a share by at most
    :data:`_FLEXIBLE`, the part is simplified again with that many triangles fewer asked for
    (at most :data:`_ROUNDS` times). A part the simplifier cannot reduce to its share (within
    the error limit; open borders of thin sheets and CAD parts) keeps what it reached, so such
    a model can end above its budget; the other parts do not make up for it (that stripped
    them of detail, measured: the petals of a lily).
    """
    counts = [len(p.faces) for p in model.parts]
    shares = part_budgets(counts, triangle_budget(size))
    lods: list[PartLod | None] = []
    for part, share, count in zip(model.parts, shares, counts, strict=True):
        lod = simplify_part(part, share, size) if share < count else None
        asked = share
        for _ in range(_ROUNDS):
            if lod is None or not share < len(lod.faces) <= share * _FLEXIBLE or asked <= MIN_PART_FACES:
                break
            asked = max(MIN_PART_FACES, asked - (len(lod.faces) - share))
            retry = simplify_part(part, asked, size)
            if len(retry.faces) >= len(lod.faces):  # stopped by the error limit, not by undone collapses
                break
            lod = retry
        lods.append(lod)
    return lods


def level_of_detail(model: Model3D, size: int, *, cache: bool = True) -> Model3D:
    """``model`` with no more triangles than are worth drawing into a ``size`` px view.

    A model within :func:`triangle_budget` comes back as it is (the same object). Otherwise its
    parts share the budget in proportion to their triangle counts (:func:`part_budgets`) and
    each part over its share is simplified (:func:`simplify_part`); small parts and point
    clouds are kept. The input is not changed: the result is a new :class:`Model3D` whose
    simplified parts share the original textures.

    Parameters
    ----------
    model : Model3D
        A loaded, normalised model.
    size : int
        Side of the square views it will be rendered into, pixels.
    cache : bool
        Read and write the simplified parts under ``cache_dir("lod")``, keyed by the model's
        content hash (:attr:`Model3D.sha256`), up axis, ``size``, :data:`LOD_FORMAT_VERSION` and
        :data:`TRIANGLES_PER_PIXEL`; an entry that is corrupt or does not fit the model's parts
        is computed again and replaced.

    Returns
    -------
    Model3D
        The same object for the same ``model`` and ``size`` while ``model`` lives (remembered
        in memory), so that a renderer keeps it uploaded however often this is called; a
        model changed in place after the first call is not simplified again.
    """
    if not needs_lod(model, size):
        return model
    key = (id(model), triangle_budget(size))
    known = _MEMO.get(key)
    if known is not None and known[0]() is model:
        return known[1]
    path = cache_path(model, size) if cache else None
    lods = _read_entry(path, model) if path is not None else None
    if lods is None:
        lods = simplified_parts(model, size)
        if path is not None:
            try:
                _write_entry(path, model, lods)
            except OSError:  # a read-only or full cache: render from the computed parts all the same
                pass
    result = model
    if any(lod is not None for lod in lods):  # else only small parts
        parts = [part if lod is None else lod.apply(part) for part, lod in zip(model.parts, lods, strict=True)]
        result = replace(model, parts=parts, clouds=list(model.clouds), offset=model.offset.copy())
    _MEMO[key] = (weakref.ref(model), result)
    weakref.finalize(model, _MEMO.pop, key, None)
    return result


__all__ = [
    "LOD_FORMAT_VERSION",
    "MIN_PART_FACES",
    "TRIANGLES_PER_PIXEL",
    "PartLod",
    "cache_key",
    "cache_path",
    "level_of_detail",
    "needs_lod",
    "part_budgets",
    "simplified_parts",
    "simplify_part",
    "triangle_budget",
]
