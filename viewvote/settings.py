"""The one place for viewvote's defaults, choice lists and the small types every stage shares.

Settings dataclasses (:class:`~viewvote.views.ViewSphere`, :class:`~viewvote.render.RenderSettings`,
...) declare each field with :func:`setting`, which keeps the field's help text, units, choices and
bounds beside its default. The CLI (:mod:`viewvote.cli`) builds its options from those fields and
the app (:mod:`viewvote.app.schemas`) its request models, so adding a setting is one change here
or in its dataclass, never a copy in a third place.
"""

from __future__ import annotations

import dataclasses
import operator
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, Literal, TypeVar, get_args, get_type_hints

from .errors import SettingsError

_Settings = TypeVar("_Settings")

UpAxis = Literal["x", "y", "z", "-x", "-y", "-z"]
"""The type of an up axis (the app validates against it)."""

UP_AXES: tuple[UpAxis, ...] = get_args(UpAxis)
"""The axes a model file may call 'up' (turned onto +Z when loading)."""

DEFAULT_UP: UpAxis = "z"
"""The up axis of a model file when none is named."""

DEFAULT_MAX_TEXTURE_MP = 16.8
"""Largest texture (or photo) a model may have when loaded, megapixels (:class:`viewvote.model.image_limits.ImageLimits`):
just above 4096 x 4096 (16.78 MP), the largest texture of the bundled example and of both suites (seven of
realscan's textures) and the largest side the renderer keeps, so the default changes no suite model."""


class OversizeAction:
    """What a texture or photo over the limit gets (:data:`OVERSIZE_ACTIONS`), for code that compares or chooses one."""

    DOWNSCALE: Final = "downscale"
    REFUSE: Final = "refuse"


OVERSIZE_ACTIONS = (OversizeAction.DOWNSCALE, OversizeAction.REFUSE)
"""What a texture or photo over the limit gets: downscaled to fit with a warning, or refused with an error."""

DEFAULT_OVERSIZE = OversizeAction.DOWNSCALE
"""The CLI's and the studies' choice of :data:`OVERSIZE_ACTIONS` (the app refuses: :data:`OversizeAction.REFUSE`)."""


class LayoutName:
    """The names of the view-sphere layouts (:data:`LAYOUTS`), for code that compares or chooses one."""

    GRID: Final = "grid"
    FIBONACCI: Final = "fibonacci"


LAYOUTS = (LayoutName.GRID, LayoutName.FIBONACCI)
"""View-sphere layouts: the paper's azimuth x polar grid, or an even Fibonacci lattice."""

PROJECTIONS = ("perspective", "orthographic")
"""Camera projections (``glFrustum`` and ``glOrtho``)."""

LIGHTS = ("headlight", "above")
"""A light following the camera (the paper's recommendation) or one from above (+Z)."""


class RuntimeName:
    """The names of the inference runtimes (:data:`RUNTIMES`), for code that compares or chooses one."""

    AUTO: Final = "auto"
    TORCH: Final = "torch"
    ONNX: Final = "onnx"
    OPENVINO: Final = "openvino"
    OPENVINO_BF16: Final = "openvino-bf16"
    OPENVINO_INT8: Final = "openvino-int8"


RUNTIMES = (
    RuntimeName.AUTO,
    RuntimeName.TORCH,
    RuntimeName.ONNX,
    RuntimeName.OPENVINO,
    RuntimeName.OPENVINO_BF16,
    RuntimeName.OPENVINO_INT8,
)
"""Inference runtimes; ``auto`` measures the installed ones once and keeps the fastest."""

REDUCED_PRECISION_RUNTIMES = (RuntimeName.OPENVINO_BF16, RuntimeName.OPENVINO_INT8)
"""Runtimes that change some views' answers (bf16 arithmetic, int8 quantization): never picked by
``auto``, and their results are cached apart from the fp32 ones."""

