"""Aggregations checked against independent references (Counter, numpy, scipy)."""

import itertools
from collections import Counter

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import entropy, gmean

from viewvote import Predictions, SettingsError, ViewSphere, log_vote, majority_vote, soft_vote, top_k, vote_counts
from viewvote.aggregate.votes import (
    AGGREGATIONS,
    aggregate_all,
    confidence,
    hierarchy_vote,
    most_confident,
    solid_angle_weights,
    summarize_target,
    weighted_majority_vote,
    weighted_soft_vote,
)
from viewvote.networks import IMAGENET_1K, imagenet_1k_labels, resolve_target
from viewvote.networks.labels import class_tree

LABELS = tuple(f"class{i}" for i in range(6))


def _probs(seed: int, n: int = 50, c: int = 6) -> np.ndarray:
    logits = np.random.default_rng(seed).normal(size=(n, c)) * 2
    p = np.exp(logits)
    return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)


@pytest.mark.parametrize("seed", range(5))
def test_majority_vote_is_the_mode_of_top1_labels(seed):
    p = _probs(seed)
    counts = Counter(p.argmax(axis=1).tolist())
    vote = majority_vote(p, LABELS)
    top = max(counts.values())
    assert counts[vote.index] == top
    assert vote.score == pytest.approx(top / len(p))
    second = sorted(counts.values(), reverse=True)[1] if len(counts) > 1 else 0
    assert vote.margin == pytest.approx((top - second) / len(p))
    # the reference order: most votes first, ties to the higher mean probability, then the lower index
    mean = p.astype(np.float64).mean(axis=0)
    expected = sorted(counts, key=lambda k: (-counts[k], -mean[k], k))
    got = vote_counts(p, LABELS)
    assert list(got) == [LABELS[k] for k in expected]
    assert got == {LABELS[k]: counts[k] for k in expected}


def test_majority_tie_goes_to_the_higher_mean_probability():
    p = np.array([[0.6, 0.4, 0.0], [0.45, 0.55, 0.0], [0.9, 0.1, 0.0], [0.1, 0.9, 0.0]], np.float32)
    # two votes each; class 0 has mean 0.5125, class 1 0.4875
    assert majority_vote(p, ("a", "b", "c")).label == "a"
    assert majority_vote(p[:, [1, 0, 2]], ("b", "a", "c")).label == "a"
    assert list(vote_counts(p, ("a", "b", "c"))) == ["a", "b"]


@pytest.mark.parametrize("seed", range(3))
def test_soft_and_log_votes_against_numpy_and_scipy(seed):
    p = _probs(seed)
    assert soft_vote(p, LABELS).index == int(np.argmax(p.astype(np.float64).mean(axis=0)))
    assert log_vote(p, LABELS).index == int(np.argmax(gmean(p.astype(np.float64), axis=0)))
    assert log_vote(p, LABELS).score == pytest.approx(gmean(p.astype(np.float64), axis=0).max(), rel=1e-6)


def test_soft_vote_can_disagree_with_majority():
    # three lukewarm votes for A against two confident ones for B
    p = np.array([[0.4, 0.35, 0.25]] * 3 + [[0.0, 1.0, 0.0]] * 2, np.float32)
    assert majority_vote(p, ("A", "B", "C")).label == "A"
    assert soft_vote(p, ("A", "B", "C")).label == "B"


def test_top_k_is_ranked_with_telescoping_margins():
    p = _probs(7)
    ranked = top_k(p, LABELS, k=4)
    mean = p.astype(np.float64).mean(axis=0)
    assert [r["index"] for r in ranked] == list(np.argsort(-mean)[:4])
    assert [r["rank"] for r in ranked] == [1, 2, 3, 4]
    for a, b in itertools.pairwise(ranked):
        assert a["margin"] == pytest.approx(a["mean_probability"] - b["mean_probability"])
    assert sum(r["votes"] for r in top_k(p, LABELS, k=6)) == len(p)


