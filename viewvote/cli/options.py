"""The options the ``viewvote`` commands share: derived from the settings dataclasses, and the progress bar.

The options of the view sphere, the rendering and the scan simulation are derived from the
settings dataclasses (:class:`~viewvote.views.ViewSphere`, :class:`~viewvote.render.RenderSettings`,
:class:`~viewvote.scans.simulate.ScanSettings`): one option per field that the field's
:func:`viewvote.settings.setting` exposes to the CLI, with its default, help, choices and metavar.
"""

from __future__ import annotations

import argparse
import sys
import time
import types
import typing
from typing import Any, TypeVar

from ..errors import SettingsError, ViewvoteError
from ..model.image_limits import DEFAULT_LIMITS, ImageLimits
from ..model.model3d import load_model
from ..model.pointcloud import DEFAULT_MAX_POINTS
from ..networks.choice import NetworkChoice
from ..reconstruct.seen import DEFAULT_SEEN_MARGIN, find_seen, seen_note, seen_sphere
from ..references.library import BUNDLED
from ..render import RenderSettings
from ..settings import (
    DEFAULT_NETWORK,
    DEFAULT_RUNTIME,
    DEFAULT_STORE,
    DEFAULT_UP,
    ONE_TIME_STAGE,
    RUNTIMES,
    UP_AXES,
    option_of,
    settings_fields,
)
from ..views import ViewSphere

PROG = "viewvote"
S = TypeVar("S")
_COUNTS = {2: "two", 3: "three", 4: "four"}


# -- options derived from the settings dataclasses ---------------------------------------------------


def _value_type(hint: Any) -> Any:
    """``int | None`` -> int, ``tuple[int, int]`` -> tuple, ``str`` -> str."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return typing.get_origin(hint) or hint


def _text(value: object) -> str:
    """A default as ``--help`` and the options write it: 6.0 -> '6', (255, 255, 255) -> '255,255,255'."""
    if isinstance(value, tuple):
        return ",".join(_text(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def help_text(text: str, default: object) -> str:
    """The help line with the default appended (None and flags have no default to show)."""
    if default is None or isinstance(default, bool):
        return text
    return f"{text} (default {_text(default)})" if text else f"default {_text(default)}"


def option_flag(f: Any) -> str:
    """``--field-name``, ``--no-field-name`` for a switch that is on by default, or the field's ``flag``."""
    name = f.name.replace("_", "-")
    return option_of(f).flag or (f"--no-{name}" if f.default is True else f"--{name}")


def add_settings_options(p: argparse.ArgumentParser, cls: type, title: str) -> None:
    """An option group with one option per field of settings dataclass ``cls`` that the CLI exposes.

    The option is ``--field-name`` (or the field's ``flag``); bool fields are switches (a True
    default gives a ``--no-...`` flag that turns it off); ``X | None`` fields take an X with
    default None; tuple fields take comma-separated text such as ``255,255,255``.
    """
    group = p.add_argument_group(title)
    hints = typing.get_type_hints(cls)
    for f in settings_fields(cls, surface="cli"):
        opt, kind = option_of(f), _value_type(hints[f.name])
        if kind is bool:
            group.add_argument(option_flag(f), dest=f.name, action="store_false" if f.default else "store_true", help=opt.help)
        elif kind is tuple:
            _tuple_items(f, hints[f.name])
            group.add_argument(
                option_flag(f), dest=f.name, default=_text(f.default), metavar=opt.metavar, help=help_text(opt.help, f.default)
            )
        else:
            metavar = opt.metavar or (None if opt.choices else option_flag(f).lstrip("-").replace("-", "_").upper())
            group.add_argument(
                option_flag(f),
                dest=f.name,
                type=kind,
                default=f.default,
                choices=opt.choices,
                metavar=metavar,
                help=help_text(opt.help, f.default),
            )


def _tuple_items(f: Any, hint: Any) -> tuple[type, ...]:
    """The item types of a fixed-size tuple field (``tuple[int, int, int]``); other shapes are not CLI options."""
    items = typing.get_args(hint)
    if typing.get_origin(hint) is not tuple or not items or Ellipsis in items:
        raise SettingsError(f"setting {f.name}: the CLI takes fixed-size tuples such as tuple[int, int, int], not {hint}")
    return items


def _parse_tuple(f: Any, hint: Any, text: str) -> tuple[Any, ...]:
    """``'255,255,255'`` -> (255, 255, 255) for a tuple field, or a one-line error naming the option."""
    items, opt = _tuple_items(f, hint), option_of(f)
    n, item = len(items), items[0]
    parts = text.split(",")
    try:
        values = tuple(t(v) for t, v in zip(items, parts, strict=True))
    except ValueError:  # a word that is not a number, or not n of them
        values = ()
    bounds = (opt.ge, opt.le)
    if len(values) != n or (None not in bounds and not all(bounds[0] <= v <= bounds[1] for v in values)):
        span = f" {_text(opt.ge)}..{_text(opt.le)}" if None not in bounds else ""
        what = "integers" if item is int else "numbers"
        raise ViewvoteError(f"{option_flag(f)} {text!r}: expected {_COUNTS.get(n, n)} {what}{span} such as {_text(f.default)}")
    return values


