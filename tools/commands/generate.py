"""`gidrmbo generate`: render a scene or a motion file into a dataset (see tools.dataset)."""
from __future__ import annotations

import shlex
import sys

from tools import dataset as ds_mod


def parse_resolution(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution: expected WIDTHxHEIGHT in px, e.g. 640x480, got {text!r}") from None
    if w <= 0 or h <= 0 or w > ds_mod.MAX_SIDE_PX or h > ds_mod.MAX_SIDE_PX:
        raise ValueError(f"--resolution: width and height must be in 1..{ds_mod.MAX_SIDE_PX} px, got {text!r}")
    return w, h


def command_line(args) -> str:
    """The canonical command line of a generate run (every option spelled out)."""
    parts = ["gidrmbo", "generate"]
    parts += ["--scene", args.scene] if args.scene else ["--motion", str(args.motion)]
    if args.subject:
        parts += ["--subject", args.subject]
    if args.frames is not None:
        parts += ["--frames", str(args.frames)]
    if args.fps is not None:
        parts += ["--fps", repr(args.fps)]
    parts += ["--cameras", args.cameras, "--resolution", args.resolution, "--seed", str(args.seed),
              "--chunk", str(args.chunk)]
    parts += ["--depth"] * args.depth + ["--parts"] * args.parts
    parts += ["--out", str(args.out)] + ["--overwrite"] * args.overwrite
    if getattr(args, "workers", 1) != 1:
        parts += ["--workers", str(args.workers)]
    if getattr(args, "scheduler", None):
        parts += ["--scheduler", args.scheduler]
    return shlex.join(parts)


def generate(args) -> int:
    from tools.generation import generate_dataset

    try:
        g = generate_dataset(args.out, scene=args.scene, motion=args.motion, subject=args.subject, frames=args.frames,
                             fps=args.fps, cameras=args.cameras, resolution=parse_resolution(args.resolution),
                             seed=args.seed, depth=args.depth, parts=args.parts, chunk=args.chunk,
                             overwrite=args.overwrite, workers=args.workers, scheduler=args.scheduler,
                             progress=not args.quiet, command_line=command_line(args))
    except KeyboardInterrupt:
        print(f"interrupted: the finished chunks are kept in {ds_mod.partial_path(args.out)}; run the same "
              f"command again to resume", file=sys.stderr)
        return 130
    if not args.quiet:
        print(f"wrote {g.path}: {g.frames} frames x {g.cameras} cameras at {g.resolution[0]}x{g.resolution[1]} "
              f"({g.subject}, {g.source})")
    return 0


def register(sub) -> None:
    p = sub.add_parser("generate", help="render a scene or motion into a dataset (Zarr + JSON)",
                       description="Render silhouettes (and optionally depth and part labels) of a scene or a "
                                   "motion file for a camera rig and write a dataset directory.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scene", help="a named scene, e.g. walk-loop, jog-loop (see scenes.presets)")
    src.add_argument("--motion", help="a motion file (gidrmbo .npz, or formats of scenes.importers)")
    p.add_argument("--subject", default=None, help="body S1, S2 or S3 (default: S1, or the motion's subject)")
    p.add_argument("--frames", type=int, default=None, help="number of frames (default: the whole scene/motion)")
    p.add_argument("--fps", type=float, default=None, help="frame rate (scenes: default 60; motions: resample)")
    p.add_argument("--cameras", default="humaneva3", help="rig name or camera JSON file (default humaneva3)")
    p.add_argument("--resolution", default="640x480", help="WIDTHxHEIGHT in px (default 640x480)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scene's variation (stored in the metadata)")
    p.add_argument("--depth", action="store_true", help="also store depth images (float32 mm)")
    p.add_argument("--parts", action="store_true", help="also store body-part label images (uint8)")
    p.add_argument("--chunk", type=int, default=16, help="frames per Zarr chunk (default 16)")
    p.add_argument("--out", required=True, help="output dataset directory")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    p.add_argument("--workers", type=int, default=1,
                   help="render chunks in N worker processes on a local Dask cluster (default 1: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="render on the workers of a running dask.distributed scheduler, e.g. tcp://host:8786 "
                        "(they must see --out on a shared file system; --workers is then ignored)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=generate)
