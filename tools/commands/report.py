"""`gidrmbo report`: error curves, silhouette overlays and a summary table of tracking runs."""
from __future__ import annotations


def report(args) -> int:
    from tools.report import write_report

    out = write_report(args.runs, args.out, overlay_frames=args.overlay_frames, video=args.video)
    print(f"wrote {out}/report.html (errors.png, overlays, report.md, summary.json)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("report", help="plots and tables of one or more run directories",
                       description="Write errors.png (per-frame 15-marker error), one overlay PNG per run "
                                   "(observed vs estimated silhouettes), report.md/.html and summary.json.")
    p.add_argument("runs", nargs="+", help="run directories (gidrmbo estimate)")
    p.add_argument("--out", required=True, help="report directory")
    p.add_argument("--overlay-frames", type=int, default=6, help="frames shown in each overlay grid")
    p.add_argument("--video", action="store_true", help="also write tracking_RUN.mp4: every frame's overlay")
    p.set_defaults(func=report)
