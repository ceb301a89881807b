"""HumanEva-like trials: disjoint windows of real takes, registered as scenes, plausible, in the area."""
from __future__ import annotations

import numpy as np
import pytest

from scenes import layout, trials
from scenes.bvh import load_bvh
from scenes.plausibility import gait_stats
from scenes.assets import shared_data_dir

SHARED = shared_data_dir()
needs_dm = pytest.mark.skipif(SHARED is None or not (SHARED / "motions" / "deepmimic").is_dir(),
                              reason="shared DeepMimic clips absent (set GIDRMBO_SHARED_DATA or ../shared/data)")


def test_windows_are_disjoint_and_named_like_humaneva():
    assert set(trials.TEST_TRIALS) == {"walk-1", "walk-2", "walk-3", "jog-1", "jog-2"}
    assert trials.TRAINING_WINDOWS and trials.windows_disjoint()
    # a deliberate overlap is detected
    t = trials.TRIALS["walk-1"]
    bad = dict(trials.TRIALS, x=trials.Trial("x", t.clip, 5.0, 7.0))
    orig = trials.TRIALS
    try:
        trials.TRIALS = bad
        assert not trials.windows_disjoint()
    finally:
        trials.TRIALS = orig


def test_trials_are_registered_scenes():
    from scenes import presets

    for n in trials.TRIALS:
        assert n in presets.SCENES
    with pytest.raises(KeyError, match="unknown trial"):
        trials.make_trial("walk-9")


@needs_dm
def test_walk_trials_share_no_frames_with_training():
    fps = 30.0
    wins = {n: trials.source_window(n, fps) for n in trials.TRIALS if trials.TRIALS[n].clip.startswith("humanoid3d_long")}
    by_clip = {}
    for n, (a, b) in wins.items():
        by_clip.setdefault(trials.TRIALS[n].clip, []).append((a, b, n))
    for spans in by_clip.values():
        spans.sort()
        for (a0, b0, n0), (a1, b1, n1) in zip(spans, spans[1:]):
            assert b0 <= a1, (n0, n1)
    # and by content: no training pose (pose sub-vector) equals any test pose
    train = np.concatenate([trials.make_trial(n, fps=fps).poses[:, layout.POSE] for n in ("walk-train", "walk-train-2")])
    for n in ("walk-1", "walk-2", "walk-3"):
        test = trials.make_trial(n, fps=fps).poses[:, layout.POSE]
        d = np.min(np.linalg.norm(test[:, None, :] - train[None, ::3, :], axis=-1))
        assert d > 1e-6, n


@needs_dm
@pytest.mark.parametrize("name,lo,hi", [("walk-1", 0.8, 1.2), ("walk-2", 0.8, 1.2), ("walk-3", 0.75, 1.2),
                                        ("jog-1", 2.5, 3.5), ("jog-2", 2.5, 3.5)])
def test_trials_are_plausible_and_in_the_capture_area(name, lo, hi):
    m = trials.make_trial(name, fps=60.0, subject="S2")
    assert m.subject == "S2" and m.fps == 60.0 and m.meta["trial"] == name and "DeepMimic" in m.meta["attribution"]
    st = gait_stats(m)
    assert lo <= st["speed_mps"] <= hi
    assert -1.0 <= st["knee_flexion_deg"][0] and st["knee_flexion_deg"][1] <= 110.0
    assert st["stance_slide_mps"] < 0.15 * st["speed_mps"]
    xy = m.poses[:, 0:2]
    assert np.all(np.abs(xy) <= 2300.0)  # inside a ~4 m x 4 m area centred on the origin
    assert np.allclose(0.5 * (xy.min(0) + xy.max(0)), 0.0, atol=1e-6)
    assert len(m) >= 50  # at least the 50 consecutive frames of Experiment A
    assert m.window(0, 50).poses.shape == (50, 40)
    with pytest.raises(ValueError, match="field 'frames'"):
        trials.make_trial(name, frames=100000)


@pytest.mark.skipif(SHARED is None or not (SHARED / "motions" / "cmu" / "02_03.bvh").is_file(),
                    reason="shared CMU BVH takes absent (set GIDRMBO_SHARED_DATA or ../shared/data)")
def test_cmu_jog_training_window_leaves_out_the_tpose_line_and_jogs():
    """The BVH training window leaves out the cgspeed T-pose reference line (the reader drops it): no
    jump between its first two frames, and a jogging speed."""
    m = trials.make_trial("jog-train-cmu", fps=30.0)
    full = load_bvh(trials.clip_path("02_03.bvh"), 30.0, "S1", reference_line="keep")
    P, F = m.poses[:, layout.POSE], full.poses[:, layout.POSE]
    steps = np.abs(np.diff(P, axis=0)).max(axis=1)  # radians per frame, largest joint
    assert steps[0] < 2 * np.median(steps)  # the first step is a jogging step, not a jump
    assert np.abs(F[1] - F[0]).max() > 4 * steps.max()  # the reference line, kept, is a jump
    assert m.meta.get("reference_line_dropped") and not full.meta.get("reference_line_dropped")
    stats = gait_stats(m)
    assert 2.0 < stats["speed_mps"] < 3.2
    assert m.meta["format"] == "bvh" and "mocap.cs.cmu.edu" in m.meta["attribution"]
