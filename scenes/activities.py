"""Activities beyond walking and jogging, and scenes that change activity (issue 11). No captured data
except in ``mixed-real``.

Scenes (registered in :mod:`scenes.presets`; ``seed`` varies each reproducibly):

- ``walk-straight``, ``jog-straight``: the procedural walk and jog along a straight line. (The loops of
  :mod:`scenes.presets` always turn left, 1-2.5 rad/s, and a relative-root model of them keeps turning
  on a straight path: a jog-loop model tracked the mixed scene's straight jog to 630 mm in 30 frames,
  and jog-loop itself at 18 mm.)
- ``stand``: standing still, with a slow lateral sway of the pelvis (15-25 mm, 3-5 s period),
  breathing and slightly bent relaxed arms, facing +x: two sway periods by default.
- ``turn``: turning on the spot (80-120 deg/s, to the left, then to the right), stepping in place with
  the walk's joint curves at a 0.3 m/s stride and 0.85 strides/s. ``turn-left`` and ``turn-right``:
  the same, one way only (what to train a turn activity on: see :func:`one_way_turn`).
- ``mixed``: walks (1.3 m/s), slows to a stop within 0.5 s (about a step), stands, turns on the spot by about half a
  turn and jogs away (3 m/s), 5.9 s in all, from the procedural gaits of :mod:`scenes.gait`.
- ``mixed-real``: real walking (the walk-2 window of long walk 1, 1.6 s), real jogging (the jog cycle
  of jog-1, 0.9 s) and real walking again (1.2 s), cut from the development takes. The walk windows are
  inside walk-2's and the jog inside jog-1's, so they are disjoint from every training window.

The paths are about 4 m long, what the 4 m x 4 m capture area holds.

Pieces are joined by :func:`stitch`: each piece's root becomes root motion (:mod:`scenes.rootmotion`'s
representation: velocity in the heading frame, yaw rate ...), consecutive pieces overlap by a blend time
over which the root motion and the joint angles are cross-faded linearly, and the root path is integrated
back and centred on the capture area. The cross-fades make foot slide (this is a test scene, not a
capture). ``meta['activity_segments']`` holds the true activity per frame range; the label changes at
the middle of each cross-fade.
"""
from __future__ import annotations

import numpy as np

from scenes import layout
from scenes.motion import Motion
from scenes.skeleton import get_subject

_I = layout.index


def stand_motion(frames: int | None = None, fps: float = 60.0, subject: str = "S1", seed: int = 0) -> Motion:
    """Standing still (default two sway periods, 6-10 s), facing +x at the origin; see the module docstring.
    Every term repeats with the sway, so whole sway periods are closed cycles."""
    rng = np.random.default_rng(seed)
    f = 1.0 / rng.uniform(3.0, 5.0)  # sway frequency, Hz
    n = int(round(2.0 / f * fps)) if frames is None else int(frames)
    t = np.arange(n) / fps
    amp = rng.uniform(15.0, 25.0)  # mm
    ph = rng.uniform(0, 2 * np.pi)
    s = get_subject(subject)
    leg = s.thigh + s.shank
    Y = np.zeros((n, layout.STATE_DIM))
    w = 2 * np.pi * f * t + ph
    sway = amp * np.sin(w)
    Y[:, 1] = sway
    Y[:, 2] = s.standing_pelvis_height - 4.0 * np.sin(w) ** 2  # the knees give a little
    Y[:, _I("root_rot.roll")] = 0.3 * sway / leg
    for side, sign in (("l", 1.0), ("r", -1.0)):  # the feet stay under the hips as the pelvis sways
        Y[:, _I(f"{side}_hip.abduction")] = -sign * sway / leg * 0.7
        Y[:, _I(f"{side}_shoulder.abduction")] = rng.uniform(0.10, 0.18)
        Y[:, _I(f"{side}_elbow.flexion")] = rng.uniform(0.15, 0.35) + 0.03 * np.sin(w)
        Y[:, _I(f"{side}_knee.flexion")] = 0.04 + 0.02 * np.sin(w) ** 2
    Y[:, _I("torso.flexion")] = 0.02 + 0.01 * np.sin(3 * w)  # breathing, three breaths per sway
    Y[:, _I("torso.lateral")] = -0.25 * sway / leg
    Y = layout.clip_to_limits(Y)
    return Motion(Y, fps, subject, "stand", {"activity": "stand", "sway_mm": amp, "sway_hz": f})


