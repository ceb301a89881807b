"""Real motion capture import: round trips against the source skeleton, plausibility on real clips."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenes.bvh import load_bvh, parse_bvh
from scenes.deepmimic import load_deepmimic, read_deepmimic
from scenes.importers import load_motion
from scenes.plausibility import format_stats, gait_stats
from scenes.retarget import Drive
from scenes.source_take import SourceTake
from scenes import layout
from scenes.assets import shared_data_dir
from scenes.motion import Motion
from scenes.skeleton import JOINTS, Skeleton, forward_kinematics, site_positions

SHARED = shared_data_dir()
DM_DIR = SHARED / "motions" / "deepmimic" if SHARED else None
BVH_DIR = Path("/usr/share/assimp/models/BVH")
J = {n: i for i, n in enumerate(JOINTS)}

needs_dm = pytest.mark.skipif(DM_DIR is None or not DM_DIR.is_dir(),
                              reason="shared DeepMimic clips absent (set GIDRMBO_SHARED_DATA or ../shared/data)")
needs_cmu = pytest.mark.skipif(not (BVH_DIR / "01_01.bvh").is_file(),
                               reason="CMU BVH takes absent: apt-get install assimp-testmodels")


def _u(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# ---- an independent DeepMimic forward kinematics, straight from the README's offsets ----------------
DM_OFF = {"chest": (0, 0.236151, 0), "neck": (0, 0.223894, 0), "hip": 0.084887, "knee": (0, -0.421546, 0),
          "ankle": (0, -0.409870, 0), "shoulder": (-0.02405, 0.24350, 0.18311), "elbow": (0, -0.274788, 0),
          "wrist": (0, -0.258947, 0)}


def dm_source_fk(path):
    """Joint positions (project axes, metres) and chest/neck rotations of a DeepMimic clip."""
    F = np.array(json.loads(Path(path).read_text())["Frames"])
    q = lambda c: Rotation.from_quat(F[:, [c + 1, c + 2, c + 3, c]])  # noqa: E731  (file is w x y z)
    hinge = lambda c: Rotation.from_rotvec(np.outer(F[:, c], [0, 0, 1]))  # noqa: E731
    root = q(4)
    chest = root * q(8)
    neck = chest * q(12)
    p = {"root": F[:, 1:4]}
    p["chest"] = p["root"] + root.apply(DM_OFF["chest"])
    p["neck"] = p["chest"] + chest.apply(DM_OFF["neck"])
    p["head_dir"] = neck.apply([0, 1, 0])
    p["up"] = root.apply([0, 1, 0])
    cols = {"r": (16, 20, 25, 29), "l": (30, 34, 39, 43)}
    for s, (hip, knee, sh, el) in cols.items():
        z = DM_OFF["hip"] * (1 if s == "r" else -1)
        p[f"{s}_hip"] = p["root"] + root.apply([0, 0, z])
        Rh = root * q(hip)
        p[f"{s}_knee"] = p[f"{s}_hip"] + Rh.apply(DM_OFF["knee"])
        p[f"{s}_ankle"] = p[f"{s}_knee"] + (Rh * hinge(knee)).apply(DM_OFF["ankle"])
        off = np.array(DM_OFF["shoulder"]) * [1, 1, 1 if s == "r" else -1]
        p[f"{s}_shoulder"] = p["chest"] + chest.apply(off)
        Rs = chest * q(sh)
        p[f"{s}_elbow"] = p[f"{s}_shoulder"] + Rs.apply(DM_OFF["elbow"])
        p[f"{s}_wrist"] = p[f"{s}_elbow"] + (Rs * hinge(el)).apply(DM_OFF["wrist"])
    C = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Y-up, +z right -> z-up, +y left
    out = {k: v @ C.T for k, v in p.items()}
    Rchest = C @ chest.as_matrix() @ C.T
    return out, Rchest


def chain_errors(Y, skel, src, R_torso_src, limbs):
    """Per-joint errors (mm) between the project's FK and the source rebuilt with the project's bone
    lengths along the source's bone directions ("up to bone-length scaling")."""
    Rg, pg = forward_kinematics(Y, skel)
    L = skel.bone_lengths
    err = {}
    # limbs hang off the project's own hip / shoulder joint
    for s in "lr":
        for a, b, c in limbs(s):
            prev = pg[:, J[a]]
            for x, y, joint in ((a, b, b), (b, c, c)):
                pred = prev + L[J[joint]] * _u(src[y] - src[x])
                err[joint] = np.linalg.norm(pg[:, J[joint]] - pred, axis=1)
                prev = pred
    return err, Rg, pg


