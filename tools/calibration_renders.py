"""Render the calibration set of the int8 runtime from models that are in no suite (how it was made).

``viewvote/data/calibration/renders.npz`` and its ``manifest.json`` are written by this script from
Debian's Sweet Home 3D furniture catalogs::

    apt-get install sweethome3d-furniture
    python tools/calibration_renders.py

**Which models.** Every catalog item of :data:`household3d_suite.CATALOGS` that is not a door or
window, was never a household3d candidate (member or not), matches none of the words kept out for
independent checks (:data:`household3d_suite.KEPT_OUT_WORDS`, :data:`KEPT_OUT_BY_MEANING`) in its name, model, category or tags,
and whose file hash differs from every suite member's and every kept-out model's and whose mesh is
no copy of a kept-out one. Of those, every :data:`STRIDE`-th in catalog order is taken (a rule fixed
before any network saw a render) up to :data:`N_MODELS`; the first :data:`N_CALIBRATION` calibrate
the quantization and the rest only validate it, so validation sees models the calibration never saw.

**Which views.** :data:`VIEWS_PER_MODEL` views per model drawn (seeded) from the paper's 420-view
grid, rendered at :data:`SIZE` px with the default render settings (white background, headlight).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import household3d_suite as h3d

from viewvote import Renderer, RenderSettings, ViewSphere, load_model
from viewvote._files import write_json_atomic
from viewvote.model.archive import materialize
from viewvote.model.geometry import mesh_signature
from viewvote.model.model3d import model_sha256
from viewvote.model.sh3f import find_catalog, read_catalog
from viewvote.study.spec import load_study, suite_path

OUT = Path(__file__).resolve().parent.parent / "viewvote" / "data" / "calibration"
N_MODELS = 48
N_CALIBRATION = 32
STRIDE = 7
VIEWS_PER_MODEL = 4
SIZE = 224
SEED = 0
KEPT_OUT_BY_MEANING = re.compile(r"kettle|carton|moka|soccer|teapot", re.IGNORECASE)
"""Kept-out objects whose catalog words do not say what they are: the CC-BY "Espresso kettle" is a
moka pot, the CC-0 milk carton a carton (see the household3d tool's docstring)."""


def suite_hashes() -> set[str]:
    """The model hashes of every object and negative model of both suites."""
    hashes = set()
    for name in ("realscan", "household3d"):
        study = load_study(suite_path(name))
        for model in (*study.objects, *study.negatives.models):
            hashes.add(model_sha256([materialize(f) for f in model.files]))
    return hashes


def main() -> int:
    catalogs = {stem: read_catalog(find_catalog(stem)) for stem in h3d.CATALOGS}
    kept = []
    for stem, model in h3d.KEPT_OUT_MODELS:
        path = materialize(catalogs[stem].member_path(catalogs[stem].item(model)))
        kept.append((model_sha256(path), mesh_signature([path])))
    candidates = {(m.catalog, m.folder) for m in h3d.MEMBERS}
    excluded = suite_hashes() | {digest for digest, _ in kept}
    eligible = []
    for stem in h3d.CATALOGS:
        for item in catalogs[stem].items:
            words = (item.name, item.model, item.category, *item.tags)
            if item.door_or_window or (stem, item.model.split("/")[1]) in candidates:
                continue
            if any(h3d.KEPT_OUT_WORDS.search(w) or KEPT_OUT_BY_MEANING.search(w) for w in words):
                continue
            eligible.append((stem, item))
    chosen, images, owners = [], [], []
    rng = np.random.default_rng(SEED)
    grid = ViewSphere().views()
    with Renderer() as gl:
        for stem, item in eligible[::STRIDE]:
            if len(chosen) == N_MODELS:
                break
            path = materialize(catalogs[stem].member_path(item))
            digest = model_sha256(path)
            signature = mesh_signature([path])
            if digest in excluded or any(signature.is_copy_of(s) for _, s in kept):
                continue
            model = load_model(path, up=item.up)
            views = [grid[i] for i in sorted(rng.choice(len(grid), VIEWS_PER_MODEL, replace=False))]
            (batch,) = gl.iter_batches(model, views, RenderSettings(size=SIZE), batch_size=VIEWS_PER_MODEL)
            images.append(batch.images)
            owners += [len(chosen)] * VIEWS_PER_MODEL
            split = "calibration" if len(chosen) < N_CALIBRATION else "validation"
            chosen.append(
                {"catalog": stem, "model": item.model, "name": item.name, "sha256": digest, "split": split, "up": item.up}
            )
            print(f"{len(chosen):2d} {split:11s} {stem}: {item.name}")
    OUT.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT / "renders.npz", images=np.concatenate(images), model=np.asarray(owners, np.int16))
    write_json_atomic(
        OUT / "manifest.json",
        {
            "made_by": "tools/calibration_renders.py",
            "source": f"Debian {h3d.PACKAGE} {h3d.PACKAGE_VERSION}",
            "size": SIZE,
            "views_per_model": VIEWS_PER_MODEL,
            "seed": SEED,
            "models": chosen,
        },
    )
    print(f"{len(chosen)} models, {len(owners)} renders -> {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
