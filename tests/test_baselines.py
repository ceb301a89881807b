"""The paper's two other baselines: annealed PF (Deutscher & Reid) and Gaussian PF (Kotecha & Djuric)."""
import numpy as np
import pytest

from estimator import trackers
from estimator.trackers import (AnnealedParticleFilter, GaussianParticleFilter, annealing_beta, annealing_schedule,
                                layer_sizes, survival_rate, weighted_gaussian)
from scenes import layout

# ---------------------------------------------------------------- pure functions


def test_annealing_beta_hits_the_target_survival_rate():
    rng = np.random.default_rng(0)
    F = -np.abs(rng.normal(0, 3.0, 200)) - 40.0  # objective values in [-100, 0]
    for target in (0.2, 0.5, 0.8):
        b = annealing_beta(F, target)
        assert 0 < b < 1e4
        assert survival_rate(F, b) == pytest.approx(target, abs=1e-3)
    # a wider spread of F needs a smaller beta for the same survival rate
    assert annealing_beta(10 * F, 0.5) < annealing_beta(F, 0.5)


def test_annealing_beta_edge_cases():
    F = np.linspace(-50, -40, 30)
    assert survival_rate(F, 0.0) == 1.0
    # never below beta_min: a beta_min already past the target is returned unchanged
    b = annealing_beta(F, 0.5)
    assert annealing_beta(F, 0.5, beta_min=3 * b) == 3 * b
    # all F equal: no beta changes the weights -> beta_min, so later layers are not locked at beta_max
    assert annealing_beta(np.full(10, -20.0), 0.5, beta_min=0.3, beta_max=77.0) == 0.3
    betas = annealing_schedule([np.full(10, -20.0), F], 0.5)
    assert betas[1] == pytest.approx(b) and betas[1] < 1e4
    with pytest.raises(ValueError, match="target"):
        annealing_beta(F, 1.0)


def test_annealing_schedule_rises_as_the_layers_concentrate():
    """Synthetic layers whose F spread shrinks (what annealing does to the particle set): beta rises."""
    rng = np.random.default_rng(1)
    layers = [-30.0 + s * rng.normal(size=40) for s in (8.0, 4.0, 2.0, 1.0, 0.5)]
    betas = annealing_schedule(layers, target=0.5)
    assert np.all(np.diff(betas) > 0), betas
    for F, b in zip(layers, betas):
        assert survival_rate(F, b) == pytest.approx(0.5, abs=1e-3)
    # a layer that spreads out again keeps the previous beta (monotone schedule)
    betas2 = annealing_schedule(layers[:3] + [layers[0]], target=0.5)
    assert betas2[3] == betas2[2]


def test_layer_sizes_spend_the_budget_exactly():
    for budget, m in ((149, 5), (150, 5), (10, 5), (97, 3), (40, 1)):
        s = layer_sizes(budget, m)
        assert len(s) == m and s.sum() == budget and s.max() - s.min() <= 1
    np.testing.assert_array_equal(layer_sizes(149, 5), [30, 30, 30, 30, 29])
    with pytest.raises(ValueError, match="--budget"):
        layer_sizes(9, 5)


