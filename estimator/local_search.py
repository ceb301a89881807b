"""A cyclic coordinate search (pure math): the small local optimiser behind the body-shape fit
(:mod:`estimator.shape`) and the style fit (:class:`estimator.trackers.GIDRMBOTracker`)."""
from __future__ import annotations

from typing import Callable

import numpy as np


def coordinate_ascent(f: Callable[[np.ndarray], float], x0, step: float, min_step: float,
                      bounds: tuple[float, float] | None = None,
                      stop: Callable[[], bool] | None = None) -> tuple[np.ndarray, float, float]:
    """Maximise ``f`` from ``x0``: in turn for each coordinate try ``+step`` then ``-step`` (clipped to
    ``bounds``; a move the clip cancels is skipped) and take the first that raises f; after a pass with
    no gain halve ``step``; end below ``min_step`` or when ``stop()`` is true. Returns (x, f(x), f(x0))."""
    x = np.array(x0, dtype=np.float64)
    best = f0 = float(f(x))
    while step >= min_step and not (stop is not None and stop()):
        improved = False
        for i in range(len(x)):
            for sign in (1.0, -1.0):
                trial = x.copy()
                trial[i] = x[i] + sign * step
                if bounds is not None:
                    trial[i] = float(np.clip(trial[i], bounds[0], bounds[1]))
                if trial[i] == x[i]:
                    continue
                F = float(f(trial))
                if F > best + 1e-9:
                    x, best, improved = trial, F, True
                    break
        if not improved:
            step /= 2
    return x, best, f0


__all__ = ["coordinate_ascent"]
