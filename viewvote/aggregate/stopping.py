"""Deciding from a growing sequence of views: early stopping for a camera that moves view by view.

A camera on a robot's wrist sees the object one view after another. Instead of waiting for every
view of the sphere, :class:`AnytimeClassifier` takes the views one at a time (or a few at a time)
and stops as soon as the leading class is statistically clear: when, with error level ``alpha``,
the leader after ``n`` views is the class that all the sphere's views would elect.

The question and its assumption
-------------------------------
The sphere's ``N`` views are a finite population; the answer on all views is the class with the
most top-1 votes (test ``'vote'``, the paper's majority) or the highest mean probability (test
``'margin'``, the soft vote). The rule treats the views seen so far as independent draws from that
population. A random order draws without replacement, for which the tests below are not exact
supermartingales but conservative in practice (simulated random orders of 420-view spheres
stopped on a wrong leader less often than ``alpha``). The assumption holds roughly for an order
whose prefixes spread over the sphere
(:func:`view_order`): a spread prefix is a stratified sample of the sphere, which estimates
the shares of smoothly varying votes at least as well as random draws do. It fails for an order
that sweeps one region first (ring by ring: the first 60 views of the paper's grid all look at
the top), which is why the camera should visit the views in :func:`view_order`'s order.

The tests (valid under repeated looks)
--------------------------------------
For the leader ``a`` and every other class ``b`` the rule computes a test supermartingale
``M_n(a, b)`` for the null hypothesis "``b`` does at least as well as ``a`` on all views", and
stops when ``min_b M_n(a, b) >= 1 / alpha``. By Ville's inequality, under that null
``P(M_n(a, b) >= 1/alpha for some n) <= alpha``, however often the rule looks and whenever it
stops. So, for the class that wins on all views, each rival has a chance of at most ``alpha`` of
ever being declared ahead of it. The chance of stopping on a wrong leader is at most ``alpha``
times the number of classes that could overtake the winner: ``alpha`` when one runner-up
contends (the common case), and rivals far behind add next to nothing. An exact tie can stop on
either side, each with a chance of at most ``alpha``.

- ``'vote'``: of the views that vote for ``a`` or ``b`` (``k`` and ``l`` of them), ``a``'s share
  ``p``; ``M = E_q[(2q)^k (2(1-q))^l]`` with ``q`` uniform on [1/2, 1], a one-sided mixture
  likelihood ratio against ``p = 1/2`` that is a supermartingale for every ``p <= 1/2``. It
  falls as ``l`` grows, so the runner-up by votes is the closest rival.
- ``'margin'``: the per-view margin ``d = p(a) - p(b)`` in [-1, 1]; ``M = mean_k prod (1 + lambda_k d)``
  over a fixed grid of bets ``lambda_k`` in (0, 1), a supermartingale when the mean margin on all
  views is <= 0 (testing by betting). Classes never among a view's two most probable are bounded
  together by the view's third probability (which can only lower ``M``).

Two deterministic rules complete it: ``'certain'`` when the views left cannot change the leader
(its lead exceeds what they could give the runner-up), and the budget (``max_views``, or all views).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SettingsError, ViewvoteError
from ..settings import as_floats, check_options, setting
from ..views import View
from .view_order import VIEW_ORDERS
from .votes import Vote, majority_vote, soft_vote

STOPPING_TESTS = ("vote", "margin")
"""Sequential tests: on the top-1 vote counts (majority vote), or on the mean-probability margin (soft vote)."""

REASONS = {
    "confident": "the leader is statistically clear",
    "certain": "the views left cannot change the leader",
    "all_views": "every view was needed",
    "max_views": "the view budget ran out before the leader was clear",
}
"""Why a sequence stopped (``None``: it has not)."""

BETS = (0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 0.9)
"""The margin test's bets ``lambda_k``: its statistic is the mean of the capital of each."""

NEVER = np.iinfo(np.int64).max
"""``seen_at`` of a class not yet among a view's two most probable."""