# ---- DeepMimic round trip -----------------------------------------------------------------------
@needs_dm
@pytest.mark.parametrize("clip", ["humanoid3d_walk.txt", "humanoid3d_jog.txt", "humanoid3d_dance_a.txt"])
def test_deepmimic_round_trip_within_1mm(clip):
    path = DM_DIR / clip
    m = load_deepmimic(path, subject="S1")
    skel = Skeleton.from_subject("S1")
    src, Rchest = dm_source_fk(path)
    src = {k: v * 1000.0 for k, v in src.items()}
    Y = m.poses
    limbs = lambda s: [(f"{s}_hip", f"{s}_knee", f"{s}_ankle"), (f"{s}_shoulder", f"{s}_elbow", f"{s}_wrist")]  # noqa
    err, Rg, pg = chain_errors(Y, skel, src, Rchest, limbs)
    # root: hip centre = scaled source hip centre + floor shift
    s, dz = m.meta["scale"], m.meta["floor_shift_mm"]
    hip_mid = 0.5 * (pg[:, J["l_hip"]] + pg[:, J["r_hip"]])
    src_mid = s * 0.5 * (src["l_hip"] + src["r_hip"]) + [0, 0, dz]
    err["hip_centre"] = np.linalg.norm(hip_mid - src_mid, axis=1)
    for side in "lr":
        pred = hip_mid + abs(skel.offsets[J[f"{side}_hip"]][1]) * _u(src[f"{side}_hip"] - 0.5 * (src["l_hip"] + src["r_hip"]))
        err[f"{side}_hip"] = np.linalg.norm(pg[:, J[f"{side}_hip"]] - pred, axis=1)
    # spine and head: directions of pelvis->torso->neck->head centre
    up = _u(src["up"])
    pelvis_pred = hip_mid + skel.subject.hip_drop * up
    err["pelvis"] = np.linalg.norm(pg[:, 0] - pelvis_pred, axis=1)
    torso_pred = pelvis_pred + skel.subject.pelvis_to_lumbar * _u(src["chest"] - src["root"])
    err["torso"] = np.linalg.norm(pg[:, J["torso"]] - torso_pred, axis=1)
    neck_pred = torso_pred + skel.subject.spine * _u(src["neck"] - src["chest"])
    err["neck"] = np.linalg.norm(pg[:, J["neck"]] - neck_pred, axis=1)
    head_pred = neck_pred + skel.subject.neck_to_head * _u(src["head_dir"])
    err["head_centre"] = np.linalg.norm(site_positions(Rg, pg, skel, "head_centre") - head_pred, axis=1)
    # shoulders ride rigidly on the thorax, which turns exactly as the source chest does
    for side in "lr":
        rest = skel.rest_positions[J[f"{side}_shoulder"]] - skel.rest_positions[J["torso"]]
        pred = torso_pred + np.einsum("nab,b->na", Rchest, rest)
        err[f"{side}_shoulder"] = np.linalg.norm(pg[:, J[f"{side}_shoulder"]] - pred, axis=1)
    worst = {k: float(v.max()) for k, v in err.items()}
    assert max(worst.values()) < 1.0, worst
    # the DOFs the DeepMimic humanoid lacks stay zero
    for g in ("l_wrist", "r_wrist", "l_clavicle", "r_clavicle"):
        assert np.all(Y[:, layout.GROUPS[g]] == 0.0)
    assert "zero" in m.meta["dof_sources"]["l_wrist.flexion"]


