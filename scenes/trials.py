"""HumanEva-like trials cut from longer real takes, and training windows disjoint from all of them.

| name | source | window (s) | what |
|---|---|---|---|
| walk-1 | humanoid3d_long_walk1 | 0-6 | natural walking, turning |
| walk-2 | humanoid3d_long_walk1 | 6-12 | |
| walk-3 | humanoid3d_long_walk2 | 0-6 | |
| walk-train | humanoid3d_long_walk1 | 12-end (20.8 s) | training only |
| walk-train-2 | humanoid3d_long_walk2 | 6-end (18.5 s) | training only |
| jog-1 | humanoid3d_jog, one captured cycle looped | 0-1.4 of the loop | straight, along a diagonal |
| jog-2 | humanoid3d_jog, one captured cycle looped | 1.8-3.2 of the loop | straight, the other way |
| jog-train | humanoid3d_run, one captured cycle looped | 0-4 of the loop | training only (3.6 m/s) |
| jog-train-cmu | CMU 02_03.bvh (cgspeed BVH) | whole take (1.4 s) | training only (2.6 m/s, another subject) |

Honesty notes. The walk trials are disjoint stretches of two real 120 Hz takes. The only real jog is a
single cleaned DeepMimic cycle (0.87 s): jog-1 and jog-2 are disjoint *time* windows of that cycle
looped, so they repeat the same captured strides at different phases and headings; training for
jogging therefore uses different captures, never the jog's frames: the DeepMimic run cycle (3.6 m/s)
and the CMU jog 02_03 (2.6 m/s; the BVH reader drops its first motion line, the cgspeed T-pose reference).

Every trial is resampled at the source level to the requested rate, retargeted to the subject,
and moved rigidly on the floor: turned about the vertical (the jogs, to run ~4 m along a diagonal),
then its root path's bounding box centred on the world origin (the capture area's centre).
Source clips come from the development data folder (:func:`scenes.assets.shared_data_dir`; DeepMimic
clips in ``motions/deepmimic/``, BVH takes in ``motions/cmu/``), or for ``humanoid3d_run`` and
``humanoid3d_walk`` from the fetched pybullet_data asset.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes import assets, layout
from scenes.bvh import load_bvh, read_bvh
from scenes.deepmimic import DEEPMIMIC_MAP, attribution, read_deepmimic
from scenes.motion import Motion
from scenes.retarget import dof_sources, retarget
from scenes.source_take import loop_take


@dataclass(frozen=True)
class Trial:
    name: str
    clip: str  # DeepMimic clip (.txt) or CMU BVH take (.bvh) file name
    start_s: float
    stop_s: float | None  # None = to the end of the take
    loop_cycles: int = 0  # >0: the clip is one cycle, looped this many times first
    turn_deg: float = 0.0  # rigid turn about the vertical through the origin after centring
    training: bool = False
    description: str = ""


TRIALS: dict[str, Trial] = {t.name: t for t in (
    Trial("walk-1", "humanoid3d_long_walk1.txt", 0.0, 6.0, description="real walking, take 1, 0-6 s"),
    Trial("walk-2", "humanoid3d_long_walk1.txt", 6.0, 12.0, description="real walking, take 1, 6-12 s"),
    Trial("walk-3", "humanoid3d_long_walk2.txt", 0.0, 6.0, description="real walking, take 2, 0-6 s"),
    Trial("jog-1", "humanoid3d_jog.txt", 0.0, 1.4, loop_cycles=5, turn_deg=45.0,
          description="real jog cycle looped (one captured cycle), 0-1.4 s, along a diagonal"),
    Trial("jog-2", "humanoid3d_jog.txt", 1.8, 3.2, loop_cycles=5, turn_deg=-135.0,
          description="real jog cycle looped (same captured cycle), 1.8-3.2 s, the other way"),
    Trial("walk-train", "humanoid3d_long_walk1.txt", 12.0, None, training=True,
          description="training window: real walking, take 1, 12 s to the end"),
    Trial("walk-train-2", "humanoid3d_long_walk2.txt", 6.0, None, training=True,
          description="training window: real walking, take 2, 6 s to the end"),
    Trial("jog-train", "humanoid3d_run.txt", 0.0, 4.0, loop_cycles=6, training=True,
          description="training window for jogging: the run cycle (another capture) looped, 0-4 s"),
    Trial("jog-train-cmu", "02_03.bvh", 0.0, None, training=True,
          description="training window for jogging: CMU subject 2's jog (cgspeed BVH), the whole take"),
)}
TEST_TRIALS = tuple(n for n, t in TRIALS.items() if not t.training)
TRAINING_WINDOWS = tuple(n for n, t in TRIALS.items() if t.training)


def _is_bvh(clip: str) -> bool:
    return clip.lower().endswith(".bvh")


def clip_path(clip: str):
    """The clip file: development data first, then the fetched pybullet_data asset (if it has it)."""
    sd = assets.shared_data_dir()
    folder = "cmu" if _is_bvh(clip) else "deepmimic"
    if sd is not None and (sd / "motions" / folder / clip).is_file():
        return sd / "motions" / folder / clip
    if any(m.endswith("/" + clip) for m in assets.ASSETS["deepmimic"].files):
        return assets.path("deepmimic", clip)
    raise FileNotFoundError(f"trial clip {clip} not found: it is development data (set GIDRMBO_SHARED_DATA "
                            f"or provide ../shared/data/motions/{folder}/)")


def source_window(name: str, fps: float) -> tuple[int, int]:
    """Frame indices [start, stop) of a trial in its (looped, resampled) source take at ``fps``."""
    t = get_trial(name)
    take = _take(t)
    n = int(np.floor(take.times[-1] * fps + 1e-9)) + 1
    a = int(round(t.start_s * fps))
    b = n if t.stop_s is None else int(round(t.stop_s * fps))
    return a, min(b, n)


def get_trial(name: str) -> Trial:
    try:
        return TRIALS[name]
    except KeyError:
        raise KeyError(f"trial: unknown trial {name!r}; expected one of {', '.join(TRIALS)}") from None


def _take(t: Trial):
    """The trial's source take, looped when it is one cycle."""
    if _is_bvh(t.clip):
        return read_bvh(clip_path(t.clip))[0]
    take = read_deepmimic(clip_path(t.clip))
    return loop_take(take, t.loop_cycles) if t.loop_cycles else take


