"""Starting without the true first pose (`--init auto`), and starting again after losing the body."""
import json

import numpy as np
import pytest

from estimator.initialise import LostTrack, root_from_silhouettes, triangulate_rays
from tools.cli import main

FPS = "20"
SEEDS = (0, 1, 2)  # walk-loop starts at headings 133, 11 and -117 degrees


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("initialise")
    for seed in SEEDS:
        assert main(["generate", "--scene", "walk-loop", "--frames", "12" if seed else "24", "--fps", FPS,
                     "--resolution", "320x240", "--seed", str(seed), "--out", str(d / f"ds{seed}"), "--quiet"]) == 0
    assert main(["train", "--scene", "walk-loop", "--fps", FPS, "--seed", "9", "--max-iter", "60",
                 "--out", str(d / "model.npz"), "--quiet"]) == 0
    return d


def test_triangulated_rays_meet_at_their_point():
    p = np.array([300.0, -200.0, 900.0])
    C = np.array([[4000.0, 0, 1700], [0, 4500.0, 1800], [-3000.0, -3000.0, 1600]])
    np.testing.assert_allclose(triangulate_rays(C, p - C), p, atol=1e-6)


def test_root_from_silhouettes_is_near_the_pelvis(workdir):
    from tools.dataset import open_dataset

    ds = open_dataset(workdir / "ds0")
    for t in (0, 6):
        root = root_from_silhouettes(list(np.asarray(ds.silhouettes[t])), ds.cameras, 950.0)
        assert np.linalg.norm(root[:2] - np.asarray(ds.poses[t])[:2]) < 80.0  # mm over the floor
        assert root[2] == 950.0
    assert root_from_silhouettes([np.zeros((240, 320), bool)] * 3, ds.cameras, 950.0) is None


def test_lost_track_needs_several_frames():
    lost = LostTrack(f_drop=8.0, patience=3, max_offset_mm=350.0, offset_patience=2)
    assert not any(lost.update(-10.0, 50.0) for _ in range(5))
    assert [lost.update(-30.0, 50.0) for _ in range(3)] == [False, False, True]  # F low for 3 frames
    lost.reset()
    assert [lost.update(-10.0, 900.0) for _ in range(2)] == [False, True]  # far from the silhouettes


