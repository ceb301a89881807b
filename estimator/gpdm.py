"""Gaussian process dynamical model (Wang, Fleet & Hertzmann, PAMI 2008): spec section 2.1, eqs. 2-6.

``GPDM(q=3, balanced=True).fit(sequences)`` learns a latent trajectory X (N x q) for one or more
training sequences (N_i x D) by minimising the negative log posterior

    L = D/2 ln|K_Y| + 1/2 tr(K_Y^-1 Y W^2 Y^T) - N ln|W| + lam * (q/2 ln|K_X| + 1/2 tr(K_X^-1 X_out X_out^T))
        + 1/2 sum_s |x_first(s)|^2 + sum ln alpha_i + sum ln beta_i + sum w_m^2 / (2 kappa^2)

with analytic gradients, over X, log alpha, log beta and log w (positivity by log parameters; the
objective is the spec's, not re-derived for the log change of variables). ``lam = D/q`` for the
balanced GPDM (default), 1 for the plain one. Y is centred. The dynamics pairs (x_t -> x_t+1) never
cross from the end of one sequence to the start of the next; each sequence's first latent point gets
the N(0, I) prior.

Readings: kappa = 1e3 (Wang et al.; the paper prints 1e-3), spec 2.1.

Cost O(N^3) a step: 100 frames 1 s, 400 13 s, 500 25 s, 600 42 s, 1,000 98-113 s (300 iterations, one
BLAS thread, 2 shared cores). Above ``SPARSE_ABOVE`` (500) frames use the inducing-point GPDM of
:mod:`estimator.sparse_gpdm` (same interface): its ``make_gpdm(n_frames, **kw)`` picks the kind and
``gpdm_from_state(meta, arrays)`` loads either (``meta["kind"]``; states saved without one are exact).

BLAS threads: every fit runs under ``blas_limit()`` (threadpoolctl, ``FIT_THREADS`` = 1 thread). On the
2-core machine with the other core busy (a busy loop plus other jobs) one thread against two took 17 s
against 252 s (exact, 400 frames) and 74 s against 240 s (sparse, 1,000 frames, M = 200): with two
threads each small BLAS call waits on a thread that has no core.
"""
from __future__ import annotations

import contextlib

import numpy as np
import scipy.optimize as so
from tqdm.auto import tqdm

from estimator import kernels as kr

N_BETA, N_ALPHA = 2, 4
FIT_THREADS = 1  # BLAS threads while fitting (see the docstring: measured on 2 cores, one of them busy)


def blas_limit(limit: int | None = None):
    """Context limiting the BLAS thread pools to ``limit`` (default FIT_THREADS) threads."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return contextlib.nullcontext()
    return threadpool_limits(limits=FIT_THREADS if limit is None else int(limit), user_api="blas")


def _as_sequences(sequences) -> list[np.ndarray]:
    if isinstance(sequences, np.ndarray):
        sequences = [sequences]
    seqs = []
    for i, s in enumerate(sequences):
        a = np.asarray(s, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] < 1:
            raise ValueError(f"GPDM.fit: sequence {i}: expected a 2-d (N_i, D) array, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"GPDM.fit: sequence {i}: contains non-finite values")
        seqs.append(a)
    if not seqs:
        raise ValueError("GPDM.fit: expected at least one (N_i, D) sequence, got none")
    D = seqs[0].shape[1]
    for i, a in enumerate(seqs):
        if a.shape[1] != D:
            raise ValueError(f"GPDM.fit: sequence {i} has {a.shape[1]} columns, sequence 0 has {D}")
    return seqs


def dynamics_indices(lengths, cyclic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row indices (into the stacked sequences) of the dynamics inputs x_t, outputs x_t+1 and each
    sequence's first frame. No pair links one sequence's end to the next one's start; with ``cyclic``
    each sequence (of >= 3 frames) is one closed cycle: its last frame also steps to its own first."""
    lengths = [int(n) for n in lengths]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)
    ins, outs = [], []
    for s, n in zip(starts, lengths):
        ins.append(np.arange(s, s + n - 1))
        outs.append(np.arange(s + 1, s + n))
        if cyclic and n >= 3:
            ins.append(np.array([s + n - 1]))
            outs.append(np.array([s]))
    ins = np.concatenate(ins) if ins else np.zeros(0, int)
    outs = np.concatenate(outs) if outs else np.zeros(0, int)
    return ins.astype(int), outs.astype(int), starts


