"""The root as motion, not place: a root representation that does not depend on where the person is
or which way they head (issue 8). Pure math, no I/O.

A root sequence (n, 6) = pelvis position (x, y, z mm, world), yaw, pitch, roll (rad) becomes per-frame
*root motion* vectors (n, 6):

    [v_forward, v_side]  pelvis velocity over the floor from frame t-1 to t, in the heading frame of
                         frame t-1 (forward = along yaw, side = 90 deg to its left), in pelvis heights/s;
    v_z                  vertical pelvis velocity, pelvis heights/s (the height is carried from the last
                         estimate, so a body shorter or taller than the scorer's keeps its own level);
    yaw_rate             wrap(yaw_t - yaw_t-1) * fps, rad/s;
    pitch, roll          rad, as they are.

Lengths are divided by the subject's standing pelvis height (``scenes.skeleton.Subject.
standing_pelvis_height``), so one model serves taller and shorter bodies: the importers retarget a
take's root translation by the leg-length ratio, and the same ratio scales these features. Velocities
are per second, so integration uses the frame time of the data being tracked.

:func:`integrate` inverts :func:`root_motion` exactly (backward differences): given the root of frame
t-1 and the motion vector of frame t it returns the root of frame t. Frame 0 has no predecessor and
takes frame 1's velocities (a one-frame sequence gets zero velocity).

Vertical velocity rather than height: with truth MH tracked by the S1 body, an absolute height in S1
pelvis heights held the estimate 52-62 mm above the truth on every walk trial (walk-1..3 GIDRMBO 124 /
105 / 96 mm); as a velocity, with 10 mm of height in the tracker's root-only correction, 112 / 85 / 76 mm
(2 seeds), and on truth S1 33.5 against 34.1 mm (3 seeds).

Measured on DeepMimic long_walk1 (real, turning walk, 30 Hz): the absolute root's closure gap over one
gait cycle is 20-90 median steps (the body has moved on), this representation's 1-3 (the cycle comes
back), so the root GPDM becomes a closed ring like the pose one; integrating the motion of a whole
20 s take back from its first frame reproduces the path to 1e-9 mm.
"""
from __future__ import annotations

import numpy as np

from scenes import layout


def root_motion(Yr, fps: float, height_mm: float) -> np.ndarray:
    """Root sequence (n, 6) at ``fps`` Hz for a body of standing pelvis height ``height_mm`` -> root
    motion vectors (n, 6) (see the module docstring)."""
    Yr = np.asarray(Yr, dtype=np.float64)
    if Yr.ndim != 2 or Yr.shape[1] != 6:
        raise ValueError(f"root_motion: expected a root sequence (n, 6), got shape {Yr.shape}")
    if not (fps > 0 and height_mm > 0):
        raise ValueError(f"root_motion: fps and height_mm must be positive, got {fps}, {height_mm}")
    n = len(Yr)
    M = np.zeros((n, 6))
    M[:, 4:6] = Yr[:, 4:6]
    if n >= 2:
        M[1:, 2] = np.diff(Yr[:, 2]) * fps / height_mm
        d = np.diff(Yr[:, 0:2], axis=0)
        c, s = np.cos(Yr[:-1, 3]), np.sin(Yr[:-1, 3])
        M[1:, 0] = (c * d[:, 0] + s * d[:, 1]) * fps / height_mm
        M[1:, 1] = (-s * d[:, 0] + c * d[:, 1]) * fps / height_mm
        M[1:, 3] = layout.wrap_angle(np.diff(Yr[:, 3])) * fps
        M[0, 0:4] = M[1, 0:4]
    return M


def integrate(root_prev, M, dt: float, height_mm: float) -> np.ndarray:
    """Roots of the next frame (m, 6) from the previous root (6,) and motion vectors M (m, 6) (or one
    (6,) -> (6,)), frame time ``dt`` s: the exact inverse of :func:`root_motion` for one step."""
    r = np.asarray(root_prev, dtype=np.float64).reshape(6)
    M = np.asarray(M, dtype=np.float64)
    single = M.ndim == 1
    M = np.atleast_2d(M)
    c, s = np.cos(r[3]), np.sin(r[3])
    out = np.empty((len(M), 6))
    out[:, 0] = r[0] + (c * M[:, 0] - s * M[:, 1]) * dt * height_mm
    out[:, 1] = r[1] + (s * M[:, 0] + c * M[:, 1]) * dt * height_mm
    out[:, 2] = r[2] + M[:, 2] * dt * height_mm
    out[:, 3] = layout.wrap_angle(r[3] + M[:, 3] * dt)
    out[:, 4:6] = M[:, 4:6]
    return out[0] if single else out


def integrate_sequence(root0, M, dt: float, height_mm: float) -> np.ndarray:
    """A whole root sequence (n, 6) from its first root (6,) and the motion vectors M (n, 6) of every
    frame (frame 0 is ``root0`` except for its pitch and roll, taken from M[0])."""
    M = np.asarray(M, dtype=np.float64)
    out = np.empty((len(M), 6))
    out[0] = np.asarray(root0, dtype=np.float64)
    out[0, 4:6] = M[0, 4:6]
    for t in range(1, len(M)):
        out[t] = integrate(out[t - 1], M[t], dt, height_mm)
    return out
