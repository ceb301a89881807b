"""`gidrmbo plot-latent`: 3-D latent rings of a trained GIDRM, with other frames projected through g."""
from __future__ import annotations

from pathlib import Path


def _looks_like_file(text: str) -> bool:
    p = Path(text)
    return p.exists() or p.suffix.lower() in (".npz", ".txt", ".json") or "/" in text


def run(args) -> int:
    from estimator.gidrm import GIDRM
    from tools.commands.train import resolve_motion
    from tools.latent_plots import plot_latent

    model = GIDRM.load(args.model)
    poses, label = None, ""
    if args.project:
        is_file = _looks_like_file(args.project)
        m = resolve_motion(args.project if is_file else None, None if is_file else args.project, args.fps,
                           args.frames, args.subject, args.seed, args.window, where="--window")
        poses, label = m.poses, f"; projected: {m.source} ({len(m)} frames)"
    src = ", ".join(t.get("source", "?") for t in model.training_)
    plot_latent(model, args.out, project=poses, title=f"GIDRM latent spaces, trained on {src}{label}")
    print(f"wrote {args.out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("plot-latent", help="plot the 3-D latent rings of a trained GIDRM",
                       description="Draw the root and pose latent trajectories of a GIDRM model; with --project, "
                                   "also frames of a motion mapped through the back-mapping g (paper Figs. 2, 3a/b).")
    p.add_argument("model", metavar="MODEL", help="model .npz written by `gidrmbo train`")
    p.add_argument("--project", metavar="MOTION_OR_SCENE", help="motion file or synthetic scene name to project")
    p.add_argument("--window", metavar="START:STOP", help="frames of --project to use (after --fps)")
    p.add_argument("--fps", type=float, help="resample --project to this frame rate first")
    p.add_argument("--frames", type=int, help="frames to generate when --project names a scene")
    p.add_argument("--subject", default="S1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="PNG")
    p.set_defaults(func=run)