def turn_motion(frames: int | None = None, fps: float = 60.0, subject: str = "S1", seed: int = 0,
                rate_deg_s: float | None = None) -> Motion:
    """Turning on the spot (default 3 s) at the origin, starting facing +x, at ``rate_deg_s`` (+ = to the
    left); by default 80-120 deg/s by the seed, to the left for the first half and to the right for the
    second (a training scene holds both ways); see the module docstring."""
    from scenes import gait

    rng = np.random.default_rng(seed)
    n = int(round(3.0 * fps)) if frames is None else int(frames)
    if rate_deg_s is None:
        mag = rng.uniform(80.0, 120.0)
        rate = np.deg2rad(np.where(np.arange(n) < n // 2, mag, -mag))  # rad/s, per frame
    else:
        rate = np.full(n, np.deg2rad(rate_deg_s))
    cyc = gait.gait_cycle("walk", speed=300.0, cadence=0.85, arm_swing=0.4, subject=subject)
    phi = float(rng.uniform(0, 1)) + cyc.cadence * np.arange(n) / fps
    Y = cyc.joint_angles(phi)
    Y[:, 1] = 0.5 * cyc.sway(phi)
    Y[:, layout.YAW] = layout.wrap_angle(Y[:, layout.YAW] + np.concatenate([[0.0], np.cumsum(rate[1:])]) / fps)
    return Motion(Y, fps, subject, "turn", {"activity": "turn", "turn_rate_deg_s": np.rad2deg(rate[[0, -1]]).tolist()})


def one_way_turn(sign: float):
    """Scene function: turning on the spot one way only (``sign`` +1 left, -1 right), 80-120 deg/s by the
    seed, 3 s by default. Training scenes: every gait cycle cut from one of them turns one way, where a
    cycle cut from ``turn`` can hold its change of direction (a model of that cycle turns one way for half
    its phases only)."""
    def fn(frames=None, fps=60.0, subject="S1", seed=0) -> Motion:
        mag = float(np.random.default_rng([seed, 7]).uniform(80.0, 120.0))
        m = turn_motion(frames, fps, subject, seed, rate_deg_s=sign * mag)
        m.source = "turn-left" if sign > 0 else "turn-right"
        return m
    return fn


def straight_motion(kind: str):
    """Scene function: the procedural ``kind`` ('walk' or 'jog') along a straight line (+x from the
    origin), speed +-3 % and start phase by the seed; 4 s by default."""
    def fn(frames=None, fps=60.0, subject="S1", seed=0) -> Motion:
        m = _line_motion(kind, 4.0 if frames is None else frames / fps, fps, subject, np.random.default_rng(seed))
        m.meta["activity"] = kind
        return m
    return fn


def _line_motion(kind: str, seconds: float, fps: float, subject: str, rng) -> Motion:
    from scenes import gait

    cyc = gait.gait_cycle(kind, speed=gait.DEFAULT_SPEED[kind] * (1 + 0.03 * rng.uniform(-1, 1)), subject=subject)
    return cyc.motion_along(gait.LinePath(), int(round(seconds * fps)), fps, phase0=float(rng.uniform(0, 1)),
                            source=kind)


def stitch(pieces, blends_s, fps: float, subject: str, source: str, meta: dict | None = None,
           turn_deg: float = 0.0) -> Motion:
    """Join ``pieces`` [(activity, Motion at ``fps``), ...] into one Motion: consecutive pieces overlap by
    ``blends_s[k]`` seconds, where their root motion and joint angles are cross-faded linearly; the root
    path is integrated from the first piece's first root turned by ``turn_deg`` about the vertical, and its
    bounding box centred on the origin.
    ``meta['activity_segments']``: [{'activity', 'start', 'stop'}, ...] frame ranges, split at the middle
    of each cross-fade."""
    from scenes.rootmotion import integrate_sequence, root_motion

    if len(blends_s) != len(pieces) - 1:
        raise ValueError(f"stitch: expected {len(pieces) - 1} blend times for {len(pieces)} pieces, got {len(blends_s)}")
    h = get_subject(subject).standing_pelvis_height
    feats = []
    for _, m in pieces:
        M = root_motion(m.poses[:, layout.ROOT], fps, h)
        feats.append(np.hstack([M, m.poses[:, layout.POSE], m.poses[:, 2:3]]))  # + height, blended alike
    out, bounds = feats[0], []
    for k, (F, b) in enumerate(zip(feats[1:], blends_s)):
        nb = int(round(b * fps))
        if nb >= min(len(out), len(F)):
            raise ValueError(f"stitch: blend {k} ({b} s) is longer than a piece it joins")
        w = ((np.arange(nb) + 0.5) / nb)[:, None] if nb else np.zeros((0, 1))
        mid = (1 - w) * out[len(out) - nb:] + w * F[:nb]
        bounds.append(len(out) - nb + nb // 2)
        out = np.vstack([out[:len(out) - nb], mid, F[nb:]])
    M = out[:, :6]
    Y = np.zeros((len(out), layout.STATE_DIM))
    r0 = pieces[0][1].poses[0, layout.ROOT].copy()
    r0[layout.YAW] = layout.wrap_angle(r0[layout.YAW] + np.deg2rad(turn_deg))
    Y[:, layout.ROOT] = integrate_sequence(r0, M, 1.0 / fps, h)
    Y[:, 2] = out[:, -1]  # the height itself, not integrated vertical velocity (no drift)
    Y[:, layout.POSE] = out[:, 6:-1]
    centre = 0.5 * (Y[:, 0:2].min(axis=0) + Y[:, 0:2].max(axis=0))
    Y[:, 0:2] -= centre
    edges = [0] + bounds + [len(Y)]
    segments = [{"activity": a, "start": int(edges[i]), "stop": int(edges[i + 1])}
                for i, (a, _) in enumerate(pieces)]
    return Motion(layout.clip_to_limits(Y), fps, subject, source,
                  {**(meta or {}), "activity_segments": segments, "moved_mm": (-centre).tolist()})


def activity_labels(meta: dict, n: int) -> list[str] | None:
    """The true activity of each of ``n`` frames from a motion's (or dataset's motion) meta, or None."""
    segs = (meta or {}).get("activity_segments")
    if not segs:
        return None
    labels = [""] * n
    for s in segs:
        for t in range(max(0, int(s["start"])), min(n, int(s["stop"]))):
            labels[t] = str(s["activity"])
    return labels


def mixed_motion(frames: int | None = None, fps: float = 60.0, subject: str = "S1", seed: int = 0) -> Motion:
    """Walk, slow to a stop, stand, turn on the spot, jog away (5.9 s); see the module docstring."""
    rng = np.random.default_rng(seed)
    walk = _line_motion("walk", 2.0, fps, subject, rng)
    stand = stand_motion(int(round(2.0 * fps)), fps, subject, seed)
    # about half a turn over the 1.5 s between the cross-fades' middles, so the jog comes back past the walk
    turn = turn_motion(int(round(1.9 * fps)), fps, subject, seed, rate_deg_s=rng.uniform(110.0, 130.0))
    jog = _line_motion("jog", 1.3, fps, subject, rng)
    m = stitch([("walk", walk), ("stand", stand), ("turn", turn), ("jog", jog)], [0.5, 0.4, 0.4], fps, subject,
               "mixed", {"attribution": "procedural motion: gidrmbo scenes.gait and scenes.activities"},
               turn_deg=135.0)  # the path along the capture area's diagonal, where the humaneva3 views hold it
    return _first(m, frames)


def mixed_real_motion(frames: int | None = None, fps: float = 60.0, subject: str = "S1", seed: int = 0) -> Motion:
    """Real walking, jogging, walking again (3.3 s) cut from the development takes; see the module docstring.
    ``seed`` changes nothing (real data) and is only recorded."""
    from scenes.trials import make_trial

    walk = make_trial("walk-2", fps=fps, subject=subject)
    jog = make_trial("jog-1", fps=fps, subject=subject)
    n1, n2, n3 = (int(round(s * fps)) for s in (1.6, 0.9, 1.2))
    pieces = [("walk", walk.window(0, n1)), ("jog", jog.window(0, min(n2, len(jog)))),
              ("walk", walk.window(n1 + int(round(0.5 * fps)), n1 + int(round(0.5 * fps)) + n3))]
    m = stitch(pieces, [0.2, 0.2], fps, subject, "mixed-real",
               {"attribution": walk.meta["attribution"] + "; " + jog.meta["attribution"], "seed": int(seed),
                "dof_sources": walk.meta.get("dof_sources")}, turn_deg=135.0)  # the path along the area's diagonal
    return _first(m, frames)


def _first(m: Motion, frames: int | None) -> Motion:
    if frames is None:
        return m
    if frames > len(m):
        raise ValueError(f"scene {m.source}: field 'frames' asks for {frames} frames, it has {len(m)} at {m.fps:g} Hz")
    out = m.window(0, int(frames))
    out.meta = {**m.meta, "activity_segments": [
        {**s, "stop": min(s["stop"], frames)} for s in m.meta["activity_segments"] if s["start"] < frames]}
    return out


SCENES = {
    "walk-straight": (straight_motion("walk"), "walking (~1.3 m/s) along a straight line (4 s by default)"),
    "jog-straight": (straight_motion("jog"), "jogging (~3 m/s) along a straight line (4 s by default)"),
    "stand": (stand_motion, "standing still with a slow sway (two sway periods, 6-10 s, by default)"),
    "turn": (turn_motion, "turning on the spot, stepping in place (3 s by default)"),
    "turn-left": (one_way_turn(+1.0), "turning on the spot to the left only, 80-120 deg/s (3 s; for training)"),
    "turn-right": (one_way_turn(-1.0), "turning on the spot to the right only, 80-120 deg/s (3 s; for training)"),
    "mixed": (mixed_motion, "walks, slows to a stop, stands, turns on the spot and jogs away (5.9 s, procedural)"),
    "mixed-real": (mixed_real_motion, "real walking, jogging, walking again cut from the development takes (3.3 s)"),
}
