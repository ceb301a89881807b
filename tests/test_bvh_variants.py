"""CMU cgspeed BVH releases name the hand's children differently (LFingers, LeftHandIndex1, none at all):
every variant imports through the one "cmu" joint map and gives the same poses."""
from __future__ import annotations

import numpy as np
import pytest

from scenes.bvh import BVH_JOINT_MAPS, load_bvh, read_bvh
from scenes.importers import load_motion
from scenes.plausibility import gait_stats
from scenes.retarget import retarget
from scenes import layout
from scenes.assets import shared_data_dir

SHARED = shared_data_dir()
CGSPEED = SHARED / "motions" / "cmu" if SHARED else None
CGSPEED_TAKES = ["02_02.bvh", "02_03.bvh", "07_01.bvh", "08_02.bvh", "141_03.bvh"]
needs_cgspeed = pytest.mark.skipif(CGSPEED is None or not (CGSPEED / "02_03.bvh").is_file(),
                                   reason="shared CMU cgspeed takes absent (set GIDRMBO_SHARED_DATA or ../shared/data)")

# the skeleton of CMU take 01_01 in the first cgspeed release (offsets in the file's units);
# names ending in _end are End Sites
CMU = [
    ("Hips", None, (0, 0, 0)), ("LHipJoint", "Hips", (0, 0, 0)),
    ("LeftUpLeg", "LHipJoint", (1.36306, -1.79463, 0.83929)), ("LeftLeg", "LeftUpLeg", (2.44811, -6.72613, 0)),
    ("LeftFoot", "LeftLeg", (2.5622, -7.03959, 0)), ("LeftToeBase", "LeftFoot", (0.15764, -0.43311, 2.32255)),
    ("LeftToeBase_end", "LeftToeBase", (0, 0, 1.18966)), ("RHipJoint", "Hips", (0, 0, 0)),
    ("RightUpLeg", "RHipJoint", (-1.30552, -1.79463, 0.83929)), ("RightLeg", "RightUpLeg", (-2.54253, -6.98555, 0)),
    ("RightFoot", "RightLeg", (-2.56826, -7.05623, 0)), ("RightToeBase", "RightFoot", (-0.16473, -0.45259, 2.36315)),
    ("RightToeBase_end", "RightToeBase", (0, 0, 1.21082)), ("LowerBack", "Hips", (0, 0, 0)),
    ("Spine", "LowerBack", (0.02827, 2.03559, -0.19338)), ("Spine1", "Spine", (0.05672, 2.04885, -0.04275)),
    ("Neck", "Spine1", (0, 0, 0)), ("Neck1", "Neck", (-0.05417, 1.74624, 0.17202)),
    ("Head", "Neck1", (0.10407, 1.76136, -0.12397)), ("Head_end", "Head", (0.0372, 1.77044, -0.06241)),
    ("LeftShoulder", "Spine1", (0, 0, 0)), ("LeftArm", "LeftShoulder", (3.36241, 1.20089, -0.31121)),
    ("LeftForeArm", "LeftArm", (4.983, 0, 0)), ("LeftHand", "LeftForeArm", (3.48356, 0, 0)),
    ("LeftFingerBase", "LeftHand", (0, 0, 0)), ("LFingers", "LeftFingerBase", (0.71526, 0, 0)),
    ("LFingers_end", "LFingers", (0.57666, 0, 0)), ("LThumb", "LeftHand", (0, 0, 0)),
    ("LThumb_end", "LThumb", (0.58547, 0, 0.58547)), ("RightShoulder", "Spine1", (0, 0, 0)),
    ("RightArm", "RightShoulder", (-3.1366, 1.37405, -0.40465)), ("RightForeArm", "RightArm", (-5.2419, 0, 0)),
    ("RightHand", "RightForeArm", (-3.44417, 0, 0)), ("RightFingerBase", "RightHand", (0, 0, 0)),
    ("RFingers", "RightFingerBase", (-0.62253, 0, 0)), ("RFingers_end", "RFingers", (-0.5019, 0, 0)),
    ("RThumb", "RightHand", (0, 0, 0)), ("RThumb_end", "RThumb", (-0.50956, 0, 0.50956)),
]
FINGER_JOINTS = {"LeftFingerBase", "LFingers", "LThumb", "RightFingerBase", "RFingers", "RThumb"}
T = 30


