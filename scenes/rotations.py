"""Rotation helpers, vectorised: matrices (..., 3, 3), unit quaternions (..., 4) in w x y z order,
signed unit axes written ``"+x"``/``"-z"``, angles in radians."""
from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from scenes.skeleton import axis_angle_matrices


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) in w, x, y, z order -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), w x y z, w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    xyzw = Rotation.from_matrix(flat).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(R.shape[:-2] + (4,))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) with weights t broadcast to (...,)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64).copy()
    dot = np.sum(q0 * q1, axis=-1)
    q1[dot < 0] *= -1.0  # shortest path
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), dot.shape)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-9
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, s))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, s))
    out = w0[..., None] * q0 + w1[..., None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def unit(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) scaled to length 1 (zero vectors stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations (..., 3, 3) taking unit vectors a onto unit vectors b (broadcast)."""
    a, b = np.broadcast_arrays(unit(np.asarray(a, float)), unit(np.asarray(b, float)))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    # antiparallel: any axis perpendicular to a
    helper = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    perp = np.cross(a, helper)
    axis = np.where((s < 1e-12)[..., None], unit(perp), axis / np.where(s > 1e-12, s, 1.0)[..., None])
    return axis_angle_matrices(axis, np.arctan2(s, c))


def signed_angle(u: np.ndarray, v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle (radians) rotating u to v about ``axis`` (all (..., 3)); components along axis ignored."""
    return np.arctan2(np.sum(np.cross(u, v) * axis, axis=-1), np.sum(u * v, axis=-1))


def axis_vector(axis: str) -> np.ndarray:
    """A signed unit axis ``"+x"``, ``"-y"``, ... as a vector (3,)."""
    v = np.zeros(3)
    v["xyz".index(axis[1])] = 1.0 if axis[0] == "+" else -1.0
    return v


def compose(values: np.ndarray, axes: list[str]) -> np.ndarray:
    """Rotations (n, 3, 3) ``R(axes[0], values[:, 0]) R(axes[1], values[:, 1]) ...`` (intrinsic)."""
    R = np.broadcast_to(np.eye(3), values.shape[:1] + (3, 3)).copy()
    for k, ax in enumerate(axes):
        R = R @ axis_angle_matrices(axis_vector(ax), values[:, k])
    return R


def decompose(R: np.ndarray, axes: list[str]) -> np.ndarray:
    """Angles (n, len(axes)) with ``R ~= R(axes[0]) R(axes[1]) ...`` (intrinsic, signed unit axes).

    Exact for three axes; for one or two the remaining innermost rotation(s) are dropped.
    """
    letters = [a[1] for a in axes]
    signs = np.array([1.0 if a[0] == "+" else -1.0 for a in axes])
    seq = letters + [c for c in "xyz" if c not in letters]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock: still an exact decomposition
        ang = Rotation.from_matrix(R).as_euler("".join(seq).upper())
    return ang[:, :len(axes)] * signs
