"""Procedural gait and the loop scenes: closed cycles, heading, speed, planted feet, flight."""
import numpy as np
import pytest

from scenes import gait, layout
from scenes.presets import list_scenes, make_scene
from scenes.skeleton import Skeleton, forward_kinematics, site_positions

ANKLE = {"l": 13, "r": 16}


def _soles_and_ankles(m):
    sk = Skeleton.from_subject(m.subject)
    Rg, pg = forward_kinematics(m.poses, sk)
    sole = {s: np.minimum(site_positions(Rg, pg, sk, f"{s}_heel")[:, 2], site_positions(Rg, pg, sk, f"{s}_toe")[:, 2])
            for s in "lr"}
    return sole, {s: pg[:, ANKLE[s]] for s in "lr"}


def _stance_skate(m):
    """Median horizontal ankle speed (mm/s) while that foot is the lowest and on the floor."""
    sole, ank = _soles_and_ankles(m)
    out = []
    for s, o in (("l", "r"), ("r", "l")):
        v = np.linalg.norm(np.diff(ank[s][:, :2], axis=0), axis=1) * m.fps
        on = ((sole[s] < sole[o]) & (sole[s] < 20.0))[:-1]
        assert on.sum() > 0.2 * len(on)
        out.append(np.median(v[on]))
    return max(out)


@pytest.mark.parametrize("name", ["walk-loop", "jog-loop"])
def test_loop_is_a_closed_cycle_in_both_subvectors(name):
    m = make_scene(name, subject="S2", seed=1)
    lap = m.meta["lap_frames"]
    assert len(m) == lap
    longer = make_scene(name, frames=lap + 1, subject="S2", seed=1)
    np.testing.assert_array_equal(longer.poses[:lap], m.poses)
    d = longer.poses[lap] - longer.poses[0]
    d[layout.YAW] = layout.wrap_angle(d[layout.YAW])
    assert np.abs(d[layout.ROOT]).max() < 1e-6 and np.abs(d[layout.POSE]).max() < 1e-9
    # continuity across the seam: the step lap-1 -> lap (= 0) looks like any other step
    P = np.concatenate([m.poses, m.poses[:1]])
    steps = np.diff(P, axis=0)
    steps[:, layout.YAW] = layout.wrap_angle(steps[:, layout.YAW])
    seam = np.abs(steps[-1])
    assert np.all(seam <= np.abs(steps[:-1]).max(axis=0) + 1e-9)
    assert np.abs(steps).max() < 60.0  # mm or rad per frame: no jumps


@pytest.mark.parametrize("name,speed", [("walk-loop", 1300.0), ("jog-loop", 3000.0)])
def test_heading_follows_the_path_and_speed_is_near_requested(name, speed):
    m = make_scene(name, fps=60.0, seed=2)
    P = m.poses
    lap_s = len(m) / m.fps
    length = m.meta["path"]["length_mm"]
    assert abs(length / lap_s - speed) < 0.06 * speed
    # the pelvis stays in the 4 m x 4 m capture area
    assert np.abs(P[:, 0]).max() < 2000 and np.abs(P[:, 1]).max() < 2000
    # heading vs direction of travel, averaged over one gait cycle (removes sway)
    cyc = int(round(m.fps / m.meta["cadence_hz"]))
    xy = np.concatenate([P[:, :2], P[:cyc, :2]])
    vel = xy[cyc:] - xy[:-cyc]
    travel = np.arctan2(vel[:, 1], vel[:, 0])
    yaw = np.unwrap(P[:, layout.YAW])
    yaw_mean = np.array([np.mean(np.unwrap(np.concatenate([yaw, yaw[:cyc] + 2 * np.pi]))[i:i + cyc + 1])
                         for i in range(len(P))])
    err = np.abs(layout.wrap_angle(yaw_mean - travel))
    assert np.rad2deg(err).max() < 10.0
    # counter-clockwise: the yaw turns by +2 pi over the lap
    total = np.sum(layout.wrap_angle(np.diff(np.concatenate([P[:, layout.YAW], P[:1, layout.YAW]]))))
    assert total == pytest.approx(2 * np.pi, abs=1e-6)


@pytest.mark.parametrize("name,limit", [("walk-loop", 0.07), ("jog-loop", 0.08)])
def test_stance_feet_do_not_skate_on_the_loop(name, limit):
    m = make_scene(name, subject="S1", fps=120.0)
    assert _stance_skate(m) < limit * m.meta["speed_mm_s"]