def cmu_motion(still_fingers: bool, seed: int = 3) -> dict[str, np.ndarray]:
    """Channel values (degrees; the root also has positions) for every joint of CMU, by name."""
    rng = np.random.default_rng(seed)
    vals = {}
    for n, _, _ in CMU:
        if n.endswith("_end"):
            continue
        v = rng.uniform(-35.0, 35.0, size=(T, 3))
        if still_fingers and n in FINGER_JOINTS:
            v[:] = 0.0
        vals[n] = v
    vals["Hips"] = np.hstack([[0.0, 17.0, 0.0] + np.outer(np.arange(T), [0.05, 0.0, 0.4]), vals["Hips"]])
    return vals


def variant(rename=None, drop=(), add=()):
    """CMU with joints renamed ({old: new}), dropped (with their subtrees) and added ((name, parent, offset))."""
    rename = dict(rename or {})
    gone = set(drop)
    out = []
    for n, p, o in CMU:
        if n in gone or p in gone:
            gone.add(n)
            continue
        out.append((n, p, o))
    out += list(add)

    def r(n):
        if n is not None and n.endswith("_end"):  # an End Site follows its joint's name
            return rename.get(n[:-4], n[:-4]) + "_end"
        return rename.get(n, n)
    return [(r(n), r(p), o) for n, p, o in out], {r(n): n for n, _, _ in out}


def write_bvh(path, spec, source_name, vals):
    """BVH text for ``spec`` (list of (name, parent, offset)) with the channel values of the base joints."""
    kids = {n: [c for c, p, _ in spec if p == n] for n, _, _ in spec}
    off = {n: o for n, _, o in spec}
    order = []

    def block(n, depth):
        pad = "\t" * depth
        if n.endswith("_end"):
            return f"{pad}End Site\n{pad}{{\n{pad}\tOFFSET {' '.join(map(str, off[n]))}\n{pad}}}\n"
        order.append(n)
        head = "ROOT" if depth == 0 else "JOINT"
        ch = "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" if depth == 0 else \
            "3 Zrotation Yrotation Xrotation"
        s = f"{pad}{head} {n}\n{pad}{{\n{pad}\tOFFSET {' '.join(map(str, off[n]))}\n{pad}\tCHANNELS {ch}\n"
        return s + "".join(block(c, depth + 1) for c in kids[n]) + f"{pad}}}\n"

    text = "HIERARCHY\n" + block(spec[0][0], 0)
    data = np.hstack([vals[source_name[n]] for n in order])
    text += f"MOTION\nFrames: {T}\nFrame Time: 0.0083333\n" + \
        "\n".join(" ".join(f"{x:.6f}" for x in row) for row in data) + "\n"
    path.write_text(text)
    return path


def _load(path):
    return load_motion(path, subject="S1")


def _wrists(m):
    return np.hstack([m.poses[:, layout.GROUPS["l_wrist"]], m.poses[:, layout.GROUPS["r_wrist"]]])


@pytest.mark.parametrize("thumbs", [{}, {"LThumb": "LeftHandThumb1", "RThumb": "RightHandThumb1"}])
def test_index1_hands_give_the_same_poses_as_lfingers(tmp_path, thumbs):
    vals = cmu_motion(still_fingers=False)
    a = write_bvh(tmp_path / "lfingers.bvh", *variant(), vals)
    spec, src = variant({"LFingers": "LeftHandIndex1", "RFingers": "RightHandIndex1", **thumbs})
    assert any(n == "LeftHandIndex1" for n, _, _ in spec) and not any(n == "LFingers" for n, _, _ in spec)
    b = write_bvh(tmp_path / "index1.bvh", spec, src, vals)
    ma, mb = _load(a), _load(b)
    assert ma.meta["joint_map"] == mb.meta["joint_map"] == "cmu" and "aim_fallbacks" not in mb.meta
    assert np.ptp(_wrists(ma), axis=0).min() > 0.1  # the wrists really move, so the comparison means something
    assert np.max(np.abs(ma.poses - mb.poses)) < 1e-9
    assert "LeftHand->LeftHandIndex1" in mb.meta["dof_sources"]["l_wrist.flexion"]
    assert "LeftHand->LFingers" in ma.meta["dof_sources"]["l_wrist.flexion"]