def settings_from_args(cls: type[S], args: argparse.Namespace) -> S:
    """An instance of settings dataclass ``cls`` from the options :func:`add_settings_options` added."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in settings_fields(cls, surface="cli"):
        value = getattr(args, f.name)
        values[f.name] = _parse_tuple(f, hints[f.name], value) if _value_type(hints[f.name]) is tuple else value
    return cls(**values)


def add_model_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that loads, views and renders a model."""
    p.add_argument("model", nargs="+", metavar="MODEL", help="3D model file; several files are parts of one model")
    group = p.add_argument_group("model")
    group.add_argument("--up", default=DEFAULT_UP, choices=UP_AXES, help=help_text("the file's up axis", DEFAULT_UP))
    group.add_argument(
        "--max-points",
        type=int,
        default=DEFAULT_MAX_POINTS,
        help=help_text("voxel-downsample larger point clouds", DEFAULT_MAX_POINTS),
    )
    group.add_argument(
        "--package-path",
        action="append",
        default=[],
        metavar="DIR",
        help="folder that a URDF's package://NAME/... mesh URIs resolve against (repeatable; after $ROS_PACKAGE_PATH)",
    )
    add_settings_options(p, ViewSphere, "view sphere")
    add_settings_options(p, RenderSettings, "rendering")


def add_texture_options(p: argparse.ArgumentParser) -> None:
    """``--max-texture-mp`` and ``--oversize-textures``: the texture limit (:class:`~viewvote.model.image_limits.ImageLimits`)."""
    add_settings_options(p, ImageLimits, "textures")


def texture_limits(args: argparse.Namespace) -> ImageLimits:
    """The texture limit the options give (the defaults for a command without them)."""
    return settings_from_args(ImageLimits, args) if hasattr(args, "max_texture_mp") else DEFAULT_LIMITS


def add_store_option(p: argparse.ArgumentParser, help: str = "result store", default: str | None = DEFAULT_STORE) -> None:
    p.add_argument("--store", default=default, metavar="PATH", help=help_text(help, default))


def add_runtime_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--runtime",
        default=DEFAULT_RUNTIME,
        choices=RUNTIMES,
        help=help_text("inference runtime; auto: the fastest one here, measured once", DEFAULT_RUNTIME),
    )


def network_choices(args: argparse.Namespace) -> list[NetworkChoice]:
    """The ``--network`` option(s) with ``--weights`` (when the command has it) and ``--runtime``, as choices."""
    names = args.network if isinstance(args.network, list) else [args.network]
    weights = getattr(args, "weights", None)
    return [NetworkChoice.of(name, weights, args.runtime) for name in names or [DEFAULT_NETWORK]]


def add_quiet_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")


def model_from_args(args: argparse.Namespace) -> Any:
    limits = texture_limits(args)
    return load_model(
        args.model,
        up=args.up,
        max_points=args.max_points,
        max_texture_mp=limits.max_texture_mp,
        oversize=limits.oversize,
        package_paths=args.package_path,
    )


def sphere_from_args(args: argparse.Namespace) -> ViewSphere:
    return settings_from_args(ViewSphere, args)


def view_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keywords every command that views a model passes on: ``views``, ``render`` and ``up``."""
    return {"views": sphere_from_args(args), "render": render_settings_from_args(args), "up": args.up}


def render_settings_from_args(args: argparse.Namespace) -> RenderSettings:
    return settings_from_args(RenderSettings, args)


def add_seen_options(p: argparse.ArgumentParser) -> None:
    """``--all-views`` and ``--seen-margin``: how ``classify`` uses a reconstruction's ``<model>.seen.json``."""
    p.add_argument(
        "--all-views",
        action="store_true",
        help="classify from the whole sphere even when a MODEL.seen.json beside a reconstructed model records that its "
        "scans saw it from some directions only (default: only the views the scans support)",
    )
    p.add_argument(
        "--seen-margin",
        type=float,
        default=DEFAULT_SEEN_MARGIN,
        metavar="DEG",
        help=help_text("degrees beyond the polar range that the scans support", DEFAULT_SEEN_MARGIN),
    )


def seen_views(args: argparse.Namespace, sphere: ViewSphere) -> ViewSphere:
    """``sphere`` restricted to the views a one-file model's ``<stem>.seen.json`` supports, with a note on stderr.

    Without such a record, with ``--all-views``, or with an ``--up`` other than the record's, ``sphere`` itself.
    """
    found = None if args.all_views else find_seen(args.model)
    if found is None:
        return sphere
    path, record = found
    if args.up != record.up:
        print(f"{PROG}: note: {path} not used: it was recorded for --up {record.up}, not --up {args.up}", file=sys.stderr)
        return sphere
    restricted = seen_sphere(record, sphere, args.seen_margin)
    print(f"{PROG}: note: {seen_note(path, record, sphere, restricted, args.seen_margin)}", file=sys.stderr)
    return restricted


class Progress:
    """A tqdm bar per stage, written to stderr; silent with --quiet."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.bars: dict[str, Any] = {}
        self.started: dict[str, float] = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage.endswith(ONE_TIME_STAGE):  # a one-time preparation: a line before and after, even with --quiet
            if done == 0:
                self.started[stage] = time.perf_counter()
                print(f"{stage} ...", file=sys.stderr, flush=True)
            else:
                seconds = time.perf_counter() - self.started.pop(stage, time.perf_counter())
                print(f"{stage}: done in {seconds:.1f} s", file=sys.stderr, flush=True)
            return
        if self.quiet:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(total=total, desc=stage, unit="view", file=sys.stderr, leave=True)
        bar.update(done - bar.n)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def add_references_option(parser: argparse.ArgumentParser) -> None:
    """``--references LIB``: a reference library file, or ``bundled`` (:mod:`viewvote.references`)."""
    parser.add_argument(
        "--references",
        default=None,
        metavar="LIB",
        help=f"recognise by example: a reference library (TOML) or '{BUNDLED}' (household3d and realscan categories); "
        "the label becomes the library's answer, 'unknown' below its calibrated threshold",
    )
