"""The manifold Boltzmann search on a synthetic manifold (no GL): it finds the truth along the ring."""
import numpy as np
import pytest

from estimator.mbo import MBOParams, linear_search_points, mbo_search

N = 60
THETA = 2 * np.pi * np.arange(N) / N
X_TRAIN = np.c_[np.cos(THETA), np.sin(THETA), 0.1 * np.sin(2 * THETA)]
A = np.random.default_rng(0).normal(size=(3, 8))


def f(X):
    return np.tanh(np.atleast_2d(X) @ A)


def g(y):  # least-squares inverse through the nearest training point's neighbourhood
    Ys = f(X_TRAIN)
    return X_TRAIN[np.argmin(np.linalg.norm(Ys - y, axis=1))]


def test_linear_search_points_wrap_around():
    S = linear_search_points(X_TRAIN, 0, 2)
    assert S.shape == (5 + 8, 3)
    np.testing.assert_allclose(S[0], X_TRAIN[N - 2])  # B2 wraps to the end of the cycle
    np.testing.assert_allclose(S[4], X_TRAIN[2])
    np.testing.assert_allclose(S[5], X_TRAIN[N - 2] + (X_TRAIN[N - 1] - X_TRAIN[N - 2]) / 3)


def test_search_moves_towards_the_truth_and_counts_evaluations():
    truth = f(X_TRAIN[N - 3] * 1.0 + 0.0)[0]  # three frames "backwards" across the wrap
    calls = []

    def objective(Ys):
        calls.append(len(Ys))
        return -100 * np.linalg.norm(Ys - truth, axis=1)

    p = MBOParams()
    rng = np.random.default_rng(1)
    y_prev = f(X_TRAIN[0])[0]
    y, F, evals = mbo_search(objective, f, g, X_TRAIN, y_prev, p, rng)
    assert evals == sum(calls) == p.evaluations_per_call()
    assert np.linalg.norm(y - truth) < 0.3 * np.linalg.norm(y_prev - truth)
    assert abs(F - objective(y[None])[0]) < 1e-9


def test_never_worse_than_previous():
    rng = np.random.default_rng(2)
    y_prev = f(X_TRAIN[10])[0] + 0.05  # off the manifold: nothing on it is better than y_prev itself
    truth = y_prev.copy()

    def objective(Ys):
        return -np.linalg.norm(Ys - truth, axis=1)

    y, F, _ = mbo_search(objective, f, g, X_TRAIN, y_prev, MBOParams(), rng)
    np.testing.assert_array_equal(y, y_prev)
    assert F == 0.0


def test_linear_search_stays_inside_its_sequence():
    X = np.arange(30, dtype=float)[:, None] * np.ones((1, 3))  # two sequences of 10 and 20 frames
    lengths = [10, 20]
    S = linear_search_points(X, 11, 1, cyclic=False, lengths=lengths)  # 2nd frame of the 2nd sequence
    np.testing.assert_array_equal(S[:5, 0], [10, 10, 11, 12, 13])  # clamped at its start, not into seq 1
    S = linear_search_points(X, 11, 1, cyclic=True, lengths=lengths)
    np.testing.assert_array_equal(S[:5, 0], [29, 10, 11, 12, 13])  # wraps to the end of its own cycle
    S = linear_search_points(X, 9, 1, cyclic=False, lengths=lengths)
    np.testing.assert_array_equal(S[:5, 0], [7, 8, 9, 9, 9])


def test_linear_search_checks_its_lengths():
    X = np.zeros((7, 3))
    for lengths, i in (([], 0), ([4, 2], 0), ([4, 3], 9)):
        with pytest.raises(ValueError, match="lengths"):
            linear_search_points(X, i, 1, lengths=lengths)