def test_hands_ending_in_an_end_site_import_and_match(tmp_path):
    vals = cmu_motion(still_fingers=True)  # with still fingers the finger tips ride on the hand
    a = write_bvh(tmp_path / "lfingers.bvh", *variant(), vals)
    reach = {"l": 0.71526, "r": -0.62253}
    spec, src = variant(drop=FINGER_JOINTS, add=[("LeftHand_end", "LeftHand", (reach["l"], 0, 0)),
                                                 ("RightHand_end", "RightHand", (reach["r"], 0, 0))])
    assert not any("Finger" in n or "Thumb" in n for n, _, _ in spec)
    b = write_bvh(tmp_path / "no_fingers.bvh", spec, src, vals)
    ma, mb = _load(a), _load(b)
    assert mb.meta["joint_map"] == "cmu"
    assert set(mb.meta["aim_fallbacks"]) == {"l_wrist", "r_wrist"}
    assert "End Site" in mb.meta["aim_fallbacks"]["l_wrist"]
    assert np.ptp(_wrists(ma), axis=0).min() > 0.1
    assert np.max(np.abs(ma.poses - mb.poses)) < 1e-9


def test_hand_with_only_a_thumb_aims_along_the_forearm(tmp_path):
    """No finger joint and no End Site on the hand: the hand bone continues the forearm (the CMU hands'
    rest direction), carried by the hand's own rotation."""
    vals = cmu_motion(still_fingers=True)
    a = write_bvh(tmp_path / "lfingers.bvh", *variant(), vals)
    spec, src = variant(drop={"LeftFingerBase", "RightFingerBase"})
    b = write_bvh(tmp_path / "thumb_only.bvh", spec, src, vals)
    take, jmap = read_bvh(b)
    assert jmap["l_wrist"].aim == ("LeftHand", "LeftHand+extended")
    assert "LeftForeArm->LeftHand" in take.meta["aim_fallbacks"]["l_wrist"]
    mb = _load(b)
    assert np.max(np.abs(_load(a).poses - mb.poses)) < 1e-9


def test_candidate_map_works_in_retarget_directly(tmp_path):
    spec, src = variant({"LFingers": "LeftHandIndex1", "RFingers": "RightHandIndex1"})
    b = write_bvh(tmp_path / "index1.bvh", spec, src, cmu_motion(still_fingers=False))
    take, jmap = read_bvh(b)
    assert all(isinstance(n, str) for d in jmap.values() for n in (d.source, *(d.aim or ())))
    Y1, _ = retarget(take, jmap)
    Y2, _ = retarget(take, BVH_JOINT_MAPS["cmu"])  # candidate tuples resolved against the take
    assert np.array_equal(Y1, Y2)


def test_missing_joint_is_a_one_line_error_naming_file_and_joint(tmp_path):
    spec, src = variant({"LeftForeArm": "LeftLowArm"})
    b = write_bvh(tmp_path / "odd_arm.bvh", spec, src, cmu_motion(still_fingers=False))
    with pytest.raises(ValueError) as e:
        _load(b)
    msg = str(e.value)
    assert "\n" not in msg and "odd_arm.bvh" in msg and "no joint map fits" in msg
    assert "cmu lacks LeftForeArm" in msg
    with pytest.raises(ValueError, match=r"odd_arm\.bvh: joint map 'cmu' names joints the file lacks: LeftForeArm$"):
        load_bvh(b, joint_map="cmu")


@needs_cgspeed
@pytest.mark.parametrize("take", CGSPEED_TAKES)
def test_shared_cgspeed_takes_import(take):
    t, jmap = read_bvh(CGSPEED / take)
    assert t.meta["joint_map"] == "cmu" and t.meta["units"] == "cmu" and "aim_fallbacks" not in t.meta
    assert jmap["l_wrist"].aim == ("LeftHand", "LeftHandIndex1")
    assert jmap["r_wrist"].aim == ("RightHand", "RightHandIndex1")


