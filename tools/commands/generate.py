"""`gidrmbo generate`: render a scene or a motion file into a dataset (see tools.dataset)."""
from __future__ import annotations

import datetime as _dt
import hashlib
import shlex
import sys
from pathlib import Path

import numpy as np

from scenes import layout
from scenes.cameras import get_rig
from scenes.motion import Motion
from scenes.skeleton import Skeleton, get_subject
from tools import dataset as ds_mod
from tools.sources import load_motion_file
from tools import parallel

PROCEDURAL_ATTRIBUTION = "procedural motion: gidrmbo scenes.gait (no captured data)"


def parse_resolution(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution: expected WIDTHxHEIGHT in px, e.g. 640x480, got {text!r}") from None
    if w <= 0 or h <= 0 or w > 8192 or h > 8192:
        raise ValueError(f"--resolution: width and height must be in 1..8192 px, got {text!r}")
    return w, h


def resolve_motion(scene: str | None, motion: str | None, subject: str | None, frames: int | None,
                   fps: float | None, seed: int) -> Motion:
    """The motion to render (validated), from a named scene or a motion file."""
    if frames is not None and frames < 1:
        raise ValueError(f"--frames: expected a positive number of frames, got {frames}")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"--fps: expected a positive frame rate, got {fps}")
    if subject is not None:
        get_subject(subject)
    if scene is not None:
        from scenes.presets import make_scene

        return make_scene(scene, frames=frames, fps=fps or 60.0, subject=subject or "S1", seed=seed)
    m = load_motion_file(motion, fps, subject)
    if subject is not None:
        m.subject = subject
    get_subject(m.subject)
    if frames is not None:
        if frames > len(m):
            raise ValueError(f"--frames: {motion} has {len(m)} frames, asked for {frames}")
        m = m.window(0, frames)
    return m


def _file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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
    from tqdm import tqdm

    from tools import __version__

    out = Path(args.out)
    w, h = parse_resolution(args.resolution)
    cameras = get_rig(args.cameras, w, h)
    if args.chunk < 1:
        raise ValueError(f"--chunk: expected a positive number of frames, got {args.chunk}")
    workers, scheduler = getattr(args, "workers", 1), getattr(args, "scheduler", None)
    if workers < 1:
        raise ValueError(f"--workers: expected a positive number of worker processes, got {workers}")
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"{out}: already exists (use --overwrite to replace it)")
    motion = resolve_motion(args.scene, args.motion, args.subject, args.frames, args.fps, args.seed)
    Y = layout.validate_poses(motion.poses, where="poses")
    skeleton = Skeleton.from_subject(motion.subject)

    from render.silhouettes import Renderer
    from scenes.body import get_body

    body = get_body(motion.subject, coarse=False)
    if args.scene:
        source = {"type": "scene", "name": args.scene, "description": motion.source}
        attributions = [str(a) for a in np.atleast_1d(motion.meta.get("attribution", []))] or [PROCEDURAL_ATTRIBUTION]
    else:
        source = {"type": "motion", "path": str(args.motion), "sha256": _file_sha256(args.motion),
                  "source": motion.source}
        attributions = [str(a) for a in np.atleast_1d(motion.meta.get("attribution", []))]
    if motion.subject == "MH":  # the body itself is third-party data
        from scenes.assets import attributions as asset_attributions

        attributions.append(asset_attributions()["makehuman"]["attribution"])
    params = {"subject": motion.subject, "fps": motion.fps, "depth": bool(args.depth), "parts": bool(args.parts),
              "chunk": args.chunk, "body_triangles": body.n_triangles, "layout": layout.LAYOUT_VERSION,
              "software": __version__}
    key = ds_mod.fingerprint(Y, cameras, params)
    metadata = {
        "software_version": __version__, "layout_version": layout.LAYOUT_VERSION, "seed": int(args.seed),
        "command_line": command_line(args), "subject": motion.subject, "fps": motion.fps,
        "source": source, "motion_meta": _jsonable(motion.meta), "camera_rig": args.cameras,
        "body": {"subject": motion.subject, "coarse": False, "triangles": body.n_triangles},
        "units": {"length": "mm", "angle": "rad", "image": "px"}, "attributions": attributions,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if workers > 1 or scheduler:  # Dask: no GL context in this process (workers are spawned)
        try:
            parallel.generate_parallel(out, Y, subject=motion.subject, cameras=cameras, metadata=metadata, key=key,
                                       depth=args.depth, parts=args.parts, chunk=args.chunk,
                                       overwrite=args.overwrite, workers=workers, scheduler=scheduler,
                                       progress=not args.quiet)
        except KeyboardInterrupt:
            return _interrupted(out)
    else:
        try:
            renderer = Renderer(body, cameras)
        except RuntimeError as exc:  # no EGL display: the context's message names the packages
            raise ValueError(str(exc).splitlines()[0]) from None
        try:
            writer = ds_mod.DatasetWriter(out, n_frames=len(Y), cameras=cameras, metadata=metadata, key=key,
                                          depth=args.depth, parts=args.parts, chunk=args.chunk,
                                          overwrite=args.overwrite)
            pending = writer.pending()
            done_frames = len(Y) - sum(b - a for a, b in pending)
            if writer.resumed and done_frames:
                print(f"resuming {writer.tmp}: {done_frames} of {len(Y)} frames already written", file=sys.stderr)
            with tqdm(total=len(Y), initial=done_frames, unit="frame", desc="generate",
                      disable=args.quiet or None) as bar:
                for a, b in pending:
                    arrays = parallel.render_chunk(renderer, skeleton, cameras, Y[a:b], args.depth, args.parts)
                    writer.write_chunk(a, b, arrays)
                    bar.update(b - a)
        except KeyboardInterrupt:
            return _interrupted(out)
        finally:
            renderer.release()
        writer.commit()
    if not args.quiet:
        print(f"wrote {out}: {len(Y)} frames x {len(cameras)} cameras at {w}x{h} ({motion.subject}, {source.get('name') or source.get('path')})")
    return 0


def _interrupted(out) -> int:
    print(f"interrupted: the finished chunks are kept in {ds_mod.partial_path(out)}; run the same command "
          f"again to resume", file=sys.stderr)
    return 130


def _jsonable(obj):
    """Motion meta made JSON-safe (numpy scalars/arrays to Python)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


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
