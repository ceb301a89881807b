"""The relative root (scenes.rootmotion): exact inverse, invariance to where the person walks and which
way they head, in the model and in tracking; and the baselines' constant-velocity motion model."""
from types import SimpleNamespace

import numpy as np
import pytest

from scenes import rootmotion
from estimator.gidrm import GIDRM
from scenes import layout
from tests.test_gidrm import synth_walk


def _moved(Y, turn_deg=0.0, shift=(0.0, 0.0)):
    """The same motion turned about the vertical through the origin, then shifted on the floor (mm)."""
    Y = np.array(Y, dtype=np.float64)
    c, s = np.cos(np.deg2rad(turn_deg)), np.sin(np.deg2rad(turn_deg))
    Y[:, 0:2] = Y[:, 0:2] @ np.array([[c, -s], [s, c]]).T + np.asarray(shift)
    Y[:, layout.YAW] = layout.wrap_angle(Y[:, layout.YAW] + np.deg2rad(turn_deg))
    return Y


def test_integrate_inverts_root_motion_across_the_yaw_wrap():
    Y = synth_walk(200)[:, :6]  # a circle: the heading passes +-pi every 80 frames
    M = rootmotion.root_motion(Y, 30.0, 950.0)
    back = rootmotion.integrate_sequence(Y[0], M, 1 / 30.0, 950.0)
    np.testing.assert_allclose(back[:, :3], Y[:, :3], atol=1e-8)
    np.testing.assert_allclose(layout.wrap_angle(back[:, 3] - Y[:, 3]), 0.0, atol=1e-12)
    # one step of integrate is the inverse of one row of root_motion
    np.testing.assert_allclose(rootmotion.integrate(Y[40], M[41], 1 / 30.0, 950.0)[:3], Y[41, :3], atol=1e-9)
    # walking on a circle, each step a chord seen from the last heading: R sin(th) forward, R (1 - cos th) left
    th = 2 * np.pi / 80
    assert np.allclose(M[1:, 0] * 950.0, 1500.0 * np.sin(th) * 30.0, rtol=1e-9)
    assert np.allclose(M[1:, 1] * 950.0, 1500.0 * (1 - np.cos(th)) * 30.0, rtol=1e-9)
    assert np.allclose(M[1:, 3], 2 * np.pi / 80 * 30.0)
    with pytest.raises(ValueError, match="root sequence"):
        rootmotion.root_motion(np.zeros((4, 5)), 30.0, 950.0)


def test_training_on_a_moved_and_turned_motion_gives_the_same_model():
    Y = synth_walk(60)
    a = GIDRM(max_iter=40).fit(Y)
    b = GIDRM(max_iter=40).fit(_moved(Y, turn_deg=137.0, shift=(2500.0, -1800.0)))
    for sa, sb in ((a.root_, b.root_), (a.pose_, b.pose_)):
        np.testing.assert_allclose(sb.X_, sa.X_, atol=1e-6)
    # the paper's absolute root is not invariant: the same motion elsewhere is another model
    c = GIDRM(max_iter=40, root="absolute").fit(Y)
    d = GIDRM(max_iter=40, root="absolute").fit(_moved(Y, turn_deg=137.0, shift=(2500.0, -1800.0)))
    assert not np.allclose(c.root_.X_, d.root_.X_, atol=1e-3)


@pytest.fixture(scope="module")
def real_walk_model():
    from scenes import assets

    if assets.shared_data_dir() is None:
        pytest.skip("the real walking takes are development data (../shared/data or GIDRMBO_SHARED_DATA) and are absent")
    from tools.training import default_sources, train_model

    return train_model(default_sources("walk"), max_frames=80, max_iter=200)


def _moved_rig(cams, turn_deg=0.0, shift=(0.0, 0.0)):
    """The cameras carried along with :func:`_moved` (the whole scene moved rigidly)."""
    from dataclasses import replace

    c, s = np.cos(np.deg2rad(turn_deg)), np.sin(np.deg2rad(turn_deg))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    sh = np.array([shift[0], shift[1], 0.0])
    return [replace(k, R=k.R @ Rz.T, t=k.t - k.R @ Rz.T @ sh) for k in cams]


