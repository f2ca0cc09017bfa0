"""Fuzz the Sweet Home 3D catalog reader and archive members: ``read_catalog``, then ``materialize`` and ``load_model``.

The first byte picks what the rest is: ``.sh3f`` (a catalog archive) or ``.properties`` (the text of a
``PluginFurnitureCatalog.properties``, zipped here as a catalog with the model files of the seed
catalog). The catalog is read; when it reads, the models of its first two items are extracted into
a private cache under small :class:`~viewvote.model.archive.ArchiveLimits` and loaded.
Property: a catalog whose items name a model and an up axis, models that load valid, or a
one-line :class:`~viewvote.errors.ViewvoteError`; never another exception, a hang or a blow-up.

    python fuzz/fuzz_sh3f.py CORPUS_DIR [libFuzzer flags]     (or: python fuzz/run.py --target sh3f)
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harness

FORMATS = (".sh3f", ".properties")
MODELS = Path(__file__).resolve().parent / "corpus" / "sh3f" / "catalog_two_items"
"""The seed catalog whose model files a ``.properties`` input is zipped with."""


@contextlib.contextmanager
def private_cache(folder: Path) -> Iterator[None]:
    """``VIEWVOTE_CACHE`` pointed at ``folder`` for the body (the extracted members go there, nowhere else)."""
    before = os.environ.get("VIEWVOTE_CACHE")
    os.environ["VIEWVOTE_CACHE"] = str(folder)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("VIEWVOTE_CACHE", None)
        else:
            os.environ["VIEWVOTE_CACHE"] = before


def _as_catalog(text: bytes) -> bytes:
    """A catalog archive of the seed catalog's model files and ``text`` as its properties file."""
    from viewvote.model.sh3f import CATALOG_FILE

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as out:
        out.writestr(CATALOG_FILE, text)
        if MODELS.is_file():
            with zipfile.ZipFile(io.BytesIO(MODELS.read_bytes()[1:])) as seed:
                for info in seed.infolist():
                    if info.filename != CATALOG_FILE:
                        out.writestr(info, seed.read(info))
    return buf.getvalue()


def _read(path: Path) -> int:
    """Read the catalog and load the models of its first two items; the number of models loaded."""
    from fuzzing import PropertyViolation, check_model

    from viewvote.model.archive import ArchiveLimits, materialize
    from viewvote.model.model3d import load_model
    from viewvote.model.sh3f import read_catalog
    from viewvote.settings import UP_AXES

    catalog = read_catalog(path)
    loaded = 0
    for item in catalog.items[:2]:
        if not item.model or item.up not in UP_AXES or item.model.startswith("/"):
            raise PropertyViolation(f"item #{item.index}: model {item.model!r}, up {item.up!r}")
        member = materialize(catalog.member_path(item), ArchiveLimits(max_files=64, max_bytes=16 << 20))
        cache = Path(os.environ["VIEWVOTE_CACHE"]).resolve()
        if not member.resolve().is_relative_to(cache):
            raise PropertyViolation(f"{member} is outside the cache {cache}")
        check_model(load_model(member, up=item.up))
        loaded += 1
    return loaded


def check(data: bytes) -> None:
    """Read ``data[1:]`` as a catalog (or as its properties text); enforce the property."""
    if not data:
        return
    from fuzzing import run_property, write_input

    _harness.warm_up("sh3f", check)
    suffix, content = _harness.pick(data, FORMATS)
    folder = _harness.fresh_folder("sh3f")
    path = write_input(folder, "catalog.sh3f", _as_catalog(content) if suffix == ".properties" else content)
    with private_cache(folder / "cache"):
        run_property("read_catalog", lambda: _read(path), name=None, n_bytes=len(content) + (16 << 20), guarded=_harness.GUARDED)


def main() -> None:
    _harness.main("sh3f", check, ["viewvote.model.sh3f", "viewvote.model.archive", "zipfile"])


if __name__ == "__main__":
    main()
