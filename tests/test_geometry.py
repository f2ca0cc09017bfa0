"""Copies of one mesh: rescaled, shifted, re-ordered and rotated copies of a real scan against other meshes."""

from __future__ import annotations

import numpy as np
import trimesh

from viewvote.model.geometry import NEAR, mesh_signature


def _write(mesh: trimesh.Trimesh, path):
    mesh.export(path)
    return path


def test_rescaled_shifted_and_reordered_copies_share_the_key_and_a_rotated_copy_is_near(tmp_path, mug_path):
    scan = trimesh.load(mug_path, force="mesh", process=False, skip_materials=True)
    original = mesh_signature([mug_path])
    assert original.n_faces == len(scan.faces) and original.n_vertices == len(scan.vertices)

    order = np.random.default_rng(0).permutation(len(scan.vertices))
    inverse = np.argsort(order)
    reordered = trimesh.Trimesh(scan.vertices[order] * 2.5 + [3.0, -1.0, 0.5], inverse[scan.faces], process=False)
    copy = mesh_signature([_write(reordered, tmp_path / "bigger_copy.obj")])
    assert copy.key == original.key and copy.distance(original) < 1e-9 and copy.is_copy_of(original)

    turn = trimesh.transformations.rotation_matrix(0.7, [0.3, 0.2, 1.0])[:3, :3]
    rotated = mesh_signature([_write(trimesh.Trimesh(scan.vertices @ turn.T, scan.faces, process=False), tmp_path / "rot.obj")])
    assert rotated.key != original.key and rotated.distance(original) < NEAR and rotated.is_copy_of(original)


def test_other_meshes_are_not_copies(frypan_path, mug_path, bottle_paths):
    signatures = [mesh_signature([frypan_path]), mesh_signature([mug_path]), mesh_signature(bottle_paths)]
    for i, a in enumerate(signatures):
        for b in signatures[i + 1 :]:
            assert a.key != b.key and a.distance(b) > NEAR and not a.is_copy_of(b)