def _track_ways(model, ways, frames=31, seeds=(0, 1, 2)):
    """Mean 15-marker error (mm, over seeds) of GIDRMBO on the real walk-2 moved each way (name -> (turn, shift,
    move the rig too))."""
    from estimator.trackers import GIDRMBOTracker
    from render.scorer import Scorer
    from render.silhouettes import Renderer
    from scenes.body import get_body
    from scenes.cameras import humaneva3
    from scenes.skeleton import markers
    from scenes.trials import make_trial
    from tools.experiments import track

    Y0 = make_trial("walk-2", frames=frames, fps=30).poses
    body, coarse = get_body("S1"), get_body("S1", coarse=True)
    errors = {}
    for name, (turn, shift, with_rig) in ways.items():
        Y = _moved(Y0, turn, shift)
        cams = _moved_rig(humaneva3(320, 240), turn, shift) if with_rig else humaneva3(320, 240)
        with Renderer(body, cams) as r, Scorer(coarse, cams, resolution=(160, 120), backend="cpu") as sc:
            ds = SimpleNamespace(poses=Y, silhouettes=r.render(Y)["silhouette"], markers3d=markers(Y, body.skeleton))
            errors[name] = float(np.mean([
                track(ds, GIDRMBOTracker(model, sc, seed=seed, fps=30), 0, len(Y), coarse.skeleton,
                      progress=False)["errors_mm"][1:].mean() for seed in seeds]))
    print("mean error:", {k: round(v, 1) for k, v in errors.items()})
    return errors


def test_one_model_tracks_a_walk_wherever_it_happens(real_walk_model):
    """The same real walk as captured, turned by 90 degrees and shifted by 1.5 m, the cameras carried along
    (so that the images are the same): errors within 1.2x of each other. With the cameras left where
    they stand the views differ, and the errors with them, but every way stays tracked."""
    carried = _track_ways(real_walk_model, {"captured": (0, (0, 0), True), "turned 90": (90, (0, 0), True),
                                            "shifted 1.5 m": (0, (1500, 0), True)})
    assert max(carried.values()) <= 1.2 * min(carried.values()), carried
    fixed = _track_ways(real_walk_model, {"turned 90, fixed rig": (90, (0, 0), False),
                                          "shifted 1.5 m, fixed rig": (0, (0, 1500), False)}, seeds=(0,))
    assert max(list(carried.values()) + list(fixed.values())) < 70, (carried, fixed)


# ---------------------------------------------------------------- baselines' constant-velocity model

class _FlatScorer:
    """A scorer stand-in whose objective is flat: the particles move by the motion model alone."""

    valid = np.array([True])

    def observe(self, masks):
        pass

    def score(self, Y):
        return np.zeros(len(Y))


@pytest.mark.parametrize("name", ["pf", "apf", "gpf"])
def test_constant_velocity_baselines_keep_moving_at_the_last_velocity(name):
    from estimator.trackers import make_tracker

    y0 = layout.clip_to_limits(np.zeros((1, 40)))[0]
    y0[2] = 900.0
    v = np.zeros(40)
    v[0], v[layout.YAW] = 40.0, 0.02
    for motion in ("cv", "rw"):
        trk = make_tracker(name if motion == "rw" else f"{name}-cv", _FlatScorer(), None, budget=400, seed=0)
        expect = trk.velocity_gain if motion == "cv" else 0.0
        assert trk.motion == motion and (motion == "rw" or expect > 0)
        trk.init(y0)
        trk.y_prev_, trk.y_ = y0 - v, y0.copy()  # as if it had just moved by v
        y = trk._update()
        assert y[0] == pytest.approx(expect * 40.0, abs=6.0), (name, motion, y[0])
        assert y[layout.YAW] == pytest.approx(expect * 0.02, abs=0.006)
    with pytest.raises(ValueError, match="motion"):
        make_tracker(name, _FlatScorer(), None, motion="ballistic")


def test_paper_search_spends_the_default_budget_without_root_only_samples():
    from estimator.trackers import GIDRMBOTracker
    from tools.experiments import PAPER_SEARCH

    paper, default = GIDRMBOTracker(None, None, **PAPER_SEARCH), GIDRMBOTracker(None, None)
    assert paper.h_root == 0 and paper.anchor == "latent" and default.h_root > 0
    assert paper.evaluations_per_frame == default.evaluations_per_frame == 149
    with pytest.raises(ValueError, match="anchor"):
        GIDRMBOTracker(None, None, anchor="nearest")
