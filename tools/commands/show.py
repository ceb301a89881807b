"""`gidrmbo show DIR --out FILE`: a contact sheet PNG (frames x cameras) or an MP4/GIF of a dataset."""
from __future__ import annotations

from pathlib import Path


def show(args) -> int:
    from tools.contact_sheet import contact_sheet, select_frames, write_image, write_video
    from tools.dataset import open_dataset

    out = Path(args.out)
    kind = out.suffix.lower()
    if kind not in (".png", ".jpg", ".mp4", ".gif"):
        raise ValueError(f"--out: expected a .png, .jpg, .mp4 or .gif file name, got {out.name!r}")
    if not (0 < args.scale <= 4):
        raise ValueError(f"--scale: expected a factor in (0, 4], got {args.scale}")
    ds = open_dataset(args.dir)
    video = kind in (".mp4", ".gif")
    frames = select_frames(ds.n_frames, args.frames, args.every, None if video else 8)
    if video:
        write_video(out, ds, frames, args.scale, args.fps)
    else:
        img = contact_sheet(ds, frames, args.scale)
        write_image(out, img)
    print(f"wrote {out}: {len(frames)} frames x {len(ds.cameras)} cameras")
    return 0


def register(sub) -> None:
    p = sub.add_parser("show", help="contact sheet PNG or MP4/GIF of a dataset's silhouettes and skeletons")
    p.add_argument("dir", help="dataset directory (written by gidrmbo generate)")
    p.add_argument("--out", required=True, help="output file: .png/.jpg (contact sheet) or .mp4/.gif (video)")
    p.add_argument("--frames", default=None, help="'I,J,K' or 'START:STOP[:STEP]' (default: 8 evenly spaced "
                                                  "frames for a sheet, all for a video)")
    p.add_argument("--every", type=int, default=None, help="take every K-th of the selected frames")
    p.add_argument("--scale", type=float, default=1.0, help="tile size relative to the dataset resolution")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default: the dataset's)")
    p.set_defaults(func=show)
