"""COCO object detectors used as classifiers: torchvision's Mask / Faster R-CNN and Ultralytics YOLO.

A detector votes like a classifier: an image's score for a class is the best confidence of the
detections of that class, 0 when it has none (:func:`detections_to_class_scores`). Scores of
different classes do not sum to 1 (``kind='detector'``). The classes are the 80 COCO categories,
label set :data:`COCO` (``'coco'``), named as torchvision's ``_COCO_CATEGORIES`` without its
``__background__`` and ``N/A`` entries; torchvision's 91-index labels are mapped onto them
(:func:`coco91_to_80`), and Ultralytics' 80 COCO classes are the same names in the same order.

The runners keep the raw detections of the last batch in ``runner.last_detections`` (one
:class:`Detections` per image: boxes, labels, scores, Mask R-CNN masks) for later use.

Input: the whole view, no crop (``crop_pct=1.0``): R-CNNs take 800 px (torchvision's ``min_size``;
the model's own transform normalises with ImageNet mean / std and keeps an 800 px image as it is),
YOLO 640 px (Ultralytics letterboxes and scales to [0, 1] itself). Render views at that size;
other square images are resized (bilinear), non-square ones are still centre-cropped by
:class:`~viewvote.networks.preprocess.Preprocessing`.

Networks
--------
- ``maskrcnn_resnet50_fpn``, ``fasterrcnn_resnet50_fpn``: torchvision (core dependency), COCO_V1
  weights from ``download.pytorch.org`` cached as torchvision caches them
  (``$TORCH_HOME/hub/checkpoints/maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth``), resolved by
  :func:`viewvote.networks.weights.resolve_weights` (explicit file, cache, download; one-line
  :class:`~viewvote.errors.WeightsUnavailableError` offline). The architecture is built as
  torchvision builds it for those weights (frozen batch norm, ``eps=0`` after loading).
- ``yolov8n`` ... ``yolov8x``, ``yolo11n`` ... ``yolo11x``: Ultralytics YOLO, extra ``'yolo'``
  (``pip install 'viewvote[yolo]'``). **Ultralytics is licensed AGPL-3.0** (its code and its
  weights); installing the extra puts AGPL software into the environment. The weights
  (``yolov8n.pt``) come from the ``ultralytics/assets`` GitHub release and are cached in the same
  torch hub folder (``$TORCH_HOME/hub/checkpoints/yolov8n.pt``).

Every builder takes ``random_weights=True`` (random weights: tests, timing), ``score_threshold``
(default 0.05, torchvision's ``box_score_thresh``; YOLO's ``conf`` too), ``max_detections`` per image
(torchvision's 100, Ultralytics' 300), ``keep_masks`` and ``device``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache, partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._extras import require
from ...errors import SettingsError, ViewvoteError, WeightsUnavailableError
from ...settings import RuntimeName
from ..labels import LabelSet
from ..preprocess import Preprocessing
from ..registry import default_device, register_networks
from ..spec import NetworkSpec
from ..weights import TorchHubWeights, Weights, check_weights_options, load_weights, resolve_weights

YOLO_LICENCE = "Ultralytics, AGPL-3.0"
"""The terms of the ``yolo`` extra (code and weights), named with its install line."""
YOLO_ASSETS_URL = "https://github.com/ultralytics/assets/releases/download/v8.4.0/"
DEFAULT_SCORE_THRESHOLD = 0.05

# ---------------------------------------------------------------- COCO labels


def coco_91_categories() -> tuple[str, ...]:
    """torchvision's 91 COCO category slots (``__background__`` at 0, ``N/A`` for unused ids)."""
    from torchvision.models._meta import _COCO_CATEGORIES

    return tuple(_COCO_CATEGORIES)


def _is_class(name: str) -> bool:
    return name not in ("__background__", "N/A")


@cache
def coco_labels() -> tuple[str, ...]:
    """The 80 COCO class names in torchvision's (= Ultralytics') order."""
    return tuple(name for name in coco_91_categories() if _is_class(name))


@cache
def coco91_to_80() -> NDArray[np.int64]:
    """(91,) int64: torchvision's COCO label -> index into :func:`coco_labels`, -1 for background / N/A."""
    table = np.full(len(coco_91_categories()), -1, np.int64)
    index = 0
    for label, name in enumerate(coco_91_categories()):
        if _is_class(name):
            table[label] = index
            index += 1
    return table


COCO = LabelSet("coco", coco_labels)
"""The 80 COCO 2017 detection classes (no WNIDs)."""


# ---------------------------------------------------------------- detections -> class scores