@dataclass(frozen=True)
class StoppingRule:
    """When an anytime classification over a sequence of views stops.

    Parameters
    ----------
    test : {'vote', 'margin'}
        ``'vote'``: a sequential test on the top-1 vote counts of the leader against the runner-up
        (the answer is the majority vote); ``'margin'``: on the mean-probability margin of the
        leader against every other class (the answer is the soft vote).
    alpha : float
        Error level: the chance, per rival, of stopping on a class that all views would not elect.
    min_views : int
        Views before the first look.
    max_views : int or None
        Stop after this many views at most, with the leader then (None: all the sphere's views).
    order : {'spread', 'passes', 'sphere'}
        How the camera visits the sphere's views (see :func:`view_order`).
    """

    test: str = setting(
        "vote",
        "sequential test on the top-1 votes (majority) or the mean probabilities (soft vote)",
        choices=STOPPING_TESTS,
        flag="--stop-test",
    )
    alpha: float = setting(
        0.05, "chance, per rival, of stopping on a class all views would not elect", metavar="P", gt=0, lt=1, flag="--stop-alpha"
    )
    min_views: int = setting(8, "views before the rule first looks", metavar="N", ge=1, flag="--stop-min-views")
    max_views: int | None = setting(
        None,
        "stop after this many views at most, with the leader then (default: all)",
        metavar="N",
        ge=1,
        flag="--stop-max-views",
    )
    order: str = setting(
        "spread",
        "the camera's path: spread prefixes, the same in shorter tours, or the sphere's order",
        choices=VIEW_ORDERS,
        flag="--view-order",
    )

    def __post_init__(self) -> None:
        as_floats(self)
        check_options(self)
        if self.max_views is not None and self.max_views < self.min_views:
            raise SettingsError(f"max_views ({self.max_views}) must not be below min_views ({self.min_views})")

    @property
    def threshold(self) -> float:
        """``log(1 / alpha)``: the log evidence at which the rule stops."""
        return -math.log(self.alpha)

    def to_dict(self) -> dict[str, object]:
        """The rule as plain JSON types."""
        return {
            "test": self.test,
            "alpha": self.alpha,
            "min_views": self.min_views,
            "max_views": self.max_views,
            "order": self.order,
        }


@dataclass(frozen=True)
class Stopping:
    """Where a sequence of views stopped and what it answered.

    Attributes
    ----------
    n_used : int
        Views used.
    vote : Vote
        The answer after them: the majority vote (test ``'vote'``) or the soft vote (``'margin'``).
    reason : str or None
        A key of :data:`REASONS`; None while undecided (or when the views ran out first).
    log_evidence : float
        Log of the test statistic of the leader against its closest rival at the last look
        (0 before the first look); the rule stops at ``log(1/alpha)``.
    test : str
    alpha : float
    total : int or None
        Views of the whole sequence (the sphere), when known.
    """

    n_used: int
    vote: Vote
    reason: str | None
    log_evidence: float
    test: str
    alpha: float
    total: int | None = None

    def text(self) -> str:
        """One line: how many views were used, and why the sequence stopped."""
        of = f" of {self.total}" if self.total is not None else ""
        why = REASONS.get(self.reason or "", "undecided")
        evidence = f"evidence {math.exp(min(self.log_evidence, 700)):.3g}, stops at {1 / self.alpha:.3g}"
        score = "vote share" if self.test == "vote" else "mean p"
        return (
            f"stopped after {self.n_used}{of} views: {why} ({self.test} test, alpha {self.alpha:g}, {evidence}); "
            f"leader {self.vote.label!r}, {score} {self.vote.score:.3f}, margin {self.vote.margin:.3f}"
        )

    def to_dict(self) -> dict[str, object]:
        """Plain JSON types (an infinite evidence is written as None)."""
        evidence = self.log_evidence if math.isfinite(self.log_evidence) else None
        return {
            "n_used": self.n_used,
            "vote": asdict(self.vote),
            "reason": self.reason,
            "log_evidence": evidence,
            "test": self.test,
            "alpha": self.alpha,
            "total": self.total,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Stopping:
        """The inverse of :meth:`to_dict`."""
        evidence = d.get("log_evidence")
        vote: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d["vote"].items()}  # JSON's lists: tuples
        return cls(
            int(d["n_used"]),
            Vote(**vote),
            d.get("reason"),
            math.inf if evidence is None else float(evidence),
            str(d["test"]),
            float(d["alpha"]),
            d.get("total"),
        )


