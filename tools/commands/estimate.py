"""`gidrmbo estimate`: run a tracker on a dataset against its rendered truth."""
from __future__ import annotations

import argparse

from estimator.trackers import STYLE_FRAMES
from render.backends import CHOICES as BACKEND_CHOICES


def estimate(args) -> int:
    from tools.commands.generate import parse_resolution
    from tools.experiments import read_run, run_estimation

    out = run_estimation(args.dataset, args.out, tracker=args.tracker, model_path=args.model, frames=args.frames,
                         resolution=parse_resolution(args.resolution), backend=args.backend, subject=args.subject,
                         coarse=not args.full_body, budget=args.budget, seed=args.seed, progress=not args.quiet,
                         paper_search=args.paper_search, init=args.init, restart=args.restart,
                         fit_shape=args.fit_shape,
                         style_frames=None if args.fit_style is None else STYLE_FRAMES if args.fit_style else 0)
    r = read_run(out)
    s = r["summary"]
    if "starts" in r:
        first = [s for s in r["starts"] if s["reason"] == "start"]
        print((f"start from the silhouettes: {first[0]['evaluations']} evaluations; " if first else "")
              + f"re-starts at frames {r['restart_frames'] or 'none'}; "
              f"{r['evaluations_per_frame_with_starts']:.0f} evaluations/frame with the starts")
    fit = r["settings"].get("style_fit")
    if fit:
        print(f"style fitted after {fit['frame_count']} frames: mean F {fit['F_before']:.2f} -> {fit['F_after']:.2f}, "
              f"{fit['evaluations']} evaluations (--no-fit-style: off)")
    if r.get("activity_accuracy") is not None:
        delays = ", ".join(f"{d['to']} {d['delay'] if d['delay'] is not None else 'never'}" for d in r["switch_delays"])
        print(f"activity right in {100 * r['activity_accuracy']:.0f} % of the frames; frames to switch: {delays}")
    print(f"wrote {out}: {args.tracker} over {s['frames']} frames, {r['evaluations_per_frame']:.0f} evaluations/frame, "
          f"error mean {s['mean_mm']:.1f} mm, std {s['std_mm']:.1f}, max {s['max_mm']:.1f} "
          f"({r['seconds_per_frame']:.3f} s/frame, {r['settings']['backend']} scorer)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("estimate", help="track a dataset with GIDRMBO or a baseline; write a run directory",
                       description="Estimate the 40-dim poses of a dataset from its silhouettes, frame 0 from the "
                                   "truth (as in the paper) or from its silhouettes (--init auto), and measure the 15-marker error in mm.")
    p.add_argument("dataset", help="dataset directory (gidrmbo generate)")
    from estimator.trackers import TRACKER_NAMES, TRACKERS

    p.add_argument("--tracker", default="gidrmbo", choices=TRACKER_NAMES,
                   help="; ".join(f"{k.name}: {k.help}" for k in TRACKERS.values()) + " (default gidrmbo)")
    p.add_argument("--model", help="GIDRM model file (gidrmbo train); needed by --tracker gidrmbo")
    p.add_argument("--frames", help="START:STOP window of frames (default: all)")
    p.add_argument("--resolution", default="160x120", help="scoring resolution WIDTHxHEIGHT (default 160x120)")
    p.add_argument("--backend", default="auto", choices=BACKEND_CHOICES,
                   help="scorer backend (auto: the fastest measured on this machine, cached)")
    p.add_argument("--subject", help="body the scorer uses (default: the dataset's subject)")
    p.add_argument("--full-body", action="store_true", help="score with the full mesh instead of the coarse one")
    p.add_argument("--fit-style", action=argparse.BooleanOptionalAction, default=None,
                   help=f"GIDRMBO fits the subject's style (a constant offset of torso lean, shoulders and elbows) "
                        f"after {STYLE_FRAMES} frames, for a model trained on other people's takes (measured on "
                        f"the real jogs, 10 seeds: 85.8 -> 64.9 mm; walks of the model's own actor, 6 seeds: "
                        f"34.5 -> 37.3); default: on for gidrmbo with a single-activity model, off with "
                        f"--paper-search (the paper's setting)")
    p.add_argument("--fit-shape", action="store_true",
                   help="fit the scorer body's bone lengths and girth to the first frame before tracking, at its "
                        "true pose (or, with --init auto, at the pose found from the silhouettes): for a person "
                        "built otherwise than --subject (about 4 s; 20 s with --init auto)")
    p.add_argument("--budget", type=int, help="objective evaluations per frame for baselines "
                                              "(default: the same as GIDRMBO's)")
    p.add_argument("--paper-search", action="store_true",
                   help="GIDRMBO's search as the paper has it (eq. 15 centre, 16 fine-tuning samples, no root-only "
                        "ones); with a `train --root absolute` model, the paper's setting")
    p.add_argument("--init", choices=("truth", "auto"), default="truth",
                   help="first pose: truth (default, the paper's) or auto (from the first frame's silhouettes alone: "
                        "their triangulated centre and a global search over the model's training poses and headings; "
                        "the tracker then starts again by itself when it loses the body)")

    p.add_argument("--restart", action=argparse.BooleanOptionalAction, default=None,
                   help="start again from the silhouettes by itself when the body is lost (F low for several frames, "
                        "or the silhouettes away from the estimate), its cost counted in the run's evaluations; default: on for "
                        "gidrmbo (off with --paper-search and --init truth, the paper's setting)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="run directory to write")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=estimate)