# ---- CMU BVH round trip -------------------------------------------------------------------------
def bvh_source_fk(path):
    """Joint positions (file units, file axes) by an independent Euler composition (scipy)."""
    bvh = parse_bvh(Path(path).read_text())
    T = len(bvh.frames)
    G = [None] * len(bvh.names)
    P = np.zeros((T, len(bvh.names), 3))
    col = 0
    for j, ch in enumerate(bvh.channels):
        pos = np.zeros((T, 3))
        rot_axes, rot_cols = "", []
        for c in ch:
            if c.lower().endswith("position"):
                pos[:, "xyz".index(c[0].lower())] = bvh.frames[:, col]
            else:
                rot_axes += c[0].upper()
                rot_cols.append(col)
            col += 1
        R = Rotation.from_euler(rot_axes, bvh.frames[:, rot_cols], degrees=True) if rot_axes else \
            Rotation.identity(T)
        p = bvh.parents[j]
        if p < 0:
            G[j] = R
            P[:, j] = bvh.offsets[j] + pos
        else:
            G[j] = G[p] * R
            P[:, j] = P[:, p] + G[p].apply(bvh.offsets[j] + pos)
    return {n: P[:, i] for i, n in enumerate(bvh.names)}


@needs_cmu
@pytest.mark.parametrize("take", ["01_01.bvh"])
def test_cmu_bvh_round_trip_within_1mm(take):
    path = BVH_DIR / take
    m = load_bvh(path, subject="S2", reference_line="keep")  # every line, as the raw FK below reads them
    assert m.meta["joint_map"] == "cmu" and m.meta["units"] == "cmu"
    assert len(load_bvh(path, subject="S2")) == len(m) - 1  # by default the cgspeed T-pose line goes
    C = np.array(m.meta["axes_to_project"])
    assert np.allclose(C, [[0, 0, 1], [1, 0, 0], [0, 1, 0]])  # CMU: +z forward, +x left, +y up
    raw = bvh_source_fk(path)
    src = {k: (v * 25.4 / 0.45) @ C.T for k, v in raw.items()}
    skel = Skeleton.from_subject("S2")
    names = {"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand"}
    for side, S in (("l", "Left"), ("r", "Right")):
        for k, v in names.items():
            src[f"{side}_{k}"] = src[f"{S}{v}"]
    limbs = lambda s: [(f"{s}_hip", f"{s}_knee", f"{s}_ankle"), (f"{s}_shoulder", f"{s}_elbow", f"{s}_wrist")]  # noqa
    err, Rg, pg = chain_errors(m.poses, skel, src, None, limbs)
    s, dz = m.meta["scale"], m.meta["floor_shift_mm"]
    hip_mid = 0.5 * (pg[:, J["l_hip"]] + pg[:, J["r_hip"]])
    err["hip_centre"] = np.linalg.norm(hip_mid - (s * 0.5 * (src["l_hip"] + src["r_hip"]) + [0, 0, dz]), axis=1)
    neck_pred = pg[:, J["torso"]] + skel.subject.spine * _u(src["Neck"] - src["Spine"])
    err["neck"] = np.linalg.norm(pg[:, J["neck"]] - neck_pred, axis=1)
    head_pred = pg[:, J["neck"]] + skel.subject.neck_to_head * _u(src["Head"] - src["Neck"])
    err["head_centre"] = np.linalg.norm(site_positions(Rg, pg, skel, "head_centre") - head_pred, axis=1)
    worst = {k: float(v.max()) for k, v in err.items()}
    assert max(worst.values()) < 1.0, worst


