"""Incremental back-mapping g: data -> latent (spec 2.2, eqs. 7-14, Algorithm 1 "OLSLMO").

RBF model ``X ~ Phi W_D`` with ``Phi_ij = exp(b |y_i - c_j|^2)``, ``b = -1 / (2 width^2)`` (width in the
units of y), centres c_j chosen among the training rows of Y by multi-output orthogonal least
squares (Chen, Cowan & Grant 1991): at step k every remaining candidate column is Gram-Schmidt
orthogonalised against the chosen ones (w), and the candidate with the largest summed error-reduction
ratio ``V = sum_v (w^T x_v)^2 / (w^T w * x_v^T x_v)`` (= the spec's ``w^T w g_v^2 / x_v^T x_v``) is
taken. Selection stops at the smallest N_k with ``|X - Phi W_D|^2 / (N q) < epsilon``; W_D is then
solved by least squares on the chosen columns. No bias term, as in the paper.

Implementation: the orthogonalised candidates are never stored. With an orthonormal basis Q of the
chosen columns, the candidate residual norms and their projections on X are downdated per step
(``w_k^T P_(k-1) = w_k^T Phi`` because w_k is orthogonal to the earlier basis), so a step costs one
N x N mat-vec; the new basis vector is re-orthogonalised twice (CGS2) for stability.
"""
from __future__ import annotations

import numpy as np

from estimator import kernels as kr


def median_distance(Y: np.ndarray, max_rows: int = 2000, seed: int = 0) -> float:
    """Median pairwise Euclidean distance between rows of Y (a random subset above ``max_rows``)."""
    Y = np.asarray(Y, dtype=np.float64)
    if len(Y) > max_rows:
        Y = Y[np.random.default_rng(seed).choice(len(Y), max_rows, replace=False)]
    D2 = kr.sqdist(Y)
    iu = np.triu_indices(len(Y), 1)
    return float(np.sqrt(np.median(D2[iu]))) if len(iu[0]) else 1.0