@pytest.mark.parametrize("kind", ["walk", "jog"])
def test_stance_feet_planted_on_a_straight_line(kind):
    cyc = gait.gait_cycle(kind, subject="S3")
    m = cyc.motion_along(gait.LinePath(), 480, 120.0)
    assert _stance_skate(m) < 0.045 * cyc.speed
    # the progression advances one stride per cycle
    assert cyc.progression(np.array([1.25]))[0] - cyc.progression(np.array([0.25]))[0] == pytest.approx(cyc.stride)


def test_walk_keeps_a_foot_on_the_floor_and_jog_has_flight():
    walk = make_scene("walk-loop", fps=120.0)
    sole, _ = _soles_and_ankles(walk)
    lowest = np.minimum(sole["l"], sole["r"])
    assert lowest.max() < 20.0 and lowest.min() > -20.0
    jog = make_scene("jog-loop", fps=120.0)
    sole, _ = _soles_and_ankles(jog)
    lowest = np.minimum(sole["l"], sole["r"])
    flight = lowest > 15.0
    assert 0.08 < flight.mean() < 0.45  # two flight phases per cycle
    assert jog.poses[flight, 2].max() > jog.poses[~flight, 2].max() + 15  # the pelvis peaks in flight


def test_joint_ranges_are_realistic_and_within_limits():
    w = make_scene("walk-loop").poses
    j = make_scene("jog-loop").poses
    for P in (w, j):
        assert np.all(P >= layout.LOWER - 1e-12) and np.all(P <= layout.UPPER + 1e-12)
    knee = layout.index("l_knee.flexion")
    elbow = layout.index("l_elbow.flexion")
    assert 0 <= np.rad2deg(w[:, knee].min()) < 10 and 55 < np.rad2deg(w[:, knee].max()) < 72
    assert np.rad2deg(j[:, knee].max()) > np.rad2deg(w[:, knee].max()) + 20
    assert np.rad2deg(j[:, elbow].mean()) > np.rad2deg(w[:, elbow].mean()) + 40
    # arms counter-swing: left shoulder flexion anti-correlated with left hip flexion
    sh, hip = w[:, layout.index("l_shoulder.flexion")], w[:, layout.index("l_hip.flexion")]
    assert np.corrcoef(sh, hip)[0, 1] < -0.8
    # left/right are half a cycle apart: right knee ~ left knee shifted
    assert np.corrcoef(w[:, knee], w[:, layout.index("r_knee.flexion")])[0, 1] < 0.3


def test_pelvis_bob_is_at_twice_the_cadence():
    m = make_scene("walk-loop")
    z = m.poses[:, 2] - m.poses[:, 2].mean()
    spec = np.abs(np.fft.rfft(z))
    assert int(np.argmax(spec[1:]) + 1) == 2 * m.meta["cycles_per_lap"]
    assert 20.0 < np.ptp(z) < 80.0  # mm
    assert m.poses[:, 2].max() <= Skeleton.from_subject("S1").subject.standing_pelvis_height + 5


def test_seed_is_reproducible_and_varies_the_gait():
    a = make_scene("walk-loop", frames=50, seed=4)
    b = make_scene("walk-loop", frames=50, seed=4)
    c = make_scene("walk-loop", frames=50, seed=5)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.allclose(a.poses, c.poses)


def test_gait_parameters_and_errors():
    c = gait.gait_cycle("walk", stride=1400.0, cadence=0.9)
    assert c.speed == pytest.approx(1260.0)
    assert gait.gait_cycle("jog", speed=3500.0).stride > gait.gait_cycle("jog", speed=2500.0).stride
    assert np.ptp(gait.gait_cycle("walk", arm_swing=0.0).joint_angles(np.linspace(0, 1, 50))[:, 16]) < 1e-9
    with pytest.raises(ValueError, match="kind"):
        gait.gait_cycle("hop")
    with pytest.raises(ValueError, match="speed"):
        gait.gait_cycle("walk", speed=-1.0)
    with pytest.raises(ValueError, match="inconsistent"):
        gait.gait_cycle("walk", speed=1000.0, stride=1000.0, cadence=2.0)
    with pytest.raises(KeyError, match="unknown scene"):
        make_scene("moonwalk")
    with pytest.raises(KeyError, match="subject"):
        make_scene("walk-loop", subject="S9")
    assert {"walk-loop", "jog-loop"} <= {n for n, _ in list_scenes()}