def test_empty_input_is_an_error():
    with pytest.raises(SettingsError, match="N >= 1"):
        majority_vote(np.zeros((0, 6), np.float32), LABELS)
    with pytest.raises(SettingsError, match="two classes"):
        soft_vote(np.ones((3, 1), np.float32), LABELS[:1])


def _ring_predictions(seed: int) -> tuple[np.ndarray, np.ndarray, Predictions]:
    p = _probs(seed, n=40)
    polar = np.repeat([0.0, 30.0, 60.0, 90.0], 10)
    azimuth = np.tile(np.arange(10) * 36.0, 4)
    preds = Predictions(p, LABELS, "toy", "toy-weights", azimuth, polar, np.tile(np.arange(10), 4), np.repeat(np.arange(4), 10))
    return p, polar, preds


def test_summarize_target_against_per_ring_counts():
    p, polar, preds = _ring_predictions(3)
    summary = summarize_target(preds, "class2, class4")
    hit = np.isin(p.argmax(axis=1), [2, 4])
    assert summary.name == "class2, class4" and summary.classes == ["class2", "class4"]
    assert summary.top1_share == pytest.approx(hit.mean())
    assert summary.mean_score == pytest.approx((p[:, 2].astype(np.float64) + p[:, 4]).mean())
    assert list(summary.top1_share_by_polar) == ["0", "30", "60", "90"]
    for ring, share in summary.top1_share_by_polar.items():
        assert share == pytest.approx(hit[polar == float(ring)].mean())
    assert summary.text().startswith("target 'class2, class4' (class2, class4): top-1 in ")


def test_aggregate_all_is_every_aggregation():
    p, _, preds = _ring_predictions(4)
    agg = aggregate_all(preds, "class1", k=3)
    votes = agg["aggregations"]
    assert list(votes) == list(AGGREGATIONS) and next(iter(votes)) == "majority"
    assert votes["majority"] == majority_vote(p, LABELS) and votes["soft"] == soft_vote(p, LABELS)
    assert votes["log"] == log_vote(p, LABELS) and agg["votes"] == vote_counts(p, LABELS)
    assert votes["area"] == weighted_soft_vote(p, LABELS, solid_angle_weights(preds.polar))
    assert agg["top_k"] == top_k(p, LABELS, 3)
    assert agg["target"] == summarize_target(preds, "class1")
    assert aggregate_all(preds)["target"] is None


# ---- solid angles, weights and confidence ---------------------------------------------------


def test_solid_angle_weights_of_the_paper_grid_against_the_band_integrals():
    sphere = ViewSphere()
    polar = np.array([v.polar for v in sphere.views()])
    weights = solid_angle_weights(polar)
    assert weights.sum() == pytest.approx(4 * np.pi)
    bands = [(0, 15), (15, 45), (45, 75), (75, 105), (105, 135), (135, 165), (165, 180)]
    for ring, (low, high) in zip(range(0, 181, 30), bands, strict=True):
        band, _ = quad(lambda t: 2 * np.pi * np.sin(t), np.radians(low), np.radians(high))  # scipy's integral of the band
        assert weights[polar == ring] == pytest.approx(np.full(60, band / 60))
    # a pole view stands for about 1/15 of an equator view: the 120 pole views count like 8 equator views
    ratio = (1 - np.cos(np.radians(15))) / (2 * np.sin(np.radians(15)))
    assert weights[polar == 0][0] / weights[polar == 90][0] == pytest.approx(ratio)


def test_solid_angle_weights_of_a_cap_and_of_a_fibonacci_sphere():
    polar = np.array([v.polar for v in ViewSphere(max_polar=90).views()])
    weights = solid_angle_weights(polar)  # rings 0..90: the last band reaches half a gap below the equator
    assert weights.sum() == pytest.approx(2 * np.pi * (1 - np.cos(np.radians(105))))
    fibonacci = np.array([v.polar for v in ViewSphere(layout="fibonacci", n_views=420).views()])
    even = solid_angle_weights(fibonacci)
    assert even.sum() == pytest.approx(4 * np.pi, rel=0.01)
    # an equal-area lattice: equal weights, but for the few views next to the poles (their bands end half a gap out)
    assert even[5:-5] == pytest.approx(np.full(410, 4 * np.pi / 420), rel=0.01)
    assert even == pytest.approx(np.full(420, 4 * np.pi / 420), rel=0.4)
    assert solid_angle_weights(np.full(3, np.nan)) == pytest.approx(np.full(3, 4 * np.pi / 3))  # photos: equal


