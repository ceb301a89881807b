"""Where a command's motion comes from: a motion file or a named scene, plus frame windows."""
from __future__ import annotations

from pathlib import Path


def parse_window(text: str | None, n: int, where: str = "--window") -> tuple[int, int]:
    """'START:STOP' (STOP exclusive; either side may be empty; negative counts from the end) -> (start, stop)."""
    if text is None or text == "":
        return 0, n
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        start = int(parts[0]) if parts[0].strip() else 0
        stop = int(parts[1]) if parts[1].strip() else n
    except ValueError:
        raise ValueError(f"{where}: expected START:STOP frame numbers, e.g. 0:260, got {text!r}") from None
    start, stop = (start + n if start < 0 else start), (stop + n if stop < 0 else stop)
    if not 0 <= start < stop <= n:
        raise ValueError(f"{where}: window {text!r} is outside the frames 0:{n}")
    return start, stop


def load_motion_file(path, fps: float | None = None, subject: str | None = None):
    """A Motion from a gidrmbo .npz, a DeepMimic clip or a BVH take (scenes.importers.load_motion),
    imported clips retargeted onto ``subject`` (default S1); ``fps`` resamples."""
    from scenes.importers import load_motion

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such motion file")
    return load_motion(p, fps=fps, subject=subject or "S1")