def objective(X, log_beta, log_alpha, log_w, Y, lengths, lam: float, kappa: float = 1e3, cyclic: bool = False):
    """Negative log posterior of the spec and its gradients.

    X (N, q) latent points, Y (N, D) centred data, lengths of the stacked sequences, ``lam`` the weight
    of the dynamics term (D/q: balanced), ``cyclic`` closes each sequence into a cycle (see
    :func:`dynamics_indices`). Returns ``(L, dX, dlog_beta, dlog_alpha, dlog_w)``.
    """
    X = np.asarray(X, dtype=np.float64)
    N, q = X.shape
    D = Y.shape[1]
    beta, alpha, w = np.exp(log_beta), np.exp(log_alpha), np.exp(log_w)
    dX = np.zeros_like(X)

    # --- observation term: p(Y | X, beta, W) and p(W) ---
    Kse, D2 = kr.rbf(X, None, beta[0])
    Ky = Kse.copy()
    Ky[np.diag_indices(N)] += 1.0 / beta[1]
    Ly, _ = kr.cholesky(Ky)
    Kyi = kr.chol_inverse(Ly)
    YW = Y * w
    KiYW = Kyi @ YW
    quad_m = np.einsum("nd,nd->d", YW, KiYW)  # w_m^2 y_m^T K^-1 y_m
    L = 0.5 * D * kr.chol_logdet(Ly) + 0.5 * quad_m.sum() - N * log_w.sum() + np.sum(w ** 2) / (2 * kappa ** 2)
    G = 0.5 * (D * Kyi - KiYW @ KiYW.T)
    M = G * Kse
    dX += kr.rbf_grad_points(M, X, beta[0])
    dlb = np.array([beta[0] * np.sum(M * (-0.5 * D2)), -np.trace(G) / beta[1]]) + 1.0
    dlw = quad_m - N + w ** 2 / kappa ** 2

    # --- dynamics term: p(X | alpha), weighted by lam ---
    ins, outs, firsts = dynamics_indices(lengths, cyclic)
    dla = np.ones(N_ALPHA)
    if len(ins):
        Xi, Xo = X[ins], X[outs]
        E, D2x = kr.rbf(Xi, None, alpha[1])
        Lin = Xi @ Xi.T
        Kx = alpha[0] * E + alpha[2] * Lin
        Kx[np.diag_indices_from(Kx)] += 1.0 / alpha[3]
        Lx, _ = kr.cholesky(Kx)
        Kxi = kr.chol_inverse(Lx)
        KiXo = Kxi @ Xo
        L += lam * (0.5 * q * kr.chol_logdet(Lx) + 0.5 * np.sum(Xo * KiXo))
        Gx = lam * 0.5 * (q * Kxi - KiXo @ KiXo.T)
        Me = Gx * E
        dXi = alpha[0] * kr.rbf_grad_points(Me, Xi, alpha[1]) + 2.0 * alpha[2] * (Gx @ Xi)
        np.add.at(dX, ins, dXi)
        np.add.at(dX, outs, lam * KiXo)
        dla += np.array([alpha[0] * np.sum(Me), alpha[0] * alpha[1] * np.sum(Me * (-0.5 * D2x)),
                         alpha[2] * np.sum(Gx * Lin), -np.trace(Gx) / alpha[3]])

    # --- priors: x_first ~ N(0, I), p(alpha) ~ prod 1/alpha_i, p(beta) ~ prod 1/beta_i ---
    Xf = X[firsts]
    L += 0.5 * np.sum(Xf ** 2) + log_alpha.sum() + log_beta.sum()
    np.add.at(dX, firsts, Xf)
    return float(L), dX, dlb, dla, dlw


