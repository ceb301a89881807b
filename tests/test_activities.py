"""Several activities: the activity scenes, one model file holding a GIDRM per activity, and a tracker
that follows a motion that changes activity."""
import json

import numpy as np
import pytest

from tools.cli import main

FPS = "15"
ACTIVITIES = ["--activity", "walk=walk-straight", "--activity", "jog=jog-straight", "--activity", "stand=stand@5,stand@6,stand@7",
              "--activity", "turn=turn-left,turn-right", "--transitions", "walk:stand,stand:turn,turn:jog,jog:walk"]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("activities")
    assert main(["train", *ACTIVITIES, "--fps", FPS, "--seed", "5", "--max-iter", "60",
                 "--out", str(d / "act.npz"), "--quiet"]) == 0
    assert main(["generate", "--scene", "mixed", "--fps", FPS, "--resolution", "320x240", "--seed", "0",
                 "--out", str(d / "mixed"), "--quiet"]) == 0
    return d


def test_mixed_scene_changes_activity_smoothly():
    from scenes.presets import make_scene

    m = make_scene("mixed", fps=30, seed=1)
    segs = m.meta["activity_segments"]
    assert [s["activity"] for s in segs] == ["walk", "stand", "turn", "jog"]
    assert segs[0]["start"] == 0 and segs[-1]["stop"] == len(m)
    assert all(a["stop"] == b["start"] for a, b in zip(segs, segs[1:]))
    speed = np.linalg.norm(np.diff(m.poses[:, :2], axis=0), axis=1) * 30  # mm/s over the floor
    walk, stand, jog = (slice(s["start"] + 10, s["stop"] - 10) for s in (segs[0], segs[1], segs[3]))
    assert 1100 < np.median(speed[walk]) < 1500 and np.median(speed[stand]) < 100 and np.median(speed[jog]) > 2500
    assert speed.max() < 4500  # no jump where the pieces join
    turn = slice(segs[2]["start"], segs[2]["stop"])
    assert abs(np.unwrap(m.poses[turn, 3])[-1] - np.unwrap(m.poses[turn, 3])[0]) > np.deg2rad(100)
    assert np.abs(m.poses[:, :2]).max() < 2000  # inside the 4 m x 4 m capture area


def test_an_activity_model_is_one_npz_and_single_models_still_load(workdir, tmp_path):
    from estimator.activities import ActivityModel, load_model
    from estimator.gidrm import GIDRM

    model = load_model(workdir / "act.npz")
    assert isinstance(model, ActivityModel) and model.names == ["walk", "jog", "stand", "turn"]
    assert [model.names[k] for k in model.neighbours(model.index("stand"))] == ["walk", "turn"]
    with np.load(workdir / "act.npz", allow_pickle=False) as z:  # plain arrays and a JSON header
        assert json.loads(str(z["header"]))["format"] == "gidrmbo-activities"
    y = np.asarray(model.models[1].pose_.training_features_[:3])
    again = ActivityModel.load(workdir / "act.npz")
    np.testing.assert_array_equal(again.models[1].pose_.training_features_[:3], y)
    model.models[0].save(tmp_path / "walk.npz")
    assert isinstance(load_model(tmp_path / "walk.npz"), GIDRM)
    (tmp_path / "bad.npz").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="bad.npz"):
        load_model(tmp_path / "bad.npz")


