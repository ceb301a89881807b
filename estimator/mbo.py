"""Manifold Boltzmann optimisation (section 3.3 of the paper, section 3 of the spec) for one sub-vector.

Pure algorithm over callables, no GL and no I/O:

- ``objective(Ys) -> F``: the silhouette objective (to maximise) of sub-vector values ``Ys`` (m, D_s),
  the other sub-vector held fixed by the caller;
- ``f(X) -> Ys``: latent (m, q) to data (m, D_s) (GPDM mean, eq. 6);
- ``g(ys) -> x``: data (D_s,) to latent (q,) (the OLS back-mapping, eq. 8);
- ``X_train`` (N, q): the training latents in time order (one closed cycle: indices wrap around).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator import resampling


@dataclass(frozen=True)
class MBOParams:
    """Free parameters the paper does not fix.

    Defaults chosen by a sweep at 149 evaluations per frame, over walk-loop and jog-loop at 30 fps
    with 3 seeds each (mean error over the 6 runs): these defaults 33.1 mm; T0 = 0.5: 35.2;
    12 x 4 rounds: 35.8; T0 = 8: 37.4; 24 x 2 rounds: 38.7; p_L = 2: 41.5; n_ls = 1 with 32
    fine-tuning samples: 46.7; cooling 0.8: 47.8; p_L = 0.5: 52.7; no fine-tuning: 91.5.
    """

    n_ls: int = 3  # interior points per linear-search segment (4 segments)
    n_lns: int = 16  # Boltzmann samples per round
    rounds: int = 3  # r~, Boltzmann rounds
    p_L: float = 1.0  # step-length factor (eq. 17)
    T0: float = 2.0  # initial Boltzmann temperature, in units of F (F in [-100, 0])
    cooling: float = 0.5  # T_A <- cooling * T_A after each round
    min_step_frac: float = 0.25  # lower bound of L as a fraction of the median training step
    cyclic: bool = True  # the training sequence is one closed cycle (wrap-around search)

    def evaluations_per_call(self) -> int:
        return (5 + 4 * self.n_ls + 1) + self.n_lns * self.rounds + 1


def linear_search_points(X_train: np.ndarray, i_star: int, n_ls: int, cyclic: bool = True,
                         lengths=None) -> np.ndarray:
    """S_L: the knots B2, B1, i*, F1, F2 and ``n_ls`` evenly spaced interior points on each of the 4
    segments between them, (5 + 4 n_ls, q).

    The knots stay inside the training sequence that holds i* (``lengths``: frames per sequence, in
    order; default one sequence); they wrap around it when it is a closed cycle (``cyclic``) and
    stop at its ends otherwise.
    """
    lengths = [len(X_train)] if lengths is None else [int(n) for n in lengths]
    if not lengths or sum(lengths) != len(X_train) or min(lengths) < 1 or not 0 <= i_star < len(X_train):
        raise ValueError(f"lengths: expected positive sequence lengths summing to {len(X_train)} training "
                         f"latents (and 0 <= i_star < that), got {lengths} and i_star {i_star}")
    start = 0
    for n in lengths:  # the sequence that holds i*
        if i_star < start + n:
            break
        start += n
    offs = (i_star - start) + np.arange(-2, 3)
    idx = start + (offs % n if cyclic and n >= 3 else np.clip(offs, 0, n - 1))  # the GPDM closes n >= 3 only
    knots = X_train[idx]
    s = (np.arange(1, n_ls + 1) / (n_ls + 1))[:, None]
    inner = [knots[k] + s * (knots[k + 1] - knots[k]) for k in range(4)]
    return np.concatenate([knots] + inner, axis=0)


def _perturb(centres: np.ndarray, L: float, rng: np.random.Generator) -> np.ndarray:
    """x + eta L v/|v|, eta ~ U(-1, 1), v ~ U(-1, 1)^q (eq. 18)."""
    m, q = centres.shape
    v = rng.uniform(-1, 1, (m, q))
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    eta = rng.uniform(-1, 1, (m, 1))
    return centres + eta * L * v


def mbo_search(objective, f, g, X_train: np.ndarray, y_prev: np.ndarray, params: MBOParams,
               rng: np.random.Generator, F_prev: float | None = None, lengths=None,
               cyclic: bool | None = None, x_prev=None, i_star: int | None = None) -> tuple[np.ndarray, float, int]:
    """One sub-vector update. Returns (best sub-vector (D_s,), its F, objective evaluations used).

    The result is never worse than ``y_prev`` (eq. 22). ``F_prev``, when known, saves one evaluation.
    ``lengths`` (frames per training sequence) and ``cyclic`` (each sequence a closed cycle; default
    ``params.cyclic``) tell the linear search where the ring wraps or ends. ``x_prev``, when given, is
    the latent point of the previous frame instead of ``g(y_prev)`` (a relative root: the latent of the
    last step, while ``y_prev`` is the place it led to and ``f`` maps a latent step to the next place).
    ``i_star``, when given, is the training index the linear search is centred on instead of eq. 15's
    nearest latent to ``x_prev``.
    """
    evals = 0
    x_prev = np.asarray(g(y_prev) if x_prev is None else x_prev, dtype=np.float64).reshape(-1)
    if i_star is None:
        i_star = int(np.argmin(np.linalg.norm(X_train - x_prev, axis=1)))  # eq. 15
    S_L = linear_search_points(X_train, i_star, params.n_ls, params.cyclic if cyclic is None else cyclic, lengths)
    S_LE = np.vstack([S_L, x_prev])
    F_LE = np.asarray(objective(f(S_LE)), dtype=np.float64)
    evals += len(S_LE)
    k = int(np.argmax(F_LE))
    x_s, F_s = S_LE[k], F_LE[k]
    # eq. 17: step length from the linear search
    if k != len(S_LE) - 1:
        L = params.p_L * np.linalg.norm(x_s - x_prev)
    else:
        L = params.p_L * np.linalg.norm(x_s - S_L[int(np.argmax(F_LE[:-1]))])
    steps = np.linalg.norm(np.diff(X_train, axis=0), axis=1)
    L = max(L, params.min_step_frac * float(np.median(steps)) if len(steps) else 0.0)
    best_pts, best_F = [x_s], [F_s]
    T = params.T0
    centres = np.repeat(x_s[None], params.n_lns, axis=0)
    for _ in range(params.rounds):
        pts = _perturb(centres, L, rng)
        Fp = np.asarray(objective(f(pts)), dtype=np.float64)
        evals += len(pts)
        j = int(np.argmax(Fp))
        best_pts.append(pts[j])
        best_F.append(Fp[j])
        W = resampling.normalise_log_weights(Fp / T)  # eqs. 19-20
        centres = pts[resampling.systematic(W, rng, params.n_lns)]  # eq. 21
        T *= params.cooling
    if F_prev is None:
        F_prev = float(np.asarray(objective(np.asarray(y_prev)[None]))[0])
        evals += 1
    j = int(np.argmax(best_F))
    if best_F[j] > F_prev:
        return np.asarray(f(best_pts[j][None]))[0], float(best_F[j]), evals
    return np.asarray(y_prev, dtype=np.float64).copy(), float(F_prev), evals
