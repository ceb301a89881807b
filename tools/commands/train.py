"""`gidrmbo train`: fit a GIDRM (GPDM + OLS back-mapping per sub-vector) to one or more motions and save it."""
from __future__ import annotations

import time

from tools.sources import load_motion_file, parse_window


def scene_and_seed(text: str, seed: int = 0, where: str = "--scene") -> tuple[str, int]:
    """'stand@6' -> ('stand', 6): a scene source with its own seed; 'stand' -> ('stand', seed)."""
    name, sep, tail = str(text).partition("@")
    if not sep:
        return name, int(seed)
    try:
        value = int(tail)
    except ValueError:
        value = None
    if not name or value is None or value < 0:
        raise ValueError(f"{where}: expected a motion file, or a scene NAME or NAME@SEED (a non-negative integer "
                         f"seed), got {text!r}")
    return name, value


def make_scene_motion(name: str, frames: int | None = None, fps: float | None = None, subject: str = "S1",
                      seed: int = 0, where: str = "--scene"):
    """A built-in scene or trial as a Motion; ``name`` may carry its own seed (``stand@6``, recorded in the
    motion's source)."""
    from scenes.presets import make_scene

    text = name
    name, seed = scene_and_seed(name, seed, where)
    m = make_scene(name, frames=frames, subject=subject, seed=seed, **({"fps": fps} if fps else {}))
    if "@" in text:
        m.source = f"{m.source}@{seed}"
    return m


def resolve_motion(motion: str | None = None, scene: str | None = None, fps: float | None = None,
                   frames: int | None = None, subject: str = "S1", seed: int = 0, window: str | None = None,
                   where: str = "--window", scene_option: str = "--scene"):
    """The motion named on the command line (file or scene), resampled and windowed."""
    if (motion is None) == (scene is None):
        raise ValueError("give exactly one of --motion FILE or --scene NAME")
    m = (load_motion_file(motion, fps, subject) if motion
         else make_scene_motion(scene, frames, fps, subject, seed, where=scene_option))
    if window is not None:
        m = m.window(*parse_window(window, len(m), where))
    return m


def resolve_source(text: str, args):
    """One source of an --activity: a motion file when such a file exists, else a built-in scene or trial."""
    from pathlib import Path

    if Path(text).is_file():
        return resolve_motion(motion=text, fps=args.fps, subject=args.subject, window=args.window)
    return resolve_motion(scene=text, fps=args.fps, frames=args.frames, subject=args.subject, seed=args.seed,
                          window=args.window, scene_option="--activity")


def run(args) -> int:
    from tools.training import DEFAULT_MAX_FRAMES, train_model

    if args.activity and (args.motion or args.scene):
        raise ValueError("give either --activity NAME=SOURCE,... (several activities) or --motion/--scene (one), "
                         "not both")
    if args.transitions and not args.activity:
        raise ValueError("--transitions: only with --activity")
    if args.activity:
        return run_activities(args)
    if not args.motion and not args.scene:
        raise ValueError("give at least one --motion FILE or --scene NAME")
    if not (args.fps > 0):
        raise ValueError(f"--fps: expected a positive frame rate, got {args.fps}")
    sources = [resolve_motion(motion=f, fps=args.fps, subject=args.subject, window=args.window)
               for f in args.motion or []]
    sources += [resolve_motion(scene=s, fps=args.fps, frames=args.frames, subject=args.subject, seed=args.seed,
                               window=args.window) for s in args.scene or []]
    params = _params(args)
    t0 = time.perf_counter()
    max_frames = DEFAULT_MAX_FRAMES if args.max_frames is None else (args.max_frames or None)
    model = train_model(sources, fps=args.fps, cycles=args.cycles, max_frames=max_frames,
                        split=not args.whole, progress=not args.quiet, **params)
    dt = time.perf_counter() - t0
    model.save(args.out)
    if not args.quiet:
        n = int(sum(model.pose_.lengths_))
        print(f"{len(sources)} source(s) -> {len(model.training_)} training sequence(s), {n} frames at {model.fps_:g} fps")
        for sub in (model.root_, model.pose_):
            bm = sub.backmap_
            print(f"{sub.name}: {sub.mode if sub.name == 'root' else 'joint angles'}, cyclic={sub.gpdm_.cyclic} "
                  f"N={len(sub.X_)} D={sub.gpdm_.Y_.shape[1]} iterations={sub.gpdm_.n_iter_} "
                  f"back-map N_k={bm.n_centres_} mse={bm.mse_:.3g} (epsilon {bm.epsilon_:.3g})")
        print(f"fitted in {dt:.1f} s -> {args.out}")
    return 0


def _params(args) -> dict:
    params = dict(max_iter=args.max_iter, balanced=not args.unbalanced, rel_epsilon=args.rel_epsilon,
                  width_scale=args.width_scale, seed=args.seed, root=args.root)
    if args.cyclic is not None:
        params["cyclic"] = args.cyclic
    return params


