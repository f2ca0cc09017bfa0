"""The ``viewvote`` command line: a thin layer over the Python API."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .errors import ViewvoteError
from .render import LIGHTS, PROJECTIONS, RenderSettings
from .views import ViewSphere

PROG = "viewvote"


def add_model_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that loads, views and renders a model."""
    p.add_argument("model", nargs="+", metavar="MODEL", help="3D model file; several files are parts of one model")
    g = p.add_argument_group("model")
    g.add_argument("--up", default="z", choices=["x", "y", "z", "-x", "-y", "-z"], help="the file's up axis (default z)")
    g.add_argument("--max-points", type=int, default=2_000_000, help="voxel-downsample larger point clouds (default 2000000)")
    g = p.add_argument_group("view sphere")
    g.add_argument("--azimuth-step", type=float, default=6.0, metavar="DEG", help="degrees between azimuths (default 6)")
    g.add_argument("--polar-step", type=float, default=30.0, metavar="DEG", help="degrees between polar rings (default 30)")
    g.add_argument("--max-polar", type=float, default=180.0, metavar="DEG", help="largest polar angle (default 180)")
    g.add_argument("--min-polar", type=float, default=0.0, metavar="DEG", help="smallest polar angle (default 0)")
    g.add_argument("--layout", choices=["grid", "fibonacci"], default="grid", help="azimuth x polar grid or an even Fibonacci sphere")
    g.add_argument("--n-views", type=int, default=420, help="views of the Fibonacci layout (default 420)")
    g.add_argument("--radius", type=float, default=None, help="camera distance in model radii (default: set by --fill)")
    g = p.add_argument_group("rendering")
    g.add_argument("--size", type=int, default=None, metavar="PX", help="image side (default: the network's input size)")
    g.add_argument("--projection", choices=PROJECTIONS, default="perspective")
    g.add_argument("--fov", type=float, default=30.0, metavar="DEG", help="vertical field of view (default 30)")
    g.add_argument("--fill", type=float, default=0.9, help="share of the frame the bounding sphere spans (default 0.9)")
    g.add_argument("--crop", action="store_true", help="frame each view on the object's silhouette box")
    g.add_argument("--crop-margin", type=float, default=0.05, help="border around the silhouette box (default 0.05)")
    g.add_argument("--light", choices=LIGHTS, default="headlight", help="light following the camera, or from above")
    g.add_argument("--ambient", type=float, default=0.35, help="ambient share of the light (default 0.35)")
    g.add_argument("--background", default="255,255,255", metavar="R,G,B", help="background colour (default white)")
    g.add_argument("--msaa", type=int, default=4, help="multisample anti-aliasing samples, 0 = off (default 4)")
    g.add_argument("--point-radius", type=float, default=None, help="point-cloud splat radius in model radii (default: from the spacing)")
    g.add_argument("--point-size", type=float, default=None, metavar="PX", help="fixed point-cloud splat diameter in pixels")


def _background(text: str) -> tuple[int, int, int]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(0 <= v <= 255 for v in values):
        raise ViewvoteError(f"--background {text!r}: expected three integers 0..255 such as 255,255,255")
    return values  # type: ignore[return-value]


def _load(args: argparse.Namespace) -> Any:
    from .model.model3d import load_model

    return load_model(args.model, up=args.up, max_points=args.max_points)


def sphere_from_args(args: argparse.Namespace) -> ViewSphere:
    return ViewSphere(azimuth_step=args.azimuth_step, polar_step=args.polar_step, max_polar=args.max_polar,
                      min_polar=args.min_polar, radius=args.radius, layout=args.layout, n_views=args.n_views)


def render_settings_from_args(args: argparse.Namespace) -> RenderSettings:
    return RenderSettings(size=args.size, projection=args.projection, fov=args.fov, fill=args.fill, crop=args.crop,
                          crop_margin=args.crop_margin, light=args.light, ambient=args.ambient,
                          background=_background(args.background), msaa=args.msaa, point_radius=args.point_radius,
                          point_size=args.point_size)


