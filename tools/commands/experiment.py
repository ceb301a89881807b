"""`gidrmbo experiment ...`: the paper's experiments on the real trials, one sub-command each.

    gidrmbo experiment errors --out DIR [--json] [--quick]      # Experiment A (Fig. 5): tracking errors
    gidrmbo experiment ambiguity --out DIR [--json] [--quick]   # Experiment B (Fig. 6): left/right ambiguity
    gidrmbo experiment occlusion --out DIR [--json] [--quick]   # Experiment C (Fig. 7): blackout, occluders
    gidrmbo experiment robustness --out DIR [--json] [--quick]  # error against noise, calibration, occlusion
"""
from __future__ import annotations

import argparse

import dataclasses
import json
import sys

from estimator.trackers import STYLE_FRAMES
from render.backends import CHOICES as BACKEND_CHOICES


def _common(args, trackers) -> dict:
    """Settings keywords of the options every experiment has (trials, trackers, seeds, frames, fps,
    resolutions, backend, workers, ...), checked; ``trackers`` are the accepted names."""
    from tools.commands.generate import parse_resolution
    from tools import experiment_errors as xe

    kw = {}
    if args.trials is not None:
        kw["trials"] = xe.parse_choices(args.trials, xe.TRIALS, "--trials")
    if args.trackers is not None:
        kw["trackers"] = xe.parse_choices(args.trackers, trackers, "--trackers", case=str.lower)
    if args.seeds is not None:
        kw["seeds"] = xe.parse_ints(args.seeds, "--seeds", minimum=0)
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
    if args.side_by_side is not None and args.side_by_side < 1:
        raise ValueError(f"--side-by-side: expected a positive number of runs, got {args.side_by_side}")
    kw.update(backend=args.backend, workers=args.workers, progress=not args.quiet, rerun_stale=args.rerun_stale,
              restart=args.restart, side_by_side=args.side_by_side,
              style_frames=STYLE_FRAMES if args.fit_style else 0)
    return kw


def _log(args):
    if args.quiet and not args.json:
        return lambda msg: None
    return (lambda msg: print(msg, file=sys.stderr)) if (args.json or args.quiet) else print


def _print_json(doc) -> None:
    json.dump(doc, sys.stdout, indent=2)
    sys.stdout.write("\n")


def errors(args) -> int:
    from tools import experiment_errors as xe

    kw = _common(args, xe.BASE_TRACKERS + xe.CV_TRACKERS)
    if args.bodies is not None:
        kw["bodies"] = xe.parse_choices(args.bodies, xe.BODIES, "--bodies", case=str.upper)
    if args.scorer_body is not None:
        kw["scorer_body"] = args.scorer_body
    if args.budget_seeds is not None:
        kw["budget_seeds"] = xe.parse_ints(args.budget_seeds, "--budget-seeds", minimum=0)
    if args.budgets is not None:
        kw["budgets"] = () if args.budgets.strip().lower() == "none" else \
            xe.parse_ints(args.budgets, "--budgets", minimum=xe.MIN_GIDRMBO_BUDGET)
    s = xe.Settings.quick_settings(args.out, **kw) if args.quick else xe.Settings(out=str(args.out), **kw)
    results = xe.run_experiment(s, log=_log(args))
    if args.json:
        _print_json(xe.table_json(results))
    elif not args.quiet:
        t = results["timing_s"]
        print(f"wrote {s.out}/report.html, table.md and results.json: {len(results['rows'])} rows, "
              f"{t['runs_computed']} runs computed, {t['runs_skipped']} reused, {t['total']:.1f} s")
    return 0