# -- the tests' statistics at each look -------------------------------------------------------------


def vote_log_evidence(leader: ArrayLike, runner_up: ArrayLike) -> NDArray[np.float64]:
    """Log of the vote test's mixture statistic ``M(k, l)`` for ``k`` votes of the leader and ``l`` of a rival.

    ``M(k, l) = 2^(k+l) * integral_{1/2}^{1} q^k (1-q)^l * 2 dq``: a likelihood ratio against a
    fair split, mixed over the leader's share ``q`` uniform on [1/2, 1]. ``M(0, 0) = 1``;
    ``M(k, 0) = (2^(k+1) - 1) / (k + 1)``.

    Parameters
    ----------
    leader, runner_up : int or array of int
        Vote counts (broadcast together).

    Returns
    -------
    float64 array
        ``log M``; ``-inf`` where it underflows (far behind).
    """
    from scipy.special import betainc, betaln  # here, not at the top: scipy.special costs 0.3 s of every start-up

    k = np.asarray(leader, np.float64)
    l_ = np.asarray(runner_up, np.float64)
    with np.errstate(divide="ignore"):
        # 1 - I_{1/2}(k+1, l+1) = I_{1/2}(l+1, k+1)
        return np.asarray((k + l_ + 1) * math.log(2.0) + betaln(k + 1, l_ + 1) + np.log(betainc(l_ + 1, k + 1, 0.5)))


class _Sequence:
    """The rows of a sequence of views and the per-view statistics the tests look at, grown in place.

    ``sums`` are the running sums of the rows (each row added to the previous sum, so a sequence
    built at once and one built view by view hold the same bits); the margin test's statistics
    (``sums``, ``third``, ``seen_at``) are kept only for it.
    """

    def __init__(self, n_classes: int, margin: bool) -> None:
        self.n = 0
        self.margin = margin
        self.rows = np.zeros((0, n_classes), np.float64)
        self.sums = np.zeros((0, n_classes), np.float64)
        self.top1 = np.zeros(0, np.int64)
        self.third = np.zeros(0, np.float64)
        self.seen_at = np.full(n_classes, NEVER)
        """The first row in which each class is among the two most probable (:data:`NEVER`: none yet)."""

    def extend(self, rows: NDArray[np.float64]) -> None:
        n, need = self.n, self.n + len(rows)
        if need > len(self.rows):  # amortised growth: no copy of all rows per view
            size = max(16, 2 * len(self.rows), need)
            for name in ("rows", "sums", "top1", "third"):
                old = getattr(self, name)
                grown = np.zeros((size, *old.shape[1:]), old.dtype)
                grown[:n] = old[:n]
                setattr(self, name, grown)
        self.rows[n:need] = rows
        if not self.margin:
            self.top1[n:need] = rows.argmax(axis=1)
        else:
            one, two, self.third[n:need] = _top_two(rows)
            self.top1[n:need] = one
            start = self.sums[n - 1 : n] if n else np.zeros((1, rows.shape[1]))
            self.sums[n:need] = np.cumsum(np.concatenate([start, rows]), axis=0)[1:]
            at = np.arange(n, need)
            np.minimum.at(self.seen_at, np.concatenate([one, two]), np.concatenate([at, at]))
        self.n = need

    def truncate(self, n: int) -> None:
        """Keep the first ``n`` rows only."""
        self.n = n
        self.seen_at[self.seen_at >= n] = NEVER


