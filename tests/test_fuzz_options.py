"""Fuzzing the parsed option values viewvote owns: ``--target`` names and the view-sphere / tuple options.

``resolve_target`` gives sorted class indices or raises a ViewvoteError with a one-line message;
``ViewSphere`` accepts finite settings of at most MAX_VIEWS views or raises SettingsError; the
CLI's comma-separated tuple options parse or raise a one-line error naming the option.
"""

from __future__ import annotations

import argparse
import math

from fuzzing import fuzz_settings, run_property
from hypothesis import given
from hypothesis import strategies as st

from viewvote.cli.options import add_settings_options, settings_from_args
from viewvote.networks import get_network_spec, resolve_target
from viewvote.render import RenderSettings
from viewvote.views import MAX_VIEWS, ViewSphere

LABELS = get_network_spec("efficientnet_lite0").labels
resolve_target("dog", LABELS)  # read WordNet's index once, untimed (seconds): the first lookup is no property of an input
NAMES = (
    "frying pan",
    "coffee mug",
    "cup",
    "n03400231",
    "all:pan",
    "dog",
    "all:",
    "all:all:dog",
    "Frying Pan",
    "pan,",
    ",,,",
    "n00000000",
    "n0340023",
)
SEPARATORS = (",", ", ", " , ", ",,", "\x00", "\n", "\r\n", "\t", "\u3001", "\uff0c", "")


@fuzz_settings(50)
@given(
    parts=st.lists(st.one_of(st.sampled_from(NAMES), st.text(max_size=20)), min_size=0, max_size=4),
    sep=st.sampled_from(SEPARATORS),
)
def test_target_names_resolve_or_fail_with_one_line(parts, sep):
    target = sep.join(parts)
    indices = run_property("resolve_target", lambda: resolve_target(target, LABELS), name=None, n_bytes=len(target), seconds=20)
    if indices is not None:
        assert indices == sorted(set(indices)) and indices and all(0 <= i < len(LABELS) for i in indices)


NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-300, 1e-9, 0.0036, 0.5, 6, 30, 360, 361, -1, 0, 180, 1e308]),
    st.integers(-(10**20), 10**20),
    st.booleans(),
    st.text(max_size=5),
    st.none(),
)


@fuzz_settings(200)
@given(
    azimuth_step=NUMBERS,
    polar_step=NUMBERS,
    max_polar=NUMBERS,
    min_polar=NUMBERS,
    radius=NUMBERS,
    center=st.one_of(st.tuples(NUMBERS, NUMBERS, NUMBERS), st.lists(st.floats(), max_size=4).map(tuple)),
    layout=st.sampled_from(["grid", "fibonacci", "", "GRID"]),
    n_views=NUMBERS,
)
def test_view_spheres_are_finite_and_bounded_or_refused(
    azimuth_step, polar_step, max_polar, min_polar, radius, center, layout, n_views
):
    values = dict(
        azimuth_step=azimuth_step,
        polar_step=polar_step,
        max_polar=max_polar,
        min_polar=min_polar,
        radius=radius,
        center=center,
        layout=layout,
        n_views=n_views,
    )
    values = {k: v for k, v in values.items() if v is not None or k == "radius"}

    def make() -> ViewSphere:
        try:
            return ViewSphere(**values)
        except TypeError as exc:  # a value of the wrong type: the study file parser reports these as problems
            from viewvote.errors import SettingsError

            raise SettingsError(f"ViewSphere: {exc}") from exc

    sphere = run_property("ViewSphere", make, name=None, seconds=10)
    if sphere is not None:
        assert 0 < len(sphere) <= MAX_VIEWS
        assert sphere.radius is None or math.isfinite(sphere.radius)
        assert all(math.isfinite(c) for c in sphere.center)
        views = sphere.views()
        assert len(views) == len(sphere)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_settings_options(p, RenderSettings, "rendering")
    add_settings_options(p, ViewSphere, "view sphere")
    return p


TUPLE_OPTIONS = [a for a in _parser()._actions if a.type is None and isinstance(a.default, str) and "," in a.default]


@fuzz_settings(150)
@given(
    option=st.sampled_from([a.option_strings[0] for a in TUPLE_OPTIONS]),
    text=st.one_of(
        st.text(max_size=30),
        st.sampled_from(
            [
                "255,255,255",
                "1,2",
                "1,2,3,4",
                "nan,nan,nan",
                "inf,0,0",
                "1e999,0,0",
                ",,",
                "-1,-1,-1",
                "256,0,0",
                "0x10,0,0",
                "1_0,0,0",
            ]
        ),
    ),
)
def test_tuple_options_parse_or_name_the_option(option, text):
    if text.startswith("-"):
        text = " " + text  # argparse reads a leading '-' as an option
    args = _parser().parse_args([option, text])
    settings = run_property("settings_from_args", lambda: settings_from_args(RenderSettings, args), name=option, seconds=10)
    if settings is not None:
        values = [v for v in settings.to_dict().values() if isinstance(v, (list, tuple))] if hasattr(settings, "to_dict") else []
        assert all(math.isfinite(x) for v in values for x in v if isinstance(x, float))
