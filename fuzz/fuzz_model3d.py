"""Fuzz :func:`viewvote.load_model`: trimesh's loaders (OBJ + MTL, PLY, STL, OFF, GLB, glTF, COLLADA), lib3mf's (3MF),
the URDF reader (yourdfpy) and MuJoCo's compiler (MJCF).

The first byte of an input picks the file type, the rest is the file; for an OBJ, the part after
:data:`MTL_SEPARATOR` is its ``material.mtl``. Beside the file lie a real texture (``texture.png``,
a crop of the bundled scan's) and traps a material may name: a folder (``folder.png``), a FIFO
(``pipe.png``, which blocks whoever opens it) and a link out of the folder (``link.png``), which a URDF's meshes
and an MJCF's meshes and textures may name too.

    python fuzz/fuzz_model3d.py CORPUS_DIR [libFuzzer flags]     (or: python fuzz/run.py --target model3d)
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harness

FORMATS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".dae", ".3mf", ".urdf", ".xml")
"""The file type an input's first byte picks (new ones appended, so that older seeds keep theirs)."""
MTL_SEPARATOR = b"\n#@@mtl@@\n"
TEXTURE = Path(__file__).resolve().parent / "corpus" / "texture.png"


def model_folder() -> Path:
    """The folder the model files are written to, with the texture and the traps (made once)."""
    folder = _harness.work_dir() / "model"
    if not folder.is_dir():
        folder.mkdir()
        if TEXTURE.is_file():
            shutil.copy(TEXTURE, folder / "texture.png")
        (folder / "folder.png").mkdir()
        os.mkfifo(folder / "pipe.png")
        os.symlink("/etc/hostname", folder / "link.png")
    return folder


def check(data: bytes) -> None:
    """Write the model (and its MTL) that ``data`` describes; load it; enforce the property."""
    if not data:
        return
    from fuzzing import check_model, run_property, write_input

    from viewvote.model.model3d import load_model, model_sha256

    _harness.warm_up("model3d", check)
    suffix, content = _harness.pick(data, FORMATS)
    folder = model_folder()
    if suffix == ".obj":
        content, _, mtl = content.partition(MTL_SEPARATOR)
        write_input(folder, "material.mtl", mtl)
    path = write_input(folder, f"model{suffix}", content)
    model = run_property(
        f"load_model {path.name}", lambda: load_model(path), name=path.name, n_bytes=len(data), guarded=_harness.GUARDED
    )
    if model is not None:
        check_model(model)
        run_property(f"model_sha256 {path.name}", lambda: model_sha256(path), name=path.name, guarded=_harness.GUARDED)


def main() -> None:
    _harness.main("model3d", check, ["viewvote.model", "trimesh"])


if __name__ == "__main__":
    main()
