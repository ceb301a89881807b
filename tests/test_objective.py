"""Eq. 1 from pixel counts: values, the empty-denominator rule, left-out views, bad input."""
import numpy as np
import pytest

from render.objective import objective, view_terms


def test_perfect_match_is_zero_and_disjoint_is_worst():
    perfect = np.array([[[0, 0, 500], [0, 0, 20]]])
    disjoint = np.array([[[300, 200, 0], [10, 1, 0]]])
    assert objective(perfect)[0] == 0.0
    assert not np.signbit(objective(perfect)[0])
    assert objective(disjoint)[0] == pytest.approx(-100.0)


def test_hand_computed_value_and_constants():
    c = np.array([[[10, 30, 60], [0, 40, 40]]])  # R, B, H per view
    t0 = 0.5 * 30 / 90 + 0.5 * 10 / 70
    t1 = 0.5 * 40 / 80 + 0.5 * 0 / 40
    assert objective(c)[0] == pytest.approx(-100 / 2 * (t0 + t1))
    assert objective(c, S=1.0)[0] == pytest.approx(-(t0 + t1) / 2)
    # alpha = 1 looks only at the observed pixels the model misses (R), alpha = 0 only at B
    assert objective(c, alpha=1.0)[0] == pytest.approx(-50 * (10 / 70 + 0.0))
    assert objective(c, alpha=0.0)[0] == pytest.approx(-50 * (30 / 90 + 40 / 80))


def test_zero_denominator_counts_as_worst():
    # nothing observed and nothing drawn: both terms 0/0 -> 1
    assert view_terms(np.array([0, 0, 0]))[()] == pytest.approx(1.0)
    # model drawn where nothing is observed: B/(B+H) = 1, R/(R+H) = 0/0 -> 1
    assert view_terms(np.array([0, 25, 0]))[()] == pytest.approx(1.0)
    # observed but nothing drawn: B term 0/0 -> 1, R term 1
    assert objective(np.array([[[40, 0, 0]]]))[0] == pytest.approx(-100.0)


def test_left_out_views_do_not_count_and_nv_shrinks():
    c = np.array([[[10, 30, 60], [999, 999, 0], [0, 0, 80]]])
    t0 = 0.5 * 30 / 90 + 0.5 * 10 / 70
    f = objective(c, valid=[True, False, True])[0]
    assert f == pytest.approx(-100 / 2 * t0)
    assert objective(c[:, [0, 2]])[0] == pytest.approx(f)


def test_vectorised_over_hypotheses_and_ranked():
    rng = np.random.default_rng(3)
    c = rng.integers(0, 400, size=(50, 3, 3))
    f = objective(c)
    assert f.shape == (50,)
    assert np.all((f <= 0) & (f >= -100))
    for i in range(50):
        assert f[i] == pytest.approx(objective(c[i:i + 1])[0])
    assert objective(np.zeros((0, 3, 3), int)).shape == (0,)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="counts"):
        objective(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="valid"):
        objective(np.zeros((1, 3, 3)), valid=[True, False])
    with pytest.raises(ValueError, match="observed view"):
        objective(np.ones((1, 2, 3)), valid=[False, False])
    with pytest.raises(ValueError, match="alpha"):
        objective(np.ones((1, 2, 3)), alpha=1.5)