@pytest.mark.parametrize("seed", SEEDS)
def test_init_auto_lands_on_the_body_by_frame_10(workdir, seed):
    out = workdir / f"auto{seed}"
    assert main(["estimate", str(workdir / f"ds{seed}"), "--model", str(workdir / "model.npz"), "--init", "auto",
                 "--frames", "0:12", "--backend", "cpu", "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["init"] == "auto"
    err = np.array(doc["errors_mm"])
    assert err[0] > 0.0  # frame 0 is estimated, not copied from the truth
    assert err[10] < 100.0 and err[10:].max() < 100.0, err.round()
    start = doc["starts"][0]
    assert start["frame"] == 0 and start["reason"] == "start" and start["evaluations"] == doc["evaluations"][0]
    assert doc["evaluations_per_frame_with_starts"] == pytest.approx(sum(doc["evaluations"]) / 11)


def test_a_track_dropped_1_m_away_is_found_again_within_10_frames(workdir):
    from estimator.gidrm import GIDRM
    from estimator.initialise import SelfStartingTracker
    from render.scorer import Scorer
    from scenes.body import get_body
    from scenes.skeleton import markers
    from tools.dataset import open_dataset
    from estimator.trackers import make_tracker

    ds = open_dataset(workdir / "ds0")
    truth, sil = np.asarray(ds.poses), np.asarray(ds.silhouettes)
    body = get_body("S1", coarse=True)
    errors = {}
    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as scorer:
        for restart in (True, False):
            trk = SelfStartingTracker(make_tracker("gidrmbo", scorer, GIDRM.load(workdir / "model.npz"),
                                                   fps=ds.fps), restart=restart)
            trk.init(truth[0])
            est = [truth[0]]
            for t in range(1, len(truth)):
                if t == 8:  # the track is reset to a wrong pose 1 m away, turned by 1 rad
                    wrong = est[-1].copy()
                    wrong[0] += 1000.0
                    wrong[3] += 1.0
                    trk.inner.resume(wrong)
                est.append(trk.step(list(sil[t])))
            errors[restart] = np.linalg.norm(markers(np.array(est), body.skeleton) - ds.markers3d[:], axis=-1).mean(-1)
            if restart:
                assert any(s["frame"] >= 8 and s["reason"] != "start" for s in trk.starts_), trk.starts_
    assert errors[True][18:].max() < 100.0, errors[True].round()
    assert errors[False][18:].min() > 300.0  # without the re-start it stays lost


def test_init_auto_needs_gidrmbo(workdir, capsys):
    assert main(["estimate", str(workdir / "ds1"), "--tracker", "pf", "--init", "auto",
                 "--out", str(workdir / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--init auto" in err and "\n" not in err
    assert not (workdir / "x").exists()


def test_after_a_blackout_it_searches_at_once_and_is_on_the_body(workdir):
    """Every camera blocked for 9 frames: on the first frame seen again the tracker searches at once
    (reason 'gap', paid from the budget) and is on the body in that frame; with gap_frames=0 it does not."""
    from estimator.gidrm import GIDRM
    from estimator.initialise import SelfStartingTracker
    from render.scorer import Scorer
    from scenes.body import get_body
    from tools.dataset import open_dataset
    from tools.experiments import track
    from estimator.trackers import make_tracker

    ds = open_dataset(workdir / "ds0")
    body = get_body("S1", coarse=True)
    blackout = lambda t, masks: [None] * len(masks) if 6 <= t < 15 else masks  # noqa: E731
    runs = {}
    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as scorer:
        for gap_frames in (5, 0):
            trk = SelfStartingTracker(make_tracker("gidrmbo", scorer, GIDRM.load(workdir / "model.npz"), fps=ds.fps),
                                      gap_frames=gap_frames)
            runs[gap_frames] = (track(ds, trk, 0, ds.n_frames, body.skeleton, progress=False, occlude=blackout),
                                trk.starts_)
    res, starts = runs[5]
    gap = [s for s in starts if s["reason"] == "gap"]
    assert [s["frame"] for s in gap] == [15], starts
    assert res["evaluations"][15] >= gap[0]["evaluations"]  # paid in the frame it was made
    assert (res["evaluations"][6:15] == 0).all()  # blackout frames cost nothing
    assert res["errors_mm"][15] < 100.0, res["errors_mm"].round()
    assert not any(s["reason"] == "gap" for s in runs[0][1])


def test_a_long_shadow_does_not_pull_the_track_off_the_body(workdir):
    """A shadow twice the body's height moves the silhouettes' centre off the body: the offset test then
    asks for a re-start placed there, which scores lower than the track and is refused (and the offset
    test is muted), so the track stays on the body."""
    from estimator.gidrm import GIDRM
    from estimator.initialise import SelfStartingTracker
    from render.scorer import Scorer
    from scenes.body import get_body
    from tools import inject as inj
    from tools.dataset import open_dataset
    from tools.experiments import track
    from estimator.trackers import make_tracker

    out = workdir / "shadow"
    if not out.exists():
        inj.inject("noise", workdir / "ds0", out, which="shadow", strength=2.0, seed=0)
    ds = open_dataset(out)
    body = get_body("S1", coarse=True)
    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as scorer:
        trk = SelfStartingTracker(make_tracker("gidrmbo", scorer, GIDRM.load(workdir / "model.npz"), fps=ds.fps))
        res = track(ds, trk, 0, ds.n_frames, body.skeleton, progress=False)
    restarts = [s for s in trk.starts_ if s["reason"] != "start"]
    assert any(s["reason"] == "offset" and not s["taken"] for s in restarts), restarts  # asked for, refused
    for s in restarts:  # a re-start is taken exactly when it scores higher than the track's own step
        assert s["taken"] == (s["F"] > s["track_F"]), s
    assert res["errors_mm"].mean() < 80.0, res["errors_mm"].round()


def test_a_restart_searches_the_training_poses_with_the_fitted_style(workdir):
    """Once GIDRMBO has fitted the subject's style, a re-start's candidates carry it (else the search would
    start from the training actor's arms and lose the offset at every re-start)."""
    from estimator.gidrm import GIDRM
    from estimator.initialise import SelfStartingTracker, global_search, training_poses
    from estimator.trackers import STYLE_DOFS, GIDRMBOTracker
    from render.scorer import Scorer
    from scenes import layout
    from scenes.body import get_body
    from tools.dataset import open_dataset

    ds = open_dataset(workdir / "ds0")
    model = GIDRM.load(workdir / "model.npz")
    masks = list(np.asarray(ds.silhouettes[0]))
    offset = np.zeros(layout.STATE_DIM)
    offset[[layout.index(n) for n in STYLE_DOFS]] = 0.2
    seen = []

    def score(Y):
        seen.append(np.array(Y))
        return -np.abs(Y[:, layout.POSE]).sum(axis=1)

    for off in (None, offset):
        seen.clear()
        res = global_search(score, [model], masks, ds.cameras, 950.0, offset=off)
        expected = training_poses(model) if off is None else layout.clip_to_limits(training_poses(model) + off)
        first = seen[0][:, layout.POSE]  # the candidates: training poses at every heading
        assert all(np.isclose(expected[:, layout.POSE], c).all(axis=1).any() for c in first)
        assert res is not None and np.isfinite(res.F)
    with Scorer(get_body("S1", coarse=True), ds.cameras, resolution=(80, 60), backend="cpu") as sc:
        trk = SelfStartingTracker(GIDRMBOTracker(model, sc, style_frames=10), restart=True)
        trk.init(np.asarray(ds.poses[0]))
        assert trk._style_offset() is None  # no style fitted yet
        trk.inner.style_ = offset[model.pose_.slice]
        np.testing.assert_array_equal(trk._style_offset(), offset)


def test_a_gap_search_refines_the_tracks_own_estimate_too(workdir):
    """The search after a blackout also refines the track's estimate, moved to the silhouettes' centre:
    with a score that rewards only that pose's heading and joints, the result comes from it (the training
    frames at 12 headings do not hold that heading), and it costs StartParams.evaluations(extra=1)."""
    from estimator.gidrm import GIDRM
    from estimator.initialise import StartParams, global_search, root_from_silhouettes
    from scenes import layout
    from tools.dataset import open_dataset

    ds = open_dataset(workdir / "ds0")
    model = GIDRM.load(workdir / "model.npz")
    masks = list(np.asarray(ds.silhouettes[4]))
    track_y = np.asarray(ds.poses[4], dtype=np.float64).copy()
    track_y[layout.YAW] = 0.13  # between the searched headings (every 30 degrees)
    track_y[0:2] += [400.0, -300.0]  # the coasted place, off the body
    centre = root_from_silhouettes(masks, ds.cameras, 950.0)
    n = [0]

    def score(Y):
        n[0] += len(Y)
        return -np.abs(Y[:, 3:] - track_y[3:]).sum(axis=1) - np.linalg.norm(Y[:, 0:2] - centre[0:2], axis=1) / 100

    plain = global_search(score, [model], masks, ds.cameras, 950.0, rng=np.random.default_rng(0))
    n[0] = 0
    res = global_search(score, [model], masks, ds.cameras, 950.0, rng=np.random.default_rng(0),
                        extra=track_y[None])
    assert n[0] == res.evaluations == StartParams().evaluations([model], extra=1)
    assert res.F >= -1e-9 and plain.F < -0.1, (res.F, plain.F)  # the track's estimate, at the centre, wins
    assert abs(res.y[layout.YAW] - 0.13) < 0.05 and np.linalg.norm(res.y[0:2] - centre[0:2]) < 100.0