def detections_to_class_scores(labels: NDArray[np.integer], scores: NDArray[np.floating], n_classes: int) -> NDArray[np.float32]:
    """One image's class scores: the best detection confidence of each class, 0 without one.

    Parameters
    ----------
    labels : (K,) int
        Class index of each detection, in ``[0, n_classes)``; negative labels (no class, e.g.
        torchvision's ``N/A`` slots) are ignored.
    scores : (K,) float
        Confidence of each detection.
    n_classes : int

    Returns
    -------
    (n_classes,) float32

    Raises
    ------
    SettingsError
        Mismatched lengths or a label >= ``n_classes``.
    """
    labels = np.asarray(labels, np.int64).reshape(-1)
    scores = np.asarray(scores, np.float32).reshape(-1)
    if labels.shape != scores.shape:
        raise SettingsError(f"{labels.size} labels but {scores.size} scores")
    if labels.size and labels.max() >= n_classes:
        raise SettingsError(f"label {labels.max()} out of range for {n_classes} classes")
    out = np.zeros(n_classes, np.float32)
    keep = labels >= 0
    np.maximum.at(out, labels[keep], scores[keep])
    return out


@dataclass(frozen=True)
class Detections:
    """The detections of one image, in pixels of the network input.

    Attributes
    ----------
    boxes : (K, 4) float32
        ``x0, y0, x1, y1``.
    labels : (K,) int64
        Indices into the ``'coco'`` label set (80 classes).
    scores : (K,) float32
    masks : (K, H, W) bool or None
        Instance masks (Mask R-CNN's soft masks at 0.5), None for box-only detectors.
    """

    boxes: NDArray[np.float32]
    labels: NDArray[np.int64]
    scores: NDArray[np.float32]
    masks: NDArray[np.bool_] | None = None

    def __len__(self) -> int:
        return len(self.labels)

    def class_scores(self, n_classes: int = 80) -> NDArray[np.float32]:
        """(n_classes,) float32: :func:`detections_to_class_scores` of these detections."""
        return detections_to_class_scores(self.labels, self.scores, n_classes)


def _class_score_rows(detections: Sequence[Detections], n_classes: int) -> NDArray[np.float32]:
    rows = [d.class_scores(n_classes) for d in detections]
    return np.stack(rows) if rows else np.zeros((0, n_classes), np.float32)


# ---------------------------------------------------------------- torchvision R-CNNs


@dataclass(frozen=True)
class RcnnEntry:
    """A torchvision COCO detector (ResNet-50 FPN backbone)."""

    name: str
    display_name: str
    model_class: str
    weights_enum: str

    def weights(self) -> Any:
        """Its torchvision weights (``COCO_V1``)."""
        from torchvision.models import detection

        return getattr(detection, self.weights_enum).COCO_V1


RCNN_DETECTORS: tuple[RcnnEntry, ...] = (
    RcnnEntry("maskrcnn_resnet50_fpn", "Mask R-CNN", "MaskRCNN", "MaskRCNN_ResNet50_FPN_Weights"),
    RcnnEntry("fasterrcnn_resnet50_fpn", "Faster R-CNN", "FasterRCNN", "FasterRCNN_ResNet50_FPN_Weights"),
)


def build_rcnn_architecture(entry: RcnnEntry, score_threshold: float = DEFAULT_SCORE_THRESHOLD, max_detections: int = 100) -> Any:
    """The R-CNN as torchvision builds it for its COCO weights (frozen batch norm), randomly initialised.

    Parameters
    ----------
    entry : RcnnEntry
    score_threshold : float
        torchvision's ``box_score_thresh``.
    max_detections : int
        torchvision's ``box_detections_per_img``.

    Returns
    -------
    torch.nn.Module
        In eval mode: a list of (3, H, W) float [0, 1] images -> a list of dicts with ``boxes``
        (K, 4), ``labels`` (K,) in torchvision's 91 slots, ``scores`` (K,) and, for Mask R-CNN,
        ``masks`` (K, 1, H, W).
    """
    from torchvision.models import detection
    from torchvision.models.detection.backbone_utils import resnet_fpn_backbone
    from torchvision.ops.misc import FrozenBatchNorm2d

    backbone = resnet_fpn_backbone(backbone_name="resnet50", weights=None, norm_layer=FrozenBatchNorm2d, trainable_layers=3)
    model_class = getattr(detection, entry.model_class)
    return model_class(
        backbone, num_classes=len(coco_91_categories()), box_score_thresh=score_threshold, box_detections_per_img=max_detections
    ).eval()


def _to_detections(output: dict[str, Any], keep_masks: bool) -> Detections:
    """A torchvision output dict -> :class:`Detections` with 80-class labels (N/A detections dropped)."""
    labels = coco91_to_80()[output["labels"].cpu().numpy()]
    keep = labels >= 0
    masks = None
    if keep_masks and "masks" in output:
        masks = (output["masks"][:, 0] >= 0.5).cpu().numpy()[keep]
    return Detections(
        boxes=output["boxes"].float().cpu().numpy()[keep],
        labels=labels[keep],
        scores=output["scores"].float().cpu().numpy()[keep],
        masks=masks,
    )


