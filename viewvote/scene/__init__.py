"""Scenes: label every object of a scanned table top or bin, with what a robot needs to pick each one.

The data flow, one module per stage: :mod:`.cloud` (read the scene: a point cloud, a mesh or several
scans) -> :mod:`.support` (the table plane or the bin's floor and walls) -> :mod:`.segment` (the
objects: DBSCAN, footprint merging, touching objects split at necks, confidence) -> :mod:`.label`
(:func:`label_scene`: each object classified by its views, its box and approach, :mod:`.box`) ->
:mod:`.output` (``scene.json``, the labelled PLY, the picture, the contact sheet). :mod:`.simulate`
places real scanned objects on a simulated table or in a bin and scans them, keeping the truth.
Settings: :class:`SceneSettings`. Open3D (extra ``reconstruct``) does the DBSCAN clustering and the
registration of several scans.
"""

from __future__ import annotations

from .cloud import SceneCloud, load_scene
from .errors import NoSupportError, SceneError
from .label import label_scene
from .result import SceneObject, SceneResult
from .settings import SceneSettings
from .simulate import SimulatedScene, SimulationSettings, simulate_scene

__all__ = [
    "NoSupportError",
    "SceneCloud",
    "SceneError",
    "SceneObject",
    "SceneResult",
    "SceneSettings",
    "SimulatedScene",
    "SimulationSettings",
    "label_scene",
    "load_scene",
    "simulate_scene",
]
