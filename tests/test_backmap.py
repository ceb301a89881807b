"""OLS back-mapping (Algorithm 1): selection matches a literal implementation, N_k < N, residual < eps."""
import numpy as np
import pytest

from estimator.backmap import OLSBackMap, median_distance


def _ring(n=120, D=15, noise=0.01, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    X = np.c_[np.cos(t), np.sin(t), 0.2 * np.sin(2 * t)]
    Y = np.tanh(X @ rng.standard_normal((3, D))) + noise * rng.standard_normal((n, D))
    return Y, X


def _literal_olslmo(Y, X, b, eps):
    """Algorithm 1 written out step by step (explicit Gram-Schmidt of every candidate at each step)."""
    N, q = X.shape
    Phi = np.exp(b * ((Y[:, None, :] - Y[None, :, :]) ** 2).sum(-1))
    chosen, W = [], []
    for k in range(N):
        best, best_V, best_w = None, -np.inf, None
        for s in range(N):
            if s in chosen:
                continue
            w = Phi[:, s].copy()
            for wi in W:
                w -= (wi @ Phi[:, s]) / (wi @ wi) * wi
            ww = w @ w
            if ww < 1e-12 * (Phi[:, s] @ Phi[:, s]):
                continue
            g = w @ X / ww
            V = np.sum(ww * g ** 2 / np.einsum("nv,nv->v", X, X))
            if V > best_V:
                best, best_V, best_w = s, V, w
        chosen.append(best)
        W.append(best_w)
        P = Phi[:, chosen]
        WD = np.linalg.lstsq(P, X, rcond=None)[0]
        if np.sum((X - P @ WD) ** 2) / (N * q) < eps:
            break
    return chosen


def test_selection_matches_literal_algorithm():
    Y, X = _ring(n=40, D=6)
    m = OLSBackMap(epsilon=1e-4, width=1.0).fit(Y, X)
    ref = _literal_olslmo(Y, X, -0.5, 1e-4)
    assert m.centre_index_.tolist() == ref


def test_selects_fewer_centres_than_frames_and_meets_epsilon():
    Y, X = _ring()
    eps = 1e-3
    m = OLSBackMap(epsilon=eps).fit(Y, X)
    assert m.converged_
    assert 1 <= m.n_centres_ < len(Y)
    resid = np.sum((X - m.transform(Y)) ** 2) / X.size
    assert resid < eps and np.isclose(resid, m.mse_)
    # N_k is the smallest count that meets epsilon: one centre fewer does not
    assert len(m.mse_path_) == m.n_centres_
    assert m.mse_path_[-1] < eps and (m.n_centres_ == 1 or m.mse_path_[-2] >= eps)
    # the training MSE never rises as centres are added
    assert np.all(np.diff(m.mse_path_) <= 1e-12)
    np.testing.assert_allclose(m.centres_, Y[m.centre_index_])


def test_tighter_epsilon_needs_more_centres():
    Y, X = _ring()
    loose = OLSBackMap(epsilon=1e-2).fit(Y, X)
    tight = OLSBackMap(epsilon=1e-5).fit(Y, X)
    assert loose.n_centres_ < tight.n_centres_


def test_generalises_to_held_out_frames():
    Y, X = _ring(n=240)
    m = OLSBackMap().fit(Y[::2], X[::2])
    err = np.linalg.norm(m.transform(Y[1::2]) - X[1::2], axis=1)
    spacing = np.median(np.linalg.norm(np.diff(X[::2], axis=0), axis=1))
    assert np.median(err) < spacing


def test_default_width_and_epsilon_are_data_driven():
    Y, X = _ring()
    m = OLSBackMap(width_scale=0.5, rel_epsilon=1e-3).fit(Y, X)
    assert np.isclose(m.width_, 0.5 * median_distance(Y))
    assert np.isclose(m.epsilon_, 1e-3 * np.mean(np.var(X, axis=0)))
    m10 = OLSBackMap(width_scale=0.5, rel_epsilon=1e-3).fit(10 * Y, X)  # width follows the data's scale: same selection
    assert m10.centre_index_.tolist() == m.centre_index_.tolist()


def test_single_row_transform_and_state_roundtrip():
    Y, X = _ring(n=50)
    m = OLSBackMap().fit(Y, X)
    assert m.transform(Y[3]).shape == (3,)
    m2 = OLSBackMap.from_state(*m.get_state())
    np.testing.assert_allclose(m2.transform(Y), m.transform(Y))


def test_bad_input():
    with pytest.raises(ValueError, match="same N"):
        OLSBackMap().fit(np.zeros((5, 3)), np.zeros((4, 3)))
    Y, X = _ring(n=20)
    m = OLSBackMap().fit(Y, X)
    with pytest.raises(ValueError, match="15 columns"):
        m.transform(np.zeros((2, 4)))