def stress(args) -> int:
    from tools import experiment_errors as xe
    from tools import experiment_stress as xs

    kw = _common(args, xe.BASE_TRACKERS + xe.CV_TRACKERS)
    name = args.experiment
    if name == "ambiguity" and args.min_iou is not None:
        kw["min_iou"] = args.min_iou
    if name == "occlusion":
        if args.gap is not None:
            kw["gap"] = args.gap
        if args.gap_start is not None:
            kw["gap_start"] = args.gap_start
        if args.covers is not None:
            try:
                kw["covers"] = tuple(float(v) for v in args.covers.split(","))
            except ValueError:
                raise ValueError(f"--covers: expected comma-separated fractions, e.g. 0.25,0.5, got {args.covers!r}") from None
    kinds = None
    if name == "robustness" and args.kinds is not None:
        kinds = xe.parse_choices(args.kinds, tuple(xs.STRENGTHS), "--kinds", case=str.lower)
    s = (xs.StressSettings.quick_settings(args.out, name, **kw) if args.quick
         else xs.StressSettings(out=str(args.out), experiment=name, **kw))
    if kinds is not None:
        s = dataclasses.replace(s, strengths={k: s.strengths[k] for k in kinds})
    results = xs.run_stress(s, log=_log(args))
    if args.json:
        _print_json(xs.table_json(results))
    elif not args.quiet:
        t = results["timing_s"]
        for line in results["targets"]:
            print(line)
        print(f"wrote {s.out}/{name}/report.html, table.md and results.json: {t['runs_computed']} runs computed, "
              f"{t['runs_skipped']} reused, {t['total']:.1f} s")
    return 0


def _group_help(parser):
    def func(args) -> int:
        parser.print_help()
        return 1

    return func


def register(sub) -> None:
    from estimator.trackers import TRACKER_NAMES

    p = sub.add_parser("experiment", help="the paper's experiments on the real trials (errors, ...)",
                       description="The paper's experiments on the HumanEva-like real trials.")
    esub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    p.set_defaults(func=_group_help(p))

    e = esub.add_parser(
        "errors", help="Experiment A (Fig. 5): tracking errors of GIDRMBO and the baselines at an equal budget",
        description="Experiment A (Fig. 5) on the real trials walk-1..3 and jog-1..2 rendered for the truth "
                    "bodies S1, S2, S3 and MH with the humaneva3 rig: GIDRMBO and the PF/APF/GPF baselines "
                    "(and their constant-velocity variants) at GIDRMBO's evaluation budget, "
                    "over several seeds; per-frame error curves, a mean/std/max table, the error against the "
                    "mirrored truth, frames above 150 mm, and error against budget. Everything is cached "
                    "under --out: a rerun resumes and skips what exists.")
    e.add_argument("--bodies", help="comma-separated truth bodies (default S1,S2,S3,MH)")
    e.add_argument("--scorer-body", choices=["s1", "matching", "both", "fitted", "all"], default=None,
                   help="score with S1, with the truth body, both, S1 fitted to each dataset's first frame "
                        "(bone lengths and girth, estimator.shape: rows 'S1-fitted'), or all three (default)")
    e.add_argument("--budgets", help="evaluations per frame of the budget sweep on walk-1 S1 "
                                     "(default 50,100,200,500,1000,2000; 'none' to skip)")
    e.add_argument("--budget-seeds", help="seeds of the budget sweep (default: --seeds)")
    _common_options(e, quick="a reduced setting for checks: walk-1 and jog-1, S1 only, 10 frames, 1 seed, "
                              "budgets 50,100, 160x120 data scored at 80x60, models of at most 80 frames and 100 "
                              "GPDM iterations (options given explicitly still apply)",
                    trackers="all: " + ",".join(TRACKER_NAMES),
                    trials="walk-1,walk-2,walk-3,jog-1,jog-2", frames="50", data_resolution="640x480")
    e.set_defaults(func=errors)

    from tools import experiment_stress as xs

    quick = ("a reduced setting for checks (under a minute): walk-1 only, 1 seed, 160x120 data scored at 80x60, "
             "models of at most 80 frames and 100 GPDM iterations, {} (options given explicitly still apply)")
    common = dict(trackers="gidrmbo,pf,apf,gpf", data_resolution="320x240")
    a = esub.add_parser(
        "ambiguity", help="Experiment B (Fig. 6): legs the right way round on left/right ambiguous frames",
        description="Experiment B (Fig. 6) on the walking trials: the ambiguity injector keeps, on the frames where "
                    "a view's silhouette hardly changes under the left/right mirror (IoU >= --min-iou), only those "
                    "views. For each tracker at an equal budget: the share of those frames whose estimate is nearer "
                    "the truth than the mirrored truth, the mean error there, the clean data's same frames beside "
                    "them, and overlays of a few of those frames. Cached under --out like `experiment errors`.")
    _common_options(a, quick=quick.format("8 tracked frames"), trials="walk-1,walk-2,walk-3",
                    frames=str(xs.FRAMES["ambiguity"]), **common)
    a.add_argument("--min-iou", type=float, help="mirror IoU of an ambiguous view (default 0.6)")
    a.set_defaults(func=stress)
    o = esub.add_parser(
        "occlusion", help="Experiment C (Fig. 7): a 15-frame blackout of every camera, 3-D occluders",
        description="Experiment C (Fig. 7) on the walking and jogging trials: every camera blacked out for --gap "
                    "frames: the error at the first frame after the gap and the frames each tracker needs to come "
                    "back within 1.5x its unoccluded error; and a person-sized blob walking with the body between "
                    "C1 (and C2) and it, covering --covers of the body: the mean error against the unoccluded one.")
    _common_options(o, quick=quick.format("12 tracked frames, a 4-frame gap from frame 3, a 25 %% occluder"),
                    trials="walk-1,walk-2,walk-3,jog-1,jog-2", frames=str(xs.FRAMES["occlusion"]), **common)
    o.add_argument("--gap", type=int, help="frames of the blackout (default 15)")
    o.add_argument("--gap-start", type=int, help="first blacked-out frame (default 15)")
    o.add_argument("--covers", help="fractions of the body the occluders cover (default 0.25,0.5)")
    o.set_defaults(func=stress)
    r = esub.add_parser(
        "robustness", help="error against strength: segmentation noise, calibration error, occluded fraction",
        description="Error against strength for every noise kind (erode, dilate, holes, speckle, shadow, drop), "
                    "for a camera rotation and a camera position error, and for the occluded fraction of the body "
                    "in one camera; one curve per tracker (PNG and table).")
    _common_options(r, quick=quick.format("6 tracked frames, one strength per curve"),
                    trials="walk-1,walk-2,walk-3,jog-1,jog-2", frames=str(xs.FRAMES["robustness"]), **common)
    r.add_argument("--kinds", help="comma-separated curves (default: " + ",".join(xs.STRENGTHS) + ")")
    r.set_defaults(func=stress)


