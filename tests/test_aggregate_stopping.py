"""Early stopping (issue 12, part 4): the sequential rule on simulated vote sequences, the moving camera's view order,
the one-view-at-a-time API against the simulation, and ``viewvote classify --stop-when-confident`` on the bundled scan."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pytest

from viewvote import ViewSphere, cli
from viewvote.aggregate.stopping import (
    AnytimeClassifier,
    Stopping,
    StoppingRule,
    simulate_stopping,
    vote_log_evidence,
)
from viewvote.aggregate.view_order import view_order
from viewvote.cli.options import settings_from_args
from viewvote.errors import SettingsError, ViewvoteError
from viewvote.pipeline import classify_until_confident

OPEN_ENDED = 10**9
"""A ``total`` no simulated sequence reaches: no "certain" or "all views" stops (draws from an infinite population)."""


def tolerance(rate: float, n: int) -> float:
    """Three binomial standard deviations of a rate estimated from ``n`` sequences."""
    return 3 * math.sqrt(rate * (1 - rate) / n)


def vote_views(rng: np.random.Generator, shares: list[float], n: int) -> np.ndarray:
    """``n`` views whose top-1 class is drawn with probabilities ``shares``: 0.9 on it, the rest spread."""
    c = len(shares)
    top = rng.choice(c, size=n, p=shares)
    p = np.full((n, c), 0.1 / (c - 1))
    p[np.arange(n), top] = 0.9
    return p


def soft_views(rng: np.random.Generator, shares: list[float], n: int) -> np.ndarray:
    """Views whose most probable class is drawn from ``shares`` with p ~ U(0.3, 0.9), the rest split at random."""
    c = len(shares)
    top = rng.choice(c, size=n, p=shares)
    u = rng.uniform(0.3, 0.9, n)
    rest = rng.dirichlet(np.ones(c - 1), size=n) * (1 - u)[:, None]
    p = np.zeros((n, c))
    others = np.array([[j for j in range(c) if j != t] for t in top])
    np.put_along_axis(p, others, rest, axis=1)
    p[np.arange(n), top] = u
    return p


def wrong_stop_rate(rule: StoppingRule, make: Callable[[np.random.Generator], tuple[np.ndarray, int, int | None]], seeds: int):
    """(share of sequences stopped on a wrong leader, share stopped by the test, mean views used) over seeded sequences."""
    wrong = confident = 0
    used = []
    for seed in range(seeds):
        p, answer, total = make(np.random.default_rng(seed))
        stop = simulate_stopping(p, None, None, rule, total=total)
        wrong += stop.reason is not None and stop.vote.index != answer
        confident += stop.reason == "confident"
        used.append(stop.n_used)
    return wrong / seeds, confident / seeds, float(np.mean(used))


# -- the rule's error rate on sequences with a known answer ---------------------------------------


def test_vote_evidence_is_the_mixture_likelihood_ratio():
    assert vote_log_evidence(0, 0) == pytest.approx(0.0, abs=1e-12)
    for k in (1, 5, 12):  # M(k, 0) = (2^(k+1) - 1) / (k + 1)
        assert math.exp(vote_log_evidence(k, 0)) == pytest.approx((2 ** (k + 1) - 1) / (k + 1))
    q = np.linspace(0.5, 1, 200_001)  # the integral itself, for a few counts
    for k, l_ in ((7, 2), (20, 11), (3, 3)):
        integral = np.trapezoid(2 ** (k + l_) * q**k * (1 - q) ** l_ * 2, q)
        assert math.exp(vote_log_evidence(k, l_)) == pytest.approx(integral, rel=1e-6)
    falls = vote_log_evidence(30, np.arange(30))
    assert np.all(np.diff(falls) < 0)  # the runner-up by votes is the closest rival


@pytest.mark.parametrize(
    "shares",
    [
        [0.31, 0.29, 0.1, 0.1, 0.1, 0.1],  # a known winner, 2 points ahead
        [0.30, 0.30, 0.1, 0.1, 0.1, 0.1],  # an exact tie: class 1 is the "wrong" side, each side <= alpha
        [0.30, 0.29, 0.29, 0.04, 0.04, 0.04],  # two rivals within reach
    ],
)
def test_vote_rule_stops_on_a_wrong_leader_at_most_alpha(shares):
    rule, seeds = StoppingRule(alpha=0.2), 1500
    rate, confident, _ = wrong_stop_rate(rule, lambda rng: (vote_views(rng, shares, 600), 0, OPEN_ENDED), seeds)
    assert rate <= rule.alpha + tolerance(rule.alpha, seeds)
    assert confident > 0.02  # near ties do stop sometimes: the bound is not met by never stopping


def test_vote_rule_holds_on_a_finite_sphere_visited_in_random_order():
    """Draws without replacement from 420 views whose full-sphere winner leads by 4 votes: the answer on all 420 is known."""
    counts = [130, 126, 60, 54, 50]
    rule, seeds = StoppingRule(alpha=0.2), 1500

    def sphere(rng):
        votes = rng.permutation(np.repeat(np.arange(len(counts)), counts))
        p = np.full((len(votes), len(counts)), 0.02)
        p[np.arange(len(votes)), votes] = 0.92
        return p, 0, None  # total = 420: the certain and all-views stops apply

    rate, _, used = wrong_stop_rate(rule, sphere, seeds)
    assert rate <= rule.alpha + tolerance(rule.alpha, seeds)
    assert used > 300  # a 4-vote lead needs most of the sphere


def test_margin_rule_stops_on_a_wrong_leader_at_most_alpha():
    shares = [0.31, 0.29, 0.1, 0.1, 0.1, 0.1]  # mean probabilities 0.241 vs 0.231: class 0 wins the soft vote
    rule, seeds = StoppingRule(test="margin", alpha=0.2), 400
    rate, confident, _ = wrong_stop_rate(rule, lambda rng: (soft_views(rng, shares, 400), 0, OPEN_ENDED), seeds)
    assert rate <= rule.alpha + tolerance(rule.alpha, seeds)
    assert confident > 0.02


@pytest.mark.parametrize("test, most", [("vote", 20), ("margin", 40)])
def test_clear_cases_stop_early_and_right(test, most):
    shares = [0.8, 0.1, 0.025, 0.025, 0.025, 0.025]
    make = vote_views if test == "vote" else soft_views
    rate, confident, used = wrong_stop_rate(StoppingRule(test=test), lambda rng: (make(rng, shares, 420), 0, None), 200)
    assert rate == 0 and confident == 1 and used <= most


@pytest.mark.parametrize("test", ["vote", "margin"])
def test_an_exact_tie_never_stops_before_the_budget(test):
    a, b = [0.6, 0.3, 0.1], [0.3, 0.6, 0.1]
    p = np.array([a, b] * 210)  # leader and runner-up swap view by view: tied after every second view
    stop = simulate_stopping(p, None, None, StoppingRule(test=test, max_views=300))
    assert (stop.n_used, stop.reason) == (300, "max_views")
    stop = simulate_stopping(p, None, None, StoppingRule(test=test))
    assert (stop.n_used, stop.reason) == (420, "all_views")
    anytime = AnytimeClassifier(["a", "b", "c"], StoppingRule(test=test), total=None)
    assert anytime.add(p) == 420 and not anytime.decided and anytime.log_evidence < 1


def test_certain_when_the_views_left_cannot_change_the_leader():
    p = np.tile([0.9, 0.05, 0.05], (420, 1))  # every view votes for class 0; only the count can stop this rule
    stop = simulate_stopping(p, None, None, StoppingRule(alpha=1e-300))
    assert (stop.n_used, stop.reason, stop.vote.index) == (211, "certain", 0)  # 211 votes > the 209 views left
    assert simulate_stopping(p, None, None, StoppingRule()).reason == "confident"


# -- the API that takes views one at a time -------------------------------------------------------


@pytest.mark.parametrize("test", ["vote", "margin"])
@pytest.mark.parametrize("step", [1, 5])
def test_anytime_classifier_view_by_view_equals_the_simulation(test, step):
    views = ViewSphere().views()
    order = view_order(views)
    labels = [f"class {i}" for i in range(8)]
    for seed, shares in enumerate(([0.4, 0.3, 0.1, 0.1, 0.05, 0.05, 0, 0], [0.34, 0.3, 0.2, 0.1, 0.06, 0, 0, 0])):
        p = (vote_views if test == "vote" else soft_views)(np.random.default_rng(seed), shares, 420).astype(np.float32)
        for rule in (StoppingRule(test=test), StoppingRule(test=test, alpha=0.3, min_views=12, max_views=90)):
            expected = simulate_stopping(p, labels, order, rule)
            anytime = AnytimeClassifier(labels, rule, total=420)
            for k in range(0, 420, step):
                rows = order[k : k + step]
                taken = anytime.add(p[rows] if step > 1 else p[rows[0]], [views[i] for i in rows])
                assert taken == (len(rows) if not anytime.decided else anytime.n_views - k)
                if anytime.decided:
                    break
            assert anytime.stopping() == expected
            assert [v.index for v in anytime.views] == order[: expected.n_used]
            assert anytime.add(p[:3]) == 0  # decided: takes no more
            assert anytime.leader == expected.vote and anytime.probabilities.shape == (expected.n_used, 8)


def test_anytime_classifier_checks_its_input():
    anytime = AnytimeClassifier(["a", "b"])
    with pytest.raises(ViewvoteError):
        anytime.leader  # noqa: B018 - no views yet
    with pytest.raises(SettingsError):
        anytime.add(np.ones(3))
    with pytest.raises(SettingsError):
        anytime.add(np.ones((2, 2)), ViewSphere().views()[:3])
    with pytest.raises(SettingsError):
        StoppingRule(alpha=0)
    with pytest.raises(SettingsError):
        StoppingRule(min_views=20, max_views=10)
    stop = Stopping(5, anytime_vote(), "certain", math.inf, "vote", 0.05, 420)
    assert Stopping.from_dict(json.loads(json.dumps(stop.to_dict()))) == stop
    assert "stopped after 5 of 420 views: the views left cannot change the leader" in stop.text()


def anytime_vote():
    anytime = AnytimeClassifier(["a", "b"])
    anytime.add([0.7, 0.3])
    return anytime.leader


# -- viewvote classify --stop-when-confident ------------------------------------------------------


def test_cli_options_are_the_rule_fields():
    parser = cli.build_parser()
    args = parser.parse_args(["classify", "m.obj"])
    assert not args.stop_when_confident and settings_from_args(StoppingRule, args) == StoppingRule()
    argv = ["classify", "m.obj", "--stop-when-confident", "--stop-test", "margin", "--stop-alpha", "0.1"]
    argv += ["--stop-min-views", "4", "--stop-max-views", "60", "--view-order", "passes"]
    args = parser.parse_args(argv)
    rule = StoppingRule(test="margin", alpha=0.1, min_views=4, max_views=60, order="passes")
    assert args.stop_when_confident and settings_from_args(StoppingRule, args) == rule


def test_classify_until_confident_keeps_the_views_used_only(frypan_path, lite0):
    rule = StoppingRule(alpha=1e-6, max_views=11)  # stops inside the second batch of 4 views
    result = classify_until_confident(frypan_path, lite0, rule=rule, batch_size=4, target="frying pan")
    n = result.views["stopped_after"]
    assert n == result.n_views == len(result.predictions.azimuth) <= 11
    assert result.views["n_views"] == 420 and result.views["stopping"]["rule"] == rule.to_dict()
    again = simulate_stopping(result.predictions.probabilities, result.predictions.labels, None, rule, total=420)
    assert again.n_used == n and again.reason == result.views["stopping"]["reason"]
    first = ViewSphere().views()[view_order(ViewSphere().views())[0]]
    assert (result.predictions.azimuth[0], result.predictions.polar[0]) == (first.azimuth, first.polar)


@pytest.mark.slow
def test_classify_stop_when_confident_on_the_bundled_scan(frypan_path, tmp_path):
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "viewvote", "classify", str(frypan_path), "--stop-when-confident", "--out", str(out), "-q"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    n = result["n_views"]
    assert n < 420 == result["views"]["n_views"] and result["views"]["stopped_after"] == n
    assert result["views"]["stopping"]["reason"] in ("confident", "certain")
    assert result["labels"]["majority"] == "frying pan" and sum(result["votes"].values()) == n
    with np.load(out / "predictions.npz") as z:
        assert z["probabilities"].shape == (n, 1000) and z["polar"].shape == (n,)
    assert f"stopped after {n} of 420 views" in proc.stdout