NETWORK_KINDS = ("classifier", "detector", "zero-shot")
"""What a network does: label an image, find objects in it, or match it to text prompts."""

DEFAULT_RUNTIME = RuntimeName.AUTO
"""The runtime used when none is named: the fastest installed fp32 one, measured once per network and machine."""

DEFAULT_NETWORK = "efficientnet_lite0"
"""The network used when none is named (real weights that install offline)."""


class AggregationName:
    """The names of the aggregations (the keys of :data:`viewvote.aggregate.votes.AGGREGATIONS`, which defines them)."""

    MAJORITY: Final = "majority"
    SOFT: Final = "soft"
    LOG: Final = "log"
    AREA: Final = "area"
    AREA_MAJORITY: Final = "area_majority"
    ENTROPY: Final = "entropy"
    CONFIDENT: Final = "confident"
    HIERARCHY: Final = "hierarchy"


DEFAULT_AGGREGATION = AggregationName.AREA
"""The aggregation whose answer is an object's ``label`` (a key of :data:`viewvote.aggregate.AGGREGATIONS`);
chosen from the realscan suite's measurement (README, "Which answer is the default")."""

DEFAULT_STORE = "viewvote.db"
"""The result store's file name (SQLite), in the current folder unless a path is given."""

DEFAULT_FILL = 0.9
"""Share of the frame the model's bounding sphere spans (``RenderSettings.fill``)."""

DEFAULT_IMAGE_SIZE = 224
"""Image side (pixels) when no network sets one, e.g. when rendering alone."""

DEFAULT_BATCH_SIZE = 32
"""Views per render batch and forward pass."""

DEFAULT_PREFETCH = 2
"""Rendered batches that may wait for inference while the next one renders (0: no overlap)."""

DEFAULT_RENDER_BATCH = 64
"""Views per batch when rendering alone (no network to feed)."""

DEFAULT_GRID_STEP = 0.04
"""Threshold step of the evaluation's plots (the paper's grid 0, 0.04, ..., 1)."""

DEFAULT_BOOTSTRAP = 1000
"""Bootstrap replicates of an evaluation's confidence intervals."""

DEFAULT_HOST = "127.0.0.1"
"""The app's bind address: loopback, so that only this machine reaches it."""

DEFAULT_PORT = 8000
"""The app's TCP port."""

OMP_WAIT_POLICY = "PASSIVE"
"""The OpenMP wait policy of viewvote's own processes (see :func:`use_passive_openmp`)."""

