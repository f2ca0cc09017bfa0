"""Recognition by example, measured: instance recognition, category by example, open set, the bundled library.

Run ``python benchmarks/references_collect.py`` first (it describes every household3d and realscan
member and its simulated queries into a result store), then ``python benchmarks/bench_references.py``:
it reads the stored view features back (no rendering), writes ``benchmarks/results/references.json``,
prints the README's tables and, with ``--write-bundled``, writes the bundled library
(``viewvote/data/references/bundled-efficientnet_lite0.npz``).

* **Descriptor choices**: layer (penultimate features or logits) x view pooling (area-weighted mean,
  plain mean, max) x centring (the mean of the other members, none) x label score (nearest
  reference, centroid), and the references' views (210, or the 105 / 42 / 21 of coarser sub-grids).
* **Instance recognition**: every member is a reference of its own name (221); the queries are its
  simulated point cloud, one-sided partial scan and reconstruction (``references_collect.py``).
* **Category by example**: household3d's 37 categories with k = 1, 3, 5 references drawn per category
  from the members other than the query (10 draws per query), the query being the member's model.
* **Open set**: the categories split in two halves at random (10 splits); the library holds every
  member of one half (not the query); queries of the other half should come back unknown at the
  threshold calibrated on the library by leave-one-out.
* **The realscan suite with the bundled library**: every member of both suites as a reference by
  category, the query and its copies (same mesh signature) left out; the answer is right when its
  WordNet synset is one of the accepted classes' synsets or a hypernym of one (a coffee mug is
  answered "cup", a desk "table"), against the plain ImageNet vote (area, the same 210 views).
  A second score asks for the object's own category.
* **Fusion**: the library's answer, or the ImageNet vote's class when that class lies under one of
  the library's best three labels (WordNet).
* **Cost**: descriptor seconds per reference and per query, a 150-reference library's build time.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from viewvote._files import write_json_atomic
from viewvote.aggregate.votes import VOTES, solid_angle_weights
from viewvote.evaluate.intervals import wilson_interval
from viewvote.model.geometry import mesh_signature
from viewvote.networks import get_labels, resolve_target
from viewvote.networks.labels import IMAGENET_1K
from viewvote.networks.wordnet import get_wordnet, synset_of_wnid
from viewvote.references.descriptors import l2_normalise, pool_views
from viewvote.references.library import ReferenceLibrary, ReferenceSettings, bundled_path
from viewvote.references.match import calibrate_threshold, label_similarities, loo_scores
from viewvote.settings import DEFAULT_AGGREGATION
from viewvote.store import ResultStore
from viewvote.study import load_study, suite_path

RESULTS = Path(__file__).parent / "results"
NETWORK = "efficientnet_lite0"
REFERENCE_STEP, QUERY_STEP = 12.0, 24.0
SUBGRIDS = (12, 24, 60, 120)
"""Azimuth steps of the references' view subsets (every one a sub-grid of the 12-degree grid)."""
DRAWS = 10
SEED = 0

Variant = tuple[str, str, bool]  # layer, pooling ('area', 'mean', 'max'), view-normalised


def stored_features(
    store: ResultStore,
) -> dict[tuple[str, float, str], tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.int64]]]:
    """(model sha256, azimuth step, layer) -> (features, polar, azimuth index) of every stored descriptors run."""
    out = {}
    for run in store.list_runs("descriptors"):
        step = float(run.settings["views"]["azimuth_step"])
        p = store.load_predictions(run)
        out[(str(run.model_sha256), step, str(run.settings["layer"]))] = (
            p.probabilities.astype(np.float32),
            p.polar,
            p.azimuth_index,
        )
    return out


def pooled(features: NDArray[np.float32], polar: NDArray[np.float64], how: str) -> NDArray[np.float64]:
    """The (D,) descriptor of one variant's pooling."""
    if how == "area":
        return pool_views(features, solid_angle_weights(polar), "mean")
    return pool_views(features, None, how)


