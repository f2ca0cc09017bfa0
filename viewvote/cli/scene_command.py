"""``viewvote scene``: label every object of a scanned table top or bin (:func:`~viewvote.scene.label.label_scene`)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..scene.label import label_scene
from ..scene.settings import SceneSettings
from ..settings import DEFAULT_NETWORK
from .options import add_quiet_option, add_references_option, add_settings_options, settings_from_args


def cmd_scene(args: argparse.Namespace) -> int:
    settings = settings_from_args(SceneSettings, args)
    vocabulary = tuple(w for w in (args.vocabulary or "").split(",") if w.strip()) or None
    settings = settings.with_changes(networks=tuple(args.network or [DEFAULT_NETWORK]), vocabulary=vocabulary)

    def progress(stage: str, done: int, total: int) -> None:
        if not args.quiet:
            print(f"{stage}: {done}/{total}", file=sys.stderr, flush=True)

    scene = args.scene if len(args.scene) > 1 else args.scene[0]
    result = label_scene(scene, settings, out_dir=args.out, progress=progress, references=args.references)
    print(result.summary())
    print(f"wrote {args.out}/scene.json, scene_labels.ply, scene.png" + (", objects.png" if result.objects else ""))
    return 0


def add_scene_parser(sub: Any) -> None:
    """The ``scene`` sub-command."""
    p = sub.add_parser("scene", help="label every object of a scanned table top or bin (Open3D, extra [reconstruct])")
    p.add_argument(
        "scene", nargs="+", metavar="SCENE", help="a point cloud or mesh of the scene, or several scans (files or a scan folder)"
    )
    p.add_argument("--out", required=True, metavar="DIR", help="write scene.json, scene_labels.ply, scene.png, objects.png here")
    p.add_argument(
        "--network",
        action="append",
        default=None,
        metavar="NAME",
        help=f"network that classifies each object; repeat for an ensemble (default {DEFAULT_NETWORK})",
    )
    p.add_argument(
        "--vocabulary",
        default=None,
        metavar="CLASSES",
        help="the classes that may be in the scene, comma separated ('coffee mug, frying pan'); the votes keep to them",
    )
    add_references_option(p)
    add_settings_options(p, SceneSettings, "scene")
    add_quiet_option(p)
    p.set_defaults(func=cmd_scene)
