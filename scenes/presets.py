"""Named scenes: ``make_scene(name, frames, fps, subject, seed) -> Motion``.

Built in: ``walk-loop`` and ``jog-loop`` -- the pelvis travels a closed 3.2 m x 2.2 m ellipse
(semi-axes 1.6 m x 1.1 m, centred at the origin of the 4 m x 4 m capture area, counter-clockwise),
heading along the tangent, with a whole number of gait cycles per lap, so that both sub-vectors
(root 0:6 and pose 6:40) are closed cycles. ``frames=None`` gives exactly one lap; more frames keep
going round. Other modules add scenes with :func:`register_scene`.

The seed varies the gait a little (reproducibly): speed +-3 %, arm swing +-10 %, the starting
phase and the starting point on the path.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from scenes.motion import Motion
from scenes.skeleton import get_subject


@dataclass(frozen=True)
class SceneEntry:
    name: str
    fn: Callable[..., Motion]  # fn(frames=None|int, fps=float, subject=str, seed=int) -> Motion
    description: str


SCENES: dict[str, SceneEntry] = {}


def register_scene(name: str, fn: Callable[..., Motion], description: str, replace: bool = False) -> None:
    """Add a scene: ``fn(frames, fps, subject, seed) -> Motion`` (keyword arguments)."""
    if name in SCENES and not replace:
        raise ValueError(f"scene: {name!r} is already registered")
    SCENES[name] = SceneEntry(name, fn, description)


def list_scenes() -> list[tuple[str, str]]:
    """(name, description) of every registered scene, sorted by name."""
    return [(n, SCENES[n].description) for n in sorted(SCENES)]


def make_scene(name: str, frames: int | None = None, fps: float = 60.0, subject: str = "S1",
               seed: int = 0) -> Motion:
    """The motion of scene ``name`` for ``subject`` at ``fps``; ``frames=None`` = the scene's natural length."""
    if name not in SCENES:
        raise KeyError(f"scene: unknown scene {name!r}; expected one of {', '.join(sorted(SCENES))}")
    get_subject(subject)  # one-line error for an unknown subject
    if frames is not None and (int(frames) != frames or frames < 1):
        raise ValueError(f"scene: field 'frames' must be a positive integer, got {frames!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"scene: field 'fps' must be a positive number, got {fps!r}")
    m = SCENES[name].fn(frames=None if frames is None else int(frames), fps=float(fps), subject=subject,
                        seed=int(seed))
    m.meta.setdefault("scene", name)
    m.meta.setdefault("seed", int(seed))
    return m


def _loop(kind: str, speed: float):
    def fn(frames=None, fps=60.0, subject="S1", seed=0) -> Motion:
        from scenes import gait

        rng = np.random.default_rng(seed)
        v = speed * (1.0 + 0.03 * rng.uniform(-1, 1))
        arm = 1.0 + 0.1 * rng.uniform(-1, 1)
        phase0 = float(rng.uniform(0, 1))
        path = gait.EllipsePath(1600.0, 1100.0)
        m = gait.loop_motion(kind, subject, fps=fps, frames=None, speed=v, arm_swing=arm, path=path,
                             phase0=phase0, source=f"{kind}-loop")
        lap = m.meta["lap_frames"]
        start = int(rng.integers(0, lap))  # where on the lap frame 0 is
        n = lap if frames is None else frames
        idx = (start + np.arange(n)) % lap  # the lap is a closed cycle: frame lap == frame 0
        return Motion(m.poses[idx], fps, subject, f"{kind}-loop", dict(m.meta, start_frame=start))
    return fn


register_scene("walk-loop", _loop("walk", 1300.0),
               "walking (~1.3 m/s) round a 3.2 m x 2.2 m ellipse, one lap by default (closed cycle)")
register_scene("jog-loop", _loop("jog", 3000.0),
               "jogging (~3 m/s) with flight phases round the same ellipse, one lap by default (closed cycle)")


def _register_trials() -> None:
    """The real-data trials of scenes.trials (walk-1..3, jog-1..2, training windows) as scenes."""
    from scenes import trials

    for name, t in trials.TRIALS.items():
        register_scene(name, lambda frames=None, fps=60.0, subject="S1", seed=0, _n=name:
                       trials.make_trial(_n, frames, fps, subject, seed), t.description)


_register_trials()


def _register_activities() -> None:
    """The activity scenes of scenes.activities (stand, turn, mixed, mixed-real)."""
    from scenes import activities

    for name, (fn, description) in activities.SCENES.items():
        register_scene(name, fn, description)


_register_activities()
