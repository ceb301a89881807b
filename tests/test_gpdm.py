"""GPDM: analytic gradients vs finite differences, sequence handling, ring learning, prediction."""
import numpy as np
import pytest

from estimator import gpdm as gpdm_module
from estimator import kernels as kr
from estimator.gpdm import FIT_THREADS, GPDM, blas_limit, dynamics_indices, objective


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with blas_limit(1):  # tiny matrices: 2 BLAS threads on a busy 2-core machine are many times slower
        yield


def _problem(seed=0, lengths=(9, 7), q=3, D=5):
    rng = np.random.default_rng(seed)
    N = sum(lengths)
    Y = rng.standard_normal((N, D))
    Y -= Y.mean(axis=0)
    X = rng.standard_normal((N, q))
    lb = np.log([1.3, 50.0])
    la = np.log([0.8, 1.2, 0.3, 40.0])
    lw = np.log(rng.uniform(0.5, 2.0, D))
    return X, lb, la, lw, Y, list(lengths)


def _numeric(args, idx, Y, lengths, lam, h=1e-6, cyclic=False):
    base = args[idx]
    out = np.zeros_like(base)
    for i in np.ndindex(base.shape):
        vals = []
        for sgn in (1, -1):
            a = [x.copy() for x in args]
            a[idx][i] += sgn * h
            vals.append(objective(*a, Y, lengths, lam, cyclic=cyclic)[0])
        out[i] = (vals[0] - vals[1]) / (2 * h)
    return out


@pytest.mark.parametrize("balanced,cyclic", [(False, False), (True, False), (True, True)])
@pytest.mark.parametrize("group,idx", [("X", 0), ("log_beta", 1), ("log_alpha", 2), ("log_w", 3)])
def test_gradients_match_central_differences(balanced, cyclic, group, idx):
    X, lb, la, lw, Y, lengths = _problem()  # two sequences
    lam = Y.shape[1] / X.shape[1] if balanced else 1.0
    L, *grads = objective(X, lb, la, lw, Y, lengths, lam, cyclic=cyclic)
    num = _numeric([X, lb, la, lw], idx, Y, lengths, lam, cyclic=cyclic)
    rel = np.linalg.norm(grads[idx] - num) / np.linalg.norm(num)
    assert rel < 1e-5, f"{group}: relative gradient error {rel:.2e}"


def test_dynamics_never_link_sequences():
    ins, outs, firsts = dynamics_indices([4, 3, 1, 2])
    pairs = set(zip(ins.tolist(), outs.tolist()))
    assert pairs == {(0, 1), (1, 2), (2, 3), (4, 5), (5, 6), (8, 9)}
    assert firsts.tolist() == [0, 4, 7, 8]
    # cyclic: each sequence of >= 3 frames also closes on itself, still never into the next one
    ins, outs, _ = dynamics_indices([4, 3, 1, 2], cyclic=True)
    assert set(zip(ins.tolist(), outs.tolist())) == pairs | {(3, 0), (6, 4)}
    # the objective of two sequences differs from the same frames as one sequence (the link 8->9 is gone)
    X, lb, la, lw, Y, _ = _problem()
    assert objective(X, lb, la, lw, Y, [9, 7], 1.0)[0] != objective(X, lb, la, lw, Y, [16], 1.0)[0]


def test_balanced_weight_is_D_over_q():
    X, lb, la, lw, Y, lengths = _problem()
    L1 = objective(X, lb, la, lw, Y, lengths, 1.0)[0]
    L2 = objective(X, lb, la, lw, Y, lengths, 2.0)[0]
    L3 = objective(X, lb, la, lw, Y, lengths, 3.0)[0]
    assert np.isclose(L3 - L2, L2 - L1)  # linear in lam: only the dynamics term is weighted


def _circle_data(n=80, D=12, noise=0.02, seed=0, turns=1.0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi * turns, n, endpoint=False)
    Z = np.c_[np.cos(t), np.sin(t), 0.3 * np.cos(2 * t)]
    Y = np.tanh(Z @ rng.standard_normal((3, D))) + noise * rng.standard_normal((n, D))
    return Y


def test_fit_learns_smooth_ring_and_lowers_objective():
    Y = _circle_data()
    m = GPDM(max_iter=80).fit(Y)
    assert m.X_.shape == (80, 3) and m.w_.shape == (12,) and m.alpha_.shape == (4,) and m.beta_.shape == (2,)
    # the optimiser moved downhill from the PCA start
    start = GPDM(max_iter=0).fit(Y)
    assert m.objective_ < start.objective_
    steps = np.linalg.norm(np.diff(m.X_, axis=0), axis=1)
    assert steps.max() < 3 * np.median(steps)
    # the training data are reproduced by eq. 6 far better than by their mean
    mean, var = m.predict(m.X_)
    assert np.mean((mean - Y) ** 2) < 0.05 * np.mean((Y - Y.mean(0)) ** 2)
    assert var.shape == Y.shape and np.all(var > 0)
    # variance grows away from the data
    far = m.X_.mean(0) + 10 * np.abs(m.X_).max()
    assert m.predict(far)[1].mean() > 5 * var.mean()


def test_dynamics_prediction_follows_the_ring():
    Y = _circle_data(n=60)
    m = GPDM(max_iter=80).fit(Y)
    pred = m.predict_dynamics(m.X_[:-1])
    err = np.linalg.norm(pred - m.X_[1:], axis=1)
    step = np.median(np.linalg.norm(np.diff(m.X_, axis=0), axis=1))
    assert np.median(err) < 0.5 * step
    mean, var = m.predict_dynamics(m.X_[0], return_var=True)
    assert mean.shape == (3,) and var > 0
    assert m.simulate(m.X_[0], 5).shape == (6, 3)


def test_two_sequences_and_state_roundtrip():
    Y = _circle_data(n=60)
    m = GPDM(max_iter=30, balanced=False).fit([Y[:35], Y[35:]])
    assert m.lengths_.tolist() == [35, 25]
    meta, arrays = m.get_state()
    m2 = GPDM.from_state(meta, arrays)
    x = np.random.default_rng(1).standard_normal((4, 3))
    np.testing.assert_allclose(m2.predict(x)[0], m.predict(x)[0])
    np.testing.assert_allclose(m2.predict_dynamics(x), m.predict_dynamics(x))


def test_bad_input_messages():
    with pytest.raises(ValueError, match="sequence 1 has 4 columns"):
        GPDM().fit([np.zeros((5, 3)), np.zeros((5, 4))])
    with pytest.raises(ValueError, match="non-finite"):
        GPDM().fit(np.full((5, 3), np.nan))
    with pytest.raises(RuntimeError, match="fit"):
        GPDM().predict(np.zeros(3))


def test_cholesky_jitter_rescues_singular_matrix():
    K = np.ones((4, 4))  # rank 1
    L, jitter = kr.cholesky(K)
    assert jitter > 0 and np.allclose(L @ L.T, K, atol=1e-4)


def test_fit_runs_with_fit_threads_blas_threads(monkeypatch):
    from threadpoolctl import threadpool_info
    seen = []

    def spy(*a, **k):
        seen.append({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})
        return objective(*a, **k)

    monkeypatch.setattr(gpdm_module, "objective", spy)
    with blas_limit(2):
        before = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
        GPDM(max_iter=2).fit(_circle_data(n=20))
        after = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
    assert seen and all(s == {FIT_THREADS} for s in seen)
    assert after == before  # restored after the fit
