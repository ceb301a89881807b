"""What every motion-capture reader produces (:class:`SourceTake`: a source skeleton's rest offsets
and per-frame local rotations, in the project's axes and mm) and the limits every reader enforces
before it allocates or computes: file size, frame count (:data:`scenes.motion.MAX_FRAMES`, the limit of
every motion), frames x joints, frame time (the motion frame-rate range of :mod:`scenes.motion`),
magnitudes."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.motion import MAX_FPS, MAX_FRAMES, MIN_FPS
from scenes.rotations import matrix_to_quat, quat_to_matrix, slerp
from scenes.skeleton import axis_angle_matrices

MAX_FILE_BYTES = 256 * 2**20  # a motion file larger than this is refused before it is read
MAX_JOINT_FRAMES = 4_000_000  # frames x source joints of a take, read or resampled (~1.5 GB at most)
MAX_ABS_VALUE = 1e6  # every number in a motion file, in the file's units (mm/cm/m, degrees/radians)
FRAME_TIME_S = (1.0 / MAX_FPS, 1.0 / MIN_FPS)  # one frame's duration (s): the motion frame-rate range


def check_frame_count(frames: float, joints: int, where: str, what: str) -> None:
    """ValueError (one line) when a take of ``frames`` frames and ``joints`` joints would pass the
    stated limits; ``what`` names the field that made the count (e.g. "'Frames'", "--fps 30")."""
    if not np.isfinite(frames) or frames > MAX_FRAMES:
        n = "infinitely many" if not np.isfinite(frames) else f"{frames:.0f}"
        raise ValueError(f"{where}: {what} gives {n} frames; at most {MAX_FRAMES} frames are allowed")
    if frames * joints > MAX_JOINT_FRAMES:
        raise ValueError(f"{where}: {what} gives {frames:.0f} frames x {joints} joints; at most "
                         f"{MAX_JOINT_FRAMES} joint-frames are allowed")


def read_source_text(path, what: str) -> str:
    """The text of a motion file (UTF-8), one-line errors naming the file: missing, larger than
    :data:`MAX_FILE_BYTES`, unreadable or not text. ``what`` names the format ("BVH", ...)."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what} file") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read {what} ({e.strerror})") from None
    if size > MAX_FILE_BYTES:
        raise ValueError(f"{path}: {size} bytes; a {what} file may have at most {MAX_FILE_BYTES} bytes")
    try:
        return path.read_bytes().decode("utf-8")
    except OSError as e:
        raise ValueError(f"{path}: cannot read {what} ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a {what} text file (byte {e.start} is not UTF-8)") from None