def _common_options(e, quick: str, trackers: str, trials: str, frames: str, data_resolution: str) -> None:
    """The options every experiment has (defaults named in the help)."""
    e.add_argument("--out", required=True, help="experiment directory (models, data, runs, report)")
    e.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    e.add_argument("--quick", action="store_true", help=quick)
    e.add_argument("--trials", help=f"comma-separated trials (default {trials})")
    e.add_argument("--trackers", help=f"comma-separated trackers (default: {trackers})")
    e.add_argument("--seeds", help="comma-separated seeds (default 0,1,2)")
    e.add_argument("--frames", type=int, help=f"tracked frames after frame 0 (default {frames})")
    e.add_argument("--fps", type=float, help="frame rate (default 30)")
    e.add_argument("--resolution", help="scoring resolution WIDTHxHEIGHT (default 160x120)")
    e.add_argument("--data-resolution", help=f"rendered dataset resolution (default {data_resolution})")
    e.add_argument("--backend", default="auto", choices=BACKEND_CHOICES,
                   help="scorer backend (auto: the fastest measured on this machine, cached)")
    e.add_argument("--workers", type=int, default=1,
                   help="run the independent runs on N local Dask worker processes (default 1: in this process)")
    e.add_argument("--fit-style", action=argparse.BooleanOptionalAction, default=True,
                   help="GIDRMBO fits the subject's style (a constant offset of torso lean, shoulders and elbows) "
                        f"after {STYLE_FRAMES} frames, its cost counted in its evaluations (default: on; "
                        "--no-restart --no-fit-style: the paper's algorithm alone)")
    e.add_argument("--side-by-side", type=int, metavar="N",
                   help="with one worker, track up to N runs of a dataset together on one scorer, their hypotheses "
                        "counted in one call (same numbers; default 16 with the gl backend, where a GPU wants large "
                        "batches, else 1)")
    e.add_argument("--rerun-stale", action="store_true",
                   help="recompute the runs (and retrain the models) that other code made: each records a "
                        "fingerprint of estimator/, render/, scenes/ and the tools that decide its numbers "
                        "(default: reuse them, with a note)")
    e.add_argument("--restart", action=argparse.BooleanOptionalAction, default=True,
                   help="GIDRMBO starts again by itself when it loses the body, its cost counted in its evaluations "
                        "per frame (default: on; --no-restart --no-fit-style: the paper's algorithm alone)")
    e.add_argument("--quiet", action="store_true", help="no progress bars or messages")