def test_train_activity_bad_input_is_one_line(workdir, capsys):
    for argv in (["--activity", "walk"], ["--activity", "walk=walk-loop", "--scene", "walk-loop"],
                 ["--activity", "walk=walk-loop", "--transitions", "walk:run"]):
        assert main(["train", *argv, "--out", str(workdir / "x.npz"), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert ("--activity" in err or "--transitions" in err or "run" in err) and "\n" not in err
    assert not (workdir / "x.npz").exists()


def test_the_tracker_switches_within_10_frames_of_each_change(workdir):
    out = workdir / "run"
    assert main(["estimate", str(workdir / "mixed"), "--model", str(workdir / "act.npz"), "--backend", "cpu",
                 "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["activities"] == ["walk", "jog", "stand", "turn"]
    assert len(doc["activities"]) == len(doc["true_activities"]) == len(doc["errors_mm"])
    delays = doc["switch_delays"]
    assert [d["to"] for d in delays] == ["stand", "turn", "jog"]
    assert all(d["delay"] is not None and d["delay"] <= 10 for d in delays), delays
    assert doc["activity_accuracy"] >= 0.85
    # the budget: a frame's full search and probes within 1.5x GIDRMBO's 149, and the re-starts paid from the
    # rest (SelfStartingTracker lets them run ahead of 1.5x by at most 10 frames' worth)
    per_frame = np.asarray(doc["evaluations"][1:])
    assert np.median(per_frame) <= 1.5 * 149
    frames = len(per_frame)
    assert doc["evaluations_per_frame_with_starts"] <= 1.5 * 149 * (frames + 10) / frames
    report = workdir / "report"
    assert main(["report", str(out), "--out", str(report), "--overlay-frames", "2"]) == 0
    assert (report / "activities.png").stat().st_size > 1000
    assert "activity right" in (report / "report.md").read_text()


def test_one_way_turn_scenes_give_cycles_that_turn_one_way():
    from scenes.presets import make_scene
    from tools.training import training_windows

    for name, sign in (("turn-left", 1.0), ("turn-right", -1.0)):
        m = make_scene(name, fps=30, seed=5)
        rate = np.rad2deg(np.diff(np.unwrap(m.poses[:, 3]))) * 30  # deg/s
        assert np.all(sign * rate > 70) and np.all(sign * rate < 130), (name, rate.min(), rate.max())
        for a, b in training_windows(m):  # every training cycle turns one way
            assert np.all(sign * rate[a:b - 1] > 0)
    both = make_scene("turn", fps=30, seed=5)  # the two-way scene: its one cycle holds the change of direction
    rate = np.diff(np.unwrap(both.poses[:, 3]))
    (a, b), = training_windows(both)
    assert rate[a:b - 1].min() < 0 < rate[a:b - 1].max()


def test_a_scene_source_takes_its_own_seed(workdir, capsys):
    from estimator.activities import load_model
    from tools.commands.train import scene_and_seed

    assert scene_and_seed("stand@6", 0) == ("stand", 6) and scene_and_seed("stand", 3) == ("stand", 3)
    stand = load_model(workdir / "act.npz").models[2]
    assert len(stand.pose_.lengths_) == 3  # stand@5, stand@6, stand@7: three takes
    first = [np.asarray(stand.pose_.training_features_[int(sum(stand.pose_.lengths_[:k]))]) for k in range(3)]
    assert not np.allclose(first[0], first[1]) and not np.allclose(first[1], first[2])
    for bad in ("stand@x", "stand@-1", "@3"):
        assert main(["train", "--scene", bad, "--out", str(workdir / "y.npz"), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert "--scene" in err and "NAME@SEED" in err and "\n" not in err
    assert not (workdir / "y.npz").exists()


def test_a_standing_body_tracked_as_turning_is_soon_believed_standing(workdir):
    """The turning manifold holds a standing body well enough; the standing one must still win it back (its
    probes go on from their own last fit, and turn to the heading the other manifold left the body at)."""
    from estimator.activities import load_model
    from render.scorer import Scorer
    from scenes import body as body_mod
    from tools.dataset import open_dataset

    ds, model = open_dataset(workdir / "mixed"), load_model(workdir / "act.npz")
    segs = {s["activity"]: s for s in ds.metadata["motion_meta"]["activity_segments"]}
    start = segs["stand"]["start"] + 3
    with Scorer(body_mod.get_body("S1", coarse=True), ds.cameras, resolution=(160, 120), backend="cpu") as scorer:
        for seed in (0, 1):
            trk = model.make_tracker(scorer, seed=seed, fps=ds.fps, settle=0)  # believed turning, as after a switch
            trk.init(ds.poses[start])
            trk.resume(ds.poses[start], activity=model.index("turn"))
            for t in range(start + 1, start + 13):
                trk.step(list(np.asarray(ds.silhouettes[t])))
            assert "stand" in trk.activities_[-6:], (seed, trk.activities_)


def test_turned_around_turns_by_pi_swaps_the_sides_and_is_its_own_inverse():
    """The turn-around sample's pose: heading + pi, legs and arms swapped; twice is the identity."""
    from estimator.trackers import turned_around
    from scenes import layout

    y = np.zeros(layout.STATE_DIM)
    y[layout.YAW], y[layout.index("l_knee.flexion")] = 3.0, 0.4
    back = turned_around(y)
    assert abs(layout.wrap_angle(back[layout.YAW] - (3.0 - np.pi))) < 1e-12
    assert back[layout.index("r_knee.flexion")] == 0.4 and back[layout.index("l_knee.flexion")] == 0.0
    np.testing.assert_allclose(turned_around(back), y, atol=1e-12)


def test_the_activity_tracker_turns_a_backwards_standing_track_round(workdir):
    """Front and back of a standing body look alike; the turn-around sample turns a track that a re-start
    left facing backwards the right way round (without it, it stays backwards)."""
    from estimator.activities import load_model
    from estimator.trackers import turned_around
    from render.scorer import Scorer
    from scenes import body as body_mod
    from scenes import layout
    from tools.dataset import open_dataset

    ds, model = open_dataset(workdir / "mixed"), load_model(workdir / "act.npz")
    segs = {s["activity"]: s for s in ds.metadata["motion_meta"]["activity_segments"]}
    start = segs["stand"]["start"] + 5
    off = {}
    with Scorer(body_mod.get_body("S1", coarse=True), ds.cameras, resolution=(160, 120), backend="cpu") as scorer:
        for turn_check in (True, False):
            trk = model.make_tracker(scorer, seed=0, fps=ds.fps, settle=0, turn_check=turn_check)
            y0 = turned_around(ds.poses[start])
            trk.init(y0)
            trk.resume(y0, activity=model.index("stand"))
            for t in range(start + 1, start + 9):
                y = trk.step(list(np.asarray(ds.silhouettes[t])))
            off[turn_check] = abs(np.degrees(layout.wrap_angle(y[layout.YAW] - ds.poses[start + 8][layout.YAW])))
    assert off[True] < 30 and off[False] > 150, off