def _retargeted(t: Trial, fps: float, subject: str) -> tuple[np.ndarray, dict]:
    """The whole source take at ``fps`` retargeted to ``subject``: poses (T, 40) and the facts of the
    import (format, scale, floor, what each DOF comes from, attribution)."""
    if _is_bvh(t.clip):
        m = load_bvh(clip_path(t.clip), fps, subject)
        return m.poses, {"format": "bvh", **m.meta}
    Y, facts = retarget(_take(t).resample(fps), DEEPMIMIC_MAP, subject)
    return Y, {"format": "deepmimic", **facts, "dof_sources": dof_sources(DEEPMIMIC_MAP),
               "attribution": attribution(t.clip)}


def make_trial(name: str, frames: int | None = None, fps: float = 60.0, subject: str = "S1",
               seed: int = 0) -> Motion:
    """The trial's motion for ``subject`` at ``fps`` (``frames=None``: the whole window; else its first
    ``frames``). Real data: ``seed`` changes nothing and is only recorded."""
    t = get_trial(name)
    Y, facts = _retargeted(t, fps, subject)
    a, b = source_window(name, fps)
    b = min(b, len(Y))
    if frames is not None:
        if frames > b - a:
            raise ValueError(f"trial {name}: field 'frames' asks for {frames} frames, the window has {b - a} "
                             f"at {fps:g} Hz")
        b = a + int(frames)
    W = Y[a:b].copy()
    if t.turn_deg:
        c, s = np.cos(np.deg2rad(t.turn_deg)), np.sin(np.deg2rad(t.turn_deg))
        W[:, 0:2] = W[:, 0:2] @ np.array([[c, -s], [s, c]]).T
        W[:, layout.YAW] = layout.wrap_angle(W[:, layout.YAW] + np.deg2rad(t.turn_deg))
    centre = 0.5 * (W[:, 0:2].min(axis=0) + W[:, 0:2].max(axis=0))
    W[:, 0:2] -= centre
    meta = {"trial": name, "clip": t.clip, "training": t.training,
            "window_frames": [a, b], "window_s": [a / fps, b / fps], "looped_cycles": t.loop_cycles,
            "turned_deg": t.turn_deg, "then_moved_mm": (-centre).tolist(), "seed": int(seed),
            "description": t.description, **facts}
    if t.loop_cycles:
        meta["note"] = "one captured cycle looped: windows of the same loop repeat the same strides"
    return Motion(W, fps, subject, f"trial {name}: {t.clip}[{a / fps:.2f}s:{b / fps:.2f}s]", meta)


def windows_disjoint() -> bool:
    """True when no two trials (tests or training) share a source second of the same clip."""
    spans = {}
    for t in TRIALS.values():
        spans.setdefault(t.clip, []).append((t.start_s, np.inf if t.stop_s is None else t.stop_s))
    for iv in spans.values():
        iv.sort()
        if any(iv[i][1] > iv[i + 1][0] for i in range(len(iv) - 1)):
            return False
    return True


__all__ = ["Trial", "TRIALS", "TEST_TRIALS", "TRAINING_WINDOWS", "make_trial", "source_window", "clip_path",
           "windows_disjoint", "get_trial"]
