"""GIDRMBO's predicted pose (GIDRMBOTracker predict_pose): each frame's search starts from the pose the pose
GPDM predicts one frame on, not from the previous frame's pose; off in the paper's setting."""
import numpy as np
import pytest

from estimator.gidrm import GIDRM
from estimator.trackers import GIDRMBOTracker
from scenes import layout
from scenes.assets import shared_data_dir
from tools.cli import main

SHARED = shared_data_dir()
needs_takes = pytest.mark.skipif(
    SHARED is None or not (SHARED / "motions" / "deepmimic").is_dir() or not (SHARED / "motions" / "cmu").is_dir(),
    reason="shared DeepMimic and CMU takes absent (set GIDRMBO_SHARED_DATA or ../shared/data)")


class _NoScorer:
    """The tracker's constructor keeps a scorer; the pose prediction never scores."""


@pytest.fixture(scope="module")
def walk_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("predict")
    assert main(["train", "--scene", "walk-loop", "--fps", "30", "--out", str(d / "walk.npz"), "--quiet"]) == 0
    return GIDRM.load(d / "walk.npz")


def _training_poses(model):
    return np.asarray(model.pose_.inverse_transform(model.pose_.X_))


def test_the_predicted_pose_is_the_next_training_pose(walk_model):
    """From each training frame's pose the prediction lands near the next frame's pose, much nearer than the
    frame it came from (one step of a walk at 30 fps moves the joints by about 0.1 rad)."""
    trk = GIDRMBOTracker(walk_model, _NoScorer(), fps=30)
    trk.style_ = None  # as init() leaves it, before a style is fitted
    P = _training_poses(walk_model)
    y = np.zeros(layout.STATE_DIM)
    to_next, to_same = [], []
    for i in range(len(P) - 1):
        y[walk_model.pose_.slice] = P[i]
        pred = trk._predicted_pose(y)
        to_next.append(np.linalg.norm(pred - P[i + 1]))
        to_same.append(np.linalg.norm(pred - P[i]))
    assert np.median(to_next) < 0.5 * np.median(to_same), (np.median(to_next), np.median(to_same))
    lo, hi = layout.LOWER[walk_model.pose_.slice], layout.UPPER[walk_model.pose_.slice]
    assert np.all(pred >= lo) and np.all(pred <= hi)


def test_the_predicted_pose_carries_the_style(walk_model):
    """With a style offset fitted, the prediction is the manifold's prediction of the pose without the offset,
    plus the offset (within the joint limits)."""
    trk = GIDRMBOTracker(walk_model, _NoScorer(), fps=30)
    trk.style_ = None
    P = _training_poses(walk_model)
    y = np.zeros(layout.STATE_DIM)
    y[walk_model.pose_.slice] = P[3]
    plain = trk._predicted_pose(y)
    style = np.zeros(len(P[3]))
    style[[layout.index("l_shoulder.abduction") - layout.POSE.start, layout.index("l_elbow.flexion") - layout.POSE.start]] = 0.1
    trk.style_ = style
    y[walk_model.pose_.slice] = P[3] + style
    lo, hi = layout.LOWER[walk_model.pose_.slice], layout.UPPER[walk_model.pose_.slice]
    np.testing.assert_allclose(trk._predicted_pose(y), np.clip(plain + style, lo, hi), atol=1e-9)


@pytest.fixture(scope="module")
def jog(real_jog):
    """The real jog-1 (2.8 m/s, 94 mm a frame) and a model of CMU subject 2's jog (conftest.real_jog)."""
    return real_jog


def _pelvis_height_offset(jog, predict_pose, seed):
    """How far (mm) the estimated pelvis sits above the true one, on average, and the mean error (mm); with
    the style fit, as GIDRMBO runs by default."""
    from render.scorer import Scorer
    from scenes.body import get_body
    from tools.dataset import open_dataset
    from tools.experiments import track

    ds = open_dataset(jog / "ds").load()
    body = get_body("S1", coarse=True)
    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as sc:
        trk = GIDRMBOTracker(GIDRM.load(jog / "model.npz"), sc, seed=seed, fps=ds.fps, predict_pose=predict_pose,
                             style_frames=10)
        r = track(ds, trk, 0, ds.n_frames, body.skeleton, progress=False)
    dz = np.asarray(r["estimates"])[1:, 2] - np.asarray(ds.poses)[1:, 2]
    return float(np.mean(dz)), float(np.mean(r["errors_mm"][1:]))


@needs_takes
def test_the_predicted_pose_keeps_a_jog_down_on_its_legs(jog):
    """Started from the previous pose, the root search judges each new place with a body one frame behind,
    and on a jog (94 mm a frame) the best fit it finds lifts the pelvis and bends the pose to make up for
    it: the estimate sits 12-18 mm too high. Started from the predicted pose it sits within 10 mm (measured
    on seeds 0-3: 16.7 -> 3.9 mm on average). The error in mm is measured in Experiment A (jog-1..2, 20
    seeds: 68.3 -> 57.1 mm)."""
    off = [_pelvis_height_offset(jog, False, seed) for seed in (0, 1)]
    on = [_pelvis_height_offset(jog, True, seed) for seed in (0, 1)]
    dz_off, dz_on = np.mean([o[0] for o in off]), np.mean([o[0] for o in on])
    assert dz_on < dz_off - 5.0 and abs(dz_on) < 10.0, (dz_on, dz_off)
    assert max(o[1] for o in on) < 120, on


def test_the_paper_search_starts_from_the_previous_pose(walk_model):
    from estimator.activities import ActivityModel
    from estimator.trackers import make_tracker
    from tools.experiments import PAPER_SEARCH

    assert GIDRMBOTracker(walk_model, _NoScorer()).predict_pose
    assert not make_tracker("gidrmbo", _NoScorer(), walk_model, **PAPER_SEARCH).predict_pose
    # several activities: the probes start where the full searches start, either way
    acts = ActivityModel({"a": walk_model, "b": walk_model})
    for on in (True, False):
        trk = make_tracker("gidrmbo", _NoScorer(), acts, predict_pose=on)
        assert {t.predict_pose for t in trk.trackers + trk.probe_trackers} == {on}


@needs_takes
def test_estimate_records_where_the_search_starts(jog, tmp_path):
    from tools.experiments import read_run

    for opts, expected in (([], True), (["--paper-search"], False)):
        out = tmp_path / f"run{len(opts)}"
        assert main(["estimate", str(jog / "ds"), "--model", str(jog / "model.npz"), *opts, "--frames", "0:3",
                     "--backend", "cpu", "--out", str(out), "--quiet"]) == 0
        assert read_run(out)["settings"]["predict_pose"] is expected
    assert main(["estimate", str(jog / "ds"), "--tracker", "pf", "--frames", "0:3", "--backend", "cpu",
                 "--out", str(tmp_path / "run_pf"), "--quiet"]) == 0
    assert "predict_pose" not in read_run(tmp_path / "run_pf")["settings"]
