"""`gidrmbo experiment ...`: the paper's experiments on the real trials, one sub-command each.

    gidrmbo experiment errors --out DIR [--json] [--quick]    # Experiment A (Fig. 5): tracking errors

Further experiments (ambiguity, occlusion, robustness) register beside ``errors`` in :func:`register`.
"""
from __future__ import annotations

import json
import sys

from render.backends import CHOICES as BACKEND_CHOICES


def errors(args) -> int:
    from tools.commands.generate import parse_resolution
    from tools import experiment_errors as xe

    kw = {}
    if args.trials is not None:
        kw["trials"] = xe.parse_choices(args.trials, xe.TRIALS, "--trials")
    if args.bodies is not None:
        kw["bodies"] = xe.parse_choices(args.bodies, xe.BODIES, "--bodies", case=str.upper)
    if args.scorer_body is not None:
        kw["scorer_body"] = args.scorer_body
    if args.trackers is not None:
        kw["trackers"] = xe.parse_choices(args.trackers, xe.BASE_TRACKERS + xe.CV_TRACKERS, "--trackers",
                                          case=str.lower)
    if args.seeds is not None:
        kw["seeds"] = xe.parse_ints(args.seeds, "--seeds", minimum=0)
    if args.budget_seeds is not None:
        kw["budget_seeds"] = xe.parse_ints(args.budget_seeds, "--budget-seeds", minimum=0)
    if args.frames is not None:
        if args.frames < 1:
            raise ValueError(f"--frames: expected at least 1 tracked frame, got {args.frames}")
        kw["frames"] = args.frames
    if args.fps is not None:
        kw["fps"] = args.fps
    if args.resolution is not None:
        kw["resolution"] = parse_resolution(args.resolution)
    if args.data_resolution is not None:
        try:
            kw["data_resolution"] = parse_resolution(args.data_resolution)
        except ValueError as exc:
            raise ValueError(str(exc).replace("--resolution", "--data-resolution")) from None
    if args.budgets is not None:
        kw["budgets"] = () if args.budgets.strip().lower() == "none" else \
            xe.parse_ints(args.budgets, "--budgets", minimum=xe.MIN_GIDRMBO_BUDGET)
    kw.update(backend=args.backend, workers=args.workers, progress=not args.quiet, rerun_stale=args.rerun_stale)
    s = xe.Settings.quick_settings(args.out, **kw) if args.quick else xe.Settings(out=str(args.out), **kw)
    log = (lambda msg: print(msg, file=sys.stderr)) if (args.json or args.quiet) else print
    if args.quiet and not args.json:
        log = lambda msg: None  # noqa: E731
    results = xe.run_experiment(s, log=log)
    if args.json:
        json.dump(xe.table_json(results), sys.stdout, indent=2)
        sys.stdout.write("\n")
    elif not args.quiet:
        t = results["timing_s"]
        print(f"wrote {s.out}/report.html, table.md and results.json: {len(results['rows'])} rows, "
              f"{t['runs_computed']} runs computed, {t['runs_skipped']} reused, {t['total']:.1f} s")
    return 0


def _group_help(parser):
    def func(args) -> int:
        parser.print_help()
        return 1

    return func


def register(sub) -> None:
    p = sub.add_parser("experiment", help="the paper's experiments on the real trials (errors, ...)",
                       description="The paper's experiments on the HumanEva-like real trials.")
    esub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    p.set_defaults(func=_group_help(p))

    e = esub.add_parser(
        "errors", help="Experiment A (Fig. 5): tracking errors of GIDRMBO and the baselines at an equal budget",
        description="Experiment A (Fig. 5) on the real trials walk-1..3 and jog-1..2 rendered for the truth "
                    "bodies S1, S2, S3 and MH with the humaneva3 rig: GIDRMBO and the PF/APF/GPF baselines "
                    "(and their constant-velocity variants where available) at GIDRMBO's evaluation budget, "
                    "over several seeds; per-frame error curves, a mean/std/max table, the error against the "
                    "mirrored truth, frames above 150 mm, and error against budget. Everything is cached "
                    "under --out: a rerun resumes and skips what exists.")
    e.add_argument("--out", required=True, help="experiment directory (models, data, runs, report)")
    e.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    e.add_argument("--quick", action="store_true",
                   help="a reduced setting for checks: walk-1 and jog-1, S1 only, 10 frames, 1 seed, "
                        "budgets 50,100, 160x120 data scored at 80x60, models of at most 80 frames and 100 GPDM "
                        "iterations (options given explicitly still apply)")
    e.add_argument("--trials", help="comma-separated trials (default walk-1,walk-2,walk-3,jog-1,jog-2)")
    e.add_argument("--bodies", help="comma-separated truth bodies (default S1,S2,S3,MH)")
    e.add_argument("--scorer-body", choices=["s1", "matching", "both"], default=None,
                   help="score with S1, with the truth body, or both (default both)")
    e.add_argument("--trackers", help="comma-separated trackers (default: gidrmbo,pf,apf,gpf and pf-cv,apf-cv,"
                                      "gpf-cv where the baselines have a motion option)")
    e.add_argument("--seeds", help="comma-separated seeds (default 0,1,2)")
    e.add_argument("--frames", type=int, help="tracked frames after frame 0 (default 50)")
    e.add_argument("--fps", type=float, help="frame rate (default 30)")
    e.add_argument("--budgets", help="evaluations per frame of the budget sweep on walk-1 S1 "
                                     "(default 50,100,200,500,1000,2000; 'none' to skip)")
    e.add_argument("--budget-seeds", help="seeds of the budget sweep (default: --seeds)")
    e.add_argument("--resolution", help="scoring resolution WIDTHxHEIGHT (default 160x120)")
    e.add_argument("--data-resolution", help="rendered dataset resolution (default 640x480)")
    e.add_argument("--backend", default="auto", choices=BACKEND_CHOICES,
                   help="scorer backend (auto: the fastest measured on this machine, cached)")
    e.add_argument("--workers", type=int, default=1,
                   help="run the independent runs on N local Dask worker processes (default 1: in this process)")
    e.add_argument("--rerun-stale", action="store_true",
                   help="recompute the runs (and retrain the models) that other code made: each records a "
                        "fingerprint of estimator/, render/, scenes/ and the tools that decide its numbers "
                        "(default: reuse them, with a note)")
    e.add_argument("--quiet", action="store_true", help="no progress bars or messages")
    e.set_defaults(func=errors)
