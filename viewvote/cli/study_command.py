"""``viewvote study``: run a study file (or a benchmark suite) and print its accuracy summary."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..errors import SettingsError
from ..settings import DEFAULT_BATCH_SIZE
from ..study.run import StudyProgress, StudyResult, run_study
from ..study.spec import load_study, suite_names, suite_path
from .options import PROG, add_quiet_option, add_store_option, help_text


class StudyBar:
    """A tqdm bar of tasks with the workers' throughput and the time left; silent with ``--quiet``."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.bar: Any = None

    def __call__(self, state: StudyProgress) -> None:
        if self.bar is None:
            where = f" on {state.where}" if state.where else ""
            print(f"{state.total} tasks, {state.cached} already in the store{where}", file=sys.stderr, flush=True)
            if state.dashboard:
                print(f"Dask dashboard: {state.dashboard}", file=sys.stderr, flush=True)
            if self.quiet:
                self.bar = False
                return
            from tqdm import tqdm

            self.bar = tqdm(total=state.total, initial=state.done, desc="study", unit="task", file=sys.stderr)
        if self.bar is False:
            return
        rates = " ".join(f"{w.rsplit(':', 1)[-1]}:{r:.1f}" for w, r in sorted(state.views_per_s.items()))
        eta = f"eta {state.eta_s:.0f} s" if state.eta_s is not None else ""
        failed = f"{state.failed} failed" if state.failed else ""
        self.bar.set_postfix_str(
            "  ".join(p for p in (f"views/s per worker {rates}" if rates else "", eta, failed) if p), refresh=False
        )
        self.bar.update(state.done - self.bar.n)

    def close(self) -> None:
        if self.bar:
            self.bar.close()


def print_summary(result: StudyResult) -> None:
    """The accuracy per network and aggregation, the failures, and where the outputs are."""
    views = len(result.study.views) > 1 or len(result.study.renders) > 1
    print(f"study {result.study.name}: {len(result.tasks)} tasks, {len(result.failures)} failed")
    print(f"{'network':<28} {'aggregation':<12} {'correct':>9} {'accuracy':>9}  95% interval (Wilson)")
    for row in result.summary:
        where = f" v{row['views']}r{row['render']}" if views else ""
        accuracy = "-" if row["accuracy"] is None else f"{row['accuracy']:.1%}"
        interval = row["interval"] or {}
        span = f"{interval['low']:.1%}..{interval['high']:.1%}" if interval else ""
        print(f"{row['network'] + where:<28} {row['aggregation']:<12} {row['correct']:>4}/{row['n']:<4} {accuracy:>9}  {span}")
    for row in result.data.get("references") or []:
        where = f" v{row['views']}r{row['render']}" if views else ""
        lo, hi = row["interval"]
        print(
            f"{row['network'] + where:<28} {'by example':<12} {row['right']:>4}/{row['n']:<4} {row['accuracy']:>9.1%}  "
            f"{lo:.1%}..{hi:.1%}  ({row['unknown']} unknown)"
        )
    for failure in result.failures:
        print(f"{PROG}: warning: {failure['object']} x {failure['network']}: {failure['error']}", file=sys.stderr)
    print(f"wrote {result.out_dir / 'study.json'} and {result.out_dir / 'report.html'}; recorded as study {result.run_id}")


def cmd_study(args: argparse.Namespace) -> int:
    if (args.file is None) == (args.suite is None):
        raise SettingsError("give a study file or --suite NAME (one of them)")
    study = load_study(args.file if args.file is not None else suite_path(args.suite))
    bar = StudyBar(args.quiet)
    try:
        result = run_study(
            study,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            store=args.store,
            batch_size=args.batch_size,
            progress=bar,
        )
    finally:
        bar.close()
    print_summary(result)
    return 0


def add_study_parser(sub: Any) -> None:
    """The ``study`` sub-command."""
    p = sub.add_parser("study", help="run many objects x networks x settings (a study file or a suite), on Dask")
    p.add_argument("file", nargs="?", default=None, metavar="STUDY.toml", help="the study file (see the README)")
    p.add_argument(
        "--suite",
        default=None,
        metavar="NAME",
        help=f"a benchmark suite shipped with viewvote instead ({', '.join(suite_names())})",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="write study.json, tables, figures and report.html here")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes of a local Dask cluster (default: one per core; 0: in this process)",
    )
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a running Dask scheduler, tcp://HOST:PORT")
    add_store_option(p)
    p.add_argument(
        "--batch-size", type=int, default=DEFAULT_BATCH_SIZE, help=help_text("views per forward pass", DEFAULT_BATCH_SIZE)
    )
    add_quiet_option(p)
    p.set_defaults(func=cmd_study)
