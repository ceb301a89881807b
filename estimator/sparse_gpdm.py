"""Sparse (inducing-point) GPDM: the GPDM of :mod:`estimator.gpdm` at O(N M^2) a step (issue 8).

``SparseGPDM(q=3, ..., n_inducing=200).fit(sequences)`` has the interface of :class:`estimator.gpdm.GPDM`
(same keyword arguments, learned attributes, ``predict``/``predict_dynamics``/``simulate``,
``get_state``/``from_state`` with ``meta["kind"] == "sparse"``); ``make_gpdm(n_frames)``
picks exact (<= 500 frames) or sparse, ``gpdm_from_state`` loads either.

Model: both GPs of the GPDM objective (observation X -> Y W, RBF + noise; dynamics x_t -> x_t+1,
RBF + linear + noise, weighted by D/q when balanced) are replaced by Titsias' variational (VFE) bound
on M shared inducing inputs Z (M, q):

    -ln p(Y|X) ~ D/2 ln|Q + s I| + 1/2 tr((Q + s I)^-1 Y W^2 Y^T) + D/(2s) tr(K - Q),  Q = K_fu K_uu^-1 K_uf

(and the same for X_out given X_in with q outputs); every other term (-N ln|W|, the priors on W, alpha,
beta and each sequence's first point) is the exact GPDM's. Analytic gradients w.r.t. X, Z, log beta,
log alpha, log w (:func:`sparse_objective`; nothing N x N is formed). K_uu gets 1e-6 of its RBF
amplitude as jitter (part of the model and of its gradients). With Z = X (M = N) and no jitter both
terms are the exact ones. Z starts at a farthest-point subset of the PCA start and is optimised with
the rest (``inducing="free"``) or stays tied to those latent points (``"tied"``). Predictions are cached:
mean ``k(x, Z) A`` (O(M D) a point), variance ``k** + s - k(x,Z) Mv k(Z,x)`` (O(M^2) a point).

Measured (2 shared cores, load 4-6 from other jobs, one BLAS thread; real data: the 34 joint angles of
walk-train / walk-train-2 / jog-train at 30 Hz (<= 600 frames), 60 Hz (<= 2,000) or 120 Hz, cut into
sequences of 250 frames, scaled as GIDRM does; 300 L-BFGS-B iterations):

- fit time (M = 200, free): 100 frames 1.1 s (exact, by make_gpdm), 1,000 frames 27-36 s, 5,000 frames
  118-135 s (M = 150: 74-86 s). Exact GPDM: 400 frames 13 s, 500 25 s, 600 42 s, 1,000
  98-113 s. One objective evaluation at 5,000 frames: 0.21 s (M = 150), 0.30 s (M = 200).
- against the exact GPDM, held-out reconstruction (train at 30 Hz, test on the 120-Hz frames half way
  between two training frames, predicted at the latent midpoint; RMS joint-angle error in rad; data RMS
  0.17, PCA-3 0.077 / 0.088, PCA-6 0.039 / 0.046, linear interpolation of the two poses 0.003):
  400 frames exact 0.0071, sparse 0.021 (M = 150), 0.013 (M = 250); 600 frames exact 0.026, sparse 0.031
  (M = 200); 1,000 frames exact 0.029 (113 s), sparse 0.032 (M = 200, 27-33 s), 0.034 (150), 0.039 (100).
  So the sparse model is a smoother f (it needs M basis functions for the whole manifold) that closes
  on the exact one as the data get more varied; below 500 frames the exact one is better and no slower:
  hence make_gpdm's threshold of 500.
- rings are smoother: largest latent step / median step (worst sequence) 1.6-2.6 sparse vs 2.7-3.0
  exact; the exact objective evaluated at the sparse solution is lower than at the exact fit's own 300
  iterations (1,000 frames: -296.6k vs -283.3k; 624 frames: -206.6k vs -202.7k).
- VFE vs DTC (no trace term), 1,000 frames M = 150: exact objective at the solution -297.3k vs -280.6k,
  largest step 1.7 vs 3.1 x median, held-out 0.034 vs 0.032 rad (400 frames: 0.021 vs 0.017 but steps
  1.6 vs 3.0): VFE (a true bound, so optimising Z cannot overfit; smoother rings).
- free vs tied Z (VFE): held-out 0.0209 vs 0.0222 (400 frames, M = 150), 0.0342 vs 0.0360 (1,000, 150),
  0.0319 vs 0.0327 (1,000, 200); training reconstruction at 5,000 frames 2.95 % vs 3.14 % of the
  variance, at about the same time: free.
- iterations (1,000 frames, M = 200): 150 / 300 / 600 give held-out 0.031 / 0.032 / 0.032 rad and
  largest step 2.3 / 2.7 / 2.9 x median; the objective keeps falling (mostly by shrinking the dynamics
  noise 1/alpha4, as in the exact GPDM), the model does not change: 300 (as the exact GPDM).
- BLAS threads (see :mod:`estimator.gpdm`): 1,000 frames with a busy loop on the other core took 74 s
  with one thread, 240 s with two.
- predict, 30 points, one BLAS thread: mean 0.16 ms, with variance 0.35 ms, predict_dynamics 0.16 ms
  (exact GPDM of 400 frames: 0.52 / 1.17 / 0.24 ms). With two BLAS threads on the busy machine the
  variance path of either kind took 16 ms: run tracking loops under ``blas_limit()`` too.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from estimator import kernels as kr
from estimator.gpdm import GPDM, N_ALPHA, N_BETA, dynamics_indices

JITTER = 1e-6  # added to the RBF part of K_uu (relative to the RBF amplitude): part of the model, differentiated
APPROXES = ("vfe", "dtc")
INDUCING = ("free", "tied")


def _tri(L, B, trans=False):
    return sla.solve_triangular(L, B, lower=True, trans="T" if trans else "N", check_finite=False)


def sparse_gp_term(Kuu, Kuf, kdiag_sum, s, Y, vfe=True):
    """One sparse GP with D = Y.shape[1] independent outputs sharing a kernel: Sigma = Q + s I,
    Q = K_fu K_uu^-1 K_uf (DTC), plus the Titsias trace term with ``vfe``:

        L = D/2 ln|Sigma| + 1/2 tr(Sigma^-1 Y Y^T) [+ D/(2s) (tr K_ff - tr Q)]

    Returns ``(L, dL/dK_uu (symmetric), dL/dK_uf, dL/d diag(K_ff) (one number for every n), dL/ds,
    Sigma^-1 Y)``. Cost O(N M^2 + N M D); nothing N x N is formed.
    """
    M, N = Kuf.shape
    D = Y.shape[1]
    Luu, _ = kr.cholesky(Kuu)
    V = _tri(Luu, Kuf)  # Luu^-1 K_uf: B = I + V V^T / s stays >= I (forming K_uf K_fu first does not)
    VVt = V @ V.T
    B = VVt / s
    B[np.diag_indices(M)] += 1.0
    LB, _ = kr.cholesky(B)
    c = _tri(LB, V @ Y)
    trQ = float(np.trace(VVt))
    resid = kdiag_sum - trQ
    L = 0.5 * D * (N * np.log(s) + kr.chol_logdet(LB)) + 0.5 * (np.sum(Y * Y) - np.sum(c * c) / s) / s
    Bi = kr.chol_inverse(LB)
    BiVY = _tri(LB, c, trans=True)  # B^-1 V Y
    R = (Y - V.T @ BiVY / s) / s  # Sigma^-1 Y
    T = _tri(Luu, BiVY, trans=True) / s  # (s K_uu + K_uf K_fu)^-1 K_uf Y
    E = Bi - np.eye(M) if vfe else Bi
    # dL/dK_uf = 2 PCG with PCG = K_uu^-1 K_uf dL/dQ; dL/dK_uu = -PCG K_fu K_uu^-1
    Gf = _tri(Luu, (D / s) * (E @ V), trans=True) - T @ R.T
    PCGVt = 0.5 * _tri(Luu, (D / s) * (E @ VVt), trans=True) - 0.5 * T @ (V @ R).T
    Gu = -_tri(Luu, PCGVt.T, trans=True).T
    Gu = 0.5 * (Gu + Gu.T)
    dLds = 0.5 * (D * (N - M + np.trace(Bi)) / s - np.sum(R * R))
    gdiag = 0.0
    if vfe:
        L += 0.5 * D * resid / s
        dLds -= 0.5 * D * resid / s ** 2
        gdiag = 0.5 * D / s
    return float(L), Gu, Gf, gdiag, float(dLds), R


def sparse_objective(X, Z, log_beta, log_alpha, log_w, Y, lengths, lam: float, kappa: float = 1e3,
                     cyclic: bool = False, approx: str = "vfe", jitter: float = JITTER):
    """The GPDM objective of :func:`estimator.gpdm.objective` with both GPs replaced by their sparse
    form on the shared inducing inputs Z (M, q). Returns ``(L, dX, dZ, dlog_beta, dlog_alpha, dlog_w)``.

    With Z = X (every latent point) and ``jitter`` -> 0 both approximations equal the exact objective.
    """
    if approx not in APPROXES:
        raise ValueError(f"sparse GPDM: approx must be one of {APPROXES}, got {approx!r}")
    vfe = approx == "vfe"
    X, Z = np.asarray(X, dtype=np.float64), np.asarray(Z, dtype=np.float64)
    N, q = X.shape
    M = Z.shape[0]
    beta, alpha, w = np.exp(log_beta), np.exp(log_alpha), np.exp(log_w)
    dX = np.zeros_like(X)
    dZ = np.zeros_like(Z)
    diag = np.diag_indices(M)

    # --- observation GP: rows of Y W ~ sparse GP on X, RBF(beta1) + noise 1/beta2 ---
    D2u, D2f = kr.sqdist(Z), kr.sqdist(Z, X)  # shared by both GPs
    Euu = np.exp(-0.5 * beta[0] * D2u)
    Euu[diag] += jitter
    Euf = np.exp(-0.5 * beta[0] * D2f)
    s = 1.0 / beta[1]
    YW = Y * w
    L, Gu, Gf, _, dLds, R = sparse_gp_term(Euu, Euf, float(N), s, YW, vfe)  # diag K_ff = 1: no gradient
    L += -N * log_w.sum() + np.sum(w ** 2) / (2 * kappa ** 2)
    Mu, Mf = Gu * Euu, Gf * Euf
    g = beta[0]
    dX += -g * (Mf.sum(axis=0)[:, None] * X - Mf.T @ Z)
    dZ += -g * (Mf.sum(axis=1)[:, None] * Z - Mf @ X) + kr.rbf_grad_points(Mu, Z, g)
    dlb = np.array([-0.5 * g * (np.vdot(Mf, D2f) + np.vdot(Mu, D2u)), -s * dLds]) + 1.0
    dlw = np.einsum("nd,nd->d", YW, R) - N + w ** 2 / kappa ** 2

    # --- dynamics GP: x_t -> x_t+1, a1 RBF(a2) + a3 linear + noise 1/a4, weighted by lam ---
    ins, outs, firsts = dynamics_indices(lengths, cyclic)
    dla = np.ones(N_ALPHA)
    if len(ins):
        Xi, Xo = X[ins], X[outs]
        D2f = D2f[:, ins]
        Eu = np.exp(-0.5 * alpha[1] * D2u)
        Eu[diag] += jitter
        Ef = np.exp(-0.5 * alpha[1] * D2f)
        Lu, Lf = Z @ Z.T, Z @ Xi.T
        Kuu = alpha[0] * Eu + alpha[2] * Lu
        Kuf = alpha[0] * Ef + alpha[2] * Lf
        xx = np.einsum("ij,ij->i", Xi, Xi)
        kdiag = len(ins) * alpha[0] + alpha[2] * xx.sum()
        sx = 1.0 / alpha[3]
        Lx, Gu, Gf, gd, dLds, Rx = sparse_gp_term(Kuu, Kuf, kdiag, sx, Xo, vfe)
        L += lam * Lx
        Gu, Gf, gd, dLds = lam * Gu, lam * Gf, lam * gd, lam * dLds
        MEu, MEf = Gu * Eu, Gf * Ef
        a1, a2, a3 = alpha[0], alpha[1], alpha[2]
        dXi = a1 * (-a2) * (MEf.sum(axis=0)[:, None] * Xi - MEf.T @ Z) + a3 * (Gf.T @ Z) + 2.0 * a3 * gd * Xi
        dZ += a1 * (-a2) * (MEf.sum(axis=1)[:, None] * Z - MEf @ Xi) + a3 * (Gf @ Xi)
        dZ += a1 * kr.rbf_grad_points(MEu, Z, a2) + 2.0 * a3 * (Gu @ Z)
        np.add.at(dX, ins, dXi)
        np.add.at(dX, outs, lam * Rx)
        dla += np.array([a1 * (MEf.sum() + MEu.sum() + gd * len(ins)),
                         -0.5 * a1 * a2 * (np.vdot(MEf, D2f) + np.vdot(MEu, D2u)),
                         a3 * (np.vdot(Gf, Lf) + np.vdot(Gu, Lu) + gd * xx.sum()),
                         -sx * dLds])

    # --- priors, as the exact GPDM ---
    Xf = X[firsts]
    L += 0.5 * np.sum(Xf ** 2) + log_alpha.sum() + log_beta.sum()
    np.add.at(dX, firsts, Xf)
    return float(L), dX, dZ, dlb, dla, dlw


def farthest_points(X: np.ndarray, m: int) -> np.ndarray:
    """Indices of m rows of X chosen by farthest-point sampling from the row nearest the mean (sorted)."""
    N = len(X)
    if m >= N:
        return np.arange(N)
    idx = [int(np.argmin(np.sum((X - X.mean(0)) ** 2, axis=1)))]
    d = np.sum((X - X[idx[0]]) ** 2, axis=1)
    for _ in range(m - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.sum((X - X[i]) ** 2, axis=1))
    return np.sort(np.array(idx, dtype=int))


class SparseGPDM(GPDM):
    """Inducing-point GPDM with the interface of :class:`estimator.gpdm.GPDM` (see there for ``q``,
    ``balanced``, ``kappa``, ``max_iter``, ``seed``, ``verbose``, ``cyclic``, ``noise_floor``).

    ``n_inducing`` M shared inducing inputs Z for both GPs (M >= N: every latent point), started at a
    farthest-point subset of the PCA start; ``inducing="free"`` optimises Z with the rest, ``"tied"``
    keeps Z = X[subset]. ``approx`` "vfe" (Titsias' variational bound) or "dtc".
    Extra learned attributes: ``Z_`` (M, q) and ``inducing_index_`` (the starting subset).
    """

    kind = "sparse"

    def __init__(self, q: int = 3, balanced: bool = True, kappa: float = 1e3, max_iter: int = 300,
                 seed: int = 0, verbose: bool = False, cyclic: bool = False, noise_floor: float = 1e-8,
                 n_inducing: int = 200, inducing: str = "free", approx: str = "vfe"):
        super().__init__(q=q, balanced=balanced, kappa=kappa, max_iter=max_iter, seed=seed, verbose=verbose,
                         cyclic=cyclic, noise_floor=noise_floor)
        if inducing not in INDUCING:
            raise ValueError(f"SparseGPDM: inducing must be one of {INDUCING}, got {inducing!r}")
        if approx not in APPROXES:
            raise ValueError(f"SparseGPDM: approx must be one of {APPROXES}, got {approx!r}")
        if int(n_inducing) < 1:
            raise ValueError(f"SparseGPDM: n_inducing must be >= 1, got {n_inducing}")
        self.n_inducing, self.inducing, self.approx = int(n_inducing), inducing, approx

    def fit(self, sequences) -> "SparseGPDM":
        """Fit to one (N, D) array or a list of (N_i, D) arrays (frames in time order)."""
        w0, X0 = self._prepare(sequences)
        N, D = self.Y_.shape
        q = self.q
        idx = farthest_points(X0, self.n_inducing)
        self.inducing_index_ = idx
        free = self.inducing == "free"
        M = len(idx)
        nX, nZ = N * q, (M * q if free else 0)
        parts = [X0.ravel()] + ([X0[idx].ravel()] if free else [])
        theta0 = np.concatenate(parts + [np.log([1.0, 100.0]), np.log([1.0, 1.0, 1.0, 1e3]), np.log(w0)])
        hi_noise = np.log(1.0 / self.noise_floor)
        kb = [(np.log(1e-4), np.log(1e8))] * (N_BETA + N_ALPHA)
        kb[1] = kb[N_BETA + 3] = (np.log(1e-4), hi_noise)
        bounds = [(-np.inf, np.inf)] * (nX + nZ) + kb + [(np.log(1e-8), np.log(1e8))] * D
        lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
        theta0 = np.clip(theta0, lo, hi)
        lam = D / q if self.balanced else 1.0
        Yc, lengths, kappa, cyclic, approx = self.Y_, self.lengths_, self.kappa, self.cyclic, self.approx
        o = nX + nZ

        def unpack(theta):
            X = theta[:nX].reshape(N, q)
            Z = theta[nX:o].reshape(M, q) if free else X[idx]
            return X, Z, theta[o:o + N_BETA], theta[o + N_BETA:o + N_BETA + N_ALPHA], theta[o + N_BETA + N_ALPHA:]

        def fun(theta):
            X, Z, lb, la, lw = unpack(theta)
            L, dX, dZ, dlb, dla, dlw = sparse_objective(X, Z, lb, la, lw, Yc, lengths, lam, kappa, cyclic, approx)
            if free:
                return L, np.concatenate([dX.ravel(), dZ.ravel(), dlb, dla, dlw])
            np.add.at(dX, idx, dZ)
            return L, np.concatenate([dX.ravel(), dlb, dla, dlw])

        res = self._minimize(fun, theta0, bounds, f"sparse GPDM N={N} M={M} D={D}")
        X, Z, lb, la, lw = unpack(res.x)
        self.X_, self.Z_ = X.copy(), Z.copy()
        self.beta_, self.alpha_, self.w_ = np.exp(lb), np.exp(la), np.exp(lw)
        self.n_iter_ = int(res.nit)
        self.objective_ = float(res.fun)
        self._cache()
        return self

    # ---------------------------------------------------------------------------------------------
    @staticmethod
    def _predictor(Kuu, Kuf, s, Y):
        """(A, Mv): predictive mean k(x, Z) A and variance k** + s - k(x,Z) Mv k(Z,x) (Titsias / DTC)."""
        M = Kuu.shape[0]
        Luu, _ = kr.cholesky(Kuu)
        V = _tri(Luu, Kuf)
        B = V @ V.T / s
        B[np.diag_indices(M)] += 1.0
        LB, _ = kr.cholesky(B)
        A = _tri(Luu, kr.chol_solve(LB, V @ Y), trans=True) / s
        Li = _tri(Luu, np.eye(M))
        Mv = Li.T @ (np.eye(M) - kr.chol_inverse(LB)) @ Li
        return A, 0.5 * (Mv + Mv.T)

    def _cache(self) -> None:
        Z, M = self.Z_, len(self.Z_)
        Euu = kr.rbf(Z, None, self.beta_[0])[0]
        Euu[np.diag_indices(M)] += JITTER
        self._A_y, self._Mv_y = self._predictor(Euu, kr.rbf(Z, self.X_, self.beta_[0])[0], 1.0 / self.beta_[1],
                                                self.Y_)
        ins, outs, _ = dynamics_indices(self.lengths_, self.cyclic)
        self._n_dyn = len(ins)
        if len(ins):
            a = self.alpha_
            Eu = kr.rbf(Z, None, a[1])[0]
            Eu[np.diag_indices(M)] += JITTER
            Kuu = a[0] * Eu + a[2] * (Z @ Z.T)
            Kuf = kr.k_x(Z, self.X_[ins], a)
            self._A_x, self._Mv_x = self._predictor(Kuu, Kuf, 1.0 / a[3], self.X_[outs])

    # ---------------------------------------------------------------------------------------------
    def predict(self, x, return_var: bool = True):
        """Sparse eq. 6: mean ``mu_Y + k(x*, Z) A`` (O(M D) per point) and, with ``return_var``, the
        predictive variance (m, D) in data units^2, ``(1 + 1/beta2 - k^T Mv k) / w_m^2`` (O(M^2))."""
        self._check()
        x, single = self._as_latent(x)
        Ks = kr.rbf(x, self.Z_, self.beta_[0])[0]
        mean = self.mean_ + Ks @ self._A_y
        if not return_var:
            return mean[0] if single else mean
        nv = 1.0 / self.beta_[1]
        s2 = np.maximum(1.0 + nv - np.einsum("mi,mi->m", Ks @ self._Mv_y, Ks), nv)
        var = s2[:, None] / self.w_[None, :] ** 2
        return (mean[0], var[0]) if single else (mean, var)

    def predict_dynamics(self, x, return_var: bool = False):
        """Sparse mean latent step ``k_X(x_t, Z) A_x``; with ``return_var`` also the isotropic variance."""
        self._check()
        x, single = self._as_latent(x)
        if self._n_dyn == 0:
            raise RuntimeError("GPDM: no dynamics pairs (every training sequence has one frame)")
        kxs = kr.k_x(x, self.Z_, self.alpha_)
        mean = kxs @ self._A_x
        if not return_var:
            return mean[0] if single else mean
        a = self.alpha_
        prior = a[0] + a[2] * np.einsum("ij,ij->i", x, x) + 1.0 / a[3]
        var = np.maximum(prior - np.einsum("mi,mi->m", kxs @ self._Mv_x, kxs), 1.0 / a[3])
        return (mean[0], var[0]) if single else (mean, var)

    # --- plain-array state (no pickle) ------------------------------------------------------------
    def get_state(self) -> tuple[dict, dict]:
        meta, arrays = super().get_state()
        meta.update({"kind": self.kind, "n_inducing": self.n_inducing, "inducing": self.inducing,
                     "approx": self.approx})
        arrays.update({"Z": self.Z_, "inducing_index": self.inducing_index_})
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict, arrays: dict) -> "SparseGPDM":
        if meta.get("kind") != cls.kind:
            raise ValueError(f"SparseGPDM state: kind {meta.get('kind')!r}, expected {cls.kind!r}")
        m = cls(q=meta["q"], balanced=meta["balanced"], kappa=meta["kappa"], max_iter=meta["max_iter"],
                seed=meta["seed"], cyclic=meta.get("cyclic", False), noise_floor=meta.get("noise_floor", 1e-8),
                n_inducing=meta["n_inducing"], inducing=meta["inducing"], approx=meta["approx"])
        m._load_arrays(meta, arrays)
        m.Z_ = np.asarray(arrays["Z"], dtype=np.float64)
        m.inducing_index_ = np.asarray(arrays["inducing_index"], dtype=int)
        if m.Z_.ndim != 2 or m.Z_.shape[1] != m.q:
            raise ValueError(f"SparseGPDM state: Z has shape {m.Z_.shape}, expected (M, {m.q})")
        m._cache()
        return m


# --- choosing and loading either kind -------------------------------------------------------------
SPARSE_ABOVE = 500  # make_gpdm(method="auto"): exact GPDM up to this many frames, sparse above
KINDS = ("exact", "sparse")


def make_gpdm(n_frames: int, method: str = "auto", n_inducing: int | None = None, **kw) -> GPDM:
    """An unfitted GPDM for ``n_frames`` training frames (all sequences together): the exact
    :class:`GPDM` for ``method="exact"`` or ("auto") ``n_frames <= SPARSE_ABOVE``, else a
    :class:`estimator.sparse_gpdm.SparseGPDM` with ``n_inducing`` inducing points (None: its default).
    ``kw`` are the GPDM keyword arguments (q, balanced, kappa, max_iter, seed, verbose, cyclic, noise_floor;
    for the sparse one also inducing, approx)."""
    if method not in ("auto",) + KINDS:
        raise ValueError(f"make_gpdm: method must be 'auto', 'exact' or 'sparse', got {method!r}")
    if method == "auto":
        method = "exact" if int(n_frames) <= SPARSE_ABOVE else "sparse"
    if method == "exact":
        return GPDM(**kw)
    return SparseGPDM(**kw) if n_inducing is None else SparseGPDM(n_inducing=n_inducing, **kw)


def gpdm_from_state(meta: dict, arrays: dict) -> GPDM:
    """Rebuild a fitted GPDM of whichever kind ``get_state`` saved (meta "kind"; none: exact)."""
    kind = meta.get("kind", "exact")
    if kind == "exact":
        return GPDM.from_state(meta, arrays)
    if kind == "sparse":
        return SparseGPDM.from_state(meta, arrays)
    raise ValueError(f"GPDM state: unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