def subgrid(azimuth_index: NDArray[np.int64], step: int) -> NDArray[np.bool_]:
    """The views of the 12-degree grid that also lie on the ``step``-degree grid."""
    return azimuth_index % (step // int(REFERENCE_STEP)) == 0


def normalise(x: NDArray[np.float64], mean: NDArray[np.float64] | None) -> NDArray[np.float64]:
    return l2_normalise(x - mean if mean is not None else x)


def share(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson_interval(k, n)
    return {"k": int(k), "n": int(n), "share": k / n if n else float("nan"), "interval": [lo, hi]}


# ------------------------------------------------------------------------------------------------


def instance_recognition(
    refs: NDArray[np.float64], queries: dict[str, tuple[list[int], NDArray[np.float64]]], centre: bool, match: str
) -> dict[str, Any]:
    """Top-1 of each query kind over the library of every member (labels: the members' own names)."""
    mean = refs.mean(axis=0) if centre else None
    unit = normalise(refs, mean)
    names = [str(i) for i in range(len(refs))]
    out = {}
    for kind, (owners, q) in queries.items():
        scores = label_similarities(normalise(q, mean), unit, names, names, match)
        best = scores.argmax(axis=1)
        out[kind] = share(int(sum(int(names[b]) == o for b, o in zip(best, owners, strict=True))), len(owners))
    return out


def category_kshot(
    descriptors: NDArray[np.float64],
    categories: list[str],
    k: int,
    centre: bool,
    match: str,
    rng: np.random.Generator,
    draws: int = DRAWS,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Accuracy of category by example with ``k`` references per category (the query never among them)."""
    n = len(descriptors)
    total = descriptors.sum(axis=0)
    cats = sorted(set(categories))
    members = {c: [i for i in range(n) if categories[i] == c] for c in cats}
    right = np.zeros(n)
    for q in range(n):
        mean = (total - descriptors[q]) / (n - 1) if centre else None
        query = normalise(descriptors[q : q + 1], mean)
        for _ in range(draws):
            chosen, labels = [], []
            for c in cats:
                others = [i for i in members[c] if i != q]
                pick = rng.choice(others, size=min(k, len(others)), replace=False)
                chosen += list(pick)
                labels += [c] * len(pick)
            scores = label_similarities(query, normalise(descriptors[chosen], mean), labels, cats, match)[0]
            right[q] += cats[int(scores.argmax())] == categories[q]
    right /= draws
    per = {c: {"n": len(members[c]), "accuracy": float(right[members[c]].mean())} for c in cats}
    lo, hi = wilson_interval(round(float(right.sum())), n)
    return {"k": k, "n": n, "accuracy": float(right.mean()), "interval": [lo, hi]}, per


def open_set(
    descriptors: NDArray[np.float64],
    categories: list[str],
    centre: bool,
    match: str,
    rng: np.random.Generator,
    share_unknown: float,
    splits: int = DRAWS,
) -> dict[str, Any]:
    """Unknown-category queries marked unknown, and the known queries' accuracy with and without the threshold."""
    cats = sorted(set(categories))
    marked = unknown_n = known_right = known_right_kept = known_n = 0
    thresholds = []
    for _ in range(splits):
        known = set(rng.choice(cats, size=len(cats) // 2, replace=False))
        in_library = [i for i, c in enumerate(categories) if c in known]
        mean = descriptors[in_library].mean(axis=0) if centre else None
        unit_all = normalise(descriptors[in_library], mean)
        labels_all = [categories[i] for i in in_library]
        # calibrated once per split on the whole library (a query in it is left out of the matching only)
        _, loo_unknown = loo_scores(unit_all, labels_all, None, match)
        threshold = calibrate_threshold(loo_unknown, share_unknown)
        thresholds.append(threshold)
        position = {i: k for k, i in enumerate(in_library)}
        for q in range(len(descriptors)):
            keep = [k for k, i in enumerate(in_library) if i != q]
            labels = [labels_all[k] for k in keep]
            distinct = sorted(set(labels))
            scores = label_similarities(normalise(descriptors[q : q + 1], mean), unit_all[keep], labels, distinct, match)[0]
            best = int(scores.argmax())
            is_unknown = scores[best] < threshold
            if q in position:
                known_n += 1
                ok = distinct[best] == categories[q]
                known_right += ok
                known_right_kept += ok and not is_unknown
            else:
                unknown_n += 1
                marked += is_unknown
    return {
        "unknown_share_setting": share_unknown,
        "unknown_marked": share(marked, unknown_n),
        "known_accuracy": share(known_right, known_n),
        "known_accuracy_with_threshold": share(known_right_kept, known_n),
        "cost_points": 100 * (known_right - known_right_kept) / max(1, known_n),
        "threshold_mean": float(np.mean(thresholds)),
    }


# ------------------------------------------------------------------------------------------------
# The realscan suite with the bundled library


def accepted_synsets(labels: Sequence[str]) -> set[str]:
    """The synsets of the ImageNet classes an object's accepted labels resolve to."""
    classes = get_labels(IMAGENET_1K.name)
    out = set()
    for i in resolve_target(list(labels), classes):
        synset = synset_of_wnid(IMAGENET_1K.wnids()[i]) if callable(getattr(IMAGENET_1K, "wnids", None)) else None
        if synset is not None:
            out.add(synset.name())
    return out


def related(answer_synset: str, accepted: set[str]) -> bool:
    """The answer is an accepted class's synset or one of its hypernyms."""
    wn = get_wordnet()
    for name in accepted:
        synset = wn.synset(name)
        if answer_synset == name or any(answer_synset == h.name() for path in synset.hypernym_paths() for h in path):
            return True
    return False


def instance_results(
    all_refs: NDArray[np.float64],
    stacked: dict[str, tuple[list[int], NDArray[np.float64]]],
    members: list[dict[str, Any]],
    failures: dict[str, list[str]],
    centre: bool,
    match: str,
) -> tuple[dict[str, Any], dict[str, list[tuple[str, str]]]]:
    """Instance recognition of every query kind (centred and not) and the confused pairs."""
    if not stacked:
        return {}, {}
    inst = instance_recognition(all_refs, stacked, centre, match)
    for kind in inst:
        inst[kind]["failed_reconstructions"] = failures.get(kind, [])
    inst_plain = instance_recognition(all_refs, stacked, False, match)
    print("instance", inst, flush=True)
    wrong = {}
    mean = all_refs.mean(axis=0)
    for kind, (owners, q) in stacked.items():
        scores = normalise(q, mean) @ normalise(all_refs, mean).T
        wrong[kind] = [
            (members[o]["name"], members[int(b)]["name"])
            for o, b in zip(owners, scores.argmax(axis=1), strict=True)
            if int(b) != o
        ]
    return {"n_references": len(members), "centred": inst, "not_centred": inst_plain}, wrong


def failure_sheet(
    store: ResultStore, members: list[dict[str, Any]], descriptors: NDArray[np.float64], path: Path, most: int = 30
) -> list[dict[str, str]]:
    """Contact sheet of category by example with every other member as a reference: each wrong query beside
    its nearest (wrong) reference and its nearest same-category member (one side view each)."""
    from viewvote.render import contact_sheet, write_png

    n = len(members)
    mean_all = descriptors.sum(axis=0)
    thumbs = {}
    for run in store.list_runs("views"):
        if float(run.settings["views"]["azimuth_step"]) == REFERENCE_STEP and run.cache_key:
            thumbs[str(run.model_sha256)] = (store.get_thumbnails(run.cache_key), run)
    rows, tiles, captions = [], [], []
    for q in range(n):
        mean = (mean_all - descriptors[q]) / (n - 1)
        unit = normalise(descriptors, mean)
        sims = unit @ unit[q]
        sims[q] = -np.inf
        nearest = int(np.argmax(sims))
        if members[nearest]["category"] == members[q]["category"] or len(rows) >= most:
            continue
        own = [i for i in range(n) if i != q and members[i]["category"] == members[q]["category"]]
        best_own = max(own, key=lambda i: sims[i])
        rows.append(
            {
                "query": members[q]["name"],
                "category": members[q]["category"],
                "nearest": members[nearest]["name"],
                "nearest_category": members[nearest]["category"],
            }
        )
        for i, caption in (
            (q, f"{members[q]['category']}: {members[q]['name']}"),
            (nearest, f"-> {members[nearest]['category']}"),
            (best_own, "same category"),
        ):
            images, run = thumbs[members[i]["sha256"]]
            p = store.load_predictions(run)
            side = int(np.flatnonzero((np.round(p.polar) == 90) & (p.azimuth_index == 2))[0])
            tiles.append(images[side])
            captions.append(caption[:28])
    if tiles:
        write_png(path, contact_sheet(np.stack(tiles), columns=6, labels=captions, tile=112))
    return rows


def _pct(x: dict[str, Any]) -> str:
    lo, hi = x["interval"]
    return f"{100 * x['share']:.0f} % ({x['k']}/{x['n']}; {100 * lo:.0f}-{100 * hi:.0f})"


def tables(result: dict[str, Any]) -> str:
    """The README's tables (Markdown) of a results file."""
    out = ["| instance recognition (221 references) | top-1, centred (Wilson 95 %) | not centred |", "|---|---|---|"]
    for kind, row in result.get("instance", {}).get("centred", {}).items():
        out.append(f"| {kind} | {_pct(row)} | {_pct(result['instance']['not_centred'][kind])} |")
    out += ["", "| category by example (household3d, 37 categories) | accuracy (Wilson 95 %) |", "|---|---|"]
    for k, row in result["category"].items():
        lo, hi = row["interval"]
        out.append(f"| k = {k[1:]} reference(s) per category | {100 * row['accuracy']:.0f} % ({100 * lo:.0f}-{100 * hi:.0f}) |")
    out += [
        "",
        "| open set: unknown_share | unknown queries marked unknown | known accuracy | with the threshold | cost (points) |",
    ]
    out.append("|---|---|---|---|---|")
    for row in result["open_set"]:
        out.append(
            f"| {row['unknown_share_setting']} | {_pct(row['unknown_marked'])} | {_pct(row['known_accuracy'])} | "
            f"{_pct(row['known_accuracy_with_threshold'])} | {row['cost_points']:.0f} |"
        )
    r = result["realscan_bundled"]
    out += ["", "| realscan suite (25), same 210 views | right (Wilson 95 %) |", "|---|---|"]
    for key, title in (
        ("vote", "ImageNet area vote (accepted labels)"),
        ("library", "`--references bundled` (accepted labels, WordNet)"),
        ("library_category", "`--references bundled` (the object's own category)"),
        ("fused", "fusion: the vote's class when under one of the library's best 3"),
        ("vote_first", "fusion: the vote's class when under any library label"),
        ("category_in_library", "ceiling: the object's category has another member in the library"),
    ):
        out.append(f"| {title} | {_pct(r[key])} |")
    out += ["", "| descriptor | k = 1 | k = 5 |", "|---|---|---|"]
    for row in result["descriptor_choices"]:
        k1 = "-" if row["k1"] is None else f"{100 * row['k1']:.1f} %"
        centre = "centred" if row["centre"] else "not centred"
        out.append(f"| {row['layer']}, {row['pooling']}, {centre}, {row['match']} | {k1} | {100 * row['k5']:.1f} % |")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--store", type=Path, default=Path("/tmp/refs/store.db"))
    parser.add_argument("--draws", type=int, default=DRAWS)
    parser.add_argument("--write-bundled", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS / "references.json")
    args = parser.parse_args()
    start = time.perf_counter()
    listing = json.loads(args.store.with_name("queries.json").read_text())
    members = list(listing["references"].values())
    with ResultStore(args.store) as store:
        features = stored_features(store)
        predictions = {
            str(r.model_sha256): store.load_predictions(r)
            for r in store.list_runs("views")
            if float(r.settings["views"]["azimuth_step"]) == REFERENCE_STEP
        }
    categories_of: dict[str, str] = {}  # category word -> synset
    category_of: dict[tuple[str, str], str | None] = {}  # (suite, member) -> its category, read from the suite now
    for suite in ("household3d", "realscan"):
        study = load_study(suite_path(suite))
        categories_of.update(study.categories)
        category_of.update({(suite, o.name): o.category for o in study.objects})
    for m in members:
        m["category"] = category_of[(m["suite"], m["name"])]
    print(f"read {len(features)} feature sets of {len(members)} members in {time.perf_counter() - start:.0f} s", flush=True)

    def ref(m: dict[str, Any], layer: str, how: str, step: int = int(REFERENCE_STEP)) -> NDArray[np.float64]:
        f, polar, az = features[(m["sha256"], REFERENCE_STEP, layer)]
        keep = subgrid(az, step)
        return pooled(f[keep], polar[keep], how)

    h3d = [m for m in members if m["suite"] == "household3d"]
    h3d_categories = [m["category"] for m in h3d]
    result: dict[str, Any] = {
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "network": NETWORK,
    }

    # -- descriptor choices on category by example (k = 1 and 5) and instance recognition (points) --
    choices = []
    for layer in ("penultimate", "logits"):
        for how in ("area", "mean", "max"):
            d = np.stack([ref(m, layer, how) for m in h3d])
            for centre in (True, False):
                for match in ("nearest", "centroid"):
                    row: dict[str, Any] = {"layer": layer, "pooling": how, "centre": centre, "match": match}
                    for k in (1, 5):
                        if k == 1 and match == "centroid":
                            row["k1"] = None  # one reference: the centroid is the reference
                            continue
                        row[f"k{k}"] = category_kshot(
                            d, h3d_categories, k, centre, match, np.random.default_rng(SEED), max(2, args.draws // 2)
                        )[0]["accuracy"]
                    choices.append(row)
                    print("choice", row, flush=True)
    result["descriptor_choices"] = choices
    views_rows = []
    for step in SUBGRIDS:
        d = np.stack([ref(m, "penultimate", "area", step) for m in h3d])
        acc = category_kshot(d, h3d_categories, 1, True, "nearest", np.random.default_rng(SEED), max(2, args.draws // 2))[0][
            "accuracy"
        ]
        views_rows.append({"azimuth_step": step, "views": int(360 / step) * 7, "k1": acc})
        print("views", views_rows[-1], flush=True)
    result["reference_views"] = views_rows

    # -- the chosen descriptor: penultimate, area mean, centred, nearest -----------------------
    layer, how, centre, match = "penultimate", "area", True, "nearest"
    result["chosen"] = {"layer": layer, "pooling": how, "centre": centre, "match": match}
    all_refs = np.stack([ref(m, layer, how) for m in members])
    index = {m["name"]: i for i, m in enumerate(members)}
    queries: dict[str, tuple[list[int], list[NDArray[np.float64]]]] = defaultdict(lambda: ([], []))
    failures: dict[str, list[str]] = defaultdict(list)
    query_seconds: list[float] = []
    for name, row in listing["queries"].items():
        for kind, q in row["kinds"].items():
            if "error" in q:
                failures[kind].append(name)
                continue
            f, polar, _ = features[(q["sha256"], QUERY_STEP, layer)]
            queries[kind][0].append(index[name])
            queries[kind][1].append(pooled(f, polar, how))
            query_seconds.append(q["describe_s"])
    stacked = {kind: (owners, np.stack(vs)) for kind, (owners, vs) in queries.items()}
    result["instance"], result["instance_confusions"] = instance_results(all_refs, stacked, members, failures, centre, match)

    # -- category by example, k = 1, 3, 5 --------------------------------------------------------
    d = np.stack([ref(m, layer, how) for m in h3d])
    kshot = {}
    for k in (1, 3, 5):
        summary, per = category_kshot(d, h3d_categories, k, centre, match, np.random.default_rng(SEED), args.draws)
        kshot[f"k{k}"] = {**summary, "per_category": per}
        print("k-shot", summary, flush=True)
    result["category"] = kshot
    # and with the point-cloud queries against model references
    with ResultStore(args.store) as store:
        result["category_failures"] = failure_sheet(store, h3d, d, RESULTS / "references_failures.png")
    # -- open set ----------------------------------------------------------------------------------
    result["open_set"] = [
        open_set(d, h3d_categories, centre, match, np.random.default_rng(SEED), s, max(2, args.draws // 2))
        for s in (0.8, 0.9, 0.95)
    ]
    print("open set", result["open_set"], flush=True)

    # -- the realscan suite with the bundled library -------------------------------------------
    signatures = {m["name"]: mesh_signature(m["files"]) for m in members}
    real = [m for m in members if m["suite"] == "realscan"]
    labels_all = [m["category"] for m in members]
    rows = []
    for m in real:
        keep = [not signatures[o["name"]].is_copy_of(signatures[m["name"]]) for o in members]
        lib_idx = [i for i, k in enumerate(keep) if k]
        mean = all_refs[lib_idx].mean(axis=0)
        unit = normalise(all_refs[lib_idx], mean)
        labels = [labels_all[i] for i in lib_idx]
        distinct = sorted(set(labels))
        scores = label_similarities(
            normalise(all_refs[index[m["name"]] : index[m["name"]] + 1], mean), unit, labels, distinct, match
        )[0]
        order = np.argsort(-scores)
        answer = distinct[int(order[0])]
        accepted = accepted_synsets(m["labels"])
        synset = categories_of[answer]
        vote = VOTES[DEFAULT_AGGREGATION](predictions[m["sha256"]]).label
        vote_right = bool(
            resolve_target(list(m["labels"]), get_labels(IMAGENET_1K.name))
            and vote in {get_labels(IMAGENET_1K.name)[i] for i in resolve_target(list(m["labels"]), get_labels(IMAGENET_1K.name))}
        )
        top3 = [distinct[int(i)] for i in order[:3]]
        fused = answer
        vote_synset = None
        classes = get_labels(IMAGENET_1K.name)
        if vote in classes:
            vote_synset = (
                synset_of_wnid(IMAGENET_1K.wnids()[classes.index(vote)])
                if callable(getattr(IMAGENET_1K, "wnids", None))
                else None
            )
        vote_first = answer  # the vote's class when it lies under any of the library's labels, else the library's answer
        if vote_synset is not None:
            for label in top3:
                if related(categories_of[label], {vote_synset.name()}):
                    fused = label
                    break
            under = [label for label in distinct if related(categories_of[label], {vote_synset.name()})]
            if under:
                vote_first = max(under, key=lambda label: scores[distinct.index(label)])
        rows.append(
            {
                "name": m["name"],
                "accepted": m["labels"],
                "category": m["category"],
                "answer": answer,
                "similarity": float(scores[order[0]]),
                "next": top3[1:],
                "right": related(synset, accepted),
                "category_right": answer == m["category"],
                "vote": vote,
                "vote_right": vote_right,
                "fused": fused,
                "fused_right": related(categories_of[fused], accepted),
                "vote_first": vote_first,
                "vote_first_right": related(categories_of[vote_first], accepted),
                "left_out": [members[i]["name"] for i, k in enumerate(keep) if not k],
                "category_in_library": any(labels_all[i] == m["category"] for i in lib_idx),
            }
        )
    n = len(rows)
    result["realscan_bundled"] = {
        "library": share(sum(r["right"] for r in rows), n),
        "library_category": share(sum(r["category_right"] for r in rows), n),
        "vote": share(sum(r["vote_right"] for r in rows), n),
        "fused": share(sum(r["fused_right"] for r in rows), n),
        "vote_first": share(sum(r["vote_first_right"] for r in rows), n),
        "category_in_library": share(sum(r["category_in_library"] for r in rows), n),
        "objects": rows,
    }
    print("realscan", {k: v for k, v in result["realscan_bundled"].items() if k != "objects"}, flush=True)

    # -- cost --------------------------------------------------------------------------------------
    ref_seconds = [m["seconds"] for m in members]
    result["cost"] = {
        "reference_s_median": float(np.median(ref_seconds)),
        "reference_views": 210,
        "query_s_median": float(np.median(query_seconds)) if query_seconds else None,
        "query_views": 105,
        "library_150_s": float(np.mean(ref_seconds) * 150),
        "runtime": "torch (FeatureRunner), 2 cores",
    }
    result["seconds"] = time.perf_counter() - start
    write_json_atomic(args.out, result)
    print(tables(result))
    print(f"wrote {args.out}")

    if args.write_bundled:
        groups = {}
        for m in members:
            for g, sig in groups.items():
                if signatures[m["name"]].is_copy_of(sig):
                    m["group"] = g
                    break
            else:
                groups[m["name"]] = signatures[m["name"]]
                m["group"] = m["name"]
        library = ReferenceLibrary(
            [f"{m['suite']}/{m['name']}" for m in members],
            labels_all,
            all_refs,
            NETWORK,
            "efficientnet-lite0-57934424.pth",
            ReferenceSettings(centre="library"),
            sha256=[m["sha256"] for m in members],
            groups=[m["group"] for m in members],
            signatures=np.stack([signatures[m["name"]].descriptor for m in members]),
        )
        library.save(bundled_path(NETWORK))
        print(f"wrote {bundled_path(NETWORK)}")


if __name__ == "__main__":
    main()