class GPDM:
    """GPDM with q latent dimensions, fitted by L-BFGS-B from a PCA start (float64).

    Parameters: ``q`` latent dimension; ``balanced`` weights the dynamics term by D/q (default; without
    it the dynamics barely shape X when D >> q); ``kappa`` the width of the prior on W; ``max_iter``
    L-BFGS-B iterations (300: 1000 changed no ring measure on real walks, at 3x the time); ``seed``
    seeds a 1e-4 jitter of the PCA start;
    ``verbose`` shows a tqdm bar; ``cyclic`` treats each training sequence as one closed cycle (the
    dynamics also step from its last frame to its first; use it for windows of whole gait cycles: it
    closes the latent ring, which a plain GPDM leaves open by the cycle-to-cycle variation);
    ``noise_floor`` bounds both noise variances 1/beta2, 1/alpha4 from below (scaled-data units; the
    default 1e-8 is effectively free: floors of 1e-3 and 1e-2 closed fewer real-walk rings, 7/10 and 1/10
    against 9/10). The start: X by PCA of the data at one common scale (the caller's feature scaling is
    kept), beta = (1, 100), alpha = (1, 1, 1, 1000), w = 1 / RMS of the data.

    Learned attributes: ``X_`` (N, q), ``beta_`` (2,), ``alpha_`` (4,), ``w_`` (D,), ``mean_`` (D,),
    ``Y_`` (N, D) centred training data, ``lengths_`` per-sequence frame counts, ``n_iter_``,
    ``objective_`` (final L).
    """

    kind = "exact"

    def __init__(self, q: int = 3, balanced: bool = True, kappa: float = 1e3, max_iter: int = 300,
                 seed: int = 0, verbose: bool = False, cyclic: bool = False, noise_floor: float = 1e-8):
        self.cyclic, self.noise_floor = bool(cyclic), float(noise_floor)
        self.q, self.balanced, self.kappa, self.max_iter = int(q), bool(balanced), float(kappa), int(max_iter)
        self.seed, self.verbose = int(seed), bool(verbose)

    # ---------------------------------------------------------------------------------------------
    @property
    def lam(self) -> float:
        return self.Y_.shape[1] / self.q if self.balanced else 1.0

    def _pca_start(self, Yc: np.ndarray, w0: np.ndarray) -> np.ndarray:
        Z = Yc * w0
        U, S, _ = np.linalg.svd(Z, full_matrices=False)
        X = U[:, : self.q] * S[: self.q]
        if X.shape[1] < self.q:
            X = np.hstack([X, np.zeros((X.shape[0], self.q - X.shape[1]))])
        s0 = X[:, 0].std()
        X = X / (s0 if s0 > 0 else 1.0)  # first principal coordinate at unit std
        rng = np.random.default_rng(self.seed)
        return X + 1e-4 * rng.standard_normal(X.shape)

    def _prepare(self, sequences) -> tuple[np.ndarray, np.ndarray]:
        """Set ``mean_``, ``Y_`` (centred) and ``lengths_`` from the training sequences; return the start
        ``(w0, X0)``: one common scale (the caller's feature scaling is respected) and the PCA of the
        scaled data."""
        seqs = _as_sequences(sequences)
        Y = np.vstack(seqs)
        if len(Y) < 3:
            raise ValueError(f"GPDM.fit: need at least 3 frames in all, got {len(Y)}")
        self.mean_ = Y.mean(axis=0)
        self.Y_ = Y - self.mean_
        self.lengths_ = np.array([len(s) for s in seqs], dtype=int)
        rms = float(np.sqrt(np.mean(self.Y_ ** 2)))
        w0 = np.full(Y.shape[1], 1.0 / rms if rms > 0 else 1.0)
        return w0, self._pca_start(self.Y_, w0)

    def _minimize(self, fun, theta0, bounds, desc: str):
        """L-BFGS-B on ``fun(theta) -> (L, grad)`` for ``max_iter`` iterations, under the BLAS thread limit,
        with a tqdm bar when ``verbose``."""
        bar = tqdm(total=self.max_iter, desc=desc, disable=not self.verbose, leave=False)
        try:
            with blas_limit():
                return so.minimize(fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds,
                                   callback=lambda *_: bar.update(1),
                                   options={"maxiter": self.max_iter, "maxfun": 2 * self.max_iter + 20})
        finally:
            bar.close()

    def fit(self, sequences) -> "GPDM":
        """Fit to one (N, D) array or a list of (N_i, D) arrays (frames in time order)."""
        w0, X0 = self._prepare(sequences)
        N, D = self.Y_.shape
        q = self.q
        theta0 = np.concatenate([X0.ravel(), np.log([1.0, 100.0]), np.log([1.0, 1.0, 1.0, 1e3]), np.log(w0)])
        nX = N * q
        big = np.inf
        hi_noise = np.log(1.0 / self.noise_floor)  # noise precisions beta2, alpha4 at most 1/noise_floor
        kb = [(np.log(1e-4), np.log(1e8))] * (N_BETA + N_ALPHA)
        kb[1] = kb[N_BETA + 3] = (np.log(1e-4), hi_noise)
        bounds = [(-big, big)] * nX + kb + [(np.log(1e-8), np.log(1e8))] * D
        lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
        theta0 = np.clip(theta0, lo, hi)
        lam = D / q if self.balanced else 1.0
        Yc, lengths, kappa, cyclic = self.Y_, self.lengths_, self.kappa, self.cyclic

        def fun(theta):
            X = theta[:nX].reshape(N, q)
            lb = theta[nX:nX + N_BETA]
            la = theta[nX + N_BETA:nX + N_BETA + N_ALPHA]
            lw = theta[nX + N_BETA + N_ALPHA:]
            L, dX, dlb, dla, dlw = objective(X, lb, la, lw, Yc, lengths, lam, kappa, cyclic)
            return L, np.concatenate([dX.ravel(), dlb, dla, dlw])

        res = self._minimize(fun, theta0, bounds, f"GPDM N={N} D={D}")
        th = res.x
        self.X_ = th[:nX].reshape(N, q).copy()
        self.beta_ = np.exp(th[nX:nX + N_BETA])
        self.alpha_ = np.exp(th[nX + N_BETA:nX + N_BETA + N_ALPHA])
        self.w_ = np.exp(th[nX + N_BETA + N_ALPHA:])
        self.n_iter_ = int(res.nit)
        self.objective_ = float(res.fun)
        self._cache()
        return self

    def _cache(self) -> None:
        Ky = kr.k_y(self.X_, None, self.beta_)
        self._Ly, _ = kr.cholesky(Ky)
        self._KiY = kr.chol_solve(self._Ly, self.Y_)
        ins, outs, _ = dynamics_indices(self.lengths_, self.cyclic)
        self._dyn_in, self._dyn_out = self.X_[ins], self.X_[outs]
        if len(ins):
            self._Lx, _ = kr.cholesky(kr.k_x(self._dyn_in, None, self.alpha_))
            self._KiXo = kr.chol_solve(self._Lx, self._dyn_out)

    def _check(self):
        if not hasattr(self, "X_"):
            raise RuntimeError("GPDM: call fit() (or load a fitted model) first")

    def _as_latent(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if x.shape[1] != self.q:
            raise ValueError(f"GPDM: latent points must have {self.q} columns, got shape {x.shape}")
        return x, single

    # ---------------------------------------------------------------------------------------------
    def predict(self, x, return_var: bool = True):
        """Eq. 6: ``f(x*) = mu_Y + Y^T K_Y^-1 k_Y(X, x*)``. x (m, q) or (q,).

        Returns mean (m, D) and, with ``return_var``, the predictive variance (m, D) in data units^2:
        ``(k(x*,x*) + 1/beta2 - k^T K_Y^-1 k) / w_m^2``.
        """
        self._check()
        x, single = self._as_latent(x)
        Ks, _ = kr.rbf(x, self.X_, self.beta_[0])
        mean = self.mean_ + Ks @ self._KiY
        if not return_var:
            return mean[0] if single else mean
        V = kr.chol_solve(self._Ly, Ks.T)
        s2 = np.maximum(1.0 + 1.0 / self.beta_[1] - np.einsum("mn,nm->m", Ks, V), 1.0 / self.beta_[1])
        var = s2[:, None] / self.w_[None, :] ** 2
        return (mean[0], var[0]) if single else (mean, var)

    def predict_dynamics(self, x, return_var: bool = False):
        """Mean latent step ``x_t -> x_t+1 = X_out^T K_X^-1 k_X(X_in, x_t)``; x (m, q) or (q,).
        With ``return_var`` also the isotropic variance (m,) of the next point."""
        self._check()
        x, single = self._as_latent(x)
        if len(self._dyn_in) == 0:
            raise RuntimeError("GPDM: no dynamics pairs (every training sequence has one frame)")
        kxs = kr.k_x(x, self._dyn_in, self.alpha_)
        mean = kxs @ self._KiXo
        if not return_var:
            return mean[0] if single else mean
        V = kr.chol_solve(self._Lx, kxs.T)
        prior = self.alpha_[0] + self.alpha_[2] * np.einsum("ij,ij->i", x, x) + 1.0 / self.alpha_[3]
        var = np.maximum(prior - np.einsum("mn,nm->m", kxs, V), 1.0 / self.alpha_[3])
        return (mean[0], var[0]) if single else (mean, var)

    def simulate(self, x0, steps: int) -> np.ndarray:
        """Mean-prediction rollout of the latent dynamics: (steps + 1, q), first row x0."""
        out = [np.asarray(x0, dtype=np.float64)]
        for _ in range(int(steps)):
            out.append(self.predict_dynamics(out[-1]))
        return np.array(out)

    # --- plain-array state for save/load (no pickle) ----------------------------------------------
    def get_state(self) -> tuple[dict, dict]:
        """(JSON-able settings, arrays) describing the fitted model."""
        self._check()
        meta = {"kind": self.kind, "q": self.q, "balanced": self.balanced, "kappa": self.kappa,
                "max_iter": self.max_iter, "seed": self.seed, "cyclic": self.cyclic, "noise_floor": self.noise_floor,
                "n_iter": self.n_iter_, "objective": self.objective_}
        arrays = {"X": self.X_, "beta": self.beta_, "alpha": self.alpha_, "w": self.w_, "mean": self.mean_,
                  "Y": self.Y_, "lengths": self.lengths_}
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict, arrays: dict) -> "GPDM":
        """Rebuild from :meth:`get_state` (a state of the other kind: use
        :func:`estimator.sparse_gpdm.gpdm_from_state`, which loads either)."""
        kind = meta.get("kind", "exact")
        if kind != cls.kind:
            raise ValueError(f"{cls.__name__} state: kind {kind!r}, expected {cls.kind!r}")
        m = cls(q=meta["q"], balanced=meta["balanced"], kappa=meta["kappa"], max_iter=meta["max_iter"],
                seed=meta["seed"], cyclic=meta.get("cyclic", False),
                noise_floor=meta.get("noise_floor", 1e-8))
        m._load_arrays(meta, arrays)
        m._cache()
        return m

    def _load_arrays(self, meta: dict, arrays: dict) -> None:
        m = self
        m.X_, m.beta_, m.alpha_, m.w_ = (np.asarray(arrays[k], dtype=np.float64) for k in ("X", "beta", "alpha", "w"))
        m.mean_, m.Y_ = np.asarray(arrays["mean"], np.float64), np.asarray(arrays["Y"], np.float64)
        m.lengths_ = np.asarray(arrays["lengths"], dtype=int)
        m.n_iter_, m.objective_ = int(meta["n_iter"]), float(meta["objective"])
        if m.X_.shape != (m.Y_.shape[0], m.q) or m.lengths_.sum() != m.Y_.shape[0]:
            raise ValueError(f"GPDM state: X {m.X_.shape}, Y {m.Y_.shape}, lengths sum {m.lengths_.sum()} disagree")
