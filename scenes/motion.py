"""`Motion`: a (T, 40) pose sequence with its frame rate, subject and source; npz in and out."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import atomic, layout
from scenes.jsonio import number

MIN_FPS, MAX_FPS = 1.0, 10000.0  # frame rates a motion file may have (Hz)
MAX_FRAMES = 1_000_000  # frames a motion may have, read or resampled (320 MB of poses)


@dataclass
class Motion:
    poses: np.ndarray  # (T, 40) float64: mm and radians, see scenes.layout
    fps: float
    subject: str = "S1"
    source: str = "unknown"
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.poses = layout.validate_poses(self.poses, where=f"motion '{self.source}': poses")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"motion '{self.source}': fps must be a positive number, got {self.fps!r}")
        self.fps = float(self.fps)

    def __len__(self) -> int:
        return self.poses.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (len(self) - 1) / self.fps

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self)) / self.fps

    def window(self, start: int, stop: int) -> "Motion":
        """Frames [start, stop) as a new Motion."""
        if not (0 <= start < stop <= len(self)):
            raise ValueError(f"motion '{self.source}': window [{start}, {stop}) is outside 0..{len(self)}")
        return Motion(self.poses[start:stop].copy(), self.fps, self.subject, f"{self.source}[{start}:{stop}]",
                      dict(self.meta))

    def resample(self, fps: float) -> "Motion":
        """Resample to another frame rate: linear in position and joint angles, root yaw unwrapped
        before interpolation and wrapped back after (so a turn through +-pi does not spin back)."""
        if fps == self.fps:
            return Motion(self.poses.copy(), fps, self.subject, self.source, dict(self.meta))
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"motion '{self.source}': resample: fps must be a positive number, got {fps!r}")
        n_new = int(self.duration * fps) + 1
        if n_new > MAX_FRAMES:
            raise ValueError(f"motion '{self.source}': resampling {len(self)} frames at {self.fps:g} Hz to {fps:g} Hz "
                             f"makes {n_new} frames, more than the limit {MAX_FRAMES}")
        P = self.poses.copy()
        P[:, layout.YAW] = np.unwrap(P[:, layout.YAW])
        t_new = np.arange(0.0, self.duration + 1e-9, 1.0 / fps)
        out = np.empty((len(t_new), layout.STATE_DIM))
        for d in range(layout.STATE_DIM):
            out[:, d] = np.interp(t_new, self.times, P[:, d])
        out[:, layout.YAW] = layout.wrap_angle(out[:, layout.YAW])
        return Motion(out, fps, self.subject, self.source, dict(self.meta))

    # --- I/O (npz without pickle) ---------------------------------------------------------------
    def save(self, path) -> None:
        header = {"fps": self.fps, "subject": self.subject, "source": self.source,
                  "layout_version": layout.LAYOUT_VERSION, "meta": self.meta}
        atomic.save_npz(path, header, {"poses": self.poses})

    @classmethod
    def load(cls, path) -> "Motion":
        """Read a motion npz; every field is checked (one ValueError naming the file and the field)
        before a Motion is made: poses (T, 40) real and finite with 1 <= T <= MAX_FRAMES, header fps
        in [MIN_FPS, MAX_FPS] Hz, subject and source strings, meta an object."""
        path = Path(path)
        header, arrays = atomic.load_npz(path, "motion", max_bytes=MAX_FRAMES * layout.STATE_DIM * 8)
        if "poses" not in arrays:
            raise ValueError(f"{path}: not a gidrmbo motion npz (no 'poses' array)")
        version = header.get("layout_version", layout.LAYOUT_VERSION)
        if not isinstance(version, str) or version.split(".")[0] != layout.LAYOUT_VERSION.split(".")[0]:
            raise ValueError(f"{path}: header field 'layout_version' is {version!r}, incompatible with "
                             f"{layout.LAYOUT_VERSION!r}")
        fps = number(header, "fps", f"{path}: header", MIN_FPS, MAX_FPS)
        for key in ("subject", "source"):
            if key in header and not isinstance(header[key], str):
                raise ValueError(f"{path}: header field '{key}' must be a string, got {header[key]!r}"[:200])
        meta = header.get("meta", {})
        if not isinstance(meta, dict):
            raise ValueError(f"{path}: header field 'meta' must be a JSON object, got {type(meta).__name__}")
        poses = check_poses(arrays["poses"], f"{path}: array 'poses'")
        return cls(poses, fps, header.get("subject", "S1"), header.get("source", str(path)), meta)


def check_poses(a: np.ndarray, where: str, max_frames: int | None = None) -> np.ndarray:
    """A stored pose array as float64 (T, 40): real numbers (float or int), 1 <= T <= ``max_frames``
    (default :data:`MAX_FRAMES`), all finite; ValueError naming ``where`` and the first bad entry."""
    max_frames = MAX_FRAMES if max_frames is None else max_frames
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{where}: dtype {a.dtype} is not real numbers (expected float64)")
    if a.ndim != 2 or a.shape[1] != layout.STATE_DIM or not 1 <= a.shape[0] <= max_frames:
        raise ValueError(f"{where}: shape {a.shape}, expected (T, {layout.STATE_DIM}) with 1 <= T <= {max_frames}")
    return layout.validate_poses(a, where=where)