class TorchvisionDetectorRunner:
    """Runs a torchvision detector over network-ready images and reduces detections to class scores.

    Parameters
    ----------
    module : torch.nn.Module
        A torchvision detection model in eval mode (91 COCO slots).
    device : str
    keep_masks : bool
        Keep Mask R-CNN's instance masks in :attr:`last_detections`.

    Attributes
    ----------
    last_detections : list of Detections
        The detections of the images of the last :meth:`predict` call.
    """

    runtime = RuntimeName.TORCH

    def __init__(self, module: Any, device: str = "cpu", keep_masks: bool = True) -> None:
        self.module = module.eval().to(device)
        self.device = device
        self.keep_masks = keep_masks
        self.last_detections: list[Detections] = []

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> (B, 80) float32 best confidence per COCO class."""
        import torch

        batch = [torch.from_numpy(np.ascontiguousarray(im)).to(self.device).permute(2, 0, 1).float().div_(255) for im in images]
        with torch.inference_mode():
            outputs = self.module(batch) if batch else []
        self.last_detections = [_to_detections(out, self.keep_masks) for out in outputs]
        return _class_score_rows(self.last_detections, len(coco_labels()))


def _build_rcnn(
    entry: RcnnEntry,
    source: TorchHubWeights,
    weights_path: str | None,
    *,
    random_weights: bool = False,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    max_detections: int = 100,
    device: str | None = None,
    keep_masks: bool = True,
) -> TorchvisionDetectorRunner:
    """``NetworkSpec.build`` of a torchvision detector: a :class:`TorchvisionDetectorRunner`."""
    from torchvision.models.detection._utils import overwrite_eps

    check_weights_options(weights_path, random_weights, entry.name)
    path = None if random_weights else resolve_weights(source, weights_path)
    model = build_rcnn_architecture(entry, score_threshold, max_detections)
    if path is not None:
        load_weights(model, path, entry.name)
        overwrite_eps(model, 0.0)  # as torchvision does for the COCO_V1 weights
    return TorchvisionDetectorRunner(model, device or default_device(), keep_masks)


def rcnn_spec(entry: RcnnEntry) -> NetworkSpec:
    """The registry entry of a torchvision detector, from its ``COCO_V1`` weights' metadata."""
    weights = entry.weights()
    if tuple(weights.meta["categories"]) != coco_91_categories():
        raise ViewvoteError(f"{weights}: its categories are not torchvision's COCO list")
    source = TorchHubWeights(network=entry.name, url=weights.url)
    return NetworkSpec(
        name=entry.name,
        display_name=entry.display_name,
        source="torchvision",
        preprocessing=Preprocessing(800, crop_pct=1.0, interpolation="bilinear"),
        classes=COCO,
        num_params=int(weights.meta["num_params"]),
        dataset="COCO 2017",
        weights=Weights(source=source),
        build=partial(_build_rcnn, entry, source),
        kind="detector",
    )


# ---------------------------------------------------------------- Ultralytics YOLO


@dataclass(frozen=True)
class YoloEntry:
    """An Ultralytics COCO detection model (``yolov8n`` -> ``yolov8n.pt`` / ``yolov8n.yaml``)."""

    name: str
    display_name: str
    num_params: int

    @property
    def weights_file(self) -> str:
        return f"{self.name}.pt"


YOLO_DETECTORS: tuple[YoloEntry, ...] = (
    YoloEntry("yolov8n", "YOLOv8n", 3_157_200),
    YoloEntry("yolov8s", "YOLOv8s", 11_166_560),
    YoloEntry("yolov8m", "YOLOv8m", 25_902_640),
    YoloEntry("yolov8l", "YOLOv8l", 43_691_520),
    YoloEntry("yolov8x", "YOLOv8x", 68_229_648),
    YoloEntry("yolo11n", "YOLO11n", 2_624_080),
    YoloEntry("yolo11s", "YOLO11s", 9_458_752),
    YoloEntry("yolo11m", "YOLO11m", 20_114_688),
    YoloEntry("yolo11l", "YOLO11l", 25_372_160),
    YoloEntry("yolo11x", "YOLO11x", 56_966_176),
)


def import_yolo() -> Any:
    """``ultralytics.YOLO``.

    Raises
    ------
    MissingExtraError
        ultralytics is not installed (the message names the extra and its AGPL-3.0 licence).
    """
    return require("ultralytics", "yolo", f"YOLO detectors ({YOLO_LICENCE})").YOLO


