"""Any supported motion file as a :class:`scenes.motion.Motion`: ``load_motion(path, fps=None,
subject="S1")`` dispatches on extension and content (:func:`sniff_format`) to

- ``.npz``: a saved Motion (:meth:`scenes.motion.Motion.load`);
- DeepMimic JSON (``{"Loop", "Frames"}``, any extension, usually ``.txt``): :mod:`scenes.deepmimic`;
- BVH (``HIERARCHY`` ... ``MOTION``): :mod:`scenes.bvh`.

The motion-capture readers produce a :class:`scenes.source_take.SourceTake` (which also states the
size limits every reader enforces before it allocates); :mod:`scenes.retarget` turns it into the
project's 40-dim poses (the method is in its docstring); :mod:`scenes.rotations` holds the rotation
helpers; :mod:`scenes.plausibility` the gait facts ``gidrmbo motion info`` prints.
"""
from __future__ import annotations

from pathlib import Path

from scenes.bvh import load_bvh
from scenes.deepmimic import load_deepmimic
from scenes.motion import Motion


def sniff_format(path) -> str:
    """'npz', 'bvh' or 'deepmimic' from the extension and the first bytes; ValueError otherwise."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such motion file")
    ext = path.suffix.lower()
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise ValueError(f"{path}: cannot read the motion file ({e.strerror})") from None
    if ext == ".npz" or head[:2] == b"PK":
        return "npz"
    stripped = head.lstrip()
    if ext == ".bvh" or stripped[:9].upper() == b"HIERARCHY":
        return "bvh"
    if stripped[:1] == b"{":
        return "deepmimic"
    raise ValueError(f"{path}: unknown motion format; expected a .npz Motion, a BVH file (HIERARCHY ...) "
                     f"or a DeepMimic JSON clip ({{\"Loop\", \"Frames\"}})")


def load_motion(path, fps: float | None = None, subject="S1", **kw) -> Motion:
    """Load any supported motion file as a Motion (T x 40); ``fps`` resamples (None keeps the rate);
    ``kw`` goes to the format's loader (BVH: ``joint_map``, ``units``, ``up``; both: ``floor``)."""
    fmt = sniff_format(path)
    if fmt == "npz":
        m = Motion.load(path)
        return m.resample(fps) if fps is not None else m
    if fmt == "bvh":
        return load_bvh(path, fps, subject, **kw)
    return load_deepmimic(path, fps, subject, **kw)
