"""Fuzz the study file parser (:func:`viewvote.study.load_study`).

The input (after the format byte) is the TOML text of ``study.toml`` in a folder that holds a real
model (``objects/model.obj``, a patch of the bundled scan) and a real photo (``photos/one.png``).
Property: a checked :class:`Study` or a :class:`StudyFileError` whose every line names the study
file; never another exception, a hang or a blow-up.

    python fuzz/fuzz_spec.py CORPUS_DIR [libFuzzer flags]     (or: python fuzz/run.py --target spec)
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harness

FORMATS = (".toml",)
HERE = Path(__file__).resolve().parent
EXAMPLE = """name = "fuzz"
networks = ["efficientnet_lite0", {name = "efficientnet_lite1", runtime = "torch"}]
aggregations = ["majority", "soft"]
combinations = [{network = "efficientnet_lite0", views = 1, render = 0}, {network = 1, views = 0, render = 0}]
[[views]]
azimuth_step = 60
max_polar = 120
[[views]]
layout = "fibonacci"
n_views = 50
[render]
point_size = 2.0
[negatives]
photos = ["photos/"]
models = ["objects/model.obj@y", {name = "other", files = ["objects/model.obj"], up = "z"}]
other_objects = true
[[objects]]
name = "pan"
files = ["objects/model.obj"]
up = "z"
labels = ["frying pan", "n03400231", "all:pan"]
what = "a frying pan"
"""


def study_folder() -> Path:
    folder = _harness.work_dir() / "study"
    if not folder.is_dir():
        (folder / "objects").mkdir(parents=True)
        (folder / "photos").mkdir()
        seed = HERE / "corpus" / "model3d" / "obj_textured"
        if seed.is_file():
            (folder / "objects" / "model.obj").write_bytes(seed.read_bytes()[1:].split(b"\n#@@mtl@@\n")[0])
        texture = HERE / "corpus" / "texture.png"
        if texture.is_file():
            shutil.copy(texture, folder / "photos" / "one.png")
    return folder


def _load(path: Path) -> object:
    from fuzzing import PropertyViolation

    from viewvote.study.spec import Study, StudyFileError, load_study

    try:
        study = load_study(path)
    except StudyFileError as exc:
        lines = str(exc).split("\n")
        if not exc.problems or any(not line.startswith(f"{path}: ") or "\r" in line for line in lines):
            raise PropertyViolation(f"StudyFileError lines that do not name {path.name}: {str(exc)[:300]!r}") from exc
        return None
    if not isinstance(study, Study) or not study.networks or not study.objects or not study.combinations:
        raise PropertyViolation(f"an empty study: {study}")
    study.to_dict()
    for sphere in study.views:
        if not 0 < len(sphere) <= 100_000:
            raise PropertyViolation(f"a view sphere of {len(sphere)} views")
        if (sphere.radius is not None and not math.isfinite(sphere.radius)) or not all(math.isfinite(c) for c in sphere.center):
            raise PropertyViolation(f"a view sphere at radius {sphere.radius} about {sphere.center}")
    return study


def check(data: bytes) -> None:
    """Write ``data[1:]`` as a study file; load it; enforce the property."""
    if not data:
        return
    from fuzzing import run_property, write_input

    _harness.warm_up("spec", check)
    _, content = _harness.pick(data, FORMATS)
    path = write_input(study_folder(), "study.toml", content)
    run_property("load_study", lambda: _load(path), name=None, n_bytes=len(content), guarded=_harness.GUARDED)


def main() -> None:
    _harness.main(
        "spec", check, ["viewvote.study.spec", "viewvote.views", "viewvote.settings", "viewvote.networks.labels", "tomllib"]
    )


if __name__ == "__main__":
    main()