class OLSBackMap:
    """g(y) = W_D^T Phi(y)^T by OLS forward selection of RBF centres among the training rows.

    ``epsilon``: stop threshold on the training mean squared error (latent units^2); None (default)
    means ``rel_epsilon`` times the mean per-dimension variance of X.
    ``width``: Gaussian width in y units; None (default) means ``width_scale`` times the median
    pairwise distance of the training Y. ``max_centres`` caps N_k (default N).

    Learned attributes: ``centres_`` (N_k, D), ``centre_index_`` (N_k,) rows of the training Y,
    ``W_D_`` (N_k, q), ``width_``, ``b_`` (= -1/(2 width^2)), ``epsilon_``, ``mse_`` (training residual),
    ``mse_path_`` (training MSE after each added centre), ``converged_`` (mse_ < epsilon_).
    """

    def __init__(self, epsilon: float | None = None, width: float | None = None, rel_epsilon: float = 1e-3,
                 width_scale: float = 1.0, max_centres: int | None = None):
        self.epsilon, self.width, self.rel_epsilon, self.width_scale = epsilon, width, rel_epsilon, width_scale
        self.max_centres = max_centres

    def fit(self, Y, X) -> "OLSBackMap":
        """Learn g from training data Y (N, D) to their latent points X (N, q)."""
        Y = np.asarray(Y, dtype=np.float64)
        X = np.asarray(X, dtype=np.float64)
        if Y.ndim != 2 or X.ndim != 2 or len(Y) != len(X) or len(Y) < 1:
            raise ValueError(f"OLSBackMap.fit: expected Y (N, D) and X (N, q) with the same N, "
                             f"got {Y.shape}, {X.shape}")
        if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(X))):
            raise ValueError("OLSBackMap.fit: Y and X must be finite")
        N, q = X.shape
        self.width_ = float(self.width) if self.width is not None else self.width_scale * median_distance(Y)
        if not self.width_ > 0:
            raise ValueError(f"OLSBackMap: width must be > 0, got {self.width_}")
        self.b_ = -0.5 / self.width_ ** 2
        self.epsilon_ = float(self.epsilon) if self.epsilon is not None else \
            float(self.rel_epsilon * np.mean(np.var(X, axis=0)))
        if not self.epsilon_ > 0:
            raise ValueError(f"OLSBackMap: epsilon must be > 0, got {self.epsilon_}")
        kmax = N if self.max_centres is None else max(1, min(N, int(self.max_centres)))

        Phi = np.exp(self.b_ * kr.sqdist(Y))  # (N, N) candidates Phi'
        xx = np.einsum("nv,nv->v", X, X)  # x_v^T x_v
        xx_safe = np.where(xx > 0, xx, 1.0)
        norms = np.einsum("ns,ns->s", Phi, Phi)  # residual squared norms of the candidates
        norms0 = norms.copy()
        proj = Phi.T @ X  # (N, q) residual candidates' inner products with X
        Q = np.zeros((N, kmax))
        chosen: list[int] = []
        avail = np.ones(N, dtype=bool)
        err = float(xx.sum())
        path = []
        for k in range(kmax):
            ok = avail & (norms > 1e-12 * norms0)
            if not ok.any():
                break
            V = np.where(ok, np.sum(proj ** 2 / xx_safe, axis=1) / np.where(ok, norms, 1.0), -np.inf)
            s = int(np.argmax(V))
            w = Phi[:, s].copy()
            for _ in range(2):  # CGS2
                w -= Q[:, :k] @ (Q[:, :k].T @ w)
            nw = np.linalg.norm(w)
            if nw <= 0:
                avail[s] = False
                continue
            u = w / nw
            Q[:, k] = u
            chosen.append(s)
            avail[s] = False
            uPhi = u @ Phi  # = u^T P_(k-1)
            uX = u @ X
            norms = norms - uPhi ** 2
            proj = proj - np.outer(uPhi, uX)
            err -= float(uX @ uX)
            path.append(max(err, 0.0) / (N * q))
            if path[-1] < self.epsilon_:
                break
        idx = np.array(chosen, dtype=int)
        self.centre_index_ = idx
        self.centres_ = Y[idx].copy()
        self.W_D_ = np.linalg.lstsq(Phi[:, idx], X, rcond=None)[0]
        resid = X - Phi[:, idx] @ self.W_D_
        self.mse_ = float(np.sum(resid ** 2) / (N * q))
        self.mse_path_ = np.array(path)
        self.converged_ = bool(self.mse_ < self.epsilon_)
        self.n_train_ = N
        return self

    @property
    def n_centres_(self) -> int:
        return len(self.centre_index_)

    def design(self, Y) -> np.ndarray:
        """Phi(Y) (m, N_k) against the chosen centres."""
        Y = np.atleast_2d(np.asarray(Y, dtype=np.float64))
        if Y.shape[1] != self.centres_.shape[1]:
            raise ValueError(f"OLSBackMap: inputs must have {self.centres_.shape[1]} columns, got shape {Y.shape}")
        return np.exp(self.b_ * kr.sqdist(Y, self.centres_))

    def transform(self, Y) -> np.ndarray:
        """g(y) (eq. 8): latent points (m, q) of data rows Y (m, D); a single (D,) row gives (q,)."""
        if not hasattr(self, "W_D_"):
            raise RuntimeError("OLSBackMap: call fit() (or load a fitted model) first")
        single = np.ndim(Y) == 1
        out = self.design(Y) @ self.W_D_
        return out[0] if single else out

    # --- plain-array state for save/load ----------------------------------------------------------
    def get_state(self) -> tuple[dict, dict]:
        meta = {"epsilon": self.epsilon, "width": self.width, "rel_epsilon": self.rel_epsilon,
                "width_scale": self.width_scale, "max_centres": self.max_centres, "width_": self.width_,
                "epsilon_": self.epsilon_, "mse_": self.mse_, "n_train": self.n_train_}
        arrays = {"centres": self.centres_, "centre_index": self.centre_index_, "W_D": self.W_D_,
                  "mse_path": self.mse_path_}
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict, arrays: dict) -> "OLSBackMap":
        m = cls(meta["epsilon"], meta["width"], meta["rel_epsilon"], meta["width_scale"], meta["max_centres"])
        m.width_, m.epsilon_, m.mse_ = float(meta["width_"]), float(meta["epsilon_"]), float(meta["mse_"])
        m.b_ = -0.5 / m.width_ ** 2
        m.n_train_ = int(meta["n_train"])
        m.centres_ = np.asarray(arrays["centres"], np.float64)
        m.centre_index_ = np.asarray(arrays["centre_index"], int)
        m.W_D_ = np.asarray(arrays["W_D"], np.float64)
        m.mse_path_ = np.asarray(arrays["mse_path"], np.float64)
        m.converged_ = bool(m.mse_ < m.epsilon_)
        if m.W_D_.shape[0] != m.centres_.shape[0]:
            raise ValueError(f"OLSBackMap state: W_D {m.W_D_.shape} does not match centres {m.centres_.shape}")
        return m