@dataclass
class SourceTake:
    """A source skeleton animation in the project's axes (z up, +x forward, +y left) and mm."""

    name: str
    joints: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (Js, 3) rest offsets from the parent, mm, project axes
    local: np.ndarray  # (T, Js, 4) local rotations as quaternions (w x y z), project axes
    root_pos: np.ndarray  # (T, 3) root joint position, mm
    times: np.ndarray  # (T,) seconds
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        T, Js = self.local.shape[:2]
        if self.root_pos.shape != (T, 3) or self.times.shape != (T,) or self.offsets.shape != (Js, 3):
            raise ValueError(f"{self.name}: inconsistent take arrays")
        if T < 1:
            raise ValueError(f"{self.name}: no frames")

    def index(self, name: str) -> int:
        try:
            return self.joints.index(name)
        except ValueError:
            raise KeyError(f"{self.name}: source skeleton has no joint {name!r}; it has "
                           f"{', '.join(self.joints)}") from None

    @property
    def fps(self) -> float:
        """Mean frame rate, Hz."""
        return (len(self.times) - 1) / (self.times[-1] - self.times[0]) if len(self.times) > 1 else 1.0

    def fk(self) -> tuple[np.ndarray, np.ndarray]:
        """Global rotations (T, Js, 3, 3) and positions (T, Js, 3) mm of every source joint."""
        L = quat_to_matrix(self.local)
        G = np.empty_like(L)
        P = np.empty(L.shape[:2] + (3,))
        for j, p in enumerate(self.parents):
            if p < 0:
                G[:, j] = L[:, j]
                P[:, j] = self.root_pos + self.offsets[j]
            else:
                G[:, j] = G[:, p] @ L[:, j]
                P[:, j] = P[:, p] + G[:, p] @ self.offsets[j]
        return G, P

    def rest_positions(self) -> np.ndarray:
        P = np.zeros((len(self.joints), 3))
        for j, p in enumerate(self.parents):
            P[j] = self.offsets[j] + (P[p] if p >= 0 else 0.0)
        return P

    def resample(self, fps: float) -> "SourceTake":
        """Frames at ``fps`` from the first time to the last: slerp of every joint's local
        quaternion, linear root position (source level, before any retarget)."""
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"{self.name}: fps must be a positive number of Hz, got {fps!r}")
        t0, t1 = self.times[0], self.times[-1]
        check_frame_count(np.ceil(((t1 - t0) + 1e-9) * fps), len(self.joints), self.name,
                          f"fps {fps:g} over {t1 - t0:.6g} s")
        t_new = t0 + np.arange(0.0, (t1 - t0) + 1e-9, 1.0 / fps)
        i = np.clip(np.searchsorted(self.times, t_new, side="right") - 1, 0, max(len(self.times) - 2, 0))
        if len(self.times) == 1:
            return self
        a = np.clip((t_new - self.times[i]) / (self.times[i + 1] - self.times[i]), 0.0, 1.0)
        q = slerp(self.local[i], self.local[i + 1], a[:, None])
        pos = self.root_pos[i] + a[:, None] * (self.root_pos[i + 1] - self.root_pos[i])
        return SourceTake(self.name, self.joints, self.parents, self.offsets, q, pos, t_new - t0,
                          dict(self.meta, resampled_from_fps=self.fps))


def loop_take(take: SourceTake, cycles: int) -> SourceTake:
    """Repeat a one-cycle clip whose last frame is the next cycle's first (DeepMimic ``"Loop": "wrap"``)
    ``cycles`` times: each repeat is moved by the cycle's own root displacement and turned by its
    own heading change (about the vertical), so the root keeps going; joint rotations are copied."""
    if cycles < 1 or int(cycles) != cycles:
        raise ValueError(f"{take.name}: cycles must be a positive integer, got {cycles!r}")
    if len(take.times) < 3:
        raise ValueError(f"{take.name}: a looped clip needs at least 3 frames")
    check_frame_count((len(take.times) - 1) * cycles + 1, len(take.joints), take.name, f"{cycles} cycles")
    R0 = quat_to_matrix(take.local[:, 0])
    heading = np.arctan2(R0[:, 1, 0], R0[:, 0, 0])  # where the root's forward (x) axis points
    dyaw = heading[-1] - heading[0]
    Rz = axis_angle_matrices(np.array([0, 0, 1.0]), np.array(dyaw))
    n = len(take.times) - 1  # frames per cycle (the last one starts the next cycle)
    period = take.times[-1] - take.times[0]
    quats, pos, times = [], [], []
    M, off = np.eye(3), np.zeros(3)  # accumulated heading turn and root displacement
    p0 = take.root_pos[0] * [1, 1, 0]
    for k in range(int(cycles)):
        q = take.local[:n].copy()
        q[:, 0] = matrix_to_quat(M @ R0[:n])
        quats.append(q)
        pos.append((take.root_pos[:n] - p0) @ M.T + p0 + off)
        times.append(take.times[:n] + k * period)
        off = off + M @ (take.root_pos[-1] - take.root_pos[0]) * [1, 1, 0]
        M = M @ Rz
    last = take.local[:1].copy()  # closing frame: the first frame of the next cycle
    last[:, 0] = matrix_to_quat(M @ R0[:1])
    quats.append(last)
    pos.append((take.root_pos[:1] - p0) @ M.T + p0 + off)
    times.append(take.times[:1] + cycles * period)
    return SourceTake(take.name, take.joints, take.parents, take.offsets, np.concatenate(quats),
                      np.concatenate(pos), np.concatenate(times) - take.times[0],
                      dict(take.meta, looped_cycles=int(cycles), cycle_period_s=float(period)))

