"""The ``viewvote`` parser and its commands, each a thin layer over the Python API (options: :mod:`.options`)."""

from __future__ import annotations

import argparse
import json
import sys
import typing
import warnings
from collections.abc import Sequence
from pathlib import Path

from .. import __version__
from .._files import MiB, ensure_writable_folder, write_json_atomic
from ..aggregate.stopping import Stopping, StoppingRule
from ..app import serve
from ..app.uploads import UploadLimits
from ..errors import ViewvoteError
from ..evaluate.evaluation import evaluate_model, evaluation_from_store
from ..model.examples import get_example
from ..networks import add_network, config_dir, describe, fetch, remove_network
from ..networks.user_networks import describe_registered
from ..pipeline import classify_model, render_model
from ..pipeline.until_confident import STOP_BATCH, classify_until_confident
from ..reconstruct.files import reconstruct_files, simulate_scans_to_dir
from ..reconstruct.settings import ReconstructSettings
from ..render import contact_sheet, save_views, write_png
from ..report import build_html_report, report_sections, write_evaluation
from ..scans.simulate import ScanSettings
from ..settings import (
    DEFAULT_BATCH_SIZE,
    DEFAULT_BOOTSTRAP,
    DEFAULT_GRID_STEP,
    DEFAULT_HOST,
    DEFAULT_NETWORK,
    DEFAULT_PORT,
    NETWORK_KINDS,
    LayoutName,
    use_passive_openmp,
)
from ..store import RUN_KINDS, ResultStore
from .options import (
    PROG,
    Progress,
    add_model_options,
    add_quiet_option,
    add_references_option,
    add_runtime_option,
    add_seen_options,
    add_settings_options,
    add_store_option,
    add_texture_options,
    help_text,
    model_from_args,
    network_choices,
    render_settings_from_args,
    seen_views,
    settings_from_args,
    sphere_from_args,
    texture_limits,
    view_options,
)
from .scene_command import add_scene_parser
from .study_command import add_study_parser


