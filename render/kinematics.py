"""Compiled skinning matrices for the scoring hot path (numba, parallel over hypotheses).

The same forward kinematics as :func:`scenes.skeleton.skinning_matrices` -- that readable numpy
version stays the definition, and the tests hold this one to it (1e-9 mm) -- but without numpy's
per-call overhead, which dominates the small batches (16-20 hypotheses) of the manifold search.
"""
from __future__ import annotations

import threading

import numba as nb
import numpy as np

from scenes import layout
from scenes import skeleton as sk


@nb.njit(cache=True, inline="always")
def _rodrigues_into(ax, ay, az, angle, R):
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    R[0, 0] = c + ax * ax * C
    R[0, 1] = ax * ay * C - az * s
    R[0, 2] = ax * az * C + ay * s
    R[1, 0] = ay * ax * C + az * s
    R[1, 1] = c + ay * ay * C
    R[1, 2] = ay * az * C - ax * s
    R[2, 0] = az * ax * C - ay * s
    R[2, 1] = az * ay * C + ax * s
    R[2, 2] = c + az * az * C


@nb.njit(cache=True, inline="always")
def _skin_one(h, Y, slot_dof, slot_axis, parent, offsets, rest, out):
    """Skinning matrices of hypothesis h into out[h]."""
    J = parent.shape[0]
    Rg = np.empty((J, 3, 3))
    pg = np.empty((J, 3))
    L = np.empty((3, 3))
    A = np.empty((3, 3))
    T = np.empty((3, 3))
    for j in range(J):
        for a in range(3):  # L = identity
            for b in range(3):
                L[a, b] = 1.0 if a == b else 0.0
        for k in range(3):  # intrinsic composition in table order: L = L @ R(d_k)
            d = slot_dof[j, k]
            if d < 0:
                continue
            _rodrigues_into(slot_axis[j, k, 0], slot_axis[j, k, 1], slot_axis[j, k, 2], Y[h, d], A)
            for a in range(3):
                for b in range(3):
                    T[a, b] = L[a, 0] * A[0, b] + L[a, 1] * A[1, b] + L[a, 2] * A[2, b]
            L[:, :] = T
        p = parent[j]
        if p < 0:
            Rg[j] = L
            pg[j, 0], pg[j, 1], pg[j, 2] = Y[h, 0], Y[h, 1], Y[h, 2]
        else:
            for a in range(3):
                pg[j, a] = pg[p, a] + Rg[p, a, 0] * offsets[j, 0] + Rg[p, a, 1] * offsets[j, 1] \
                    + Rg[p, a, 2] * offsets[j, 2]
                for b in range(3):
                    Rg[j, a, b] = Rg[p, a, 0] * L[0, b] + Rg[p, a, 1] * L[1, b] + Rg[p, a, 2] * L[2, b]
        for a in range(3):
            for b in range(3):
                out[h, j, a, b] = Rg[j, a, b]
            out[h, j, a, 3] = pg[j, a] - (Rg[j, a, 0] * rest[j, 0] + Rg[j, a, 1] * rest[j, 1]
                                          + Rg[j, a, 2] * rest[j, 2])


@nb.njit(cache=True)
def _skin_serial(Y, slot_dof, slot_axis, parent, offsets, rest, out):
    for h in range(Y.shape[0]):
        _skin_one(h, Y, slot_dof, slot_axis, parent, offsets, rest, out)


# a separate function, not a second njit of the same one: numba's cache keys on the code, not on
# `parallel`, so two wrappers of one function would share (and overwrite) one cache entry
@nb.njit(cache=True, parallel=True)
def _skin_parallel(Y, slot_dof, slot_axis, parent, offsets, rest, out):
    for h in nb.prange(Y.shape[0]):
        _skin_one(h, Y, slot_dof, slot_axis, parent, offsets, rest, out)


PARALLEL_FROM = 64  # hypotheses; below this the threads cost more than they save
_PARENT = np.array(sk.PARENT, dtype=np.int64)


def skinning_matrices(Y, skeleton: sk.Skeleton) -> np.ndarray:
    """(n, J, 3, 4) float64 skinning matrices of poses (n, 40), as scenes.skeleton.skinning_matrices.

    Joints are processed in index order, which is topological (every parent comes first).
    """
    Y = np.ascontiguousarray(layout.validate_poses(Y))
    out = np.empty((Y.shape[0], sk.J, 3, 4))
    # numba's parallel kernels must not be entered from several Python threads at once (its
    # workqueue layer aborts): worker threads take the serial kernel
    parallel = len(Y) >= PARALLEL_FROM and threading.current_thread() is threading.main_thread()
    kernel = _skin_parallel if parallel else _skin_serial
    offsets = np.ascontiguousarray(skeleton.offsets, np.float64)
    rest = np.ascontiguousarray(skeleton.rest_positions, np.float64)
    kernel(Y, sk.SLOT_DOF, sk.SLOT_AXIS, _PARENT, offsets, rest, out)
    return out
