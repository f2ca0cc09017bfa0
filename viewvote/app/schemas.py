"""The app's request models and limits.

:data:`ViewParams`, :data:`RenderParams` and :data:`SceneParams` are derived from the settings dataclasses
(:class:`~viewvote.views.ViewSphere`, :class:`~viewvote.render.RenderSettings`,
:class:`~viewvote.scene.SceneSettings`): one field per
dataclass field that its :func:`viewvote.settings.setting` exposes to the app, with the same
name, default, description, choices (``Literal``) and bounds, so that a new setting reaches the
app's API without a copy here. Every model forbids unknown fields.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model

from ..model.pointcloud import DEFAULT_MAX_POINTS
from ..render import RenderSettings
from ..scene.settings import SceneSettings
from ..settings import DEFAULT_NETWORK, DEFAULT_UP, LayoutName, UpAxis, option_of, settings_fields
from ..views import ViewSphere
from .uploads import UploadError, UploadLimits


@dataclass(frozen=True)
class AppLimits:
    """Bounds on uploads and jobs (all configurable through :func:`create_app`).

    Attributes
    ----------
    upload : UploadLimits
        Body size, zip entries and inflated size, compression ratio, negative images.
    max_views : int
        Most views of one job's view sphere.
    max_image_size : int
        Largest render size, pixels.
    max_networks : int
        Most networks in one job.
    max_pending_jobs : int
        Most jobs waiting at once.
    max_preview_views : int
        Most views a live preview renders.
    max_bootstrap : int
        Most bootstrap replicates per network.
    max_json_bytes : int
        Largest body of a request that is not an upload (JSON): refused with 413 from its
        ``Content-Length`` before it is read, or as soon as a streamed body passes it.
    body_read_timeout_s : float
        Longest wait for the next chunk of a request body (a stalled or slow-loris upload gets
        408 and its partial file is removed).
    max_concurrent_uploads : int
        Most uploads received or processed at once; one more is answered 503 at once.
    header_timeout_s : float
        Longest time a connection may take to send a request's headers, counted from when it
        opens or from the first byte of a request on a kept-alive connection (the server closes it).
    keep_alive_s : int
        How long an idle kept-alive connection stays open (uvicorn's ``timeout_keep_alive``).
        Above the idle times of browsers' and HTTP libraries' connection pools that expire idle
        connections (Firefox 115 s is the longest common one; Chrome and curl's defaults are
        shorter), so that a client does not send a request on a connection the server is closing
        at that moment. A client that keeps idle connections longer (Python ``requests`` keeps
        them for ever) retries a request whose reused connection was closed: urllib3 does so for
        idempotent requests; for a POST the client must (the request was not received).
    max_connections : int
        Most open connections (uvicorn's ``limit_concurrency``; beyond it 503).
    max_journal_jobs : int
        Finished jobs kept in the job journal (and in memory).
    max_scene_points : int
        Most points of a scene job (its ``max_points`` and ``mesh_points``; larger scenes are
        voxel-downsampled to ``max_points`` first).
    max_scene_objects : int
        Most objects one scene job classifies (more: it fails after the segmentation).
    max_scene_points_shown : int
        Most points stored for a scene result's 3D view (``points.bin``, binary; the page asks
        for about one per pixel of its canvas, the first of a seeded order that keeps every
        object: :mod:`viewvote.app.scenes`).
    max_ransac_iterations : int
        Most RANSAC iterations per plane fit of a scene job.
    max_vocabulary : int
        Most words of a scene job's vocabulary.
    """

    upload: UploadLimits = field(default_factory=UploadLimits)
    max_views: int = 5000
    max_image_size: int = 1024
    max_networks: int = 8
    max_pending_jobs: int = 16
    max_preview_views: int = 12
    max_bootstrap: int = 2000
    max_json_bytes: int = 1024 * 1024
    body_read_timeout_s: float = 30.0
    max_concurrent_uploads: int = 4
    header_timeout_s: float = 10.0
    keep_alive_s: int = 120
    max_connections: int = 100
    max_journal_jobs: int = 200
    max_scene_points: int = DEFAULT_MAX_POINTS
    max_scene_objects: int = 64
    max_scene_points_shown: int = 200_000
    max_ransac_iterations: int = 100_000
    max_vocabulary: int = 1000


# -- request models derived from the settings dataclasses ----------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def settings_model(cls: type, base: type[_Strict], doc: str) -> Any:
    """A pydantic model (named ``base`` without its underscore) with the app's fields of settings dataclass ``cls``.

    Parameters
    ----------
    cls : dataclass type
        Fields declared with :func:`viewvote.settings.setting`; those with ``app=False`` are left out.
    base : type
        The model's base class (its methods, e.g. the conversion back to ``cls``).
    doc : str
        The model's docstring (its description in the OpenAPI schema).

    Returns
    -------
    type of BaseModel
        One field per app field: the dataclass field's type (``Literal`` of its ``choices``),
        default, ``description`` (its help) and bounds (``ge``, ``gt``, ``le``, ``lt``).
    """
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {}
    for f in settings_fields(cls, surface="app"):
        opt = option_of(f)
        annotation = Literal.__getitem__(opt.choices) if opt.choices else hints[f.name]  # Literal[...] of a run-time tuple
        fields[f.name] = (annotation, Field(f.default, ge=opt.ge, gt=opt.gt, le=opt.le, lt=opt.lt, description=opt.help or None))
    return create_model(base.__name__.lstrip("_"), __base__=base, __doc__=doc, __module__=__name__, **fields)


def _check_grid(azimuth_step: float, polar_step: float, min_polar: float, max_polar: float, max_views: int) -> None:
    """Refuse (422) a grid of far more than ``max_views`` views, told from its steps before any angle is listed.

    A step of 1e-300 degrees would otherwise list more angles than memory holds.
    """
    span = max(0.0, max_polar - min_polar)
    estimate = (360.0 / azimuth_step) * (span / polar_step + 1)
    if not math.isfinite(estimate) or estimate > 2 * max_views + 720:
        raise UploadError(f"about {estimate:.3g} views are too many (limit {max_views}); use larger steps", 422)


def _check_views(sphere: ViewSphere, max_views: int) -> ViewSphere:
    if len(sphere) > max_views:
        raise UploadError(f"{len(sphere)} views are too many (limit {max_views}); use larger steps", 422)
    return sphere


class _ViewParams(_Strict):
    def sphere(self, max_views: int) -> ViewSphere:
        """The :class:`~viewvote.views.ViewSphere` of these fields (the others keep their defaults).

        Raises
        ------
        UploadError
            More than ``max_views`` views (422), told from the steps before any angle is listed.
        """
        values = self.model_dump()
        if values.get("layout", LayoutName.GRID) == LayoutName.GRID:
            _check_grid(values["azimuth_step"], values["polar_step"], values["min_polar"], values["max_polar"], max_views)
        return _check_views(ViewSphere(**values), max_views)


class _RenderParams(_Strict):
    def settings(self, max_size: int) -> RenderSettings:
        """The :class:`~viewvote.render.RenderSettings` of these fields (the others keep their defaults).

        Raises
        ------
        UploadError
            ``size`` above ``max_size`` pixels (422).
        """
        values = self.model_dump()
        if values["size"] is not None and values["size"] > max_size:
            raise UploadError(f"image size {values['size']} is above the limit of {max_size} pixels", 422)
        return RenderSettings(**values)


class _SceneParams(_Strict):
    def settings(self, limits: AppLimits) -> SceneSettings:
        """The :class:`~viewvote.scene.SceneSettings` of these fields, within ``limits``.

        Raises
        ------
        UploadError
            422 for more points, views per object, pixels, networks, RANSAC iterations or
            vocabulary words than ``limits`` allow.
        SettingsError
            Fields that the settings refuse together (no network, an empty vocabulary).
        """
        values = self.model_dump()
        for name in ("max_points", "mesh_points"):
            if values[name] > limits.max_scene_points:
                raise UploadError(f"{name} {values[name]} is above the limit of {limits.max_scene_points} points", 422)
        if values["size"] is not None and values["size"] > limits.max_image_size:
            raise UploadError(f"image size {values['size']} is above the limit of {limits.max_image_size} pixels", 422)
        if values["ransac_iterations"] > limits.max_ransac_iterations:
            raise UploadError(f"ransac_iterations is above the limit of {limits.max_ransac_iterations}", 422)
        networks = list(dict.fromkeys(values["networks"]))
        if len(networks) > limits.max_networks:
            raise UploadError(f"{len(networks)} networks are too many for one job (limit {limits.max_networks})", 422)
        if values["vocabulary"] is not None and len(values["vocabulary"]) > limits.max_vocabulary:
            raise UploadError(f"the vocabulary has more than {limits.max_vocabulary} words", 422)
        _check_grid(values["azimuth_step"], values["polar_step"], 0.0, values["max_polar"], limits.max_views)
        settings = SceneSettings(**{**values, "networks": tuple(networks)})
        _check_views(settings.view_sphere(), limits.max_views)
        return settings


if TYPE_CHECKING:  # mypy sees the base classes; the fields are made at run time from the dataclasses
    ViewParams = _ViewParams
    RenderParams = _RenderParams
    SceneParams = _SceneParams
else:
    ViewParams = settings_model(ViewSphere, _ViewParams, "The view sphere (see :class:`viewvote.ViewSphere`).")
    RenderParams = settings_model(
        RenderSettings,
        _RenderParams,
        "How views are rendered (see :class:`viewvote.RenderSettings`); ``size`` None = the network's input size.",
    )
    SceneParams = settings_model(
        SceneSettings, _SceneParams, "How a scene is labelled (see :class:`viewvote.scene.SceneSettings`)."
    )


# -- the app's own requests ------------------------------------------------------------------------


class PreviewRequest(_Strict):
    model: str = Field(max_length=64)
    up: UpAxis = DEFAULT_UP
    views: ViewParams = Field(default_factory=ViewParams)
    render: RenderParams = Field(default_factory=RenderParams)
    count: int = Field(6, ge=0, le=64)


class ViewsRequest(_Strict):
    views: ViewParams = Field(default_factory=ViewParams)


class NegativeModelParam(_Strict):
    model: str = Field(max_length=64)
    up: UpAxis = DEFAULT_UP


class JobRequest(_Strict):
    """A classification (no negatives) or an evaluation (with negatives) of one model."""

    model: str = Field(max_length=64)
    up: UpAxis = DEFAULT_UP
    views: ViewParams = Field(default_factory=ViewParams)
    render: RenderParams = Field(default_factory=RenderParams)
    networks: list[str] = Field(default_factory=lambda: [DEFAULT_NETWORK], min_length=1, max_length=64)
    target: str | None = Field(None, max_length=500)
    negatives: list[str] = Field(default_factory=list, max_length=64)
    negative_models: list[NegativeModelParam] = Field(default_factory=list, max_length=32)
    bootstrap: int = Field(200, ge=0)
    references: str | None = Field(
        None, max_length=64, description="A reference library ('bundled' or an uploaded one's id): recognise by example too."
    )


class SceneJobRequest(_Strict):
    """Label every object of a scene (an uploaded one or a sample, by id)."""

    scene: str = Field(max_length=64)
    settings: SceneParams = Field(default_factory=SceneParams)


# -- errors ------------------------------------------------------------------------------------------


class ErrorBody(_Strict):
    """Every error the app answers: one line of text and the HTTP status again."""

    error: str = Field(description="What went wrong, one line, without server paths.")
    status: int = Field(description="The HTTP status of the response.")


ERROR_STATUSES = {
    400: "A malformed request, a foreign ``Host`` or an empty upload.",
    403: "A cross-origin or opaque-origin write.",
    404: "An unknown id, name or download.",
    405: "A method the path does not have.",
    408: "The request body stalled for longer than the read timeout.",
    409: "The job has not finished (no result yet).",
    413: "The request body is over its limit.",
    415: "An upload of an unsupported type.",
    431: "Too many request headers.",
    422: "A request that does not validate, or an upload or job request that is refused.",
    429: "Too many jobs are waiting.",
    503: "Too many uploads or connections at once; try again shortly.",
}
"""The error statuses any route may answer with (declared in the OpenAPI schema, all as :class:`ErrorBody`)."""
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorBody, "description": text} for status, text in ERROR_STATUSES.items()
}


# -- the app's answers about past studies ------------------------------------------------------------


class StudyInterval(_Strict):
    """A 95 % interval of an accuracy (fractions)."""

    low: float | None = None
    high: float | None = None


class StudyBest(_Strict):
    """The most accurate view sphere and render setting of one network, for one aggregation."""

    network: str
    accuracy: float | None = Field(None, description="Fraction of the study's objects labelled correctly.")
    interval: StudyInterval | None = None
    correct: int | None = None
    n: int | None = None
    views: Any = Field(None, description="The view sphere of this row (its index in the study's file).")
    render: Any = Field(None, description="The render setting of this row (its index in the study's file).")


class StudySummary(_Strict):
    """A finished study (``viewvote study``) as the store recorded it (a run of kind ``'study'``)."""

    id: str
    name: str
    created: str
    duration_s: float | None = None
    n_tasks: int = 0
    n_failed: int = 0
    best: list[StudyBest] = Field(
        default_factory=list, description="Each network's best accuracy for the majority vote, best first."
    )
    report_exists: bool = Field(description="Whether the study's report.html is still where the study wrote it.")
    report_url: str = Field(description="Where the app serves the report (by the study's id).")


class StudyList(_Strict):
    studies: list[StudySummary]