class _Progress:
    """A tqdm bar per stage, written to stderr; silent with --quiet."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.bars: dict[str, Any] = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.quiet:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(total=total, desc=stage, unit="view", file=sys.stderr, leave=True)
        bar.update(done - bar.n)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def cmd_classify(args: argparse.Namespace) -> int:
    from .pipeline import classify_model

    progress = _Progress(args.quiet)
    from .networks import get_network

    network = get_network(args.network, weights=args.weights, runtime=args.runtime)
    try:
        result = classify_model(_load(args), network=network, views=sphere_from_args(args),
                                render=render_settings_from_args(args), target=args.target, up=args.up,
                                batch_size=args.batch_size, out_dir=args.out,
                                save_views=args.save_views, progress=progress)
    finally:
        progress.close()
    print(result.summary())
    if args.out:
        print(f"wrote {Path(args.out) / 'result.json'} and {Path(args.out) / 'predictions.npz'}")
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from ._files import write_json_atomic
    from .pipeline import render_model
    from .render import contact_sheet, save_views, write_png

    progress = _Progress(args.quiet)
    settings = render_settings_from_args(args)
    if settings.size is None:
        settings = settings.with_size(224)
    try:
        batch = render_model(_load(args), sphere_from_args(args), settings, progress=progress)
    finally:
        progress.close()
    out = Path(args.out)
    (out / "views").mkdir(parents=True, exist_ok=True)
    save_views(batch.views, batch.images, out / "views")
    write_png(out / "contact_sheet.png", contact_sheet(batch.images, columns=args.sheet_columns, tile=min(settings.size, 128)))
    write_json_atomic(out / "views.json", [{"index": v.index, "azimuth": v.azimuth, "polar": v.polar} for v in batch.views])
    print(f"wrote {len(batch)} views to {out / 'views'} and {out / 'contact_sheet.png'}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .model.examples import get_example
    from .pipeline import classify_model

    example = get_example()
    print(f"demo: {example.credit}\n  {example.path}\n  expected ImageNet class: {example.imagenet_class!r}")
    progress = _Progress(args.quiet)
    try:
        result = classify_model(example.path, network=args.network, up=example.up, target=example.imagenet_class,
                                out_dir=args.out, progress=progress)
    finally:
        progress.close()
    print(result.summary())
    ok = result.soft.label == example.imagenet_class
    print(f"demo {'OK' if ok else 'MISMATCH'}: the soft vote {'is' if ok else 'is not'} {example.imagenet_class!r}")
    if args.out:
        print(f"wrote {Path(args.out) / 'result.json'}")
    return 0 if ok else 1


def cmd_networks(args: argparse.Namespace) -> int:
    from .networks import describe

    if args.networks_command == "fetch":
        from .networks.weights import fetch

        for name in args.names:
            print(f"{name}: {fetch(name)}")
        return 0
    rows = describe()
    if args.kind:
        rows = [r for r in rows if r["kind"] == args.kind]
    print(f"{'name':34s} {'display name':30s} {'kind':10s} {'input':>5s} {'classes':>7s} {'params':>8s}  weights")
    for r in rows:
        print(f"{r['name']:34s} {r['display_name']:30s} {r['kind']:10s} {r['input_size']:5d} {r['num_classes']:7d} "
              f"{r['num_params'] / 1e6:7.1f}M  {r['availability']}")
    print(f"{len(rows)} networks; weights: 'present' = on disk, 'would download' = fetched on first use when online")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluate.evaluation import evaluate_model

    progress = _Progress(args.quiet)
    try:
        evaluation = evaluate_model(
            args.model, args.target, negatives=args.negatives, negative_models=args.negative_model,
            networks=args.network or ["efficientnet_lite0"], views=sphere_from_args(args),
            render=render_settings_from_args(args), up=args.up, store=args.store, grid_step=args.grid_step,
            n_boot=args.bootstrap, runtime=args.runtime, progress=progress)
    finally:
        progress.close()
    for path, reason in evaluation.failed_negatives:
        print(f"{PROG}: warning: {path}: not decoded ({reason})", file=sys.stderr)
    if evaluation.failed_negatives:
        print(f"{PROG}: warning: {len(evaluation.failed_negatives)} negative file(s) skipped", file=sys.stderr)
    print(evaluation.markdown())
    best = evaluation.networks[[e.network for e in evaluation.networks].index(evaluation.best_network)]
    print(f"most successful network: {evaluation.best_network} (overall success {best.row.overall_success:.1f}% "
          f"at threshold {best.row.threshold:.4g}; {len(best.view_scores)} views, {len(best.negative_scores)} negatives)")
    print(f"stored as evaluation {evaluation.id} in {args.store}")
    if args.out:
        evaluation.save(args.out, figures=not args.no_figures)
        print(f"wrote {Path(args.out) / 'evaluation.json'}, table.md/csv/json" + ("" if args.no_figures else " and figures/"))
    return 0


def cmd_runs(args: argparse.Namespace) -> int:
    from .store import ResultStore

    with ResultStore(args.store) as store:
        if args.runs_command == "show":
            print(json.dumps(store.get_run(args.id).to_dict(), indent=2))
            return 0
        runs = store.list_runs(args.kind)
        print(f"{'id':14s} {'kind':10s} {'created':20s} {'network':20s} {'images':>6s}  model / target")
        for r in runs:
            what = (r.result or {}).get("target", "") if r.kind == "evaluation" else (r.model_path or "")
            print(f"{r.id:14s} {r.kind:10s} {r.created[:19]:20s} {r.network or '-':20s} {r.n_images or 0:6d}  {what}")
        counters = store.counters()
        print(f"{len(runs)} run(s); renders {counters.get('renders', 0)}, classifications "
              f"{counters.get('classifications', 0)}, cache hits {counters.get('cache_hits', 0)}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from .evaluate.evaluation import evaluation_from_store
    from .report.sections import report_sections
    from .report.html import build_html_report
    from .store import ResultStore

    with ResultStore(args.store) as store:
        sections = []
        for run_id in args.runs:
            sections += report_sections(evaluation_from_store(store, run_id))
    out = build_html_report(sections, args.html, title=f"viewvote report: {', '.join(args.runs)}")
    print(f"wrote {out}")
    return 0


def cmd_simulate_scans(args: argparse.Namespace) -> int:
    from .reconstruct.pipeline import simulate_scans_to_dir
    from .reconstruct.simulate import ScanSettings

    offset = tuple(float(v) for v in args.table_offset.split(","))
    if len(offset) != 2:
        raise ViewvoteError(f"--table-offset {args.table_offset!r}: expected X,Y in metres")
    settings = ScanSettings(n_scans=args.n_scans, size=args.size, fov=args.fov, elevation=args.elevation, noise=args.noise,
                            outliers=args.outliers, angle_jitter=args.angle_jitter, table_offset=offset,
                            table_cut=args.table_cut, unit=args.unit, up=args.up, seed=args.seed)
    print(simulate_scans_to_dir(args.mesh, args.out, settings))
    return 0


def cmd_reconstruct(args: argparse.Namespace) -> int:
    from .reconstruct.pipeline import reconstruct_files

    options: dict[str, Any] = {"method": args.method, "poisson_depth": args.depth, "min_fitness": args.min_fitness,
                               "orient": args.orient, "turntable": not args.no_turntable}
    for name in ("voxel_size", "min_support", "max_points_per_scan"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    report = reconstruct_files(args.scans, args.out, turntable_step_deg=args.turntable_step, calibration=args.calibration,
                               report_path=args.report, **options)
    print(report.text())
    return 0


def cmd_app(args: argparse.Namespace) -> int:
    from .app import serve

    serve(args.host, args.port, args.store, upload_dir=args.upload_dir, max_upload_mb=args.max_upload_mb,
          open_browser=args.open)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="Classify 3D objects by rendering many views and letting pre-trained 2D networks vote.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("classify", help="render a model from the view sphere, classify every view and vote")
    add_model_options(p)
    p.add_argument("--network", default="efficientnet_lite0", help="network name (see 'viewvote networks')")
    p.add_argument("--weights", default=None, metavar="PATH", help="weights file instead of the network's default")
    p.add_argument("--runtime", default="torch", metavar="RUNTIME",
                   help="torch (default), onnx, openvino, openvino-bf16, or auto (the fastest here, measured once)")
    p.add_argument("--target", default=None, help="expected class name(s) or WNIDs, comma separated ('coffee mug, cup'); "
                   "a WordNet word such as 'bottle' or 'dog' matches every class below it ('all:cup' forces that)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--out", default=None, metavar="DIR", help="write result.json and predictions.npz here")
    p.add_argument("--save-views", action="store_true", help="also write every view as PNG under DIR/views")
    p.add_argument("--json", action="store_true", help="print result.json to stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_classify)

    p = sub.add_parser("render", help="render the views of a model and a contact sheet")
    add_model_options(p)
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--sheet-columns", type=int, default=None, help="tiles per contact-sheet row (default: azimuth steps)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="classify the bundled real example (a scanned frying pan)")
    p.add_argument("--network", default="efficientnet_lite0")
    p.add_argument("--out", default=None, metavar="DIR")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("evaluate", help="score views against negatives at every threshold and compare networks")
    add_model_options(p)
    p.add_argument("--target", required=True, help="the object's class name(s), comma separated")
    p.add_argument("--negatives", default=None, metavar="DIR", help="folder of negative images (jpg/png/webp/bmp)")
    p.add_argument("--negative-model", action="append", default=[], metavar="MODEL[@UP]",
                   help="another 3D model whose views are negatives (repeatable; '@y' gives its up axis)")
    p.add_argument("--network", action="append", default=[], help="network to evaluate (repeatable; default efficientnet_lite0)")
    p.add_argument("--store", default="viewvote.db", metavar="PATH", help="result store (default ./viewvote.db)")
    p.add_argument("--runtime", default="torch", metavar="RUNTIME", help="inference runtime, as for classify")
    p.add_argument("--grid-step", type=float, default=0.04, help="threshold grid of the plots (default 0.04, the paper's)")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N", help="bootstrap replicates (default 1000, 0 = none)")
    p.add_argument("--out", default=None, metavar="DIR", help="write evaluation.json, the table and the figures here")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("runs", help="list or show the runs of the result store")
    runs = p.add_subparsers(dest="runs_command", required=True, metavar="ACTION")
    q = runs.add_parser("list", help="all runs, newest first")
    q.add_argument("--kind", choices=["views", "negatives", "evaluation"], default=None)
    q.add_argument("--store", default="viewvote.db", metavar="PATH")
    q = runs.add_parser("show", help="one run as JSON")
    q.add_argument("id")
    q.add_argument("--store", default="viewvote.db", metavar="PATH")
    p.set_defaults(func=cmd_runs)

    p = sub.add_parser("report", help="a self-contained HTML report of stored evaluations")
    p.add_argument("runs", nargs="+", metavar="RUN", help="evaluation run ids (see 'viewvote runs list')")
    p.add_argument("--html", required=True, metavar="OUT.html")
    p.add_argument("--store", default="viewvote.db", metavar="PATH")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("simulate-scans", help="synthesise turntable depth scans of a mesh (one PLY per scan + poses.json)")
    p.add_argument("mesh", nargs="+", metavar="MESH")
    p.add_argument("-o", "--out", required=True, metavar="DIR")
    p.add_argument("--up", default="z", choices=["x", "y", "z", "-x", "-y", "-z"])
    p.add_argument("--n-scans", type=int, default=15)
    p.add_argument("--size", type=int, default=256, metavar="PX", help="depth image side (default 256)")
    p.add_argument("--fov", type=float, default=30.0, metavar="DEG")
    p.add_argument("--elevation", type=float, default=30.0, metavar="DEG", help="camera above the table plane (default 30)")
    p.add_argument("--noise", type=float, default=0.0005, metavar="M", help="depth noise sigma, metres (default 0.0005)")
    p.add_argument("--outliers", type=float, default=0.0, help="share of outlier points (default 0)")
    p.add_argument("--angle-jitter", type=float, default=0.0, metavar="DEG", help="table angle error (unknown angles)")
    p.add_argument("--table-offset", default="0,0", metavar="X,Y", help="object offset from the table axis, metres")
    p.add_argument("--table-cut", type=float, default=0.003, metavar="M", help="points this close to the table are cut")
    p.add_argument("--unit", type=float, default=1.0, help="metres per file unit (default 1: the file is in metres)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_simulate_scans)

    p = sub.add_parser("reconstruct", help="register, filter and mesh turntable scans (Open3D, extra [reconstruct])")
    p.add_argument("scans", nargs="+", metavar="SCAN", help="scan point clouds in table order, or one simulate-scans folder")
    p.add_argument("-o", "--out", required=True, metavar="MESH.ply", help="the mesh (.ply or .obj), written only on success")
    p.add_argument("--turntable-step", type=float, default=None, metavar="DEG", help="known table step; omit when unknown")
    p.add_argument("--calibration", default=None, metavar="DIR", help="scan folder whose poses.json gives the table axis")
    p.add_argument("--report", default=None, metavar="FILE.json")
    p.add_argument("--voxel-size", type=float, default=None, metavar="M")
    p.add_argument("--method", choices=["poisson", "ball-pivoting"], default="poisson")
    p.add_argument("--depth", type=int, default=8, help="Poisson octree depth (default 8)")
    p.add_argument("--min-fitness", type=float, default=0.3, help="registration fitness below this is a failure")
    p.add_argument("--min-support", type=int, default=None, metavar="K", help="keep points confirmed by K other scans")
    p.add_argument("--orient", choices=["cameras", "tangent-plane"], default="cameras")
    p.add_argument("--max-points-per-scan", type=int, default=None)
    p.add_argument("--no-turntable", action="store_true", help="hand-held scans: global registration only (experimental)")
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("app", help="the local web app: create views, classify, evaluate and compare networks")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1; anything else warns)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--store", default="viewvote.db", metavar="PATH", help="result store shared with the CLI")
    p.add_argument("--upload-dir", default=None, metavar="DIR", help="where uploads go (default <store>.uploads/)")
    p.add_argument("--max-upload-mb", type=float, default=512)
    p.add_argument("--open", action="store_true", help="open the page in a browser")
    p.set_defaults(func=cmd_app)

    p = sub.add_parser("networks", help="list the registered networks, or download their weights")
    nets = p.add_subparsers(dest="networks_command", metavar="ACTION")
    q = nets.add_parser("list", help="every network with its input, classes and whether its weights are here")
    q.add_argument("--kind", choices=["classifier", "detector", "zero-shot"], default=None)
    q = nets.add_parser("fetch", help="download weights into the library's cache (on a connected machine)")
    q.add_argument("names", nargs="+", metavar="NAME")
    p.set_defaults(func=cmd_networks, networks_command="list", kind=None)
    return parser


def _show_warning(message: Warning | str, category: type[Warning], *args: object, **kwargs: object) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "sheet_columns", 0) is None and args.command == "render":
        args.sheet_columns = len(sphere_from_args(args).azimuths) if args.layout == "grid" else None
    warnings.showwarning = _show_warning  # one line per warning, no source echo
    try:
        return args.func(args)
    except ViewvoteError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
