"""Tests of viewvote.evaluate.bootstrap: azimuth-block bootstrap intervals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from viewvote.errors import SettingsError
from viewvote.evaluate import bootstrap
from viewvote.evaluate.bootstrap import BootstrapInterval, Interval, bootstrap_interval
from viewvote.evaluate.sweep import best_threshold, sweep_exact

N_AZ, N_POLAR = 60, 7


def _grid_azimuth() -> np.ndarray:
    """Azimuth column of each of the 420 views, polar-major like a renderer might emit."""
    return np.tile(np.arange(N_AZ), N_POLAR)


def _realistic(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scores that vary smoothly with azimuth (a hard side of the object) plus noise."""
    rng = np.random.default_rng(seed)
    az = _grid_azimuth()
    polar = np.repeat(np.arange(N_POLAR), N_AZ)
    angle = 2 * np.pi * az / N_AZ
    logit = 1.0 + 2.0 * np.cos(angle) - 0.4 * (polar - 3) ** 2 / 3 + rng.normal(0, 0.7, az.size)
    pos = 1 / (1 + np.exp(-logit))
    neg = rng.beta(1.2, 6, 350)
    return pos, neg, az


def _correlated_vs_iid() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Same scores twice: failures fill whole contiguous columns, or are spread i.i.d."""
    rng = np.random.default_rng(5)
    az = _grid_azimuth()
    failing = az < 15  # a contiguous 90 degree sector fails at every polar angle
    correlated = np.where(failing, 0.2, 0.8)
    iid = rng.permutation(correlated)
    neg = rng.uniform(0.0, 0.5, 350)
    return correlated, iid, neg, az


# ---------------------------------------------------------------------------
# resampling helpers
# ---------------------------------------------------------------------------


def test_default_block_size_is_30_degrees() -> None:
    assert bootstrap.default_block_size(60) == 5
    assert bootstrap.default_block_size(36) == 3
    assert bootstrap.default_block_size(4) == 1
    assert bootstrap.default_block_size(1) == 1


@pytest.mark.parametrize("block_size", [1, 5, 7, 60])
def test_draw_block_columns_are_contiguous_circular_blocks(block_size: int) -> None:
    rng = np.random.default_rng(1)
    cols = bootstrap.draw_block_columns(N_AZ, block_size, 50, rng)
    assert cols.shape == (50, N_AZ)
    assert cols.min() >= 0 and cols.max() < N_AZ
    n_blocks = -(-N_AZ // block_size)
    padded = np.full((50, n_blocks * block_size), -1)
    padded[:, :N_AZ] = cols
    blocks = padded.reshape(50, n_blocks, block_size)
    for row in blocks:
        for block in row:
            block = block[block >= 0]
            np.testing.assert_array_equal(np.diff(block) % N_AZ, 1)
    if block_size < N_AZ:
        assert len({tuple(r) for r in cols}) > 1  # really random


def test_block_resample_keeps_whole_azimuth_columns() -> None:
    az = _grid_azimuth()
    columns, indices = bootstrap.block_resample_indices(az, block_size=5, seed=3)
    assert columns.shape == (N_AZ,)
    assert indices.size == N_POLAR * N_AZ  # every column holds 7 views
    # the drawn views' columns are exactly the drawn columns, with multiplicity x7
    drawn_times = np.bincount(columns, minlength=N_AZ)
    np.testing.assert_array_equal(np.bincount(az[indices], minlength=N_AZ), N_POLAR * drawn_times)
    # each drawn column contributes all of its views, once per draw
    view_times = np.bincount(indices, minlength=az.size)
    np.testing.assert_array_equal(view_times, drawn_times[az])
    # some columns are repeated and some left out (it is a resample)
    assert drawn_times.max() > 1 and np.any(drawn_times == 0)


def test_block_resample_with_uneven_columns() -> None:
    az = np.array([0, 0, 0, 1, 2, 2, 4, 4, 4, 4])  # column 3 is empty, n_azimuth=6
    for seed in range(10):
        columns, indices = bootstrap.block_resample_indices(az, block_size=2, n_azimuth=6, seed=seed)
        assert columns.shape == (6,)
        for c in range(6):
            members = np.flatnonzero(az == c)
            got = np.sort(indices[az[indices] == c])
            expected = np.repeat(members, np.count_nonzero(columns == c))
            np.testing.assert_array_equal(got, np.sort(expected))


def test_block_resample_is_deterministic() -> None:
    az = _grid_azimuth()
    a = bootstrap.block_resample_indices(az, seed=11)
    b = bootstrap.block_resample_indices(az, seed=11)
    c = bootstrap.block_resample_indices(az, seed=12)
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_vectorised_replicates_match_a_plain_loop() -> None:
    pos, neg, az = _realistic(1)
    n_boot, block = 40, 5
    success, tpr = bootstrap.bootstrap_replicates(pos, neg, az, n_boot=n_boot, block_size=block, seed=9)
    columns, neg_draws = bootstrap.draw_resamples(N_AZ, neg.size, n_boot, block, seed=9)
    for b in range(n_boot):
        views = np.concatenate([np.flatnonzero(az == c) for c in columns[b]])
        best = best_threshold(sweep_exact(pos[views], neg[neg_draws[b]]))
        assert success[b] == pytest.approx(best.accuracy, abs=1e-15)
        assert tpr[b] == pytest.approx(best.tpr, abs=1e-15)


def test_gather_column_views_groups_by_replicate() -> None:
    az = _grid_azimuth()
    cols = np.array([[0, 1, 1], [59, 0, 2]])
    rep, view = bootstrap.gather_column_views(az, cols, N_AZ)
    assert rep.tolist() == [0] * 21 + [1] * 21
    assert np.array_equal(az[view[:7]], [0] * 7)
    assert np.array_equal(az[view[21:28]], [59] * 7)


# ---------------------------------------------------------------------------
# intervals
# ---------------------------------------------------------------------------


def test_interval_is_deterministic_for_a_seed() -> None:
    pos, neg, az = _realistic()
    a = bootstrap_interval(pos, neg, az, n_boot=300, seed=4)
    b = bootstrap_interval(pos, neg, az, n_boot=300, seed=4)
    c = bootstrap_interval(pos, neg, az, n_boot=300, seed=5)
    assert a == b
    assert a.success_rate != c.success_rate or a.tpr_at_best != c.tpr_at_best


def test_interval_contains_point_estimate() -> None:
    pos, neg, az = _realistic()
    result = bootstrap_interval(pos, neg, az, n_boot=1000, seed=0)
    best = best_threshold(sweep_exact(pos, neg))
    assert isinstance(result, BootstrapInterval)
    for part, estimate in ((result.success_rate, best.accuracy), (result.tpr_at_best, best.tpr)):
        assert part.estimate == estimate
        assert part.low <= estimate <= part.high
        assert part.low < part.high
        assert 0.0 <= part.low and part.high <= 1.0
    assert result.threshold == best.threshold
    assert result.block_size == 5 and result.n_azimuth == 60
    assert result.n_valid == 1000 == result.n_boot
    assert bootstrap_interval(pos, neg, az, n_boot=1000, seed=0, best=best) == result  # the known best: the same


def test_interval_to_dict_is_the_stored_json() -> None:
    pos, neg, az = _realistic()
    result = bootstrap_interval(pos, neg, az, n_boot=200, seed=3)
    d = json.loads(json.dumps(result.to_dict()))  # plain python types
    assert list(d) == [
        "success_rate",
        "tpr_at_best",
        "threshold",
        "confidence",
        "n_boot",
        "n_valid",
        "block_size",
        "n_azimuth",
        "seed",
        "method",
    ]
    assert d["success_rate"] == {
        "estimate": result.success_rate.estimate,
        "low": result.success_rate.low,
        "high": result.success_rate.high,
    }
    assert Interval(**d["tpr_at_best"]) == result.tpr_at_best
    assert (d["confidence"], d["n_boot"], d["seed"], d["block_size"]) == (0.95, 200, 3, 5)
    assert d["method"].startswith("percentile; circular block bootstrap")


def test_wider_interval_for_correlated_columns() -> None:
    correlated, iid, neg, az = _correlated_vs_iid()
    # both cases have the same point estimate: TPR 0.75 at the best threshold
    assert best_threshold(sweep_exact(correlated, neg)).tpr == 0.75
    assert best_threshold(sweep_exact(iid, neg)).tpr == 0.75
    r_corr = bootstrap_interval(correlated, neg, az, n_boot=1000, seed=0)
    r_iid = bootstrap_interval(iid, neg, az, n_boot=1000, seed=0)

    def width(part: Interval) -> float:
        return part.high - part.low

    assert width(r_corr.tpr_at_best) > 2.0 * width(r_iid.tpr_at_best)
    assert width(r_corr.success_rate) > 1.5 * width(r_iid.success_rate)


def test_blocks_widen_interval_over_single_columns_for_correlated_views() -> None:
    correlated, _, neg, az = _correlated_vs_iid()
    blocks = bootstrap_interval(correlated, neg, az, n_boot=1000, block_size=5, seed=0)
    single = bootstrap_interval(correlated, neg, az, n_boot=1000, block_size=1, seed=0)
    w_blocks = blocks.tpr_at_best.high - blocks.tpr_at_best.low
    w_single = single.tpr_at_best.high - single.tpr_at_best.low
    assert w_blocks > 1.2 * w_single


def test_confidence_level_orders_widths() -> None:
    pos, neg, az = _realistic()
    r90 = bootstrap_interval(pos, neg, az, n_boot=500, confidence=0.90, seed=1)
    r99 = bootstrap_interval(pos, neg, az, n_boot=500, confidence=0.99, seed=1)
    assert r99.success_rate.low <= r90.success_rate.low
    assert r99.success_rate.high >= r90.success_rate.high


# ---------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------


def test_bootstrap_errors() -> None:
    pos, neg, az = _realistic()
    with pytest.raises(SettingsError, match="scores_pos is empty"):
        bootstrap_interval([], neg, [])
    with pytest.raises(SettingsError, match="scores_neg is empty"):
        bootstrap_interval(pos, [], az)
    with pytest.raises(SettingsError, match="entries"):
        bootstrap_interval(pos, neg, az[:-1])
    with pytest.raises(SettingsError, match="block_size"):
        bootstrap_interval(pos, neg, az, block_size=0)
    with pytest.raises(SettingsError, match="block_size"):
        bootstrap_interval(pos, neg, az, block_size=61)
    with pytest.raises(SettingsError, match="confidence"):
        bootstrap_interval(pos, neg, az, confidence=1.0)
    with pytest.raises(SettingsError, match="integers"):
        bootstrap_interval(pos, neg, az + 0.5)
    with pytest.raises(SettingsError, match="n_azimuth"):
        bootstrap_interval(pos, neg, az, n_azimuth=30)