def cmd_classify(args: argparse.Namespace) -> int:
    options: dict[str, typing.Any] = view_options(args)
    options["views"] = seen_views(args, options["views"])  # a reconstruction's seen directions, when recorded beside it
    classify: typing.Callable[..., typing.Any] = classify_model
    if args.stop_when_confident:  # the views in a moving camera's order until the leading class is clear
        if args.store:
            print(f"{PROG}: warning: --store is not used with --stop-when-confident (nothing is stored)", file=sys.stderr)
        classify = classify_until_confident
        options.update(rule=settings_from_args(StoppingRule, args), batch_size=min(args.batch_size, STOP_BATCH))
    else:
        options.update(store=args.store, batch_size=args.batch_size, references=args.references)
    if args.stop_when_confident and args.references:
        raise ViewvoteError("--references needs every view's features: it does not go with --stop-when-confident")
    progress = Progress(args.quiet)
    try:
        result = classify(
            args.model,
            max_points=args.max_points,
            textures=texture_limits(args),
            package_paths=args.package_path,
            network=network_choices(args)[0],
            target=args.target,
            out_dir=args.out,
            save_views=args.save_views,
            progress=progress,
            **options,
        )
    finally:
        progress.close()
    if args.stop_when_confident:
        print(Stopping.from_dict(typing.cast(dict[str, typing.Any], result.views["stopping"])).text())
    print(result.summary())
    if args.out:
        print(f"wrote {Path(args.out) / 'result.json'} and {Path(args.out) / 'predictions.npz'}")
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    progress = Progress(args.quiet)
    settings, sphere = render_settings_from_args(args), sphere_from_args(args)
    columns = args.sheet_columns or (len(sphere.azimuths) if sphere.layout == LayoutName.GRID else None)
    try:
        batch = render_model(model_from_args(args), sphere, settings, progress=progress)
    finally:
        progress.close()
    out = Path(args.out)
    save_views(batch.views, batch.images, out / "views")
    write_png(out / "contact_sheet.png", contact_sheet(batch.images, columns=columns, tile=min(settings.image_size, 128)))
    write_json_atomic(out / "views.json", [{"index": v.index, "azimuth": v.azimuth, "polar": v.polar} for v in batch.views])
    print(f"wrote {len(batch)} views to {out / 'views'} and {out / 'contact_sheet.png'}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    example = get_example()
    print(f"demo: {example.credit}\n  {example.path}\n  expected ImageNet class: {example.imagenet_class!r}")
    progress = Progress(args.quiet)
    try:
        result = classify_model(
            example.path, network=args.network, up=example.up, target=example.imagenet_class, out_dir=args.out, progress=progress
        )
    finally:
        progress.close()
    print(result.summary())
    ok = result.label == example.imagenet_class
    print(f"demo {'OK' if ok else 'MISMATCH'}: the label {'is' if ok else 'is not'} {example.imagenet_class!r}")
    if args.out:
        print(f"wrote {Path(args.out) / 'result.json'}")
    return 0 if ok else 1


def cmd_networks(args: argparse.Namespace) -> int:
    if args.networks_command == "fetch":
        for name in args.names:
            print(f"{name}: {fetch(name)}")
        return 0
    if args.networks_command == "add":
        card = add_network(args.card)
        size = card.preprocessing.input_size
        print(f"added {card.name} ({card.format}, {card.classes_count} labels, input {size} px) from {card.source}")
        print(f"  use it as --network {card.name}; registered in {config_dir()}")
        return 0
    if args.networks_command == "remove":
        print(f"removed {args.name} (was {remove_network(args.name)}; its files are left alone)")
        return 0
    rows = describe()
    if args.kind:
        rows = [r for r in rows if r["kind"] == args.kind]
    print(f"{'name':34s} {'display name':30s} {'kind':10s} {'input':>5s} {'classes':>7s} {'params':>8s}  weights")
    for r in rows:
        millions = typing.cast(int, r["num_params"]) / 1e6
        print(
            f"{r['name']:34s} {r['display_name']:30s} {r['kind']:10s} {r['input_size']:5d} {r['num_classes']:7d} "
            f"{millions:7.1f}M  {r['availability']}"
        )
    print(f"{len(rows)} networks; weights: 'present' = on disk, 'would download' = fetched on first use when online")
    added = describe_registered()
    if added:
        print(f"\nadded with 'viewvote networks add' ({config_dir()}):")
        for row in added:
            print(f"  {row['name']:32s} {row['format']:12s} {row['state']}  {row['source']}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    if args.out:
        ensure_writable_folder(args.out)  # fails now, not after the evaluation
    progress = Progress(args.quiet)
    try:
        evaluation = evaluate_model(
            args.model,
            args.target,
            negatives=args.negatives,
            negative_models=args.negative_model,
            networks=network_choices(args),
            store=args.store,
            grid_step=args.grid_step,
            n_boot=args.bootstrap,
            progress=progress,
            references=args.references,
            **view_options(args),
        )
    finally:
        progress.close()
    for path, reason in evaluation.failed_negatives:
        print(f"{PROG}: warning: {path}: not decoded ({reason})", file=sys.stderr)
    if evaluation.failed_negatives:
        print(f"{PROG}: warning: {len(evaluation.failed_negatives)} negative file(s) skipped", file=sys.stderr)
    print(evaluation.markdown())
    best = evaluation.get(evaluation.best_network)
    print(
        f"most successful network: {evaluation.best_network} (overall success {best.row.overall_success:.1%} "
        f"at threshold {best.row.threshold:.4g}; {len(best.view_scores)} views, {len(best.negative_scores)} negatives)"
    )
    for network, match in (evaluation.references or {}).items():
        unknown = " (unknown: below the threshold)" if match["unknown"] else ""
        print(
            f"{network} by example: {match['label']}{unknown}, similarity {match['similarity']:.3f}; "
            f"{match['negatives_unknown']}/{match['n_negatives']} negatives marked unknown"
        )
    print(f"stored as evaluation {evaluation.id} in {args.store}")
    if args.out:
        write_evaluation(evaluation, args.out, figures=not args.no_figures)
        print(f"wrote {Path(args.out) / 'evaluation.json'}, table.md/csv/json" + ("" if args.no_figures else " and figures/"))
    return 0


def cmd_runs(args: argparse.Namespace) -> int:
    with ResultStore(args.store) as store:
        if args.runs_command == "show":
            print(json.dumps(store.get_run(args.id).to_dict(), indent=2))
            return 0
        runs = store.list_runs(args.kind)
        print(f"{'id':14s} {'kind':10s} {'created':20s} {'network':20s} {'images':>6s}  model / target")
        for r in runs:
            summary = r.result or {}
            what = {
                "evaluation": summary.get("target", ""),
                "study": f"study {summary.get('name', '')}: {summary.get('report', '')}",
            }
            what = what.get(r.kind, r.model_path or "")
            print(f"{r.id:14s} {r.kind:10s} {r.created[:19]:20s} {r.network or '-':20s} {r.n_images or 0:6d}  {what}")
        counters = store.counters()
        print(
            f"{len(runs)} run(s); renders {counters.get('renders', 0)}, classifications "
            f"{counters.get('classifications', 0)}, cache hits {counters.get('cache_hits', 0)}"
        )
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    with ResultStore(args.store) as store:
        sections = []
        for run_id in args.runs:
            sections += report_sections(evaluation_from_store(store, run_id))
    out = build_html_report(sections, args.html, title=f"viewvote report: {', '.join(args.runs)}")
    print(f"wrote {out}")
    return 0


def cmd_simulate_scans(args: argparse.Namespace) -> int:
    print(simulate_scans_to_dir(args.mesh, args.out, settings_from_args(ScanSettings, args)))
    return 0


def cmd_reconstruct(args: argparse.Namespace) -> int:
    settings = settings_from_args(ReconstructSettings, args)
    report = reconstruct_files(args.scans, args.out, settings, calibration=args.calibration, report_path=args.report)
    print(report.text())
    return 0


def cmd_app(args: argparse.Namespace) -> int:
    serve(args.host, args.port, args.store, upload_dir=args.upload_dir, max_upload_mb=args.max_upload_mb, open_browser=args.open)
    return 0


Subparsers = argparse._SubParsersAction  # the object add_subparsers returns (argparse has no public name for it)


def build_parser() -> argparse.ArgumentParser:
    """The ``viewvote`` parser: one sub-command per ``_add_*`` function below."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="Classify 3D objects by rendering many views and letting pre-trained 2D networks vote."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (
        _add_classify,
        _add_render,
        _add_demo,
        _add_evaluate,
        _add_runs,
        _add_report,
        _add_simulate_scans,
        _add_reconstruct,
        _add_app,
        _add_networks,
        add_study_parser,
        add_scene_parser,
    ):
        add(sub)
    return parser


def _add_classify(sub: Subparsers) -> None:
    p = sub.add_parser("classify", help="render a model from the view sphere, classify every view and vote")
    add_model_options(p)
    p.add_argument(
        "--network",
        default=DEFAULT_NETWORK,
        help=help_text("network name (see 'viewvote networks') or a model card / file", DEFAULT_NETWORK),
    )
    p.add_argument("--weights", default=None, metavar="PATH", help="weights file instead of the network's default")
    add_runtime_option(p)
    p.add_argument(
        "--target",
        default=None,
        help="expected class name(s) or WNIDs, comma separated ('coffee mug, cup'); "
        "a WordNet word such as 'bottle' or 'dog' matches every class below it ('all:cup' forces that)",
    )
    p.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE, help=help_text("views per batch", DEFAULT_BATCH_SIZE))
    add_references_option(p)
    add_store_option(p, "keep the renders and predictions in this result store and reuse them (default: none)", default=None)
    p.add_argument("--out", default=None, metavar="DIR", help="write result.json and predictions.npz here")
    p.add_argument("--save-views", action="store_true", help="also write every view as PNG under DIR/views")
    p.add_argument("--json", action="store_true", help="print result.json to stdout")
    p.add_argument(
        "--stop-when-confident",
        action="store_true",
        help="a camera moving view by view: visit the views in --view-order and stop as soon as the leading class is "
        f"statistically clear (batches of at most {STOP_BATCH} views; never stored)",
    )
    add_settings_options(p, StoppingRule, "early stopping (with --stop-when-confident)")
    add_texture_options(p)
    add_seen_options(p)
    add_quiet_option(p)
    p.set_defaults(func=cmd_classify)


def _add_render(sub: Subparsers) -> None:
    p = sub.add_parser("render", help="render the views of a model and a contact sheet")
    add_model_options(p)
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--sheet-columns", type=int, default=None, help="tiles per contact-sheet row (default: azimuth steps)")
    add_texture_options(p)
    add_quiet_option(p)
    p.set_defaults(func=cmd_render)


def _add_demo(sub: Subparsers) -> None:
    p = sub.add_parser("demo", help="classify the bundled real example (a scanned frying pan)")
    p.add_argument("--network", default=DEFAULT_NETWORK, help=help_text("network name", DEFAULT_NETWORK))
    p.add_argument("--out", default=None, metavar="DIR")
    add_quiet_option(p)
    p.set_defaults(func=cmd_demo)


def _add_evaluate(sub: Subparsers) -> None:
    p = sub.add_parser("evaluate", help="score views against negatives at every threshold and compare networks")
    add_model_options(p)
    p.add_argument("--target", required=True, help="the object's class name(s), comma separated")
    p.add_argument("--negatives", default=None, metavar="DIR", help="folder of negative images (jpg/png/webp/bmp)")
    p.add_argument(
        "--negative-model",
        action="append",
        default=[],
        metavar="MODEL[@UP]",
        help="another 3D model whose views are negatives (repeatable; '@y' gives its up axis)",
    )
    p.add_argument("--network", action="append", default=[], help=f"network to evaluate (repeatable; default {DEFAULT_NETWORK})")
    add_references_option(p)
    add_store_option(p)
    add_runtime_option(p)
    p.add_argument(
        "--grid-step", type=float, default=DEFAULT_GRID_STEP, help=help_text("threshold grid of the plots", DEFAULT_GRID_STEP)
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=DEFAULT_BOOTSTRAP,
        metavar="N",
        help=help_text("bootstrap replicates, 0 = none", DEFAULT_BOOTSTRAP),
    )
    p.add_argument("--out", default=None, metavar="DIR", help="write evaluation.json, the table and the figures here")
    p.add_argument("--no-figures", action="store_true")
    add_quiet_option(p)
    p.set_defaults(func=cmd_evaluate)


def _add_runs(sub: Subparsers) -> None:
    p = sub.add_parser("runs", help="list or show the runs of the result store")
    runs = p.add_subparsers(dest="runs_command", required=True, metavar="ACTION")
    q = runs.add_parser("list", help="all runs, newest first")
    q.add_argument("--kind", choices=RUN_KINDS, default=None)
    add_store_option(q)
    q = runs.add_parser("show", help="one run as JSON")
    q.add_argument("id")
    add_store_option(q)
    p.set_defaults(func=cmd_runs)


def _add_report(sub: Subparsers) -> None:
    p = sub.add_parser("report", help="a self-contained HTML report of stored evaluations")
    p.add_argument("runs", nargs="+", metavar="RUN", help="evaluation run ids (see 'viewvote runs list')")
    p.add_argument("--html", required=True, metavar="OUT.html")
    add_store_option(p)
    p.set_defaults(func=cmd_report)


def _add_simulate_scans(sub: Subparsers) -> None:
    p = sub.add_parser("simulate-scans", help="synthesise turntable depth scans of a mesh (one PLY per scan + poses.json)")
    p.add_argument("mesh", nargs="+", metavar="MESH")
    p.add_argument("-o", "--out", required=True, metavar="DIR")
    add_settings_options(p, ScanSettings, "scanner")
    p.set_defaults(func=cmd_simulate_scans)


def _add_reconstruct(sub: Subparsers) -> None:
    p = sub.add_parser("reconstruct", help="register, filter and mesh turntable scans (Open3D, extra [reconstruct])")
    p.add_argument("scans", nargs="+", metavar="SCAN", help="scan point clouds in table order, or one simulate-scans folder")
    p.add_argument("-o", "--out", required=True, metavar="MESH.ply", help="the mesh (.ply or .obj), written only on success")
    p.add_argument("--calibration", default=None, metavar="DIR", help="scan folder whose poses.json gives the table axis")
    p.add_argument("--report", default=None, metavar="FILE.json")
    add_settings_options(p, ReconstructSettings, "reconstruction")
    p.set_defaults(func=cmd_reconstruct)


def _add_app(sub: Subparsers) -> None:
    p = sub.add_parser("app", help="the local web app: create views, classify, evaluate and compare networks")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"bind address (default {DEFAULT_HOST}; anything else warns)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=help_text("TCP port, 0 = any free one", DEFAULT_PORT))
    add_store_option(p, "result store shared with the CLI")
    p.add_argument("--upload-dir", default=None, metavar="DIR", help="where uploads go (default <store>.uploads/)")
    max_mb = UploadLimits().max_upload_bytes / MiB
    p.add_argument("--max-upload-mb", type=float, default=max_mb, help=help_text("largest upload, MiB", max_mb))
    p.add_argument("--open", action="store_true", help="open the page in a browser")
    p.set_defaults(func=cmd_app)


def _add_networks(sub: Subparsers) -> None:
    p = sub.add_parser("networks", help="list the registered networks, or download their weights")
    nets = p.add_subparsers(dest="networks_command", metavar="ACTION")
    q = nets.add_parser("list", help="every network with its input, classes and whether its weights are here")
    q.add_argument("--kind", choices=NETWORK_KINDS, default=None)
    q = nets.add_parser("fetch", help="download weights into the library's cache (on a connected machine)")
    q.add_argument("names", nargs="+", metavar="NAME")
    q = nets.add_parser("add", help="register your own network (a model card, or a model file or folder) by name")
    q.add_argument("card", metavar="CARD", help="a model card (.toml), a model file with its card beside it, or a model folder")
    q = nets.add_parser("remove", help="forget a network added with 'networks add' (its files stay)")
    q.add_argument("name", metavar="NAME")
    p.set_defaults(func=cmd_networks, networks_command="list", kind=None)


def _show_warning(message: Warning | str, category: type[Warning], *args: object, **kwargs: object) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``viewvote`` with ``argv`` (default: the command line); returns the exit status.

    0: done; 1: a file that cannot be read or written (a full disk, a read-only folder); 2: bad input
    (one line naming the file or value); 130: interrupted (rerun the same command to resume).
    """
    use_passive_openmp()  # this process's own setting, before anything imports torch
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning  # one line per warning, no source echo
    try:
        return args.func(args)
    except ViewvoteError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, OSError) else 2  # 1: the machine (a full disk, a read-only folder); 2: the input
    except OSError as exc:  # a file that cannot be read or written, outside viewvote's own checks
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{PROG}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
