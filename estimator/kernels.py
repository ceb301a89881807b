"""Pure kernel math for the GPDM (spec 2.1) and the OLS back-mapping (spec 2.2). No I/O.

All arrays are float64. ``sqdist(A, B)`` is the (n, m) matrix of squared Euclidean distances.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def sqdist(A: np.ndarray, B: np.ndarray | None = None) -> np.ndarray:
    """Squared Euclidean distances (n, m) between the rows of A (n, d) and B (m, d); >= 0."""
    if B is None:
        s = np.einsum("ij,ij->i", A, A)
        D = s[:, None] + s[None, :] - 2.0 * (A @ A.T)
        np.fill_diagonal(D, 0.0)
    else:
        D = np.einsum("ij,ij->i", A, A)[:, None] + np.einsum("ij,ij->i", B, B)[None, :] - 2.0 * (A @ B.T)
    return np.maximum(D, 0.0)


def rbf(A: np.ndarray, B: np.ndarray | None, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """``exp(-gamma/2 |a - b|^2)`` (n, m) and the squared distances it used."""
    D2 = sqdist(A, B)
    return np.exp(-0.5 * gamma * D2), D2


def k_y(A: np.ndarray, B: np.ndarray | None, beta: np.ndarray) -> np.ndarray:
    """Observation kernel ``exp(-b1/2 |x-x'|^2) (+ 1/b2 on the diagonal when B is None)``, beta = (b1, b2)."""
    K, _ = rbf(A, B, beta[0])
    if B is None:
        K[np.diag_indices_from(K)] += 1.0 / beta[1]
    return K


def k_x(A: np.ndarray, B: np.ndarray | None, alpha: np.ndarray) -> np.ndarray:
    """Dynamics kernel ``a1 exp(-a2/2 |x-x'|^2) + a3 x.x' (+ 1/a4 on the diagonal when B is None)``."""
    E, _ = rbf(A, B, alpha[1])
    K = alpha[0] * E + alpha[2] * (A @ (A if B is None else B).T)
    if B is None:
        K[np.diag_indices_from(K)] += 1.0 / alpha[3]
    return K


def cholesky(K: np.ndarray, max_tries: int = 8) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of a symmetric PSD matrix, adding jitter (x10 per try, from 1e-10 of the
    mean diagonal) until it factors. Returns (L, jitter added). Raises ``np.linalg.LinAlgError``."""
    jitter = 0.0
    scale = float(np.mean(np.diag(K))) if K.size else 1.0
    for i in range(max_tries + 1):
        try:
            Kj = K if jitter == 0.0 else K + jitter * np.eye(K.shape[0])
            return sla.cholesky(Kj, lower=True, check_finite=False), jitter
        except (np.linalg.LinAlgError, sla.LinAlgError):
            jitter = scale * 1e-10 * 10.0 ** i
    raise np.linalg.LinAlgError(f"kernel matrix not positive definite even with jitter {jitter:g}")


def chol_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    return sla.cho_solve((L, True), B, check_finite=False)


def chol_logdet(L: np.ndarray) -> float:
    return 2.0 * float(np.sum(np.log(np.diag(L))))


def chol_inverse(L: np.ndarray) -> np.ndarray:
    """K^-1 from its lower Cholesky factor (symmetric)."""
    C, info = sla.lapack.dpotri(L, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dpotri failed (info={info})")
    C = np.tril(C)
    return C + np.tril(C, -1).T


def rbf_grad_points(M: np.ndarray, X: np.ndarray, gamma: float) -> np.ndarray:
    """d/dX of ``sum_ij G_ij exp(-gamma/2 |x_i - x_j|^2)`` for symmetric G, given ``M = G * exp(...)``:
    ``-2 gamma (diag(M 1) X - M X)``."""
    return -2.0 * gamma * (M.sum(axis=1)[:, None] * X - M @ X)
