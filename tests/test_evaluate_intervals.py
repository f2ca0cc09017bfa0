"""Tests of viewvote.evaluate.intervals: the Wilson score interval, against SciPy and by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binomtest, norm

from viewvote.errors import SettingsError
from viewvote.evaluate.intervals import wilson_interval

CONFIDENCES = (0.5, 0.8, 0.9, 0.95, 0.99, 0.999)
GRID = [(k, n) for n in (1, 2, 3, 5, 7, 10, 13, 20, 31, 50, 100, 420) for k in sorted({0, 1, n // 3, n // 2, n - 1, n})]


def _scipy(k: int, n: int, confidence: float) -> tuple[float, float]:
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@pytest.mark.parametrize("confidence", CONFIDENCES)
@pytest.mark.parametrize(("k", "n"), GRID)
def test_matches_scipy_on_a_grid(k, n, confidence):
    low, high = wilson_interval(k, n, confidence)
    expected = _scipy(k, n, confidence)
    np.testing.assert_allclose((low, high), expected, rtol=1e-12, atol=1e-14)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_matches_scipy_on_random_counts_and_levels():
    rng = np.random.default_rng(20240611)
    for _ in range(400):
        n = int(rng.integers(1, 2000))
        k = int(rng.integers(0, n + 1))
        confidence = float(rng.uniform(0.05, 0.9995))
        np.testing.assert_allclose(wilson_interval(k, n, confidence), _scipy(k, n, confidence), rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("n", [1, 4, 17, 420])
def test_ends_are_exact_at_zero_and_all_successes(n):
    low0, high0 = wilson_interval(0, n)
    lown, highn = wilson_interval(n, n)
    assert low0 == 0.0 and highn == 1.0
    assert _scipy(0, n, 0.95)[0] == 0.0 and _scipy(n, n, 0.95)[1] == 1.0
    # symmetric: k successes and n - k failures mirror each other
    assert high0 == pytest.approx(1.0 - lown, abs=1e-15)
    # at k = 0 the upper bound is z^2 / (n + z^2)
    z = norm.ppf(0.975)
    assert high0 == pytest.approx(z**2 / (n + z**2), rel=1e-12)


def test_one_case_by_hand():
    # k = 8 of n = 10 at 95 %: z = 1.959963985, p = 0.8, z^2/n = 0.3841458821
    # centre = (0.8 + 0.1920729411) / 1.3841458821 = 0.71674016
    # half   = 1.959963985 / 1.3841458821 * sqrt(0.016 + 0.0096036471) = 1.4160097 * 0.1600114 = 0.22657769
    # (low, high) = (0.49016247, 0.94331785)
    z = 1.959963984540054
    p, n = 0.8, 10
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert centre == pytest.approx(0.71674016, abs=1e-8)
    assert half == pytest.approx(0.22657769, abs=1e-8)
    low, high = wilson_interval(8, 10, 0.95)
    assert low == pytest.approx(centre - half, abs=1e-15) and high == pytest.approx(centre + half, abs=1e-15)
    assert low == pytest.approx(0.49016247, abs=1e-8) and high == pytest.approx(0.94331785, abs=1e-8)


def test_narrows_with_n_and_widens_with_confidence():
    widths = [np.subtract(*wilson_interval(n // 2, n)[::-1]) for n in (10, 40, 160, 640)]
    assert np.all(np.diff(widths) < 0)
    # each 4x in n about halves the width, the more exactly the larger n (the z^2/n terms vanish)
    ratios = np.array(widths[:-1]) / np.array(widths[1:])
    assert np.all(np.diff(ratios) > 0) and np.all(ratios < 2.0) and ratios[-1] == pytest.approx(2.0, rel=0.01)
    levels = [np.subtract(*wilson_interval(7, 20, c)[::-1]) for c in CONFIDENCES]
    assert np.all(np.diff(levels) > 0)


def test_default_confidence_is_95_percent():
    assert wilson_interval(3, 9) == wilson_interval(3, 9, 0.95)


def test_no_trials_tell_nothing():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 0, 0.5) == (0.0, 1.0)


def test_numpy_integers_are_counts():
    assert wilson_interval(np.int64(3), np.int32(11)) == wilson_interval(3, 11)


@pytest.mark.parametrize(
    ("k", "n", "confidence", "message"),
    [
        (0, -1, 0.95, "number of trials"),
        (-1, 5, 0.95, r"\[0, n\]"),
        (6, 5, 0.95, r"\[0, n\]"),
        (1, 0, 0.95, r"\[0, n\]"),
        (1.0, 5, 0.95, "integer"),
        (1, 5.0, 0.95, "integer"),
        (True, 5, 0.95, "integer"),
        (1, 5, 0.0, "confidence"),
        (1, 5, 1.0, "confidence"),
        (1, 5, 95, "confidence"),
        (1, 5, float("nan"), "confidence"),
    ],
)
def test_bad_input_raises_a_settings_error(k, n, confidence, message):
    with pytest.raises(SettingsError, match=message):
        wilson_interval(k, n, confidence)