ProgressCallback = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: called as work advances; ``stage`` names it ('render', ...)."""

ONE_TIME_STAGE = " (once)"
"""The end of the progress stages of one-time work (preparing a network for a runtime): ``(stage, 0, 1)``
when it starts, ``(stage, 1, 1)`` when it is done; the CLI prints them as lines."""


@dataclass(frozen=True)
class Option:
    """How a settings field is presented to users (CLI option, app request field).

    Attributes
    ----------
    help : str
        One line for ``--help`` and the app's schema; the default is appended by the CLI.
    metavar : str or None
        Placeholder in ``--help`` (e.g. ``'DEG'``, ``'PX'``).
    choices : tuple of str or None
        Allowed values.
    ge, gt, le, lt : float or None
        Bounds (inclusive ``ge``/``le``, exclusive ``gt``/``lt``) for the app's validation.
    flag : str or None
        CLI option name when it differs from ``--field-name``.
    cli, app : bool
        Whether the CLI / the app expose the field.
    """

    help: str = ""
    metavar: str | None = None
    choices: tuple[str, ...] | None = None
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    flag: str | None = None
    cli: bool = True
    app: bool = True


def setting(default: Any, help: str = "", **option: Any) -> Any:
    """A dataclass field with a default and its :class:`Option` (``dataclasses.field`` metadata).

    Parameters
    ----------
    default : object
        The field's default (immutable values only; tuples for sequences).
    help : str
        One line describing the field, with its unit.
    **option
        Further :class:`Option` attributes (``metavar``, ``choices``, ``ge``, ``gt``, ``le``,
        ``lt``, ``flag``, ``cli``, ``app``).

    Returns
    -------
    dataclasses.Field
    """
    return dataclasses.field(default=default, metadata={"option": Option(help=help, **option)})


def option_of(f: dataclasses.Field[Any]) -> Option:
    """The :class:`Option` of a dataclass field (an empty one where the field has none)."""
    opt = f.metadata.get("option")
    return opt if isinstance(opt, Option) else Option()


def settings_fields(cls: type, *, surface: str) -> list[dataclasses.Field[Any]]:
    """The fields of settings dataclass ``cls`` that ``surface`` (``'cli'`` or ``'app'``) exposes."""
    if surface not in ("cli", "app"):
        raise SettingsError(f"surface must be 'cli' or 'app', got {surface!r}")
    return [f for f in dataclasses.fields(cls) if getattr(option_of(f), surface)]


def replace_fields(settings: _Settings, **changes: Any) -> _Settings:
    """A copy of the settings dataclass ``settings`` with some fields changed (unknown names raise :class:`SettingsError`)."""
    names = {f.name for f in dataclasses.fields(settings)}  # type: ignore[arg-type]
    unknown = sorted(set(changes) - names)
    if unknown:
        raise SettingsError(f"unknown {type(settings).__name__} field(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
    return dataclasses.replace(settings, **changes)  # type: ignore[type-var]


def use_passive_openmp() -> None:
    """Let OpenMP threads sleep rather than spin while they wait (unless ``OMP_WAIT_POLICY`` is set).

    torch's OpenMP threads spin-wait by default; on a busy machine that made inference up to 20x
    slower. The policy is read when torch is first imported, so this must run before that. The
    ``viewvote`` command and the app's job worker call it for their own processes; importing
    :mod:`viewvote` does not, so a library user decides for their process (set
    ``OMP_WAIT_POLICY=PASSIVE`` in the environment, or call this before importing torch).
    """
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)


def as_floats(obj: Any) -> None:
    """Make the integers given to the float fields of frozen settings dataclass ``obj`` floats (tuple items too).

    ``ViewSphere(azimuth_step=60)``, ``--azimuth-step 60`` and ``azimuth_step = 60`` in a study file
    are one setting, and must give one result store key (whose JSON tells 60 from 60.0).
    """
    for name, hint in get_type_hints(type(obj)).items():
        kinds = [hint, *get_args(hint), *(a for h in get_args(hint) for a in get_args(h))]
        if float not in kinds:
            continue
        value = getattr(obj, name)
        if isinstance(value, int) and not isinstance(value, bool):
            object.__setattr__(obj, name, float(value))
        elif isinstance(value, tuple):
            object.__setattr__(obj, name, tuple(float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value))


def check_options(obj: Any) -> None:
    """Check every field of settings dataclass ``obj`` against its :class:`Option`'s choices and bounds.

    None values are skipped (they mean "not given"); the bounds of a tuple field hold for each of
    its items. Raises :class:`SettingsError` naming the first field out of bounds and the bound.
    """
    for f in dataclasses.fields(obj):
        opt, value = option_of(f), getattr(obj, f.name)
        if value is None:
            continue
        name = f"{type(obj).__name__}.{f.name}"
        if opt.choices is not None and value not in opt.choices:
            raise SettingsError(f"{name} must be one of {', '.join(opt.choices)}, got {value!r}")
        for bound, holds, sign in (
            (opt.ge, operator.ge, ">="),
            (opt.gt, operator.gt, ">"),
            (opt.le, operator.le, "<="),
            (opt.lt, operator.lt, "<"),
        ):
            items = value if isinstance(value, tuple) else (value,)
            if bound is not None and not all(holds(v, bound) for v in items):
                raise SettingsError(f"{name} must be {sign} {bound:g}, got {value!r}")
