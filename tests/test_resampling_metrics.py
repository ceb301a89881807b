import numpy as np
import pytest

from estimator import metrics, resampling
from scenes import layout, skeleton as sk


@pytest.mark.parametrize("name", sorted(resampling.SCHEMES))
def test_resampling_is_unbiased(name):
    rng = np.random.default_rng(0)
    W = resampling.normalise_log_weights(np.log([0.5, 0.3, 0.15, 0.05, 0.0 + 1e-300]))
    counts = np.zeros(5)
    for _ in range(400):
        idx = resampling.SCHEMES[name](W, rng, 50)
        assert idx.shape == (50,) and idx.min() >= 0 and idx.max() < 5
        counts += np.bincount(idx, minlength=5)
    np.testing.assert_allclose(counts / counts.sum(), W, atol=0.01)


def test_systematic_has_low_variance():
    rng = np.random.default_rng(1)
    W = np.array([0.25, 0.25, 0.5])
    for _ in range(50):  # one offset: counts are floor/ceil of M W
        c = np.bincount(resampling.systematic(W, rng, 8), minlength=3)
        assert np.all(np.abs(c - 8 * W) < 1)


def test_ess_and_normalisation():
    W = resampling.normalise_log_weights([1000.0, 1000.0, -1e9])
    np.testing.assert_allclose(W, [0.5, 0.5, 0.0])
    assert resampling.effective_sample_size(W) == pytest.approx(2.0)


def test_marker_error_zero_and_translation():
    skel = sk.Skeleton.from_subject("S1")
    Y = np.tile(sk.standing_pose(skel), (4, 1))
    assert np.all(metrics.marker_error(Y, Y, skel) == 0)
    Z = Y.copy()
    Z[:, 0] += 30.0  # a 3 cm shift moves every marker 30 mm
    np.testing.assert_allclose(metrics.marker_error(Z, Y, skel), 30.0)
    M = layout.mirror(Y)  # the zero pose is symmetric: mirroring changes nothing
    np.testing.assert_allclose(metrics.marker_error(M, Y, skel), 0.0, atol=1e-9)
    s = metrics.summary([1.0, 3.0])
    assert s["mean_mm"] == 2.0 and s["max_mm"] == 3.0
