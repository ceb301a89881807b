"""The HumanEva error metric: mean Euclidean distance over the 15 virtual markers, in mm."""
from __future__ import annotations

import numpy as np

from scenes import skeleton as sk


def marker_error(Y_est, Y_true, skeleton: sk.Skeleton) -> np.ndarray:
    """Per-frame error (T,) in mm: mean over the 15 markers of |FK(y_est) - FK(y_true)|."""
    A = sk.markers(Y_est, skeleton)
    B = sk.markers(Y_true, skeleton)
    return np.linalg.norm(A - B, axis=-1).mean(axis=-1)


def summary(errors) -> dict:
    """Mean, std and max of per-frame errors (mm)."""
    e = np.asarray(errors, dtype=np.float64)
    return {"mean_mm": float(e.mean()), "std_mm": float(e.std()), "max_mm": float(e.max()), "frames": int(e.size)}
