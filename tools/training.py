"""Training a GIDRM from many takes: the library behind `gidrmbo train` and the experiments.

:func:`training_windows` cuts each source motion (resampled to one rate) into consecutive whole gait
cycles; each cycle is one training sequence, a closed ring (the dynamics step from its last frame back
to its first), and the manifold search never crosses from one sequence into another. :func:`train_model`
fits one :class:`estimator.gidrm.GIDRM` to the cycles of every source. :func:`default_sources` names the
built-in training takes per activity (the trials' training windows, disjoint from every test trial).
"""
from __future__ import annotations

import numpy as np

from estimator.gidrm import GIDRM, cycle_window, gait_period
from scenes.motion import Motion

DEFAULT_FPS = 30.0
# frames kept over all sources (whole cycles spread evenly beyond that). Measured on the real walks walk-1..3
# (GIDRMBO defaults, 3 seeds, models from both walking takes' training windows): 80 frames (one cycle per take)
# 34.1 mm mean / 110 mm worst frame; 4 cycles (149 frames) 37.0 / 109; 160 frames (2 per take) 45.7 / 140;
# 320 frames (8 cycles) 49 (walk-1, -2 only) / 166. More cycles cover the test poses better (f(g(y)) of
# walk-1 91 -> 48 mm from 80 to 320 frames), but the search around the nearest training frame does worse.
DEFAULT_MAX_FRAMES = 80
ACTIVITIES = {"walk": ("walk-train", "walk-train-2"), "jog": ("jog-train-cmu",)}


def default_sources(activity: str = "walk", fps: float = DEFAULT_FPS, subject: str = "S1") -> list[Motion]:
    """The built-in training takes of an activity ('walk': both real walking takes' training windows;
    'jog': the real run cycle), retargeted to ``subject`` at ``fps``."""
    from scenes.trials import make_trial

    if activity not in ACTIVITIES:
        raise ValueError(f"activity: expected one of {', '.join(ACTIVITIES)}, got {activity!r}")
    return [make_trial(name, fps=fps, subject=subject) for name in ACTIVITIES[activity]]


def training_windows(motion: Motion, cycles: int = 1, period: int | None = None) -> list[tuple[int, int]]:
    """Consecutive windows [start, stop) of ``cycles`` whole gait cycles covering a motion: the first
    starts where the pose comes back best within the first period (:func:`cycle_window`), each next one
    at the frame where the last one's pose came back. A motion too short for one cycle is one window
    (its whole length)."""
    n = len(motion)
    try:
        P = period or gait_period(motion.poses)
        start, stop = cycle_window(motion.poses, cycles=cycles, search=(0, min(P, n - 1)), period=P)
    except ValueError:  # no periodic structure or too short: train on the whole take as it is
        return [(0, n)]
    out = [(start, stop)]
    while True:
        a = out[-1][1]
        try:
            _, b = cycle_window(motion.poses, cycles=cycles, search=(a, a + 1), period=P)
        except ValueError:
            break
        if b - a < max(3, P // 2):
            break
        out.append((a, b))
    return out


def select_windows(windows: list[list[tuple[int, int]]], max_frames: int | None) -> list[list[tuple[int, int]]]:
    """Keep at most ``max_frames`` frames in all: every source's windows when they fit, otherwise
    windows evenly spread over each source (every source keeps at least one), in time order."""
    total = sum(b - a for ws in windows for a, b in ws)
    if max_frames is None or total <= max_frames:
        return windows
    keep = max_frames / total
    out = []
    for ws in windows:
        k = max(1, int(np.floor(len(ws) * keep)))
        idx = np.unique(np.round(np.linspace(0, len(ws) - 1, k)).astype(int))
        out.append([ws[i] for i in idx])
    return out


def train_model(motions, fps: float | None = DEFAULT_FPS, cycles: int = 1, max_frames: int | None = DEFAULT_MAX_FRAMES,
                split: bool = True, progress: bool = False, **params) -> GIDRM:
    """Fit a GIDRM to one or more Motions: resampled to ``fps`` (None: keep their rate, which must then
    agree), each cut into consecutive windows of ``cycles`` gait cycles (``split``; else each motion is
    one sequence), at most ``max_frames`` frames in all. ``params`` go to :class:`GIDRM`
    (``root``, ``max_iter``, ``seed`` ...). The windows used are in ``model.training_``."""
    if isinstance(motions, Motion):
        motions = [motions]
    if not motions:
        raise ValueError("train: expected at least one training motion, got none")
    if cycles < 1:
        raise ValueError(f"--cycles: expected a positive number of gait cycles, got {cycles}")
    if max_frames is not None and max_frames < 10:
        raise ValueError(f"--max-frames: expected at least 10 training frames, got {max_frames}")
    ms = [m.resample(fps) if fps and abs(m.fps - fps) > 1e-9 else m for m in motions]
    wins = [training_windows(m, cycles) if split else [(0, len(m))] for m in ms]
    wins = select_windows(wins, max_frames)
    pieces = []
    for m, ws in zip(ms, wins):
        for a, b in ws:
            piece = Motion(m.poses, m.fps, m.subject, m.source, dict(m.meta)) if (a, b) == (0, len(m)) else m.window(a, b)
            piece.meta = {**piece.meta, "window": [a, b]}
            pieces.append(piece)
    n = sum(len(p) for p in pieces)
    if n < 10:
        raise ValueError(f"train: need at least 10 training frames, got {n}")
    if split:  # every window is whole cycles by construction: close both rings (see GIDRM's cyclic)
        params.setdefault("cyclic", "both")
    model = GIDRM(verbose=progress, **params)
    model.fit(pieces)
    for info, p in zip(model.training_, pieces):
        info["window"] = p.meta["window"]
    return model
