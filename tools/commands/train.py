"""`gidrmbo train`: fit a GIDRM (GPDM + OLS back-mapping per sub-vector) to a motion and save it."""
from __future__ import annotations

import time

from tools.sources import load_motion_file, parse_window


def make_scene_motion(name: str, frames: int | None = None, fps: float | None = None, subject: str = "S1",
                      seed: int = 0):
    from scenes.presets import make_scene

    return make_scene(name, frames=frames, subject=subject, seed=seed, **({"fps": fps} if fps else {}))


def resolve_motion(motion: str | None = None, scene: str | None = None, fps: float | None = None,
                   frames: int | None = None, subject: str = "S1", seed: int = 0, window: str | None = None,
                   where: str = "--window"):
    """The motion named on the command line (file or scene), resampled and windowed."""
    if (motion is None) == (scene is None):
        raise ValueError("give exactly one of --motion FILE or --scene NAME")
    m = load_motion_file(motion, fps, subject) if motion else make_scene_motion(scene, frames, fps, subject, seed)
    if window is not None:
        m = m.window(*parse_window(window, len(m), where))
    return m


def run(args) -> int:
    from estimator.gidrm import GIDRM

    m = resolve_motion(args.motion, args.scene, args.fps, args.frames, args.subject, args.seed, args.window)
    if args.cycles is not None and args.cycles < 1:
        raise ValueError(f"--cycles: expected a positive number of gait cycles, got {args.cycles}")
    if args.cycles:
        from estimator.gidrm import cycle_window, gait_period

        P = gait_period(m.poses)
        start, stop = cycle_window(m.poses, cycles=args.cycles, search=(0, min(P, len(m) - 1)), period=P)
        m = m.window(start, stop)
        if not args.quiet:
            print(f"--cycles {args.cycles}: gait period {P} frames, training window [{start}, {stop}) of the selection")
    if len(m) < 10:
        raise ValueError(f"--window: need at least 10 training frames, got {len(m)}")
    model = GIDRM(max_iter=args.max_iter, balanced=not args.unbalanced, rel_epsilon=args.rel_epsilon,
                  width_scale=args.width_scale, cyclic=args.cyclic, seed=args.seed, verbose=not args.quiet)
    t0 = time.perf_counter()
    model.fit(m)
    dt = time.perf_counter() - t0
    model.save(args.out)
    if not args.quiet:
        for sub in (model.root_, model.pose_):
            bm = sub.backmap_
            print(f"{sub.name}: cyclic={sub.gpdm_.cyclic} N={len(sub.X_)} D={sub.gpdm_.Y_.shape[1]} "
                  f"iterations={sub.gpdm_.n_iter_} "
                  f"back-map N_k={bm.n_centres_} mse={bm.mse_:.3g} (epsilon {bm.epsilon_:.3g})")
        print(f"fitted {len(m)} frames of {m.source} at {m.fps:g} fps in {dt:.1f} s -> {args.out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("train", help="fit a GIDRM (GPDM + OLS back-mapping per sub-vector) to a motion",
                       description="Fit one GPDM and one OLS back-mapping per sub-vector (root 0:6, pose 6:40) "
                                   "to the training frames and save the model as one .npz.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--motion", metavar="FILE", help="motion file: gidrmbo .npz or DeepMimic .txt/.json")
    src.add_argument("--scene", metavar="NAME", help="synthetic scene name (e.g. walk-loop, jog-loop)")
    p.add_argument("--window", metavar="START:STOP", help="training frames [START, STOP) after resampling; "
                   "choose a whole number of gait cycles for a closed ring")
    p.add_argument("--cycles", type=int, help="train on this many whole gait cycles inside the selection: the "
                   "window (starting within the first period) whose pose comes back closest to where it began")
    p.add_argument("--fps", type=float, help="resample the motion to this frame rate first")
    p.add_argument("--frames", type=int, help="frames to generate for --scene (default: the scene's own)")
    p.add_argument("--subject", default="S1", help="subject for --scene or DeepMimic imports (default S1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=int, default=300, help="L-BFGS-B iterations per GPDM (default 300)")
    p.add_argument("--rel-epsilon", type=float, default=1e-3,
                   help="back-mapping stop: training MSE below this times the latent variance (default 1e-3)")
    p.add_argument("--width-scale", type=float, default=1.0,
                   help="RBF width as a multiple of the median pairwise feature distance (default 1.0)")
    p.add_argument("--cyclic", choices=("auto", "none", "pose", "root", "both"), default="auto",
                   help="sub-vectors trained as one closed cycle; auto (default): each sub-vector whose window "
                        "comes back to its first frame within 3 median frame steps")
    p.add_argument("--unbalanced", action="store_true", help="plain GPDM (dynamics term not weighted by D/q)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--out", required=True, metavar="MODEL", help="output model .npz")
    p.set_defaults(func=run)