def test_confidence_is_one_minus_the_normalised_scipy_entropy():
    p = _probs(1, n=20)
    assert confidence(p) == pytest.approx(1 - entropy(p.astype(np.float64), axis=1) / np.log(6))
    assert confidence(np.eye(6, dtype=np.float32)) == pytest.approx(np.ones(6))
    assert confidence(np.full((1, 6), 1 / 6, np.float32)) == pytest.approx([0.0], abs=1e-7)


def test_weighted_votes_against_hand_computed_cases():
    p = np.array([[0.7, 0.2, 0.1], [0.7, 0.2, 0.1], [0.1, 0.8, 0.1]], np.float32)
    labels = ("a", "b", "c")
    assert majority_vote(p, labels).label == "a"
    # the last view counts three times: 'b' carries 3/5 of the weight, its mean (0.2 + 0.2 + 2.4) / 5 = 0.56 wins
    weights = np.array([1.0, 1.0, 3.0])
    vote = weighted_majority_vote(p, labels, weights)
    assert (vote.label, vote.score, vote.margin) == ("b", pytest.approx(0.6), pytest.approx(0.2))
    soft = weighted_soft_vote(p, labels, weights)
    assert (soft.label, soft.score) == ("b", pytest.approx(0.56))
    assert soft.margin == pytest.approx(0.56 - (0.7 + 0.7 + 0.3) / 5)
    # equal weights give the unweighted votes back
    q = _probs(3)
    assert weighted_soft_vote(q, LABELS, np.ones(len(q))).index == soft_vote(q, LABELS).index
    assert weighted_majority_vote(q, LABELS, np.full(len(q), 2.0)).index == majority_vote(q, LABELS).index
    with pytest.raises(SettingsError, match="non-negative view weights"):
        weighted_soft_vote(p, labels, np.zeros(3))


def test_most_confident_keeps_the_most_certain_share_of_the_weight():
    weights = np.array([1.0, 1.0, 1.0, 1.0, 4.0])
    certainty = np.array([0.9, 0.1, 0.8, 0.2, 0.5])
    # by certainty: 0 (w 1), 2 (w 1), 4 (w 4) ...; a quarter of the weight (2) is views 0 and 2
    assert most_confident(weights, certainty, 0.25).tolist() == [True, False, True, False, False]
    assert most_confident(weights, certainty, 0.26).tolist() == [True, False, True, False, True]
    assert most_confident(weights, certainty, 0.01).tolist() == [True, False, False, False, False]  # at least one
    assert most_confident(weights, certainty, 1.0).all()


def test_the_area_vote_stops_the_pole_rings_from_outvoting_the_sides():
    # the grid's two pole rings (120 views) say 'plate', the 300 side views split 'cup' 110 / 'bowl' 100 / 'pan' 90
    sphere = ViewSphere()
    views = sphere.views()
    polar = np.array([v.polar for v in views])
    side = np.digitize(np.arange(420) % 30, [11, 21]) + 1
    top1 = np.where(np.isin(polar, (0, 180)), 0, side)
    p = np.full((420, 4), 0.1, np.float32)
    p[np.arange(420), top1] = 0.7
    preds = Predictions.of_views(p, ("plate", "cup", "bowl", "pan"), "test", "", views)
    assert np.bincount(top1).tolist() == [120, 110, 100, 90]
    assert AGGREGATIONS["majority"].vote(preds).label == "plate"
    assert AGGREGATIONS["area_majority"].vote(preds).label == "cup"
    assert AGGREGATIONS["area"].vote(preds).label == "cup"


# ---- the hierarchy vote over WordNet ---------------------------------------------------------


