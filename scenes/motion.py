"""`Motion`: a (T, 40) pose sequence with its frame rate, subject and source; npz in and out."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes import layout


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
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        header = json.dumps({"fps": self.fps, "subject": self.subject, "source": self.source,
                             "layout_version": layout.LAYOUT_VERSION, "meta": self.meta})
        np.savez_compressed(tmp, poses=self.poses, header=np.array(header))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> "Motion":
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such motion file")
        try:
            with np.load(path, allow_pickle=False) as z:
                poses, header = z["poses"], json.loads(str(z["header"]))
        except (KeyError, ValueError, OSError) as e:  # no numpy text: it suggests unpickling the file
            raise ValueError(f"{path}: not a gidrmbo motion npz (needs arrays 'poses' and 'header'; "
                             f"{type(e).__name__})") from None
        if not isinstance(header, dict) or "fps" not in header:
            raise ValueError(f"{path}: header must be a JSON object with field 'fps' (frames per second)")
        version = str(header.get("layout_version", layout.LAYOUT_VERSION))
        if version.split(".")[0] != layout.LAYOUT_VERSION.split(".")[0]:
            raise ValueError(f"{path}: header field 'layout_version' is {version!r}, incompatible with "
                             f"{layout.LAYOUT_VERSION!r}")
        try:
            fps = float(header["fps"])
        except (TypeError, ValueError):
            raise ValueError(f"{path}: header field 'fps' must be a number, got {header['fps']!r}") from None
        return cls(poses, fps, str(header.get("subject", "S1")), str(header.get("source", path)),
                   header.get("meta", {}) if isinstance(header.get("meta"), dict) else {})
