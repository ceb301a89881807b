"""The paper's silhouette objective F (eq. 1) from per-view pixel counts; pure math, no rendering.

Per view k: ``R_k = |M_f \\ M_b|`` (observed only), ``B_k = |M_b \\ M_f|`` (model only),
``H_k = |M_f & M_b|`` (both), in pixels. Then, to be maximised, range [-S, 0]::

    F = -(S / Nv) * sum_k [ (1 - alpha) * B_k / (B_k + H_k) + alpha * R_k / (R_k + H_k) ]

A term whose denominator is 0 counts as 1 (worst). Views that are not ``valid`` (no or an empty
observation) are left out and Nv counts only the views that remain.
"""
from __future__ import annotations

import numpy as np

R, B, H = 0, 1, 2  # order of the last axis of a counts array
S_DEFAULT = 100.0
ALPHA_DEFAULT = 0.5


def view_terms(counts, alpha: float = ALPHA_DEFAULT) -> np.ndarray:
    """Per-view penalty ``(1-alpha) B/(B+H) + alpha R/(R+H)`` in [0, 1], shape counts.shape[:-1]."""
    c = np.asarray(counts)
    if c.shape[-1:] != (3,):
        raise ValueError(f"counts: expected shape (..., 3) in the order R, B, H, got {c.shape}")
    c = c.astype(np.float64)
    r, b, h = c[..., R], c[..., B], c[..., H]
    db, dr = b + h, r + h
    tb = np.divide(b, db, out=np.ones_like(b), where=db > 0)
    tr = np.divide(r, dr, out=np.ones_like(r), where=dr > 0)
    return (1.0 - alpha) * tb + alpha * tr


def objective(counts, valid=None, S: float = S_DEFAULT, alpha: float = ALPHA_DEFAULT) -> np.ndarray:
    """F per hypothesis from ``counts`` (n, Nv, 3) (R, B, H); ``valid`` (Nv,) bool selects the views.

    Returns (n,) float64 in [-S, 0]. Raises ValueError when no view is valid.
    """
    c = np.asarray(counts)
    if c.ndim != 3 or c.shape[2] != 3:
        raise ValueError(f"counts: expected shape (n, Nv, 3) in the order R, B, H, got {c.shape}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha: expected a number in [0, 1], got {alpha}")
    valid = np.ones(c.shape[1], bool) if valid is None else np.asarray(valid, bool).reshape(-1)
    if valid.shape != (c.shape[1],):
        raise ValueError(f"valid: expected {c.shape[1]} flags (one per view), got {valid.shape[0]}")
    nv = int(valid.sum())
    if nv == 0:
        raise ValueError("observations: every view is empty or missing; F needs at least one observed view")
    terms = view_terms(c[:, valid], alpha)
    return -(S / nv) * terms.sum(axis=1) + 0.0  # + 0.0 turns -0.0 into 0.0
