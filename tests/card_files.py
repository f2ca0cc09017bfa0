"""The real EfficientNet-Lite0 written to each network file format a model card may name (test data made by the tests).

Every file holds the weights of the built-in ``efficientnet_lite0`` entry, so a card network's
answers can be checked against the built-in one: ONNX (with ``torch.onnx.export``), TorchScript
(``torch.jit.trace``), OpenVINO IR (``openvino.convert_model``), a timm folder (the weights
ported into timm's ``tf_efficientnet_lite0``, whose outputs are identical, saved with timm's own
``save_for_hf``), TFLite (``tests/export_tflite.py``: the flatbuffer written with LiteRT's own schema, no TensorFlow)
and Keras (``tests/export_keras.py``: the same layers in Keras 3 on the torch backend).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from export_keras import export_lite0_keras
from export_tflite import export_lite0_tflite

from viewvote.networks import get_network, imagenet_1k_labels
from viewvote.networks.runtimes import convert_openvino, export_onnx, validation_images

LITE0_CARD = """\
labels = "imagenet-1k"
input_size = 224
resize = "crop"
crop_pct = 0.875
interpolation = "bicubic"
mean = [0.5, 0.5, 0.5]
std = [0.5, 0.5, 0.5]
"""
"""What the built-in entry's preprocessing is, as a card says it."""


def lite0_module() -> Any:
    """The built-in entry's torch module (real ImageNet weights), in eval mode."""
    return get_network("efficientnet_lite0", runtime="torch").module.eval()


def write_card(path: Path, file: str, extra: str = "", body: str = LITE0_CARD) -> Path:
    """A card at ``path`` naming ``file`` (relative to the card), with Lite0's preprocessing and ``extra`` lines."""
    path.write_text(f'file = "{file}"\n{body}{extra}')
    return path


def export_onnx_file(module: Any, folder: Path) -> Path:
    path = folder / "lite0.onnx"
    export_onnx(module, 224, path)
    return path


def export_torchscript(module: Any, folder: Path) -> Path:
    import torch

    path = folder / "lite0.pt"
    with torch.no_grad():
        torch.jit.trace(module, torch.zeros(1, 3, 224, 224)).save(str(path))
    return path


def export_openvino(module: Any, folder: Path) -> Path:
    scratch = folder / "ir"
    scratch.mkdir()
    convert_openvino(module, 224, scratch)
    for suffix in (".xml", ".bin"):
        shutil.move(scratch / f"model{suffix}", folder / f"lite0_ir{suffix}")
    scratch.rmdir()
    return folder / "lite0_ir.xml"


def export_timm_folder(module: Any, folder: Path) -> Path:
    """The Lite0 weights in timm's ``tf_efficientnet_lite0`` (same layers in the same order), saved by timm with the labels."""
    import timm
    from timm.models._hub import save_for_hf

    target = timm.create_model("tf_efficientnet_lite0", pretrained=False).eval()
    ours = [v for k, v in module.state_dict().items() if not k.endswith("num_batches_tracked")]
    keys = [k for k in target.state_dict() if not k.endswith("num_batches_tracked")]
    assert len(ours) == len(keys)
    target.load_state_dict(dict(zip(keys, ours, strict=True)), strict=False)
    out = folder / "lite0_timm"
    save_for_hf(target, out, model_config={"label_names": list(imagenet_1k_labels())})
    config = json.loads((out / "config.json").read_text())
    # the built-in entry's evaluation transform (timm's own default for these TF weights is crop 0.882, bicubic)
    config["pretrained_cfg"].update({"crop_pct": 0.875, "interpolation": "bicubic", "mean": [0.5] * 3, "std": [0.5] * 3})
    (out / "config.json").write_text(json.dumps(config))
    return out


def smooth_images(n: int = 8, seed: int = 3) -> np.ndarray:
    """``n`` (224, 224, 3) uint8 smooth colour fields (network-like, peaked outputs)."""
    return validation_images(224, n, seed=seed)


def export_all(module: Any, folder: Path) -> dict[str, Path]:
    """``module`` in every card format in ``folder``: format -> its card (the timm folder itself: it declares everything)."""
    return {
        "onnx": write_card(folder / "lite0.toml", export_onnx_file(module, folder).name),
        "torchscript": write_card(folder / "lite0_ts.toml", export_torchscript(module, folder).name),
        "openvino": write_card(folder / "lite0_ir.toml", export_openvino(module, folder).name),
        "timm": export_timm_folder(module, folder),
        "tflite": write_card(folder / "lite0_tfl.toml", export_lite0_tflite(module, folder / "lite0_tfl.tflite").name),
        "keras": write_card(folder / "lite0_k.toml", export_lite0_keras(module, folder / "lite0_k.keras").name),
    }