def _imagenet(mass: dict[str, float], n: int = 4) -> np.ndarray:
    labels = imagenet_1k_labels()
    p = np.full((n, 1000), 0.0, np.float64)
    for name, share in mass.items():
        p[:, labels.index(name)] = share
    p += (1 - p.sum(axis=1, keepdims=True)) / 1000
    return p.astype(np.float32)


def test_hierarchy_vote_of_a_class_with_a_majority_is_that_class():
    labels = imagenet_1k_labels()
    vote = hierarchy_vote(_imagenet({"coffee mug": 0.6, "cup": 0.2}), labels)
    assert (vote.label, vote.index, vote.classes) == ("coffee mug", labels.index("coffee mug"), (labels.index("coffee mug"),))
    assert vote.is_within([labels.index("coffee mug"), labels.index("cup")])


def test_hierarchy_vote_on_dog_breeds_answers_dog_and_counts_as_general():
    labels = imagenet_1k_labels()
    breeds = resolve_target("dog", labels)
    assert len(breeds) == 118  # WordNet: the 118 breeds of ImageNet-1k below dog.n.01
    p = _imagenet({"beagle": 0.2, "golden retriever": 0.2, "Siberian husky": 0.2, "tabby": 0.1})
    assert majority_vote(p, labels).label == "beagle"  # a breed no view is sure of
    vote = hierarchy_vote(p, labels)
    lowest = set(resolve_target(["beagle", "golden retriever", "Siberian husky"], labels))
    # the answer is the lowest WordNet node above the three breeds holding > 1/2 of the mass
    assert vote.index == -1 and lowest <= set(vote.classes) <= set(breeds)
    assert vote.score == pytest.approx(p[0, list(vote.classes)].sum(), rel=1e-5) and vote.score > 0.5
    assert vote.is_within(breeds) and not vote.is_above(breeds)  # accepted 'dog': correct
    beagle = [labels.index("beagle")]
    assert vote.is_above(beagle) and not vote.is_within(beagle)  # accepted 'beagle': correct but general


def test_hierarchy_vote_on_cup_and_coffee_mug_against_a_brute_force_search():
    labels = imagenet_1k_labels()
    cup, mug = labels.index("cup"), labels.index("coffee mug")
    tree = class_tree(IMAGENET_1K)
    for mass in ({"cup": 0.3, "coffee mug": 0.3}, {"coffee mug": 0.35, "beer glass": 0.1, "cup": 0.2, "teapot": 0.15}):
        p = _imagenet(mass)
        vote = hierarchy_vote(p, labels)
        # the reference: every node's summed probability, looped in Python; the smallest node above 1/2 wins
        sums = [(len(classes), -float(p[0, list(classes)].sum()), i) for i, classes in enumerate(tree.classes)]
        _, minus_score, best = min(t for t in sums if -t[1] > 0.5)
        assert (vote.classes, vote.label) == (tree.classes[best], tree.names[best])
        assert vote.score == pytest.approx(-minus_score, rel=1e-6)
        # ImageNet's 'cup' is WordNet's cup.n.06, a punch (a beverage): no node below 'physical entity' holds it
        # with the coffee mug, so a cup/mug split answers a node above the mug only (correct but general)
        assert mug in vote.classes and cup not in vote.classes
        assert vote.is_above([cup, mug]) and not vote.is_within([cup, mug])
    # a mug and a teapot meet at vessel (23 classes); a mug and a beer glass (a glass, not a vessel) at container (100)
    vessel = hierarchy_vote(_imagenet({"coffee mug": 0.3, "teapot": 0.25}), labels)
    assert (vessel.label, len(vessel.classes)) == ("vessel", 23) and {mug, labels.index("teapot")} <= set(vessel.classes)
    container = hierarchy_vote(_imagenet({"coffee mug": 0.3, "beer glass": 0.25}), labels)
    assert (container.label, len(container.classes)) == ("container", 100) and set(vessel.classes) < set(container.classes)


def test_hierarchy_vote_without_wnids_is_the_soft_vote():
    p = _probs(2)
    assert hierarchy_vote(p, LABELS) == soft_vote(p, LABELS)