def run_activities(args) -> int:
    """`train --activity NAME=SRC,... ...`: one GIDRM per activity, saved together in one model file."""
    from tools.activities import parse_activity, parse_transitions, train_activities
    from tools.training import DEFAULT_MAX_FRAMES

    if not (args.fps > 0):
        raise ValueError(f"--fps: expected a positive frame rate, got {args.fps}")
    sources = {}
    for text in args.activity:
        name, srcs = parse_activity(text)
        if name in sources:
            raise ValueError(f"--activity: {name!r} is given twice")
        sources[name] = [resolve_source(s, args) for s in srcs]
    max_frames = DEFAULT_MAX_FRAMES if args.max_frames is None else (args.max_frames or None)
    t0 = time.perf_counter()
    model = train_activities(sources, parse_transitions(args.transitions), progress=not args.quiet, fps=args.fps,
                             cycles=args.cycles, max_frames=max_frames, split=not args.whole, **_params(args))
    model.save(args.out)
    if not args.quiet:
        for k, (name, m) in enumerate(zip(model.names, model.models)):
            nb = ", ".join(model.names[j] for j in model.neighbours(k)) or "none"
            print(f"{name}: {len(m.training_)} training sequence(s), {int(sum(m.pose_.lengths_))} frames; "
                  f"changes to {nb}")
        print(f"fitted {len(model.names)} activities in {time.perf_counter() - t0:.1f} s -> {args.out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("train", help="fit a GIDRM (GPDM + OLS back-mapping per sub-vector) to one or more motions",
                       description="Fit one GPDM and one OLS back-mapping per sub-vector (root 0:6, pose 6:40) to "
                                   "the whole gait cycles of every source, each cycle one training sequence, and "
                                   "save the model as one .npz. Sources may be repeated and mixed.")
    p.add_argument("--motion", metavar="FILE", action="append",
                   help="motion file: gidrmbo .npz, DeepMimic .txt/.json or BVH (repeat for several takes)")
    p.add_argument("--scene", metavar="NAME[@SEED]", action="append",
                   help="built-in scene or trial (e.g. walk-loop, walk-train, jog-train; repeatable); NAME@SEED "
                        "draws that scene with its own seed (e.g. stand@5 --scene stand@6: two takes)")
    p.add_argument("--activity", metavar="NAME=SRC[,SRC...]", action="append",
                   help="several activities in one model file, one GIDRM each (repeat: --activity walk=walk-train,"
                        "walk-train-2 --activity jog=jog-train --activity stand=stand@5,stand@6,stand@7 --activity "
                        "turn=turn-left,turn-right); each SRC a motion file or a built-in scene or trial, a scene "
                        "optionally with its own seed (NAME@SEED)")
    p.add_argument("--transitions", metavar="A:B[,C:D...]",
                   help="with --activity: the changes of activity the tracker looks for, both ways (default: every pair)")
    p.add_argument("--window", metavar="START:STOP", help="frames [START, STOP) of every source, after resampling")
    p.add_argument("--cycles", type=int, default=1,
                   help="gait cycles per training sequence (default 1: each source cut into consecutive whole cycles)")
    p.add_argument("--whole", action="store_true", help="train on each source as one sequence, not cut into cycles")
    p.add_argument("--max-frames", type=int, default=None,
                   help="at most this many training frames in all, whole cycles spread evenly over every source "
                        "(default: tools.training.DEFAULT_MAX_FRAMES; 0: no limit)")
    p.add_argument("--fps", type=float, default=30.0,
                   help="resample every source to this frame rate (default 30, also for data at 15 or 60 fps: "
                        "a 30 fps model tracked real walks at 15 and 60 fps better than models trained at "
                        "those rates)")
    p.add_argument("--frames", type=int, help="frames to generate for --scene (default: the scene's own)")
    p.add_argument("--subject", default="S1", help="subject for --scene and imported takes (default S1)")
    p.add_argument("--root", choices=("relative", "absolute"), default="relative",
                   help="relative (default): the root as motion in the body's heading frame, independent of where "
                        "the person walks; absolute: the paper's world position and heading")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=int, default=300, help="L-BFGS-B iterations per GPDM (default 300)")
    p.add_argument("--rel-epsilon", type=float, default=1e-3,
                   help="back-mapping stop: training MSE below this times the latent variance (default 1e-3)")
    p.add_argument("--width-scale", type=float, default=1.0,
                   help="RBF width as a multiple of the median pairwise feature distance (default 1.0)")
    p.add_argument("--cyclic", choices=("auto", "none", "pose", "root", "both"), default=None,
                   help="sub-vectors trained as closed cycles (default: both when cut into cycles, else auto: each "
                        "sub-vector whose sequences come back to their first frame within 3 median steps)")
    p.add_argument("--unbalanced", action="store_true", help="plain GPDM (dynamics term not weighted by D/q)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--out", required=True, metavar="MODEL", help="output model .npz")
    p.set_defaults(func=run)