def test_weighted_gaussian_matches_numpy_and_adds_the_floor():
    rng = np.random.default_rng(2)
    P = rng.normal(size=(50, 4)) * [1.0, 2.0, 0.5, 3.0] + [1.0, -2.0, 0.0, 5.0]
    U = np.full(50, 1 / 50)
    mu, cov = weighted_gaussian(P, U)
    np.testing.assert_allclose(mu, P.mean(axis=0))
    np.testing.assert_allclose(cov, np.cov(P.T, bias=True), atol=1e-12)
    W = rng.uniform(size=50)
    W /= W.sum()
    mu, cov = weighted_gaussian(P, W, floor=[0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(mu, np.average(P, axis=0, weights=W))
    np.testing.assert_allclose(cov, np.cov(P.T, aweights=W, bias=True) + np.diag([0.01, 0.04, 0.09, 0.16]),
                               atol=1e-12)
    # one sample takes all the weight: the floor alone keeps the covariance positive definite
    W1 = np.eye(50)[7]
    mu, cov = weighted_gaussian(P, W1, floor=0.5)
    np.testing.assert_allclose(mu, P[7])
    np.testing.assert_allclose(cov, 0.25 * np.eye(4), atol=1e-12)
    with pytest.raises(ValueError, match="weighted_gaussian"):
        weighted_gaussian(P, W[:10])


def test_weighted_gaussian_treats_yaw_as_an_angle():
    P = np.zeros((4, layout.STATE_DIM))
    P[:, layout.YAW] = [np.pi - 0.1, -np.pi + 0.1, np.pi - 0.05, -np.pi + 0.05]  # straddling +-pi
    mu, cov = weighted_gaussian(P, np.full(4, 0.25), yaw_ref=3.0)
    assert abs(layout.wrap_angle(mu[layout.YAW] - np.pi)) < 1e-12
    assert -np.pi <= mu[layout.YAW] < np.pi
    assert cov[layout.YAW, layout.YAW] == pytest.approx(np.mean(np.square([0.1, 0.1, 0.05, 0.05])))


# ---------------------------------------------------------------- tracking a small rendered walk


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    from render.scorer import Scorer
    from scenes import body as body_mod
    from tools.cli import main
    from tools.dataset import open_dataset

    d = tmp_path_factory.mktemp("baselines")
    assert main(["generate", "--scene", "walk-loop", "--frames", "8", "--fps", "20", "--resolution", "320x240",
                 "--seed", "1", "--out", str(d / "ds"), "--quiet"]) == 0
    ds = open_dataset(d / "ds")
    body = body_mod.get_body(ds.subject, coarse=True)
    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as scorer:
        yield d, ds, body, scorer


def _track(walk, name, budget, seed=0, **opts):
    from estimator.trackers import make_tracker
    from tools.experiments import track

    _, ds, body, scorer = walk
    trk = make_tracker(name, scorer, None, budget=budget, seed=seed, **opts)
    return trk, track(ds, trk, 0, ds.n_frames, body.skeleton, progress=False)


def _static_error(walk) -> tuple[float, float]:
    """Mean and max error (mm) of a tracker that never moves from frame 0's true pose."""
    from scenes.skeleton import markers

    _, ds, body, _ = walk
    truth = np.asarray(ds.poses)
    est = np.repeat(truth[:1], len(truth), axis=0)
    err = np.linalg.norm(markers(est, body.skeleton) - np.asarray(ds.markers3d), axis=-1).mean(axis=-1)
    return float(err[1:].mean()), float(err.max())


@pytest.mark.parametrize("name,budget", [("apf", 103), ("gpf", 90)])
def test_baseline_tracks_within_budget_and_limits(walk, name, budget):
    trk, r = _track(walk, name, budget)
    err = r["errors_mm"]
    assert err[0] == 0.0 and len(err) == 8
    static, static_max = _static_error(walk)
    assert static > 100.0  # the body walks away from frame 0
    assert err[1:].mean() < 0.6 * static, (err, static)  # seeds 0-4: APF 90-119, GPF 102-146 vs 265 mm
    assert err.max() < 0.6 * static_max, (err, static_max)
    # exactly the budget of objective evaluations per frame
    np.testing.assert_array_equal(r["evaluations"][1:], budget)
    assert trk.evaluations_per_frame == budget and trk.evaluations == 7 * budget
    est = r["estimates"]
    yaw = est[:, layout.YAW]
    assert np.all((yaw >= -np.pi) & (yaw < np.pi))
    other = np.arange(layout.STATE_DIM) != layout.YAW
    assert np.all(est[:, other] >= layout.LOWER[other] - 1e-9) and np.all(est[:, other] <= layout.UPPER[other] + 1e-9)


@pytest.mark.parametrize("name", ["apf", "gpf"])
def test_baseline_is_reproducible_by_seed(walk, name):
    _, a = _track(walk, name, 50, seed=3)
    _, b = _track(walk, name, 50, seed=3)
    _, c = _track(walk, name, 50, seed=4)
    np.testing.assert_array_equal(a["estimates"], b["estimates"])
    assert not np.array_equal(a["estimates"][1:], c["estimates"][1:])


def test_apf_anneals_each_frame(walk):
    trk, _ = _track(walk, "apf", 103)
    assert len(trk.history_) == 7
    for h in trk.history_:
        b = np.array(h["betas"])
        assert len(b) == 5 and b[0] > 0
        assert np.all(np.diff(b) >= 0) and b[-1] > b[0], b  # beta rises across the layers
    # survival rate near the default 0.3 (Deutscher's alpha) in the first layer (its beta is not held up by a previous one)
    ess0 = np.array([h["ess"][0] for h in trk.history_]) / 21
    assert np.all(np.abs(ess0 - 0.3) < 0.1), ess0


def test_cli_estimate_runs_the_baselines(walk):
    from tools.cli import main
    from tools.experiments import read_run

    d = walk[0]
    assert main(["estimate", str(d / "ds"), "--tracker", "gpf", "--budget", "40", "--backend", "cpu",
                 "--out", str(d / "run_gpf"), "--quiet"]) == 0
    r = read_run(d / "run_gpf")
    assert r["settings"]["tracker"] == "gpf" and r["evaluations_per_frame"] == 40.0
    assert main(["estimate", str(d / "ds"), "--tracker", "apf", "--budget", "7", "--backend", "cpu",
                 "--out", str(d / "bad"), "--quiet"]) == 2
    assert not (d / "bad").exists()


def test_registry_and_bad_parameters():
    assert trackers.TRACKERS["apf"].cls is AnnealedParticleFilter and trackers.TRACKERS["gpf"].cls is GaussianParticleFilter
    from tools.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices
    tracker_arg = next(a for a in sub["estimate"]._actions if a.dest == "tracker")
    assert tuple(tracker_arg.choices) == trackers.TRACKER_NAMES == tuple(trackers.TRACKERS)
    for name, kind in trackers.TRACKERS.items():  # every name builds what it says
        if kind.cls is trackers.GIDRMBOTracker:
            with pytest.raises(ValueError, match="--model: the gidrmbo tracker needs a trained GIDRM model"):
                trackers.make_tracker(name, None, None)
            continue
        trk = trackers.make_tracker(name, None, None, budget=40)
        assert type(trk) is kind.cls and trk.motion == ("cv" if name.endswith("-cv") else "rw")
    with pytest.raises(ValueError, match="unknown tracker 'kf'; expected one of gidrmbo, pf, apf, gpf, pf-cv"):
        trackers.make_tracker("kf", None, None)
    with pytest.raises(ValueError, match="diffusion"):
        AnnealedParticleFilter(None, diffusion="linear")
    with pytest.raises(ValueError, match="n_particles"):
        AnnealedParticleFilter(None, n_particles=[10, 1, 10], layers=3)
    with pytest.raises(ValueError, match="covariance"):
        GaussianParticleFilter(None, covariance="sparse")
