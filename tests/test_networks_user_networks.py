"""A user's own networks everywhere a network name goes: the CLI, ``networks add/list/remove``, studies, libraries, the app."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from app_client import app_client, wait_done
from card_files import write_card

from viewvote.cli.main import main
from viewvote.errors import SettingsError
from viewvote.networks import add_network, config_dir, get_network_spec, list_networks, registered_cards, remove_network
from viewvote.networks.cards import CardError
from viewvote.pipeline.classifier import ViewClassifier
from viewvote.pipeline.references import build_library
from viewvote.references.library import load_library
from viewvote.study import StudyFileError, run_study


@pytest.fixture
def own_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "config"
    monkeypatch.setenv("VIEWVOTE_CONFIG", str(folder))
    return folder


def test_networks_add_list_remove(own_config: Path, lite0_files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["networks", "add", str(lite0_files["onnx"])]) == 0
    assert "added lite0 (onnx, 1000 labels, input 224 px)" in capsys.readouterr().out
    assert registered_cards() == {"lite0": str(lite0_files["onnx"].resolve())}
    assert config_dir() == own_config
    assert json.loads((own_config / "networks.json").read_text())["networks"]["lite0"]["format"] == "onnx"
    assert "lite0" in list_networks() and get_network_spec("lite0").weights_id.startswith("card:lite0:")
    assert main(["networks", "list"]) == 0
    listing = capsys.readouterr().out
    assert f"lite0                            onnx         ok  {lite0_files['onnx'].resolve()}" in listing
    # another card of the same name, and a built-in name, are refused; nothing is written
    other = write_card(lite0_files["onnx"].parent / "other.toml", "lite0.onnx", 'name = "lite0"\n')
    assert main(["networks", "add", str(other)]) == 2
    assert "registered already" in capsys.readouterr().err
    builtin = write_card(lite0_files["onnx"].parent / "builtin.toml", "lite0.onnx", 'name = "efficientnet_lite0"\n')
    with pytest.raises(CardError, match="is a built-in network"):
        add_network(builtin)
    assert set(registered_cards()) == {"lite0"}
    assert main(["networks", "remove", "lite0"]) == 0
    assert registered_cards() == {}
    assert main(["networks", "remove", "lite0"]) == 2
    assert "no network 'lite0' was added" in capsys.readouterr().err


def test_a_registered_card_whose_file_is_gone_is_listed_as_broken(
    own_config: Path, lite0_files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    onnx = tmp_path / "gone.onnx"
    onnx.symlink_to(lite0_files["onnx"].with_suffix(".onnx"))
    add_network(write_card(tmp_path / "gone.toml", onnx.name))
    onnx.unlink()
    with pytest.raises(CardError, match=r"network 'gone' \(added from .*gone.toml\): .*no such file"):
        get_network_spec("gone")
    assert main(["networks", "list"]) == 0
    assert "gone                             ?            broken:" in capsys.readouterr().out
    remove_network("gone")


@pytest.mark.slow
def test_a_study_runs_a_card_in_its_dask_workers(lite0_files: dict[str, Path], tmp_path: Path, frypan_path: Path) -> None:
    """The card travels by path: a worker process that never saw it reads it again (and gets the same weights id)."""
    card = tmp_path / "cards" / "lite0.toml"
    card.parent.mkdir()
    write_card(card, str(lite0_files["onnx"].with_suffix(".onnx")))
    study = tmp_path / "study.toml"
    study.write_text(
        f"""
