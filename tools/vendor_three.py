"""Vendor three.js from the npm registry into ``viewvote/app/static/vendor/three`` (a build step).

The app must work offline and without a CDN, so the few three.js modules the page imports are
copied into the package::

    python tools/vendor_three.py           # npm pack three@THREE_VERSION, copy, rewrite imports

The addons import the bare specifier ``'three'``; an import map would need an inline script,
which the app's Content-Security-Policy forbids, so those imports are rewritten to relative
paths when copying. The MIT licence of three.js is copied beside the files.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

THREE_VERSION = "0.187.0"
DEST = Path(__file__).resolve().parent.parent / "viewvote" / "app" / "static" / "vendor" / "three"

# (file inside the npm package, destination relative to DEST)
FILES = (
    ("LICENSE", "LICENSE"),
    ("build/three.module.js", "three.module.js"),
    ("build/three.core.js", "three.core.js"),
    ("examples/jsm/controls/OrbitControls.js", "addons/controls/OrbitControls.js"),
    ("examples/jsm/loaders/GLTFLoader.js", "addons/loaders/GLTFLoader.js"),
    ("examples/jsm/utils/BufferGeometryUtils.js", "addons/utils/BufferGeometryUtils.js"),
    ("examples/jsm/utils/SkeletonUtils.js", "addons/utils/SkeletonUtils.js"),
)

_BARE_THREE = re.compile(r"""from\s+(['"])three\1""")


def rewrite_imports(text: str, relative_to_root: str) -> str:
    """Replace ``from 'three'`` by ``from '<relative_to_root>three.module.js'``."""
    return _BARE_THREE.sub(f"from '{relative_to_root}three.module.js'", text)


def _unpack(tarball: Path, into: Path) -> Path:
    with tarfile.open(tarball) as tar:
        tar.extractall(into, filter="data")
    return into / "package"


def vendor(version: str = THREE_VERSION, dest: Path = DEST) -> list[Path]:
    """Download three@``version`` with ``npm pack`` and copy :data:`FILES` into ``dest``."""
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(["npm", "pack", f"three@{version}", "--silent"], cwd=tmp, check=True, stdout=subprocess.DEVNULL)
        package = _unpack(next(Path(tmp).glob("three-*.tgz")), Path(tmp))
        for source, target in FILES:
            out = dest / target
            out.parent.mkdir(parents=True, exist_ok=True)
            if target.endswith(".js"):
                depth = target.count("/")
                text = rewrite_imports((package / source).read_text(encoding="utf-8"), "../" * depth or "./")
                out.write_text(text, encoding="utf-8")
            else:
                shutil.copyfile(package / source, out)
            written.append(out)
    (dest / "VERSION").write_text(f"three@{version} (npm registry)\n", encoding="utf-8")
    return [*written, dest / "VERSION"]


if __name__ == "__main__":
    for path in vendor(sys.argv[1] if len(sys.argv) > 1 else THREE_VERSION):
        print(path)