Looks = Callable[[int, int], tuple[NDArray[np.float64], NDArray[np.bool_]]]
"""``looks(first, end)``: (log evidence, certain) of a test at the looks after views ``first + 1 .. end``."""


def _vote_looks(top1: NDArray[np.int64], first: int, total: int | None) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(log evidence, certain) of the vote test at the looks after views ``first + 1 .. len(top1)``."""
    classes, inverse = np.unique(top1, return_inverse=True)
    n = len(top1)
    counts = np.zeros((n, len(classes)), np.int64)
    counts[np.arange(n), inverse] = 1
    counts = np.cumsum(counts, axis=0)[first:]
    ranked = np.sort(counts, axis=1)
    c1 = ranked[:, -1]
    c2 = ranked[:, -2] if len(classes) > 1 else np.zeros_like(c1)
    seen = np.arange(first + 1, n + 1)
    certain = (c1 - c2 > total - seen) if total is not None else np.zeros(len(c1), bool)
    return vote_log_evidence(c1, c2), certain


def _top_two(x: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Each row's most and second most probable class (first index among ties) and its third probability."""
    rows = np.arange(len(x))
    first = x.argmax(axis=1)
    rest = x.copy()
    rest[rows, first] = -np.inf
    second = rest.argmax(axis=1)
    rest[rows, second] = -np.inf
    third = rest.max(axis=1) if x.shape[1] > 2 else np.zeros(len(x))
    return first, second, third


