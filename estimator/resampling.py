"""Resampling schemes as small pure functions (as in the `particles` SMC library).

Each takes normalised weights ``W`` (N,) and a numpy Generator and returns M ancestor indices.
"""
from __future__ import annotations

import numpy as np


def _inverse_cdf(su: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Indices i such that cumsum(W)[i-1] <= su < cumsum(W)[i] for sorted uniforms ``su``."""
    cdf = np.cumsum(W)
    cdf[-1] = 1.0  # guard against round-off
    return np.searchsorted(cdf, su, side="right")


def multinomial(W, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    M = len(W) if M is None else M
    return _inverse_cdf(np.sort(rng.uniform(size=M)), np.asarray(W))


def stratified(W, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    M = len(W) if M is None else M
    return _inverse_cdf((np.arange(M) + rng.uniform(size=M)) / M, np.asarray(W))


def systematic(W, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    """One uniform offset for all M points (the spec's reading of eq. 21)."""
    M = len(W) if M is None else M
    return _inverse_cdf((np.arange(M) + rng.uniform()) / M, np.asarray(W))


def residual(W, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    W = np.asarray(W)
    M = len(W) if M is None else M
    counts = np.floor(M * W).astype(np.int64)
    idx = np.repeat(np.arange(len(W)), counts)
    rest = M - counts.sum()
    if rest:
        r = M * W - counts
        idx = np.r_[idx, multinomial(r / r.sum(), rng, rest)]
    return idx


def normalise_log_weights(logw) -> np.ndarray:
    """exp(logw) normalised to sum 1, computed stably."""
    lw = np.asarray(logw, dtype=np.float64)
    lw = lw - lw.max()
    w = np.exp(lw)
    return w / w.sum()


def effective_sample_size(W) -> float:
    W = np.asarray(W)
    return float(1.0 / np.sum(W * W))


SCHEMES = {"multinomial": multinomial, "stratified": stratified, "systematic": systematic, "residual": residual}
