"""Reference library files: checked before anything is computed; built through the store; matched."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from viewvote.pipeline.classifier import ViewClassifier
from viewvote.pipeline.describe import describe, describe_photos
from viewvote.pipeline.references import build_library
from viewvote.references.library import LibraryFileError, ReferenceLibrary, ReferenceSettings, bundled_mean, load_library


def _write(folder: Path, text: str) -> Path:
    path = folder / "lib.toml"
    path.write_text(text)
    return path


def test_a_bad_library_is_refused_with_one_line_per_problem(tmp_path: Path, mug_path: Path, frypan_path: Path) -> None:
    path = _write(
        tmp_path,
        f"""
network = "efficientnet_lite9"
colour = "red"
[[references]]
label = "mug"
files = ["{mug_path}"]
[[references]]
label = "Mug "
files = ["{frypan_path}"]
[[references]]
label = "pan"
files = ["missing.obj"]
[[references]]
label = "mug"
files = ["{mug_path}"]
[[references]]
label = "part"
files = ["{mug_path}"]
photos = ["a.jpg"]
""",
    )
    with pytest.raises(LibraryFileError) as caught:
        load_library(path)
    lines = str(caught.value).splitlines()
    assert all(line.startswith(f"{path}: ") for line in lines)
    text = "\n".join(lines)
    assert "unknown key 'colour'" in text
    assert "network: " in text and "efficientnet_lite0" in text  # the unknown network, with the close names
    assert "'Mug' is 'mug' spelled another way" in text
    assert "missing file missing.obj" in text
    assert "lists the same files as references[0]" in text
    assert "either files (a 3D model) or photos, not both" in text
    assert len(lines) == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib.toml"]  # nothing written


def test_not_toml_and_no_references(tmp_path: Path) -> None:
    with pytest.raises(LibraryFileError, match="not a readable TOML file"):
        load_library(_write(tmp_path, "network = "))
    with pytest.raises(LibraryFileError, match=r"expected one or more \[\[references\]\] tables"):
        load_library(_write(tmp_path, 'network = "efficientnet_lite0"'))
    with pytest.raises(LibraryFileError, match="no such library file"):
        load_library(tmp_path / "none.toml")


def test_a_detector_gives_no_features(tmp_path: Path, mug_path: Path) -> None:
    text = f'network = "fasterrcnn_resnet50_fpn"\n[[references]]\nlabel = "mug"\nfiles = ["{mug_path}"]\n'
    with pytest.raises(LibraryFileError, match="gives no features"):
        load_library(_write(tmp_path, text))


def test_photos_are_references_and_the_store_reuses_descriptors(tmp_path: Path, photos: dict[str, np.ndarray]) -> None:
    from PIL import Image

    for name, image in photos.items():
        Image.fromarray(image).save(tmp_path / f"{name}.png")
    path = _write(
        tmp_path,
        '[[references]]\nlabel = "cat"\nphotos = ["chelsea.png"]\n[[references]]\nlabel = "espresso"\nphotos = ["coffee.png"]\n',
    )
    spec = load_library(path)
    with ViewClassifier(tmp_path / "store.db") as classifier:
        first = build_library(spec, classifier)
        counted = classifier.result_store.counters()
        again = build_library(spec, classifier)
        after = classifier.result_store.counters()
    assert counted["descriptors"] == 4  # two photo sets x two layers, computed once
    assert after["descriptors"] == 4 and after["cache_hits"] == counted["cache_hits"] + 2
    np.testing.assert_allclose(first.descriptors, again.descriptors)
    assert first.descriptors.shape == (2, 1280)
    # other photos of the same subjects (mirrored and cropped copies, never references) find their reference
    for name, label in (("chelsea", "cat"), ("coffee", "espresso")):
        image = photos[name][:, ::-1]
        h, w = image.shape[:2]
        Image.fromarray(np.ascontiguousarray(image[h // 10 : h - h // 10, w // 10 : w - w // 10])).save(
            tmp_path / f"{name}-other.png"
        )
        with ViewClassifier(tmp_path / "store.db") as classifier:
            query = describe_photos(classifier, [tmp_path / f"{name}-other.png"], spec.network)
        assert first.match(first.query_descriptor(query)).label == label


def test_settings_are_checked() -> None:
    with pytest.raises(Exception, match="match must be one of nearest, centroid"):
        ReferenceSettings(match="farthest")
    with pytest.raises(Exception, match="needs"):
        ReferenceLibrary([], [], np.zeros((0, 3)), "n", "w")


@pytest.mark.slow
def test_a_real_library_recognises_reconstructions_and_point_clouds(
    three_library: Path, three_objects: dict[str, tuple[list[str], str]], renderer, tmp_path: Path
) -> None:
    from viewvote import ViewSphere, load_model
    from viewvote.pipeline.classifier import ModelSource
    from viewvote.reconstruct import ReconstructSettings, ScanSettings, mesh_to_model, reconstruct_scans, simulate_scans

    sphere = ViewSphere(azimuth_step=60)
    with ViewClassifier(tmp_path / "store.db", renderer=renderer) as classifier:
        library = build_library(load_library(three_library), classifier)
        assert len(library) == 3  # centred on the bundled library's mean (SimpleShot's base mean), not on their own
        np.testing.assert_allclose(library.mean, bundled_mean("efficientnet_lite0"))
        for label, (files, up) in three_objects.items():
            model = load_model(files, up=up)
            scan = ScanSettings(n_scans=15, size=128, unit=0.1 * model.scale, up=up, outliers=0.01)
            scans = simulate_scans(model, scan, renderer=renderer)
            reconstruction = reconstruct_scans(list(scans), ReconstructSettings(turntable_step_deg=scan.step))
            queries = {
                "points": scans.true_cloud(name=f"{label} points"),
                "partial scan": scans.true_cloud(1, name=f"{label} partial"),
                "reconstruction": mesh_to_model(reconstruction.mesh, f"{label} reconstruction"),
            }
            for kind, query in queries.items():
                match = library.match(
                    library.query_descriptor(describe(classifier, ModelSource(query), "efficientnet_lite0", sphere))
                )
                assert (match.label, match.unknown) == (label, False), f"{label} {kind}: {match}"
                assert match.similarity > match.ranking[1][1]


@pytest.mark.slow
def test_an_unrelated_real_object_is_unknown_and_the_cli_says_so(three_library: Path, tmp_path: Path) -> None:
    import json

    from viewvote._checker import package_path
    from viewvote.cli.main import main

    duck = package_path("pkg:pybullet_data/duck.obj")
    assert duck is not None
    out = tmp_path / "out"
    code = main(
        ["classify", str(duck), "--up", "y", "--references", str(three_library), "--azimuth-step", "60", "--out", str(out), "-q"]
    )
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    block = result["references"]
    assert block["unknown"] is True and block["similarity"] < block["threshold"]
    assert result["label"] == "unknown"
    assert result["vote_label"] == result["labels"]["area"]  # the network's vote stays beside it
    assert block["n_references"] == 3 and block["library"] == str(three_library)


@pytest.mark.slow
def test_a_query_that_is_a_reference_is_not_matched_to_itself(three_library: Path, mug_path: Path, tmp_path: Path) -> None:
    from viewvote import ViewSphere, classify_model

    result = classify_model(mug_path, views=ViewSphere(azimuth_step=60), references=three_library, store=tmp_path / "s.db")
    assert result.references is not None and result.references["label"] != "mug"
    assert result.label in ("unknown", result.references["label"])
