"""Pictures of a dataset: silhouettes with the projected 15-marker skeleton drawn on them.

Left limbs are drawn in orange, right limbs in blue, the spine and head in green; markers are dots.
A contact sheet is a grid with one row per frame and one column per camera; each tile is the
camera image scaled by ``scale`` (so the sheet is ``rows * round(H * scale)`` by
``cols * round(W * scale)`` px).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scenes import atomic, layout

_M = {n: i for i, n in enumerate(layout.MARKERS)}
BONES: tuple[tuple[str, str], ...] = (
    ("pelvis", "thorax"), ("thorax", "head"),
    ("thorax", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"),
    ("thorax", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
    ("pelvis", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
    ("pelvis", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"),
)
LEFT, RIGHT, CENTRE = (255, 140, 0), (30, 120, 255), (40, 200, 60)  # RGB
BACKGROUND, BODY = 30, 200  # grey levels


def _colour(a: str, b: str):
    if b.startswith("l_"):
        return LEFT
    if b.startswith("r_"):
        return RIGHT
    return CENTRE


def tile(silhouette: np.ndarray, uv: np.ndarray, scale: float = 1.0, label: str = "") -> np.ndarray:
    """One RGB uint8 tile: silhouette (H, W) bool in grey, skeleton from markers uv (15, 2) px."""
    H, W = silhouette.shape
    h, w = max(1, round(H * scale)), max(1, round(W * scale))
    grey = np.where(silhouette, BODY, BACKGROUND).astype(np.uint8)
    if (h, w) != (H, W):
        grey = cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA)
    img = np.repeat(grey[:, :, None], 3, axis=2).copy()
    # pixel centres at integers: image coordinate u maps to (u + 0.5) * s - 0.5
    p = (np.asarray(uv, dtype=np.float64) + 0.5) * np.array([w / W, h / H]) - 0.5
    thick = max(1, round(min(w, h) / 160))
    shift = 4  # sub-pixel drawing
    q = np.round(p * (1 << shift)).astype(np.int64)
    ok = np.isfinite(p).all(axis=1) & (np.abs(p) < 1e5).all(axis=1)
    for a, b in BONES:
        i, j = _M[a], _M[b]
        if ok[i] and ok[j]:
            cv2.line(img, tuple(map(int, q[i])), tuple(map(int, q[j])), _colour(a, b), thick, cv2.LINE_AA, shift)
    for n, i in _M.items():
        if ok[i]:
            cv2.circle(img, tuple(map(int, q[i])), (thick + 1) << shift, _colour(n, n), -1, cv2.LINE_AA, shift)
    if label:
        fs = max(0.3, min(w, h) / 480)
        cv2.putText(img, label, (4, 4 + round(14 * fs)), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255),
                    max(1, round(fs)), cv2.LINE_AA)
    return img


def select_frames(n_frames: int, frames: str | None = None, every: int | None = None,
                  default_count: int | None = 8) -> list[int]:
    """Frame indices from ``--frames`` ('0,5,9' or 'START:STOP[:STEP]') and/or ``--every K``;
    by default ``default_count`` evenly spaced frames (all frames if None)."""
    if every is not None and every < 1:
        raise ValueError(f"--every: expected a positive step, got {every}")
    if frames:
        try:
            if ":" in frames:
                parts = [int(v) if v else None for v in frames.split(":")]
                idx = list(range(n_frames))[slice(*parts)]
            else:
                idx = [int(v) for v in frames.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--frames: expected 'I,J,K' or 'START:STOP[:STEP]', got {frames!r}") from None
        bad = [i for i in idx if not 0 <= i < n_frames]
        if bad:
            raise ValueError(f"--frames: frame {bad[0]} is outside 0..{n_frames - 1}")
    elif every is not None or default_count is None:
        idx = list(range(n_frames))
    else:
        idx = sorted(set(np.linspace(0, n_frames - 1, min(default_count, n_frames)).round().astype(int).tolist()))
    if every is not None:
        idx = idx[::every]
    if not idx:
        raise ValueError("--frames: selects no frames")
    return idx


def frame_row(ds, t: int, scale: float, labels: bool = True) -> np.ndarray:
    """The cameras of frame t side by side, (h, C * w, 3) uint8."""
    sil = np.asarray(ds.silhouettes[t])
    uv = np.asarray(ds.markers2d[t])
    return np.concatenate([tile(sil[c], uv[c], scale, f"{t} {cam.name}" if labels else "")
                           for c, cam in enumerate(ds.cameras)], axis=1)


def contact_sheet(ds, frames: list[int], scale: float = 1.0) -> np.ndarray:
    """Rows = frames, columns = cameras; RGB uint8."""
    return np.concatenate([frame_row(ds, t, scale) for t in frames], axis=0)


def write_image(path, img: np.ndarray) -> None:
    import imageio.v3 as iio

    with atomic.atomic_file(path, suffix=Path(path).suffix) as tmp:
        iio.imwrite(tmp, img)


def write_video(path, ds, frames: list[int], scale: float = 1.0, fps: float | None = None) -> None:
    """MP4 (H.264) or GIF: one video frame per dataset frame, cameras side by side."""
    import imageio.v2 as iio2

    path = Path(path)
    fps = fps or ds.fps
    with atomic.atomic_file(path, suffix=path.suffix) as tmp:
        if path.suffix.lower() == ".gif":
            writer = iio2.get_writer(tmp, mode="I", duration=1000.0 / fps, loop=0)
        else:
            writer = iio2.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=1,
                                     ffmpeg_params=["-pix_fmt", "yuv420p"])
        try:
            for t in frames:
                img = frame_row(ds, t, scale)
                if path.suffix.lower() != ".gif":  # yuv420p needs even sizes
                    img = np.pad(img, ((0, img.shape[0] % 2), (0, img.shape[1] % 2), (0, 0)))
                writer.append_data(img)
        finally:
            writer.close()
