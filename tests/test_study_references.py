"""A study with a reference library: every object recognised by example too, scored against its category."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from viewvote._checker import package_path
from viewvote.study import load_study, run_study
from viewvote.study.spec import StudyFileError

HEAD = """
networks = ["efficientnet_lite0"]
aggregations = ["area"]
references = "{library}"
[views]
azimuth_step = 60
[categories]
mug = "mug.n.04"
toy = "plaything.n.01"
"""


def test_a_library_that_does_not_check_is_a_study_file_problem(tmp_path: Path, write_study, mug_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[references]]\nlabel = "x"\nfiles = ["gone.obj"]\n')
    path = write_study(tmp_path, [{"name": "mug", "files": [str(mug_path)], "labels": ["cup"]}], HEAD.format(library=bad))
    with pytest.raises(StudyFileError, match=r"references: .*bad.toml: references\[0\].files: missing file gone.obj"):
        load_study(path)


@pytest.mark.slow
def test_objects_are_recognised_by_example_in_a_study(tmp_path: Path, write_study, three_library: Path, assets: Path) -> None:
    porcelain = assets / "turbosquid_objects" / "porcelain_mug" / "porcelain_mug.obj"
    duck = package_path("pkg:pybullet_data/duck.obj")
    objects = [
        {"name": "porcelain_mug", "files": [str(porcelain)], "up": "z", "labels": ["coffee mug"], "category": "mug"},
        {"name": "duck", "files": [str(duck)], "up": "y", "category": "toy"},
    ]
    path = write_study(tmp_path, objects, HEAD.format(library=three_library))
    store = tmp_path / "v.db"
    result = run_study(path, tmp_path / "out", workers=0, store=store)
    entries = {e["object"]: e for e in result.tasks}
    mug = entries["porcelain_mug"]["references"]
    assert mug["label"] == "mug" and mug["right"] is True and mug["library"] == str(three_library)
    assert entries["duck"]["references"]["right"] is False
    summary = result.data["references"][0]
    assert (summary["network"], summary["n"], summary["right"]) == ("efficientnet_lite0", 2, 1)
    report = (tmp_path / "out" / "report.html").read_text()
    assert "Recognition by example" in report
    assert json.loads((tmp_path / "out" / "study.json").read_text())["study"]["references"] == str(three_library)
    # the descriptor pass classified the views too: the views tasks were store hits
    assert all(not e["computed"] for e in result.tasks)
