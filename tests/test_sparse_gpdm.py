"""Sparse GPDM: analytic gradients vs finite differences, exactness at M = N, fit, state, factory."""
import json

import numpy as np
import pytest

from estimator import sparse_gpdm as sparse_module
from estimator.gpdm import FIT_THREADS, GPDM, blas_limit, objective
from estimator.sparse_gpdm import SPARSE_ABOVE, gpdm_from_state, make_gpdm
from estimator.sparse_gpdm import SparseGPDM, farthest_points, sparse_objective


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with blas_limit(1):  # tiny matrices: 2 BLAS threads on a busy 2-core machine are ~8x slower
        yield


def _problem(seed=0, lengths=(9, 7), q=3, D=5, M=6):
    rng = np.random.default_rng(seed)
    N = sum(lengths)
    Y = rng.standard_normal((N, D))
    Y -= Y.mean(axis=0)
    X = rng.standard_normal((N, q))
    Z = rng.standard_normal((M, q))
    lb = np.log([1.3, 50.0])
    la = np.log([0.8, 1.2, 0.3, 40.0])
    lw = np.log(rng.uniform(0.5, 2.0, D))
    return [X, Z, lb, la, lw], Y, list(lengths)


def _directional(args, idx, f, g, n_dir=4, h=1e-5, seed=0):
    """Largest relative error of the analytic directional derivatives g.v against central differences of
    f along n_dir random directions v of parameter group idx (every entry of g enters each of them)."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n_dir):
        v = rng.standard_normal(args[idx].shape)
        vals = []
        for sgn in (1, -1):
            a = [x.copy() for x in args]
            a[idx] = a[idx] + sgn * h * v
            vals.append(f(a))
        num, ana = (vals[0] - vals[1]) / (2 * h), float(np.sum(g * v))
        worst = max(worst, abs(num - ana) / max(abs(num), 1e-12))
    return worst


@pytest.mark.parametrize("approx,balanced,cyclic", [("vfe", True, False), ("vfe", False, True), ("dtc", True, True)])
@pytest.mark.parametrize("group,idx", [("X", 0), ("Z", 1), ("log_beta", 2), ("log_alpha", 3), ("log_w", 4)])
def test_gradients_match_central_differences(approx, balanced, cyclic, group, idx):
    args, Y, lengths = _problem()
    lam = Y.shape[1] / 3 if balanced else 1.0
    f = lambda a: sparse_objective(*a, Y, lengths, lam, cyclic=cyclic, approx=approx)  # noqa: E731
    L, *grads = f(args)
    rel = _directional(args, idx, lambda a: f(a)[0], grads[idx])
    assert rel < 1e-6, f"{group}: relative gradient error {rel:.2e}"
    if idx >= 2:  # the hyper-parameters and W entry by entry too
        for i in np.ndindex(args[idx].shape):
            e = np.zeros_like(args[idx])
            e[i] = 1.0
            vals = [f([*args[:idx], args[idx] + sgn * 1e-6 * e, *args[idx + 1:]])[0] for sgn in (1, -1)]
            num = (vals[0] - vals[1]) / 2e-6
            assert abs(num - grads[idx][i]) <= 1e-6 * max(abs(num), 1.0), f"{group}{i}: {grads[idx][i]} vs {num}"


@pytest.mark.parametrize("approx", ["vfe", "dtc"])
@pytest.mark.parametrize("cyclic", [False, True])
def test_inducing_at_every_latent_point_is_the_exact_objective(approx, cyclic):
    (X, _, lb, la, lw), Y, lengths = _problem()
    lam = Y.shape[1] / 3
    Ls, dX, dZ, dlb, dla, dlw = sparse_objective(X, X, lb, la, lw, Y, lengths, lam, cyclic=cyclic, approx=approx,
                                                 jitter=1e-10)
    Le, eX, elb, ela, elw = objective(X, lb, la, lw, Y, lengths, lam, cyclic=cyclic)
    assert abs(Ls - Le) < 1e-5 * abs(Le)
    # Z tied to X: the total derivative along X is the exact one
    for a, b in ((dX + dZ, eX), (dlb, elb), (dla, ela), (dlw, elw)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * np.abs(b).max())
    # with fewer inducing points it is an approximation (VFE: an upper bound on the exact objective)
    L6 = sparse_objective(X, X[::3], lb, la, lw, Y, lengths, lam, cyclic=cyclic, approx=approx)[0]
    assert abs(L6 - Le) > 1e-3 * abs(Le)
    if approx == "vfe":
        assert L6 > Le


def test_dynamics_never_link_sequences():
    (X, _, lb, la, lw), Y, _ = _problem()
    two = sparse_objective(X, X, lb, la, lw, Y, [9, 7], 1.0, jitter=1e-10)[0]
    one = sparse_objective(X, X, lb, la, lw, Y, [16], 1.0, jitter=1e-10)[0]
    assert np.isclose(two, objective(X, lb, la, lw, Y, [9, 7], 1.0)[0], rtol=1e-7)
    assert not np.isclose(two, one, rtol=1e-4)


def _circle_data(n=80, D=12, noise=0.02, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    Z = np.c_[np.cos(t), np.sin(t), 0.3 * np.cos(2 * t)]
    return np.tanh(Z @ rng.standard_normal((3, D))) + noise * rng.standard_normal((n, D))


def test_all_points_inducing_predictions_match_exact_gpdm():
    Y = _circle_data(n=40)
    seqs = [Y[:22], Y[22:]]
    sp = SparseGPDM(max_iter=15, n_inducing=100, inducing="tied", cyclic=True).fit(seqs)
    assert len(sp.Z_) == 40 and np.array_equal(sp.Z_, sp.X_)
    meta, arrays = sp.get_state()
    ex = GPDM.from_state({**meta, "kind": "exact"}, arrays)  # the exact GPDM at the same parameters
    x = np.vstack([sp.X_[::3] + 0.05, np.random.default_rng(1).standard_normal((5, 3))])
    (ms, vs), (me, ve) = sp.predict(x), ex.predict(x)
    np.testing.assert_allclose(ms, me, rtol=1e-3, atol=2e-3 * np.abs(Y).max())
    np.testing.assert_allclose(vs, ve, rtol=1e-2)
    (ds, dvs), (de, dve) = sp.predict_dynamics(x, return_var=True), ex.predict_dynamics(x, return_var=True)
    np.testing.assert_allclose(ds, de, rtol=1e-3, atol=2e-3 * np.abs(de).max())
    np.testing.assert_allclose(dvs, dve, rtol=1e-2)
    # and a sparse model with few inducing points is not the exact one
    few = SparseGPDM(max_iter=0, n_inducing=5, inducing="tied", cyclic=True).fit(seqs)
    ex0 = GPDM.from_state({**few.get_state()[0], "kind": "exact"}, few.get_state()[1])
    assert np.abs(few.predict(x)[0] - ex0.predict(x)[0]).max() > 1e-2


@pytest.mark.parametrize("inducing", ["free", "tied"])
def test_fit_learns_smooth_ring(inducing):
    Y = _circle_data(n=150)
    m = SparseGPDM(max_iter=60, n_inducing=25, inducing=inducing).fit(Y)
    start = SparseGPDM(max_iter=0, n_inducing=25, inducing=inducing).fit(Y)
    assert m.objective_ < start.objective_ and m.Z_.shape == (25, 3)
    steps = np.linalg.norm(np.diff(m.X_, axis=0), axis=1)
    assert steps.max() < 3 * np.median(steps)
    mean, var = m.predict(m.X_)
    assert np.mean((mean - Y) ** 2) < 0.05 * np.mean((Y - Y.mean(0)) ** 2)
    assert var.shape == Y.shape and np.all(var > 0)
    assert m.predict(m.X_.mean(0) + 10 * np.abs(m.X_).max())[1].mean() > 5 * var.mean()
    pred = m.predict_dynamics(m.X_[:-1])
    assert np.median(np.linalg.norm(pred - m.X_[1:], axis=1)) < 0.5 * np.median(steps)
    assert m.simulate(m.X_[0], 4).shape == (5, 3)
    single, sv = m.predict(m.X_[0])
    assert single.shape == (12,) and sv.shape == (12,)


def test_state_roundtrip_and_loader():
    Y = _circle_data(n=60)
    m = SparseGPDM(max_iter=20, n_inducing=12, balanced=False).fit([Y[:35], Y[35:]])
    assert m.lengths_.tolist() == [35, 25]
    meta, arrays = m.get_state()
    meta = json.loads(json.dumps(meta))  # JSON-able
    assert meta["kind"] == "sparse" and all(isinstance(v, np.ndarray) for v in arrays.values())
    x = np.random.default_rng(1).standard_normal((4, 3))
    for m2 in (gpdm_from_state(meta, arrays), SparseGPDM.from_state(meta, arrays)):
        assert isinstance(m2, SparseGPDM) and m2.n_inducing == 12 and not m2.balanced
        np.testing.assert_allclose(m2.predict(x)[0], m.predict(x)[0])
        np.testing.assert_allclose(m2.predict(x)[1], m.predict(x)[1])
        np.testing.assert_allclose(m2.predict_dynamics(x), m.predict_dynamics(x))
        np.testing.assert_array_equal(m2.Z_, m.Z_)
    # exact states, with or without "kind" (saved before there was one), load as exact
    ex = GPDM(max_iter=3).fit(Y[:30])
    em, ea = ex.get_state()
    assert em["kind"] == "exact"
    old = {k: v for k, v in em.items() if k != "kind"}
    for e2 in (gpdm_from_state(em, ea), gpdm_from_state(old, ea)):
        assert type(e2) is GPDM
        np.testing.assert_allclose(e2.predict(x)[0], ex.predict(x)[0])
    with pytest.raises(ValueError, match="unknown kind"):
        gpdm_from_state({**em, "kind": "nope"}, ea)
    with pytest.raises(ValueError, match="kind"):
        SparseGPDM.from_state(em, ea)


def test_factory_picks_by_size():
    small = make_gpdm(SPARSE_ABOVE, q=2, cyclic=True, max_iter=7)
    big = make_gpdm(SPARSE_ABOVE + 1, q=2, cyclic=True, max_iter=7, n_inducing=33)
    assert type(small) is GPDM and small.q == 2 and small.cyclic and small.max_iter == 7
    assert isinstance(big, SparseGPDM) and big.q == 2 and big.cyclic and big.n_inducing == 33
    assert isinstance(make_gpdm(10, method="sparse"), SparseGPDM)
    assert type(make_gpdm(10 ** 6, method="exact")) is GPDM
    with pytest.raises(ValueError, match="method"):
        make_gpdm(10, method="fast")
    with pytest.raises(ValueError, match="inducing"):
        SparseGPDM(inducing="moving")


def test_farthest_points_spread_and_blas_limit():
    X = np.r_[np.zeros((50, 3)), np.eye(3) * 5]
    idx = farthest_points(X, 4)
    assert len(set(idx.tolist())) == 4 and set(idx.tolist()) >= {50, 51, 52}
    assert farthest_points(X, 100).tolist() == list(range(53))
    from threadpoolctl import threadpool_info
    with blas_limit(2):
        with blas_limit(1):
            assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")


def test_sparse_fit_runs_with_fit_threads_blas_threads(monkeypatch):
    from threadpoolctl import threadpool_info
    seen = []

    def spy(*a, **k):
        seen.append({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})
        return sparse_objective(*a, **k)

    monkeypatch.setattr(sparse_module, "sparse_objective", spy)
    with blas_limit(2):
        SparseGPDM(max_iter=2, n_inducing=8).fit(_circle_data(n=20))
    assert seen and all(s == {FIT_THREADS} for s in seen)