networks = [{{card = "cards/lite0.toml"}}, {{name = "efficientnet_lite0", runtime = "openvino"}}]
aggregations = ["majority", "soft"]
[views]
azimuth_step = 60
polar_step = 30
[[objects]]
name = "frypan"
files = ["{frypan_path}"]
up = "z"
labels = ["frying pan"]
"""
    )
    result = run_study(study, tmp_path / "out", workers=1, store=tmp_path / "v.db")
    assert not result.failures
    data = json.loads((tmp_path / "out" / "study.json").read_text())
    by_network = {t["network"]: t for t in data["tasks"]}
    assert set(by_network) == {"lite0", "efficientnet_lite0"}
    assert by_network["lite0"]["labels"] == by_network["efficientnet_lite0"]["labels"]
    assert by_network["lite0"]["labels"]["majority"] == "frying pan"
    assert result.study.networks[0].card == str(card.resolve())
    bad = tmp_path / "bad.toml"
    bad.write_text(study.read_text().replace("cards/lite0.toml", "cards/none.toml"))
    with pytest.raises(StudyFileError, match=r"networks\[0\]: .*none.toml: no such file"):
        run_study(bad, tmp_path / "bad-out", workers=0)
    assert not (tmp_path / "bad-out").exists()


@pytest.mark.slow
def test_reference_libraries_of_card_networks(lite0_files: dict[str, Path], tmp_path: Path, three_objects, renderer) -> None:
    """A timm folder and an ONNX file give penultimate features like the built-in entry; an OpenVINO IR its output layer."""

    def library(network: str, descriptor: str = "") -> Path:
        text = [f'network = "{network}"', "[views]", "azimuth_step = 60", descriptor]
        for label, (files, up) in three_objects.items():
            text += ["[[references]]", f'label = "{label}"', f"files = {json.dumps(files)}", f'up = "{up}"']
        path = tmp_path / f"library-{Path(network).stem}.toml"
        path.write_text("\n".join(text) + "\n")
        return path

    with ViewClassifier(tmp_path / "store.db", renderer=renderer) as classifier:
        built_in = build_library(load_library(library("efficientnet_lite0")), classifier)
        timm_folder = build_library(load_library(library(str(lite0_files["timm"]))), classifier)
        assert timm_folder.network == "lite0_timm" and len(timm_folder) == 3
        assert abs(timm_folder.descriptors - built_in.descriptors).max() < 1e-2  # the same network, another file
        # an ONNX file relative to the library file: its head's input (the graph gets it as a second output)
        (tmp_path / "lite0.onnx").symlink_to(lite0_files["onnx"].with_suffix(".onnx"))
        write_card(tmp_path / "lite0.toml", "lite0.onnx")
        onnx_library = build_library(load_library(library("lite0.onnx")), classifier)
        assert onnx_library.network == "lite0" and onnx_library.settings.layer == "penultimate"
        assert abs(onnx_library.descriptors - built_in.descriptors).max() < 1e-2
        logits = build_library(load_library(library(str(tmp_path / "lite0.toml"), '[descriptor]\nlayer = "logits"')), classifier)
        assert logits.settings.layer == "logits" and len(logits) == 3
        with pytest.raises(SettingsError, match='gives only its output as features: set layer = "logits"'):
            build_library(load_library(library(str(lite0_files["openvino"]))), classifier)


def test_the_app_lists_added_cards_and_refuses_paths(own_config: Path, lite0_files: dict[str, Path], tmp_path: Path) -> None:
    add_network(lite0_files["onnx"])
    for client in app_client(tmp_path):
        networks = {n["name"]: n for n in client.get("/api/networks").json()["networks"]}
        assert networks["lite0"]["added"] is True and networks["lite0"]["weights"].startswith("card:lite0:")
        assert "efficientnet_lite0" in networks
        assert client.get("/api/networks/lite0/labels").status_code == 200
        path = str(lite0_files["onnx"])
        assert client.get(f"/api/networks/{path.replace('/', '%2F')}/labels").status_code == 404
        answer = client.post("/api/jobs", json={"model": "sample-frying_pan", "networks": [path]})
        assert answer.status_code in (400, 422) and "give a network's name" in answer.text
        views = {"azimuth_step": 90, "max_polar": 90}
        job = client.post("/api/jobs", json={"model": "sample-frying_pan", "networks": ["lite0"], "views": views})
        assert job.status_code == 202, job.text
        done = wait_done(client, job.json()["id"])  # in the app's job worker process, which reads the card by name
        assert done["status"] == "done", done
