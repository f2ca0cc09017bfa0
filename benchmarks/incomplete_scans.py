"""The paper's incomplete model (the banana scanned from above only), as an experiment for ``bench_reconstruct.py``.

Scans are simulated twice: complete (only the table contact cut away) and *top-only*, with every
point below ``cut_fraction`` of the object's height removed. Both are reconstructed with the known
table step, and each mesh (and the original) is classified on the view sphere with ``max_polar``
180 and with ``max_polar`` 90.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from viewvote import Renderer, ViewSphere, classify_model, get_network, load_model
from viewvote.errors import SettingsError
from viewvote.model.model3d import Model3D
from viewvote.networks import Network
from viewvote.reconstruct import ReconstructSettings, ScanSettings, mesh_to_model, reconstruct_scans, simulate_scans
from viewvote.render.renderer import borrowed_renderer
from viewvote.settings import DEFAULT_NETWORK, DEFAULT_UP


def _reconstruct_variants(
    model: Model3D,
    name: str,
    variants: dict[str, ScanSettings],
    reconstruct: ReconstructSettings,
    use_calibration: bool,
    renderer: Renderer,
) -> tuple[dict[str, Model3D], dict[str, dict[str, Any]]]:
    """Simulate and reconstruct each scanner variant: the meshes as models and what each reconstruction made."""
    models: dict[str, Model3D] = {}
    recon: dict[str, dict[str, Any]] = {}
    for variant, settings in variants.items():
        t = time.perf_counter()
        scan_set = simulate_scans(model, settings, renderer=renderer)
        chosen = reconstruct.with_changes(turntable_step_deg=settings.step)
        if use_calibration:
            chosen = chosen.with_changes(**scan_set.calibration())
        result = reconstruct_scans(list(scan_set), chosen)
        models[variant] = mesh_to_model(result.mesh, f"{name} ({variant})")
        recon[variant] = {
            "vertices": result.report.mesh["vertices"],
            "faces": result.report.mesh["faces"],
            "table_cut_m": settings.table_cut,
            "seconds": time.perf_counter() - t,
            "points": result.report.stages.radius,
        }
    return models, recon


def incomplete_scan_experiment(
    model_path: str | os.PathLike[str],
    target: str | Sequence[str],
    *,
    network: Network | str = DEFAULT_NETWORK,
    up: str = DEFAULT_UP,
    scan: ScanSettings | None = None,
    cut_fraction: float = 0.5,
    views: ViewSphere | None = None,
    renderer: Renderer | None = None,
    include_original: bool = True,
    use_calibration: bool = True,
    reconstruct: ReconstructSettings | None = None,
) -> dict[str, Any]:
    """Classify complete and top-only reconstructions of a model (see the module docstring).

    Parameters
    ----------
    model_path : path
    target : str or list of str
        Expected class(es), e.g. ``"coffee mug, cup"``.
    network : str or Network
    up : str
    scan : ScanSettings, optional
    cut_fraction : float
        Share of the object's height (from the table) that the top-only scans miss.
    views : ViewSphere, optional
        The sphere with ``max_polar`` 180 (default ``ViewSphere(azimuth_step=12)``: 30 x 7 views); the
        polar-90 sphere is the same with ``max_polar=90``.
    renderer : Renderer, optional
    include_original : bool
        Also classify the original mesh.
    use_calibration : bool
        Give the reconstruction the simulated scanner's table axis (its calibration) instead of
        estimating it from the scans.
    reconstruct : ReconstructSettings, optional
        The reconstruction's options (the table step is the scanner's).

    Returns
    -------
    dict
        ``models`` -> name -> ``{"max_polar_180": summary, "max_polar_90": summary}`` where a summary holds
        ``label`` (majority), ``soft``, ``top1_share``, ``mean_score`` and ``top1_share_by_polar``; plus
        ``reconstruction`` (vertices, faces, seconds) per reconstructed model and the settings.
    """
    if not 0 < cut_fraction < 1:
        raise SettingsError(f"cut fraction must be in (0, 1), got {cut_fraction}")
    scan = scan or ScanSettings(up=up)
    sphere = views or ViewSphere(azimuth_step=12)
    spheres = (("max_polar_180", sphere), ("max_polar_90", replace(sphere, max_polar=min(90.0, sphere.max_polar))))
    net = network if isinstance(network, Network) else get_network(str(network))
    with borrowed_renderer(renderer) as gl:
        model = load_model(model_path, up=scan.up)
        height = float(np.ptp(model.all_vertices()[:, 2])) * scan.unit / model.scale
        variants = {"complete": scan, "top_only": replace(scan, table_cut=cut_fraction * height)}
        models, recon = _reconstruct_variants(
            model, Path(model_path).stem, variants, reconstruct or ReconstructSettings(), use_calibration, gl
        )
        if include_original:
            models = {"original": model, **models}
        out: dict[str, dict[str, Any]] = {}
        for name, m in models.items():
            out[name] = {}
            for key, s in spheres:
                r = classify_model(m, net, s, target=target, renderer=gl)
                summary = r.target
                assert summary is not None  # a target was given
                out[name][key] = {
                    "label": r.label,
                    "soft": r.soft.label,
                    "n_views": r.n_views,
                    "top1_share": summary.top1_share,
                    "mean_score": summary.mean_score,
                    "top1_share_by_polar": summary.top1_share_by_polar,
                }
    return {
        "model": str(model_path),
        "target": target if isinstance(target, str) else list(target),
        "cut_fraction": cut_fraction,
        "scan": scan.to_dict(),
        "views": sphere.to_dict(),
        "network": net.name,
        "reconstruction": recon,
        "models": out,
    }


def format_incomplete(result: dict[str, Any]) -> str:
    """A printable table of :func:`incomplete_scan_experiment`'s result."""
    lines = [f"{result['model']}: target {result['target']!r}, top-only scans miss the lower {result['cut_fraction']:.0%}"]
    for name, spheres in result["models"].items():
        for key, s in spheres.items():
            rings = "  ".join(f"{p}:{v:.0%}" for p, v in s["top1_share_by_polar"].items())
            lines.append(
                f"  {name:9s} {key}: {s['label']!r} (soft {s['soft']!r}), top-1 {s['top1_share']:.0%} of {s['n_views']} "
                f"views | by polar {rings}"
            )
    return "\n".join(lines)