def _yolo_to_detections(result: Any, keep_masks: bool) -> Detections:
    """An Ultralytics ``Results`` -> :class:`Detections` (its class ids are already the 80 COCO indices)."""
    boxes = result.boxes
    masks = None
    if keep_masks and getattr(result, "masks", None) is not None:
        masks = (result.masks.data >= 0.5).cpu().numpy()
    return Detections(
        boxes=boxes.xyxy.float().cpu().numpy(),
        labels=boxes.cls.cpu().numpy().astype(np.int64),
        scores=boxes.conf.float().cpu().numpy(),
        masks=masks,
    )


class YoloRunner:
    """Runs an Ultralytics YOLO model and reduces its detections to class scores.

    Parameters
    ----------
    model : ultralytics.YOLO
        An 80-class COCO detection model.
    image_size : int
        Ultralytics' ``imgsz``.
    score_threshold : float
        Ultralytics' ``conf``.
    device : str
    keep_masks : bool
        Keep segmentation masks (``-seg`` models) in :attr:`last_detections`.
    max_detections : int
        Ultralytics' ``max_det``.

    Attributes
    ----------
    module : torch.nn.Module
        The underlying ``DetectionModel``.
    last_detections : list of Detections
    """

    runtime = "ultralytics"

    def __init__(
        self,
        model: Any,
        image_size: int = 640,
        score_threshold: float = DEFAULT_SCORE_THRESHOLD,
        device: str = "cpu",
        keep_masks: bool = True,
        max_detections: int = 300,
    ) -> None:
        self.model = model
        self.max_detections = max_detections
        self.image_size = image_size
        self.score_threshold = score_threshold
        self.device = device
        self.keep_masks = keep_masks
        self.last_detections: list[Detections] = []

    @property
    def module(self) -> Any:
        return self.model.model

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> (B, 80) float32 best confidence per COCO class."""
        bgr = [np.ascontiguousarray(im[..., ::-1]) for im in images]  # Ultralytics reads numpy arrays as BGR
        results = (
            self.model.predict(
                bgr,
                imgsz=self.image_size,
                conf=self.score_threshold,
                device=self.device,
                max_det=self.max_detections,
                verbose=False,
            )
            if bgr
            else []
        )
        self.last_detections = [_yolo_to_detections(r, self.keep_masks) for r in results]
        return _class_score_rows(self.last_detections, len(coco_labels()))


def yolo_source(entry: YoloEntry) -> TorchHubWeights:
    """Where the COCO weights of ``entry`` come from (GitHub release; cached in the torch hub folder)."""
    return TorchHubWeights(network=entry.name, url=YOLO_ASSETS_URL + entry.weights_file)


def load_yolo(entry: YoloEntry, path: str | None) -> Any:
    """An ``ultralytics.YOLO`` from a weights file, or from its architecture (``.yaml``, random weights) when None."""
    YOLO = import_yolo()
    if path is None:
        return YOLO(f"{entry.name}.yaml")
    try:
        model = YOLO(str(path))
    except Exception as exc:  # pickle, torch and Ultralytics errors for foreign files
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        raise WeightsUnavailableError(f"{path}: not an Ultralytics YOLO checkpoint ({detail})") from exc
    if len(model.names) != len(coco_labels()):
        raise WeightsUnavailableError(f"{path}: a YOLO model of {len(model.names)} classes, not the 80 COCO classes")
    return model


def _build_yolo(
    entry: YoloEntry,
    source: TorchHubWeights,
    weights_path: str | None,
    *,
    random_weights: bool = False,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    max_detections: int = 300,
    device: str | None = None,
    keep_masks: bool = True,
) -> YoloRunner:
    """``NetworkSpec.build`` of a YOLO entry: a :class:`YoloRunner`."""
    check_weights_options(weights_path, random_weights, entry.name)
    import_yolo()
    path = None if random_weights else resolve_weights(source, weights_path)
    return YoloRunner(
        load_yolo(entry, None if path is None else str(path)),
        640,
        score_threshold,
        device or default_device(),
        keep_masks,
        max_detections,
    )


def yolo_spec(entry: YoloEntry) -> NetworkSpec:
    """The registry entry of an Ultralytics model (extra ``'yolo'``)."""
    source = yolo_source(entry)
    return NetworkSpec(
        name=entry.name,
        display_name=entry.display_name,
        source="ultralytics (AGPL-3.0)",
        preprocessing=Preprocessing(640, crop_pct=1.0, interpolation="bilinear", mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0)),
        classes=COCO,
        num_params=entry.num_params,
        dataset="COCO 2017",
        weights=Weights(source=source, licence=YOLO_LICENCE),
        build=partial(_build_yolo, entry, source),
        kind="detector",
        extra="yolo",
    )


register_networks([*map(rcnn_spec, RCNN_DETECTORS), *map(yolo_spec, YOLO_DETECTORS)])
