"""Reports of tracking runs: per-frame error curves (PNG), silhouette overlays (PNG), a summary
table (Markdown and HTML) -- what a person would rather look at than read.

Overlay colours per pixel: grey = observed and model agree (H), red = observed only (R),
blue = model only (B).
"""
from __future__ import annotations

import fnmatch
import html
import sys
from pathlib import Path

import numpy as np

from scenes import atomic
from tools.experiments import read_run

REPORT_FILES = ("report.md", "report.html", "summary.json", "errors.png", "overlay_*.png", "tracking_*.mp4")


def error_curves(runs: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.6), dpi=120)
    for r in runs:
        e = np.asarray(r["errors_mm"])
        s = r["summary"]
        label = f"{run_label(r)}: mean {s['mean_mm']:.1f} mm, max {s['max_mm']:.1f} mm"
        line, = ax.plot(np.arange(r["settings"]["frames"][0], r["settings"]["frames"][0] + len(e)), e, label=label,
                        lw=1.5)
        for t in r.get("restart_frames", []):  # where the tracker started again by itself
            ax.axvline(r["settings"]["frames"][0] + t, color=line.get_color(), ls=":", lw=1)
    ax.set_xlabel("frame")
    ax.set_ylabel("15-marker error (mm)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save_fig(fig, path)
    plt.close(fig)


def activity_timeline(runs: list[dict], path) -> bool:
    """A PNG strip per run with activities (``estimate --model`` of `train --activity`): the activity the
    tracker believed in per frame, under the true one when the dataset knows it, re-starts marked.
    False (nothing written) when no run has activities."""
    runs = [r for r in runs if r.get("activities")]
    if not runs:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({a for r in runs for a in r["activities"] + (r.get("true_activities") or [])})
    colours = {n: plt.get_cmap("tab10")(i % 10) for i, n in enumerate(names)}
    rows = [row for r in runs for row in ([("truth", r["true_activities"], r)] if r.get("true_activities") else [])
            + [(run_label(r), r["activities"], r)]]
    fig, ax = plt.subplots(figsize=(8, 0.5 + 0.45 * len(rows)), dpi=120)
    for k, (label, acts, r) in enumerate(rows):
        t0 = r["settings"]["frames"][0]
        for t, a in enumerate(acts):
            ax.barh(k, 1, left=t0 + t - 0.5, color=colours[a], height=0.8, lw=0)
        if label != "truth":
            for t in r.get("restart_frames", []):
                ax.plot(t0 + t, k, "kv", ms=6)
    ax.set_yticks(range(len(rows)), [row[0] for row in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("frame")
    ax.legend(handles=[plt.Rectangle((0, 0), 1, 1, color=colours[n]) for n in names], labels=names, fontsize=7,
              ncol=len(names), loc="upper center", bbox_to_anchor=(0.5, -0.35 if len(rows) < 3 else -0.2))
    fig.tight_layout()
    _save_fig(fig, path)
    plt.close(fig)
    return True


def _save_fig(fig, path) -> None:
    with atomic.atomic_file(path, suffix=Path(path).suffix) as tmp:
        fig.savefig(tmp)


def run_label(r: dict) -> str:
    s = r["settings"]
    return f"{s['tracker']} ({r['evaluations_per_frame']:.0f} evals/frame)"


def overlay_tile(observed: np.ndarray, model: np.ndarray) -> np.ndarray:
    """RGB uint8 (H, W, 3): grey where both, red observed only, blue model only, black neither."""
    img = np.zeros(observed.shape + (3,), np.uint8)
    img[observed & model] = (170, 170, 170)
    img[observed & ~model] = (230, 40, 40)
    img[~observed & model] = (40, 90, 230)
    return img


def run_body(settings: dict, default_subject: str):
    """The (full) body a run scored with: its subject's, or the one its shape fit made (``shape_fit``)."""
    from scenes.body import build_body, get_body

    fit = settings.get("shape_fit")
    if fit is not None:
        from estimator.shape import subject_from_fit

        if not isinstance(fit, dict):
            raise ValueError(f"run settings field 'shape_fit': expected an object, got {type(fit).__name__}")
        return build_body(subject_from_fit(fit.get("base"), fit))
    return get_body(settings.get("scorer_body", default_subject).replace("-coarse", ""))


def overlay_rows(run: dict, frames, width: int = 320) -> list[np.ndarray]:
    """One RGB row (H, C*width, 3) per run frame index in ``frames``: observed vs estimated
    silhouettes of every camera, labelled with the frame's error."""
    from PIL import Image, ImageDraw

    from render.silhouettes import Renderer
    from tools.dataset import open_dataset

    s = run["settings"]
    ds = open_dataset(s["dataset"])
    start = s["frames"][0]
    w0, h0 = ds.resolution
    h = int(round(width * h0 / w0))
    cams = [c.scaled(width, h) for c in ds.cameras]
    frames = np.asarray(frames, dtype=int)
    with Renderer(run_body(s, ds.subject), cams) as r:
        model = r.render(run["estimates"][frames])["silhouette"]
    rows = []
    for k, t in enumerate(frames):
        obs = np.asarray(ds.silhouettes[start + t])
        tiles = []
        for c in range(len(cams)):
            o = np.asarray(Image.fromarray(obs[c]).resize((width, h), Image.Resampling.NEAREST))
            tile = Image.fromarray(overlay_tile(o.astype(bool), model[k, c]))
            d = ImageDraw.Draw(tile)
            d.text((4, 4), f"{cams[c].name} frame {start + t}  {run['errors_mm'][t]:.0f} mm", fill=(255, 255, 255))
            tiles.append(np.asarray(tile))
        rows.append(np.concatenate(tiles, axis=1))
    return rows


def overlays(run: dict, path, n_frames: int = 6, width: int = 320) -> None:
    """A grid PNG (frames x cameras) of observed vs estimated silhouettes at ``width`` px per tile."""
    from PIL import Image

    T = len(run["estimates"])
    picks = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
    img = Image.fromarray(np.concatenate(overlay_rows(run, picks, width), axis=0))
    with atomic.atomic_file(path, suffix=".png") as tmp:
        img.save(tmp)


def overlay_video(run: dict, path, width: int = 320, fps: float | None = None) -> None:
    """An MP4 of every tracked frame at the dataset's frame rate: observed vs estimated silhouettes,
    cameras side by side (frames padded to even sizes, as H.264 needs)."""
    import imageio.v2 as imageio

    from tools.dataset import open_dataset

    fps = fps or open_dataset(run["settings"]["dataset"]).fps
    with atomic.atomic_file(path, suffix=".mp4") as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=1, format="FFMPEG") as f:
            for start in range(0, len(run["estimates"]), 64):  # bounded memory for long runs
                idx = np.arange(start, min(start + 64, len(run["estimates"])))
                for row in overlay_rows(run, idx, width):
                    h, w = row.shape[:2]
                    f.append_data(np.pad(row, ((0, h % 2), (0, w % 2), (0, 0))))


def summary_table(runs: list[dict]) -> tuple[str, str]:
    """(markdown, html) tables: tracker, evaluations/frame, mean/std/max error, s/frame; with runs that
    started from the silhouettes or followed activities also the evaluations/frame with the starts, the
    re-start frames and the share of frames with the right activity."""
    head = ["run", "tracker", "evals/frame", "mean mm", "std mm", "max mm", "s/frame", "backend"]
    extra = any("starts" in r or "activities" in r for r in runs)
    if extra:
        head += ["evals/frame with starts", "re-starts at", "activity right"]
    rows = []
    for r in runs:
        s, m = r["settings"], r["summary"]
        rows.append([Path(r["path"]).name, s["tracker"], f"{r['evaluations_per_frame']:.0f}", f"{m['mean_mm']:.1f}",
                     f"{m['std_mm']:.1f}", f"{m['max_mm']:.1f}", f"{r['seconds_per_frame']:.3f}", s["backend"]])
        if extra:
            acc = r.get("activity_accuracy")
            rows[-1] += [f"{r['evaluations_per_frame_with_starts']:.0f}" if "starts" in r else "",
                         ", ".join(str(t) for t in r.get("restart_frames", [])) or ("none" if "starts" in r else ""),
                         "" if acc is None else f"{100 * acc:.0f} %"]
    md = "| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n"
    md += "".join("| " + " | ".join(r) + " |\n" for r in rows)
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    tr = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return md, f"<table><tr>{th}</tr>{tr}</table>"


def check_report_replaceable(out: Path) -> None:
    """Refuse (FileExistsError) an existing ``out`` unless it is empty or a report folder written by
    :func:`write_report` (its summary.json and nothing but report files)."""
    if not out.exists():
        return
    if not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder; choose another --out")
    names = sorted(p.name for p in out.iterdir())
    if not names:
        return
    if "summary.json" not in names:
        raise FileExistsError(f"{out}: exists and is not a gidrmbo report folder (no summary.json); "
                              f"choose another --out")
    extra = [n for n in names if n != atomic.TEMP_MARKER and not any(fnmatch.fnmatch(n, pat) for pat in REPORT_FILES)]
    if extra:
        raise FileExistsError(f"{out}: holds files gidrmbo report did not write ({', '.join(extra[:3])}); "
                              f"choose another --out")


def write_report(run_dirs: list, out, overlay_frames: int = 6, video: bool = False) -> Path:
    """Error curves, overlays of each run and a summary (report.md, report.html) into ``out``;
    with ``video`` also one tracking MP4 per run. Every run and its dataset are read and checked
    first; the report is written into a marked temporary folder and swapped in for ``out`` (which
    may only be empty or an earlier report)."""
    from tools.dataset import open_dataset

    runs = [read_run(p) for p in run_dirs]
    for r in runs:
        try:
            ds = open_dataset(r["settings"]["dataset"])
        except (ValueError, FileNotFoundError) as e:
            raise ValueError(f"{Path(r['path']) / 'run.json'}: field 'settings.dataset': {e}") from None
        a, b = r["settings"]["frames"]
        if b > ds.n_frames:
            raise ValueError(f"{Path(r['path']) / 'run.json'}: field 'settings.frames' {[a, b]} is "
                             f"outside the {ds.n_frames} frames of {ds.path}")
        if not np.array_equal(np.asarray(ds.poses[a:b]), r["truth"]):
            raise ValueError(f"{Path(r['path']) / 'run.json'}: field 'settings.frames' {[a, b]}: the run's truth "
                             f"is not frames {a}:{b} of {ds.path} (another dataset, or one written again)")
    out = Path(out)
    with atomic.DirLock(out):
        for note in atomic.clean_stale(out):
            print(f"gidrmbo: {note}", file=sys.stderr)
        check_report_replaceable(out)
        tmp = atomic.make_temp_dir(out.parent, f".{out.name}.partial-")
        try:
            _fill_report(runs, tmp, overlay_frames, video)
            if out.exists() and not any(out.iterdir()):
                out.rmdir()  # an empty folder: nothing of the user's is lost
            return atomic.replace_dir(tmp, out)
        except BaseException:
            atomic.remove_temp(tmp)
            raise


def _fill_report(runs: list[dict], out: Path, overlay_frames: int, video: bool) -> None:
    error_curves(runs, out / "errors.png")
    imgs = ["errors.png"] + (["activities.png"] if activity_timeline(runs, out / "activities.png") else [])
    for r in runs:
        name = f"overlay_{Path(r['path']).name}.png"
        overlays(r, out / name, overlay_frames)
        imgs.append(name)
        if video:
            overlay_video(r, out / f"tracking_{Path(r['path']).name}.mp4")
    videos = [f"tracking_{Path(r['path']).name}.mp4" for r in runs] if video else []
    md, table = summary_table(runs)
    md = "# gidrmbo report\n\n" + md + "\n" + "".join(f"![{i}]({i})\n\n" for i in imgs)
    page = ("<!doctype html><meta charset='utf-8'><title>gidrmbo report</title>"
            "<style>body{font-family:sans-serif;margin:2em}td,th{padding:4px 10px;border-bottom:1px solid #ccc}"
            "</style><h1>gidrmbo report</h1>" + table +
            "<p>Overlays: grey = observed and model, red = observed only, blue = model only.</p>" +
            "".join(f"<p><img src='{i}' style='max-width:100%'></p>" for i in imgs) +
            "".join(f"<p>{html.escape(v)}<br><video src='{v}' controls loop style='max-width:100%'></video></p>"
                    for v in videos))
    atomic.write_text(out / "report.md", md)
    atomic.write_text(out / "report.html", page)
    atomic.write_json(out / "summary.json", [{"run": r["path"], "settings": r["settings"], **r["summary"],
                                              "evaluations_per_frame": r["evaluations_per_frame"]} for r in runs])