def test_bvh_any_channel_order_and_custom_map(tmp_path):
    """A hand-written BVH with XZY channels and other joint names, loaded through a user joint map."""
    joints = [("Root", None, (0, 0, 0)), ("Chest", "Root", (0, 40, 0)), ("Head", "Chest", (0, 50, 0)),
              ("L_Arm", "Chest", (18, 45, 0)), ("L_Fore", "L_Arm", (0, -28, 0)), ("L_Hand", "L_Fore", (0, -26, 0)),
              ("R_Arm", "Chest", (-18, 45, 0)), ("R_Fore", "R_Arm", (0, -28, 0)), ("R_Hand", "R_Fore", (0, -26, 0)),
              ("L_Thigh", "Root", (9, -5, 0)), ("L_Shin", "L_Thigh", (0, -42, 0)), ("L_Foot", "L_Shin", (0, -41, 0)),
              ("R_Thigh", "Root", (-9, -5, 0)), ("R_Shin", "R_Thigh", (0, -42, 0)), ("R_Foot", "R_Shin", (0, -41, 0))]
    kids = {n: [c for c, p, _ in joints if p == n] for n, _, _ in joints}
    off = {n: o for n, _, o in joints}

    def write(n, depth):
        pad = "  " * depth
        head = "ROOT" if depth == 0 else "JOINT"
        ch = "6 Xposition Yposition Zposition Xrotation Zrotation Yrotation" if depth == 0 else \
            "3 Xrotation Zrotation Yrotation"
        s = f"{pad}{head} {n}\n{pad}{{\n{pad}  OFFSET {off[n][0]} {off[n][1]} {off[n][2]}\n{pad}  CHANNELS {ch}\n"
        for c in kids[n]:
            s += write(c, depth + 1)
        if not kids[n]:
            s += f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 -5 8\n{pad}  }}\n"
        return s + f"{pad}}}\n"

    rng = np.random.default_rng(0)
    T = 12
    vals = rng.uniform(-25, 25, size=(T, 6 + 3 * (len(joints) - 1)))
    vals[:, 0:3] = [0, 95, 0] + np.outer(np.arange(T), [0, 0, 1.0])
    text = "HIERARCHY\n" + write("Root", 0) + f"MOTION\nFrames: {T}\nFrame Time: 0.02\n" + \
        "\n".join(" ".join(f"{v:.5f}" for v in r) for r in vals) + "\n"
    p = tmp_path / "odd.bvh"
    p.write_text(text)
    with pytest.raises(ValueError, match="no joint map fits"):
        load_motion(p)
    D = Drive
    jm = {"pelvis": D("Root"), "torso": D("Chest", ("Chest", "Head")), "neck": D("Head", ("Head", "Head_end"))}
    for s, S in (("l", "L"), ("r", "R")):
        jm.update({f"{s}_shoulder": D(f"{S}_Arm", (f"{S}_Arm", f"{S}_Fore")),
                   f"{s}_elbow": D(f"{S}_Fore", (f"{S}_Fore", f"{S}_Hand")),
                   f"{s}_hip": D(f"{S}_Thigh", (f"{S}_Thigh", f"{S}_Shin")),
                   f"{s}_knee": D(f"{S}_Shin", (f"{S}_Shin", f"{S}_Foot")), f"{s}_ankle": D(f"{S}_Foot")})
    m = load_motion(p, joint_map=jm)
    assert m.meta["units"] == "cm" and len(m) == T and m.fps == pytest.approx(50.0)
    src = bvh_source_fk(p)
    C = np.array(m.meta["axes_to_project"])
    src = {k: (v * 10.0) @ C.T for k, v in src.items()}
    for side, S in (("l", "L"), ("r", "R")):
        src[f"{side}_hip"], src[f"{side}_knee"], src[f"{side}_ankle"] = (src[f"{S}_Thigh"], src[f"{S}_Shin"],
                                                                         src[f"{S}_Foot"])
        src[f"{side}_shoulder"], src[f"{side}_elbow"], src[f"{side}_wrist"] = (src[f"{S}_Arm"], src[f"{S}_Fore"],
                                                                               src[f"{S}_Hand"])
    limbs = lambda s: [(f"{s}_hip", f"{s}_knee", f"{s}_ankle"), (f"{s}_shoulder", f"{s}_elbow", f"{s}_wrist")]  # noqa
    err, _, _ = chain_errors(m.poses, Skeleton.from_subject("S1"), src, None, limbs)
    assert max(float(v.max()) for v in err.values()) < 1.0
    assert np.all(m.poses[:, layout.GROUPS["l_wrist"]] == 0) and np.all(m.poses[:, layout.GROUPS["l_clavicle"]] == 0)


# ---- resampling, dispatch, errors ---------------------------------------------------------------
@needs_dm
def test_resampling_slerps_at_source_level_and_keeps_yaw_continuous():
    path = DM_DIR / "humanoid3d_long_walk1.txt"
    take = read_deepmimic(path)
    short = SourceTake(take.name, take.joints, take.parents, take.offsets, take.local[:1200],
                         take.root_pos[:1200], take.times[:1200], take.meta)
    at60 = short.resample(60.0)
    assert at60.local.shape[0] == 600 and np.allclose(np.diff(at60.times), 1 / 60.0)
    # every second 120 Hz frame is hit exactly (t = k/60 lies on a source sample)
    assert np.allclose(np.abs(np.sum(at60.local[::5] * short.local[::10][:len(at60.local[::5])], -1)), 1, atol=1e-6)
    # slerp output stays unit length and between its neighbours
    assert np.allclose(np.linalg.norm(at60.local, axis=-1), 1.0)
    m = load_deepmimic(path, fps=60.0)
    yaw = np.unwrap(m.poses[:, layout.YAW])
    assert np.all(np.abs(m.poses[:, layout.YAW]) <= np.pi + 1e-9)
    assert np.max(np.abs(np.diff(yaw))) < 0.1  # no spin-backs: the clip turns in circles
    assert np.ptp(yaw) > 2 * np.pi  # it really turns more than a full circle ...
    assert np.max(np.abs(np.diff(m.poses[:, layout.YAW]))) > 6.0  # ... so the wrapped yaw crosses +-pi
    rot = [d.index for d in layout.DOFS if d.unit == "rad" and d.index != layout.YAW]
    assert np.max(np.abs(np.diff(m.poses[:, rot], axis=0))) < 0.5  # all angles continuous


