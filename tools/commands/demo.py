"""`gidrmbo demo`: the main job end to end on the built-in default scene.

generate (walk-loop, S1, humaneva3) -> train GIDRM (another lap, other seed) -> estimate with GIDRMBO
and with the PF, APF and GPF baselines at the same evaluation budget -> report (errors.png, overlays,
report.html).
Each step is the same sub-command a user would type; rerunning skips the steps whose output exists.
"""
from __future__ import annotations

from pathlib import Path


def demo(args) -> int:
    from tools.cli import main
    from tools.commands.generate import parse_resolution
    from tools.generation import generate_dataset

    out = Path(args.out)
    resolution = parse_resolution(args.resolution)
    out.mkdir(parents=True, exist_ok=True)
    q = ["--quiet"] if args.quiet else []
    if (out / "dataset").exists():
        print(f"demo: {out / 'dataset'} exists, skipped")
    else:
        print(f"demo: generate {args.scene} ({args.subject}, {args.frames} frames, humaneva3) -> {out / 'dataset'}")
        generate_dataset(out / "dataset", scene=args.scene, subject=args.subject, frames=args.frames, fps=args.fps,
                         cameras="humaneva3", resolution=resolution, seed=args.seed + 1, progress=not args.quiet,
                         command_line=f"gidrmbo demo --out {out} (dataset step)")
    steps = [
        ("model.npz", ["train", "--scene", args.scene, "--subject", args.subject, "--fps", str(args.fps),
                       "--seed", str(args.seed), "--max-iter", str(args.max_iter), "--out", str(out / "model.npz")]),
        ("latent.png", ["plot-latent", str(out / "model.npz"), "--project", args.scene, "--fps", str(args.fps),
                        "--subject", args.subject, "--seed", str(args.seed + 1), "--out", str(out / "latent.png")]),
        ("run_gidrmbo", ["estimate", str(out / "dataset"), "--tracker", "gidrmbo", "--model", str(out / "model.npz"),
                         "--seed", str(args.seed), "--out", str(out / "run_gidrmbo")]),
    ]
    baselines = ("pf", "apf", "gpf")
    for name in baselines:  # at GIDRMBO's evaluation budget (estimate reads it from the model)
        steps.append((f"run_{name}", ["estimate", str(out / "dataset"), "--tracker", name, "--model",
                                      str(out / "model.npz"), "--seed", str(args.seed), "--out", str(out / f"run_{name}")]))
    steps.append(("report", ["report", str(out / "run_gidrmbo")] + [str(out / f"run_{b}") for b in baselines]
                  + ["--out", str(out / "report"), "--video"]))
    for target, argv in steps:
        if (out / target).exists() and target != "report":
            print(f"demo: {out / target} exists, skipped")
            continue
        print(f"demo: gidrmbo {' '.join(argv)}")
        quiet = q if argv[0] in ("generate", "train", "estimate") else []
        rc = main(argv + quiet)
        if rc:
            return rc
    print(f"demo: done; open {out / 'report' / 'report.html'}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("demo", help="generate -> train -> estimate -> report on the default scene",
                       description="The main job on the built-in walk-loop scene: render a dataset, train GIDRM on a "
                                   "different lap, track with GIDRMBO and the PF/APF/GPF baselines at an "
                                   "equal evaluation budget, and write a report.")
    p.add_argument("--out", default="runs/demo", help="output directory (default runs/demo)")
    p.add_argument("--scene", default="walk-loop")
    p.add_argument("--subject", default="S1")
    p.add_argument("--frames", type=int, default=50, help="frames to track (default 50, as in the paper)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    p.add_argument("--resolution", default="640x480", help="dataset resolution (default 640x480)")
    p.add_argument("--max-iter", type=int, default=200, help="GPDM iterations (default 200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=demo)
