"""`gidrmbo motion info FILE`: what a motion file holds and whether it looks like a human gait."""
from __future__ import annotations

import json


def _info(args) -> int:
    from scenes.importers import load_motion
    from scenes.plausibility import format_stats, gait_stats

    m = load_motion(args.file, fps=args.fps, subject=args.subject)
    st = gait_stats(m)
    if args.json:
        meta = {k: v for k, v in m.meta.items() if k != "dof_sources" or args.sources}
        print(json.dumps({"file": str(args.file), "subject": m.subject, "source": m.source, "stats": st,
                          "meta": meta}, indent=2, default=str))
        return 0
    fmt = m.meta.get("format", "npz")
    extra = f", source rate {m.meta['source_fps']:.6g} Hz" if "source_fps" in m.meta else ""
    print(f"{args.file}: {fmt}, subject {m.subject}{extra}")
    if "scale" in m.meta:
        print(f"retarget: leg-length scale {m.meta['scale']:.4f}, floor shift {m.meta['floor_shift_mm']:.1f} mm"
              + (f", joint map {m.meta['joint_map']}, units {m.meta['units']}" if "joint_map" in m.meta else ""))
    print(format_stats(st))
    if args.sources and "dof_sources" in m.meta:
        for k, v in m.meta["dof_sources"].items():
            print(f"  {k:<24}{v}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("motion", help="inspect motion files (DeepMimic JSON, BVH, gidrmbo npz)")
    sub = p.add_subparsers(dest="motion_command", metavar="ACTION")
    info = sub.add_parser("info", help="frames, fps, duration, speed, gait period, root height, knees, feet")
    info.add_argument("file", help="a DeepMimic .txt/.json clip, a .bvh take or a gidrmbo .npz motion")
    info.add_argument("--fps", type=float, default=None, help="resample to this rate first (Hz)")
    info.add_argument("--subject", default="S1", help="subject whose skeleton the motion drives (default S1)")
    info.add_argument("--sources", action="store_true", help="also list where each of the 40 DOFs comes from")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=_info)
    p.set_defaults(func=lambda a: (p.print_help(), 1)[1])