@needs_dm
def test_load_motion_dispatch_and_npz_round_trip(tmp_path):
    a = load_motion(DM_DIR / "humanoid3d_walk.txt", subject="S3")
    assert isinstance(a, Motion) and a.subject == "S3" and a.meta["format"] == "deepmimic"
    renamed = tmp_path / "clip.json"
    renamed.write_bytes((DM_DIR / "humanoid3d_walk.txt").read_bytes())
    b = load_motion(renamed, subject="S3")
    assert np.array_equal(a.poses, b.poses)
    a.save(tmp_path / "m.npz")
    c = load_motion(tmp_path / "m.npz")
    assert np.array_equal(a.poses, c.poses)


def test_bad_inputs_give_one_line_errors(tmp_path):
    bad = tmp_path / "x.txt"
    bad.write_text('{"Loop": "none", "Frames": [[0.1, 1, 2]]}')
    with pytest.raises(ValueError, match=r"x\.txt: field 'Frames' must be \(T, 44\)"):
        load_motion(bad)
    bad.write_text("hello")
    with pytest.raises(ValueError, match="unknown motion format"):
        load_motion(bad)
    b = tmp_path / "y.bvh"
    b.write_text("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Wrotation\n}\n")
    with pytest.raises(ValueError, match="unknown channel 'Wrotation'"):
        load_motion(b)
    b.write_text("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Xposition\n}\nMOTION\nFrames: 3\n"
                 "Frame Time: 0.1\n1 2\n")
    with pytest.raises(ValueError, match=r"Frames \(3\) x channels \(1\)"):
        load_motion(b)
    with pytest.raises(FileNotFoundError):
        load_motion(tmp_path / "missing.bvh")
    for e in (ValueError,):
        try:
            load_motion(bad)
        except e as exc:
            assert "\n" not in str(exc)


# ---- plausibility on the real clips -------------------------------------------------------------
@needs_dm
@pytest.mark.parametrize("clip,lo,hi", [("humanoid3d_long_walk1.txt", 0.8, 1.2), ("humanoid3d_long_walk2.txt", 0.75, 1.2),
                                        ("humanoid3d_walk.txt", 0.8, 1.2), ("humanoid3d_jog.txt", 2.5, 3.5)])
def test_real_clips_are_plausible(clip, lo, hi):
    m = load_motion(DM_DIR / clip, subject="S1")
    st = gait_stats(m)
    assert lo <= st["speed_mps"] <= hi, st["speed_mps"]
    h0, h1 = st["root_height_mm"]
    stand = Skeleton.from_subject("S1").subject.standing_pelvis_height
    assert stand - 150 < h0 <= h1 < stand + 80, (h0, h1, stand)  # never sinks or floats
    k0, k1 = st["knee_flexion_deg"]
    assert -1.0 <= k0 and k1 <= 110.0, (k0, k1)
    assert k1 > 40.0  # the knees really bend
    # planted feet: the flat foot moves at under 15 % of the walking/jogging speed
    assert st["stance_slide_mps"] < 0.15 * st["speed_mps"], st
    assert min(st["stance_fraction"]) > 0.05
    assert 0.6 < st["gait_period_s"] < 1.5
    assert "root height" in format_stats(st)


@needs_cmu
def test_cmu_take_is_plausible():
    m = load_motion(BVH_DIR / "01_01.bvh", fps=30.0)
    st = gait_stats(m)
    k0, k1 = st["knee_flexion_deg"]
    assert -1.0 <= k0 and k1 <= 120.0
    assert 700 < st["root_height_mm"][0] and st["root_height_mm"][1] < 1400