@needs_cgspeed
def test_shared_take_with_lfingers_names_gives_the_same_poses(tmp_path):
    text = (CGSPEED / "02_03.bvh").read_bytes().decode()
    p = tmp_path / "02_03_lfingers.bvh"
    p.write_bytes(text.replace("LeftHandIndex1", "LFingers").replace("RightHandIndex1", "RFingers").encode())
    ma, mb = _load(CGSPEED / "02_03.bvh"), _load(p)
    assert "LeftHand->LFingers" in mb.meta["dof_sources"]["l_wrist.flexion"]
    assert np.max(np.abs(ma.poses - mb.poses)) < 1e-9
    st = gait_stats(ma)
    assert 2.0 < st["speed_mps"] < 3.2  # README: a jog at about 2.6 m/s


def test_a_cgspeed_reference_line_is_dropped_and_an_ordinary_first_frame_kept(tmp_path):
    """cgspeed files start with a T-pose line (the root where frame 1 is, a few whole-degree values);
    the reader drops it, and only it: the take then equals the file written without it."""
    vals = cmu_motion(still_fingers=False)
    plain = write_bvh(tmp_path / "plain.bvh", *variant(), vals)
    lines = plain.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time"))
    first = np.array(lines[at + 1].split(), dtype=float)
    ref = np.zeros_like(first)
    ref[:3] = first[:3]  # the root translation of the first real frame
    ref[[9, 24, 47, 50]] = (-21, 21, -16, 11)  # a handful of fixed whole degrees, the rest zero
    text = "\n".join(lines[:at - 1] + [f"Frames: {T + 1}", lines[at], " ".join(f"{x:g}" for x in ref)]
                     + lines[at + 1:]) + "\n"
    with_ref = tmp_path / "with_reference.bvh"
    with_ref.write_text(text)
    a, b = _load(plain), _load(with_ref)
    assert b.meta.get("reference_line_dropped") and "reference_line_dropped" not in a.meta
    assert len(a) == len(b) == T and np.max(np.abs(a.poses - b.poses)) < 1e-9
    kept = load_motion(with_ref, subject="S1", reference_line="keep")
    assert len(kept) == T + 1  # the joint angles after it are the same (the floor shift sees one more pose)
    d = layout.wrap_angle(kept.poses[1:, layout.POSE] - a.poses[:, layout.POSE])  # angles unwrap from frame 0
    assert np.max(np.abs(d)) < 1e-9


@needs_cgspeed
def test_every_cgspeed_take_loses_its_reference_line():
    for name in CGSPEED_TAKES:
        take, _ = read_bvh(CGSPEED / name)
        assert take.meta.get("reference_line_dropped"), name


@pytest.mark.parametrize("namespace", ["mixamorig:", "Character1:", "rig:mixamorig1:"])
def test_namespaced_joint_names_import_as_the_plain_ones(tmp_path, namespace):
    """Mixamo and MotionBuilder exports put a namespace before every joint name ("mixamorig:Hips");
    the joint maps match the names without it, and the poses are those of the plain file."""
    vals = cmu_motion(still_fingers=False)
    plain = write_bvh(tmp_path / "plain.bvh", *variant(), vals)
    spec, src = variant({n: namespace + n for n, _, _ in CMU if not n.endswith("_end")})
    assert all(n.startswith(namespace) for n, _, _ in spec)
    ns = write_bvh(tmp_path / "namespaced.bvh", spec, src, vals)
    a, b = _load(plain), _load(ns)
    assert b.meta["joint_map"] == "cmu" and b.meta["namespace_stripped"] == namespace[:-1]
    assert "namespace_stripped" not in a.meta
    assert np.max(np.abs(a.poses - b.poses)) < 1e-9


def test_names_that_a_namespace_alone_tells_apart_are_kept(tmp_path):
    from scenes.bvh import strip_namespaces

    assert strip_namespaces(["a:Hips", "b:Hips"]) == (["a:Hips", "b:Hips"], None)
    assert strip_namespaces(["Hips", "Spine"]) == (["Hips", "Spine"], None)
    assert strip_namespaces(["x:Hips", "x:Spine", "Head"]) == (["Hips", "Spine", "Head"], "x")