def _log_capital(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cumulative log of the margin test's statistic ``mean_k prod_i (1 + BETS[k] d_i)`` over the rows of ``d`` (n, m)."""
    bets = np.asarray(BETS)
    logs = np.cumsum(np.log1p(d[:, :, None] * bets), axis=0)  # (n, m, K)
    top = logs.max(axis=2)
    return np.asarray(top + np.log(np.exp(logs - top[:, :, None]).sum(axis=2)) - math.log(len(bets)))


def _margin_looks(seq: _Sequence, first: int, end: int, total: int | None) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(log evidence, certain) of the margin test at the looks after views ``first + 1 .. end`` of ``seq``."""
    x, sums = seq.rows, seq.sums[first:end]
    leaders = sums.argmax(axis=1)
    rivals = np.flatnonzero(seq.seen_at < end)
    evidence = np.empty(len(sums))
    for a in np.unique(leaders):
        looks = np.flatnonzero(leaders == a)
        t = first + looks  # row of each look
        stop = int(t.max()) + 1
        own = x[:stop, a : a + 1]
        capital = _log_capital(np.concatenate([own - x[:stop, rivals], own - seq.third[:stop, None]], axis=1))[t]
        exact = capital[:, :-1]
        exact[(seq.seen_at[rivals][None, :] > t[:, None]) | (rivals[None, :] == a)] = np.inf  # not a rival yet: bounded
        evidence[looks] = np.minimum(exact.min(axis=1, initial=np.inf), capital[:, -1])
    top = np.partition(sums, -2, axis=1)[:, -2:]
    seen = np.arange(first + 1, end + 1)
    certain = (top[:, 1] - top[:, 0] > total - seen) if total is not None else np.zeros(len(sums), bool)  # a view moves it <= 1
    return evidence, certain


def _first_stop(rule: StoppingRule, looks: Looks, begin: int, end: int, total: int | None) -> tuple[int, str | None, float]:
    """``(views, reason, log evidence)`` at the first look after ``begin + 1 .. end`` views where the rule stops, else at end."""
    first = max(begin, rule.min_views - 1)
    evidence, certain = np.zeros(end - begin), np.zeros(end - begin, bool)
    if first < end:
        evidence[first - begin :], certain[first - begin :] = looks(first, end)
    n = np.arange(begin + 1, end + 1)
    why = _reasons(rule, n, evidence, certain, total)
    hit = np.flatnonzero(why != "")
    i = int(hit[0]) if len(hit) else end - begin - 1
    return int(n[i]), str(why[i]) or None, float(evidence[i])


def _reasons(
    rule: StoppingRule, n: NDArray[np.int64], evidence: NDArray[np.float64], certain: NDArray[np.bool_], total: int | None
) -> NDArray[np.object_]:
    """The reason to stop at each look after ``n`` views ('' where the rule goes on)."""
    out = np.full(len(n), "", dtype=object)
    limit = rule.max_views if rule.max_views is not None else np.iinfo(np.int64).max
    checks = (
        ("max_views", n >= limit),
        ("all_views", n == total if total is not None else np.zeros(len(n), bool)),
        ("confident", (evidence >= rule.threshold) & (n >= rule.min_views)),
        ("certain", certain & (n >= rule.min_views)),
    )
    for reason, hit in checks:  # the last one that holds wins: certain > confident > all views > budget
        out[hit] = reason
    return out


def _answer(rule: StoppingRule, probabilities: NDArray[np.floating], labels: Sequence[str]) -> Vote:
    vote = majority_vote if rule.test == "vote" else soft_vote
    return vote(probabilities, list(labels))


# -- the anytime classifier -------------------------------------------------------------------------


class AnytimeClassifier:
    """A classification that takes views one at a time and stops when the leading class is clear.

    Parameters
    ----------
    labels : sequence of str
        The network's C class names.
    rule : StoppingRule, optional
        Default: the vote test at alpha 0.05.
    total : int, optional
        Views the camera can visit in all (the sphere's): enables the ``'certain'`` and
        ``'all_views'`` stops. None: an open-ended sequence.

    Examples
    --------
    >>> anytime = AnytimeClassifier(network.labels, total=len(views))  # doctest: +SKIP
    >>> for view in path:  # doctest: +SKIP
    ...     anytime.add(network.predict_proba(render(view)), view)
    ...     if anytime.decided:
    ...         break
    >>> anytime.leader.label, anytime.n_views, anytime.reason  # doctest: +SKIP
    """

    def __init__(self, labels: Sequence[str], rule: StoppingRule | None = None, *, total: int | None = None) -> None:
        self.labels = tuple(labels)
        if len(self.labels) < 2:
            raise SettingsError("need at least two classes to vote")
        self.rule = rule or StoppingRule()
        self.total = total
        self._seq = _Sequence(len(self.labels), margin=self.rule.test == "margin")
        self._views: list[View] = []
        self.reason: str | None = None
        """Why it stopped (a key of :data:`REASONS`), or None while undecided."""
        self.log_evidence = 0.0
        """Log of the test statistic of the leader against its closest rival at the last look."""

    @property
    def n_views(self) -> int:
        """Views taken so far (after a decision: the views used)."""
        return self._seq.n

    @property
    def decided(self) -> bool:
        return self.reason is not None

    @property
    def probabilities(self) -> NDArray[np.float64]:
        """(n_views, C) probabilities of the views taken, in order."""
        return self._seq.rows[: self._seq.n]

    @property
    def views(self) -> list[View]:
        """The views taken (those given to :meth:`add`)."""
        return list(self._views)

    @property
    def leader(self) -> Vote:
        """The answer after the views taken: majority vote (test 'vote') or soft vote ('margin')."""
        if self._seq.n == 0:
            raise ViewvoteError("no views yet: add some before asking for the leader")
        return _answer(self.rule, self.probabilities, self.labels)

    def add(self, probabilities: ArrayLike, views: View | Sequence[View] | None = None) -> int:
        """Take one view's probabilities (C,) or several views' (k, C), in the order seen, until the rule stops.

        Parameters
        ----------
        probabilities : (C,) or (k, C) array
            The network's output for each view.
        views : View or sequence of k View, optional
            The views themselves (kept in :attr:`views`).

        Returns
        -------
        int
            The views taken: k, or fewer when the rule stops within them (the rest are not used);
            0 once decided.
        """
        rows = np.asarray(probabilities, np.float64)
        rows = rows[None, :] if rows.ndim == 1 else rows
        if rows.ndim != 2 or rows.shape[1] != len(self.labels):
            raise SettingsError(f"need (C,) or (k, C) probabilities with C = {len(self.labels)}, got shape {rows.shape}")
        given = [views] if isinstance(views, View) else list(views) if views is not None else []
        if given and len(given) != len(rows):
            raise SettingsError(f"{len(rows)} rows of probabilities but {len(given)} views")
        if self.decided or not len(rows):
            return 0
        begin = self._seq.n
        self._seq.extend(rows)
        n, self.reason, self.log_evidence = _first_stop(self.rule, self._looks, begin, self._seq.n, self.total)
        self._seq.truncate(n)  # the rows after a stop are not used
        self._views += given[: n - begin]
        return n - begin

    def stopping(self) -> Stopping:
        """Where the sequence stands: views used, the answer, why it stopped (None while undecided)."""
        return Stopping(self.n_views, self.leader, self.reason, self.log_evidence, self.rule.test, self.rule.alpha, self.total)

    def _looks(self, first: int, end: int) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        if self.rule.test == "vote":
            return _vote_looks(self._seq.top1[:end], first, self.total)
        return _margin_looks(self._seq, first, end, self.total)


# -- the same rule over stored predictions --------------------------------------------------------


def simulate_stopping(
    probabilities: NDArray[np.floating],
    labels: Sequence[str] | None = None,
    order: Sequence[int] | NDArray[np.integer] | None = None,
    rule: StoppingRule | None = None,
    *,
    total: int | None = None,
) -> Stopping:
    """Run ``rule`` over stored per-view probabilities visited in ``order``: what a moving camera would have used.

    Gives what :class:`AnytimeClassifier` gives when fed the rows one at a time in that order,
    computed for all looks at once.

    Parameters
    ----------
    probabilities : (N, C) float
        Every view's probabilities (e.g. ``Predictions.load('predictions.npz').probabilities``).
    labels : sequence of C str, optional
        Class names for the answer (default ``'0'``, ``'1'``, ...).
    order : sequence of int, optional
        Rows in the order visited, e.g. ``view_order(sphere.views(), rule.order)`` (default: as
        stored). May visit fewer rows than N.
    rule : StoppingRule, optional
    total : int, optional
        Views a full run has (default N): for the ``'certain'`` and ``'all_views'`` stops.

    Returns
    -------
    Stopping
        Its ``reason`` is None when ``order`` ran out before the rule stopped.
    """
    rule = rule or StoppingRule()
    p = np.asarray(probabilities)
    if p.ndim != 2 or p.shape[1] < 2:
        raise SettingsError(f"need (N, C) probabilities with C >= 2, got shape {p.shape}")
    rows = np.arange(len(p)) if order is None else np.asarray(order, np.int64)
    total = len(p) if total is None else total
    names: Sequence[str] = labels if labels is not None else [str(i) for i in range(p.shape[1])]
    limit = min(len(rows), rule.max_views or len(rows), total)
    if limit < 1:
        raise SettingsError("no views to stop on")
    looks: Looks
    if rule.test == "vote":
        top1 = p.argmax(axis=1)[rows[:limit]]
        ends = [limit]

        def looks(first: int, end: int) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
            return _vote_looks(top1[:end], first, total)
    else:
        seq = _Sequence(p.shape[1], margin=True)
        ends = []  # rows taken and looked at in chunks of growing size: a sequence that stops early costs little
        while not ends or ends[-1] < limit:
            ends.append(min(limit, rule.min_views + 16 * 2 ** len(ends)))

        def looks(first: int, end: int) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
            seq.extend(np.asarray(p[rows[seq.n : end]], np.float64))
            return _margin_looks(seq, first, end, total)

    for begin, end in zip([0, *ends[:-1]], ends, strict=True):
        n_used, reason, evidence = _first_stop(rule, looks, begin, end, total)
        if reason is not None:
            break
    vote = _answer(rule, np.asarray(p[rows[:n_used]], np.float64), names)  # as AnytimeClassifier holds them
    return Stopping(n_used, vote, reason, evidence, rule.test, rule.alpha, total)
