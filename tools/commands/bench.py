"""`gidrmbo bench scorer|tracker|side-by-side [--json]`: side-by-side speed of the scorer backends, of the
trackers, and of trackers sharing one scorer."""
from __future__ import annotations


def bench_scorer_cmd(args) -> int:
    import json

    from tools.bench import MAIN_BACKENDS, VARIANTS, bench_scorer, format_scorer
    from tools.commands.generate import parse_resolution

    backends = tuple(args.backends.split(",")) if args.backends else MAIN_BACKENDS
    bad = [b for b in backends if b not in VARIANTS]
    if bad:
        raise ValueError(f"--backends: unknown backend {bad[0]!r}; expected a comma list of {','.join(VARIANTS)}")
    w, h = parse_resolution(args.resolution)
    if args.batch < 1 or args.min_time <= 0:
        raise ValueError("--batch must be >= 1 and --min-time > 0")
    res = bench_scorer(backends, subject=args.subject, coarse=not args.full_body, resolution=(w, h),
                       batch=args.batch, min_time=args.min_time, sweep=not args.no_sweep,
                       progress=not args.no_progress)
    print(json.dumps(res, indent=2) if args.json else format_scorer(res))
    return 0


def bench_tracker_cmd(args) -> int:
    import json

    from tools.bench import bench_tracker, format_tracker
    from tools.commands.generate import parse_resolution

    if args.frames < 2 or args.repeats < 1:
        raise ValueError("--frames must be >= 2 and --repeats >= 1")
    if args.dataset and not args.model:
        raise ValueError("--model: a dataset of your own needs its GIDRM model (gidrmbo train)")
    w, h = parse_resolution(args.resolution)
    res = bench_tracker(args.dataset, args.model, frames=args.frames, repeats=args.repeats, backend=args.backend,
                        resolution=(w, h), seed=args.seed, progress=not args.no_progress)
    print(json.dumps(res, indent=2) if args.json else format_tracker(res))
    return 0


def bench_side_by_side_cmd(args) -> int:
    import json

    from render.backends import NAMES
    from tools.bench import bench_side_by_side, format_side_by_side
    from tools.commands.generate import parse_resolution

    if args.frames < 2:
        raise ValueError("--frames must be >= 2")
    if args.dataset and not args.model:
        raise ValueError("--model: a dataset of your own needs its GIDRM model (gidrmbo train)")
    try:
        members = tuple(int(x) for x in args.members.split(","))
    except ValueError:
        members = ()
    if not members or min(members) < 1:
        raise ValueError(f"--members: expected a comma list of positive tracker counts, got {args.members!r}")
    backends = tuple(args.backends.split(","))
    bad = [b for b in backends if b not in NAMES]
    if bad:
        raise ValueError(f"--backends: unknown backend {bad[0]!r}; expected a comma list of {','.join(NAMES)}")
    w, h = parse_resolution(args.resolution)
    res = bench_side_by_side(args.dataset, args.model, frames=args.frames, members=members, backends=backends,
                             resolution=(w, h), progress=not args.no_progress)
    print(json.dumps(res, indent=2) if args.json else format_side_by_side(res))
    return 0


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (hypotheses per second of the scorer backends, frames "
                                           "per second of the trackers)")
    bsub = p.add_subparsers(dest="bench", metavar="WHAT")
    s = bsub.add_parser("scorer", help="cpu / gl (device FK) / gl host FK / gl one at a time / reference (pyrender), "
                                       "side by side, with batch sizes up to 65,536 and gl's time per stage")
    s.add_argument("--json", action="store_true", help="print the result as JSON (keys hyp_per_s, ratio_vs_reference)")
    s.add_argument("--backends", default="", help="comma list of cpu,gl,reference and the gl variants gl_hostfk "
                                                  "(host forward kinematics), gl_single (one hypothesis per draw) "
                                                  "(default: all)")
    s.add_argument("--resolution", default="160x120", help="scoring resolution WIDTHxHEIGHT px (default 160x120)")
    s.add_argument("--batch", type=int, default=1024, help="hypotheses per call (default 1024)")
    s.add_argument("--subject", default="S1", help="body subject (default S1)")
    s.add_argument("--full-body", action="store_true", help="use the full body instead of the coarse scorer body")
    s.add_argument("--min-time", type=float, default=0.5, help="seconds per timed repeat (default 0.5)")
    s.add_argument("--no-sweep", action="store_true", help="skip the batch-size and resolution sweeps")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=bench_scorer_cmd)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])
    t = bsub.add_parser("tracker", help="frames per second of gidrmbo (with and without re-starts), pf, apf and gpf "
                                        "at GIDRMBO's budget, side by side on one dataset held in memory")
    t.add_argument("--dataset", help="dataset to track (default: the demo's walk-loop, rendered in a temporary folder)")
    t.add_argument("--model", help="GIDRM model of --dataset (default: trained on another lap of walk-loop)")
    t.add_argument("--frames", type=int, default=50, help="tracked frames (default 50)")
    t.add_argument("--repeats", type=int, default=3, help="repeats, round the trackers in turn; the best counts "
                                                        "(default 3)")
    from render.backends import CHOICES as BACKEND_CHOICES

    t.add_argument("--backend", default="cpu", choices=BACKEND_CHOICES, help="scorer backend (default cpu)")
    t.add_argument("--resolution", default="160x120", help="scoring resolution WIDTHxHEIGHT px (default 160x120)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--json", action="store_true", help="print the result as JSON (keys frames_per_s, "
                                                      "ratio_vs_gidrmbo_no_restart)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=bench_tracker_cmd)
    b = bsub.add_parser("side-by-side", help="K GIDRMBO trackers one after another against the same K side by "
                                             "side on one scorer (their hypotheses counted in one call)")
    b.add_argument("--dataset", help="dataset to track (default: the demo's walk-loop, rendered in a temporary folder)")
    b.add_argument("--model", help="GIDRM model of --dataset (default: trained on another lap of walk-loop)")
    b.add_argument("--frames", type=int, default=20, help="tracked frames per tracker (default 20)")
    b.add_argument("--members", default="4,16", help="comma list of tracker counts K (default 4,16)")
    b.add_argument("--backends", default="cpu,gl", help="comma list of backends (default cpu,gl)")
    b.add_argument("--resolution", default="160x120", help="scoring resolution WIDTHxHEIGHT px (default 160x120)")
    b.add_argument("--json", action="store_true", help="print the result as JSON (key rows)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=bench_side_by_side_cmd)
