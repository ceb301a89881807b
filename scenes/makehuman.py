"""Subject ``MH``: the MakeHuman (MPFB2, CC0) base mesh bound to the project's 17-joint skeleton.

Source (the ``makehuman`` asset, :mod:`scenes.assets`): ``3dobjs/base.obj`` (group ``body``, 13,380
vertices, decimetres, y up, +x = the body's left, +z forward, A-pose), the CMU-MB rig
(``rig.cmu_mb.json``: bone heads/tails as centroids of the mesh's ``joint-*`` helper cubes) and its
skinning weights (``weights.cmu_mb.json``, 31 bones).

Binding, all in mm and the project's axes (z up, +x forward, +y left):

1. Joint centres from the rig; a :class:`~scenes.skeleton.Subject` with the mesh's proportions
   (:func:`mh_subject`: thigh = hip->knee, shank = knee->ankle, ..., floor = the lowest vertex).
2. Pre-skinning: the A-pose is brought to the project's rest pose (limbs straight down) by linear-
   blend skinning with the rig's own weights: thighs, shanks, upper arms, forearms and hands are
   turned (shortest rotation) onto the vertical, feet keep their orientation, the trunk and head
   stay; the mesh is then moved so that its pelvis joint is at the origin.
3. Weights: each CMU-MB bone's weights go to the project joint whose rotation moves that body
   segment (UpLeg -> hip, Leg -> knee, Foot/ToeBase -> ankle, Arm -> shoulder, ForeArm -> elbow,
   Hand/fingers -> wrist, Shoulder -> clavicle, Spine/Spine1 -> torso, LowerBack half pelvis half
   torso, Neck/Neck1/Head -> neck, Hips/HipJoints -> pelvis); the 4 largest per vertex, renormalised.
4. ``coarse=True``: quadric edge-collapse decimation (``fast-simplification``, the Fast-Quadric-Mesh-
   Simplification wrapper from PyPI; chosen because it keeps the surface's topology and reports
   which original vertices each kept vertex absorbed, so weights and part labels are averaged over
   exactly those) to about 1,500 triangles, well under the scorer's 2,000.

The mesh is a single closed-ish skin (eye sockets open; the eyes are separate helper meshes).
"""
from __future__ import annotations

import functools
import json

import numpy as np

from scenes.skeleton import JOINTS, Skeleton, Subject

COARSE_TRIANGLES = 1500
_DM_TO_MM = 100.0
# MakeHuman (x left, y up, z forward) -> project (x forward, y left, z up)
_AXES = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])

# CMU-MB bone -> [(project joint, share)], and -> body part
_BONE_JOINT: dict[str, list[tuple[str, float]]] = {
    "Hips": [("pelvis", 1.0)], "LHipJoint": [("pelvis", 1.0)], "RHipJoint": [("pelvis", 1.0)],
    "LowerBack": [("pelvis", 0.5), ("torso", 0.5)], "Spine": [("torso", 1.0)], "Spine1": [("torso", 1.0)],
    "Neck": [("neck", 1.0)], "Neck1": [("neck", 1.0)], "Head": [("neck", 1.0)],
}
_BONE_PART: dict[str, str] = {"Hips": "pelvis", "LHipJoint": "pelvis", "RHipJoint": "pelvis",
                              "LowerBack": "abdomen", "Spine": "abdomen", "Spine1": "chest", "Neck": "neck",
                              "Neck1": "neck", "Head": "head"}
for _s, _S, _c in (("l", "Left", "L"), ("r", "Right", "R")):
    _BONE_JOINT.update({
        f"{_S}Shoulder": [(f"{_s}_clavicle", 1.0)], f"{_S}Arm": [(f"{_s}_shoulder", 1.0)],
        f"{_S}ForeArm": [(f"{_s}_elbow", 1.0)], f"{_S}Hand": [(f"{_s}_wrist", 1.0)],
        f"{_S}FingerBase": [(f"{_s}_wrist", 1.0)], f"{_S}HandFinger1": [(f"{_s}_wrist", 1.0)],
        f"{_c}Thumb": [(f"{_s}_wrist", 1.0)], f"{_S}UpLeg": [(f"{_s}_hip", 1.0)],
        f"{_S}Leg": [(f"{_s}_knee", 1.0)], f"{_S}Foot": [(f"{_s}_ankle", 1.0)],
        f"{_S}ToeBase": [(f"{_s}_ankle", 1.0)],
    })
    _BONE_PART.update({
        f"{_S}Shoulder": "chest", f"{_S}Arm": f"{_s}_upper_arm", f"{_S}ForeArm": f"{_s}_forearm",
        f"{_S}Hand": f"{_s}_hand", f"{_S}FingerBase": f"{_s}_hand", f"{_S}HandFinger1": f"{_s}_hand",
        f"{_c}Thumb": f"{_s}_hand", f"{_S}UpLeg": f"{_s}_thigh", f"{_S}Leg": f"{_s}_shank",
        f"{_S}Foot": f"{_s}_foot", f"{_S}ToeBase": f"{_s}_foot",
    })


def read_obj(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Vertices (N, 3) and faces per group (lists of 0-based polygons as (F, k) arrays) of an OBJ."""
    verts: list[list[float]] = []
    groups: dict[str, list[list[int]]] = {}
    cur = "default"
    with open(path) as f:
        for ln, line in enumerate(f, 1):
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                cur = line.split(maxsplit=1)[1].strip()
            elif line.startswith("f "):
                try:
                    groups.setdefault(cur, []).append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
                except ValueError:
                    raise ValueError(f"{path}:{ln}: bad face line") from None
    out = {}
    for g, fs in groups.items():
        k = {len(x) for x in fs}
        out[g] = np.array(fs) if len(k) == 1 else np.array([x[:3] for x in fs])
    return np.array(verts), out


def _triangulate(quads: np.ndarray) -> np.ndarray:
    if quads.shape[1] == 3:
        return quads
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-12:
        return np.eye(3)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    ang = np.arctan2(s, c)
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


@functools.lru_cache(maxsize=1)
def _source():
    """The raw MakeHuman data in project axes and mm: vertices, triangles, rig joints, weights."""
    from scenes import assets

    obj = assets.path("makehuman", "base.obj")
    rig = json.loads(assets.path("makehuman", "rig.cmu_mb.json").read_text())
    wts = json.loads(assets.path("makehuman", "weights.cmu_mb.json").read_text())["weights"]
    V, groups = read_obj(obj)
    if "body" not in groups:
        raise ValueError(f"{obj}: group 'body' missing")
    tris = _triangulate(groups["body"])
    nb = int(tris.max()) + 1  # the body's vertices come first in the file
    if nb != 13380:
        raise ValueError(f"{obj}: group 'body' should use 13,380 vertices, found {nb}")

    def cube(name):
        i = np.unique(groups[name])
        return V[i].mean(axis=0)

    def point(spec):
        if spec.get("strategy") == "CUBE" and spec.get("cube_name") in groups:
            return cube(spec["cube_name"])
        if spec.get("strategy") == "MEAN" and spec.get("vertex_indices"):
            return V[spec["vertex_indices"]].mean(axis=0)
        raise ValueError(f"rig.cmu_mb.json: cannot place a joint with {spec}")

    heads = {b: point(d["head"]) for b, d in rig.items()}
    tails = {b: point(d["tail"]) for b, d in rig.items()}
    extra = {"spine3": cube("joint-spine-3")}
    to_p = lambda x: (np.asarray(x) * _DM_TO_MM) @ _AXES.T  # noqa: E731
    bones = sorted(wts)
    W = np.zeros((nb, len(bones)), dtype=np.float64)
    for k, b in enumerate(bones):
        arr = np.asarray(wts[b], dtype=np.float64).reshape(-1, 2)
        idx = arr[:, 0].astype(int)
        keep = idx < nb
        W[idx[keep], k] = arr[keep, 1]
    parents = {b: d.get("parent") or None for b, d in rig.items()}
    return (to_p(V[:nb]), tris.astype(np.int64), {b: to_p(p) for b, p in heads.items()},
            {b: to_p(p) for b, p in tails.items()}, {k: to_p(v) for k, v in extra.items()}, bones, W, parents)


@functools.lru_cache(maxsize=1)
def mh_subject() -> Subject:
    """A Subject with the MakeHuman mesh's proportions (mm), measured from its rig and vertices."""
    V, _, H, Tl, X, *_ = _source()
    floor = V[:, 2].min()
    n = lambda a, b: float(np.linalg.norm(a - b))  # noqa: E731
    pelvis = H["Hips"]
    hip = 0.5 * (H["LeftUpLeg"] + H["RightUpLeg"])
    lumbar = X["spine3"]
    neck = H["Neck"]
    crown = V[:, 2].max()
    head_c = 0.5 * (H["Head"][2] + crown)
    foot_pts = V[(V[:, 2] < floor + 60) & (V[:, 1] > 0)]
    ankle = H["LeftFoot"]
    return Subject(
        "MH", "MakeHuman base mesh (MPFB2 hm08, CC0), average build",
        pelvis_to_lumbar=float(lumbar[2] - pelvis[2]), spine=float(neck[2] - lumbar[2]),
        neck_to_head=float(head_c - neck[2]), head_top=float(crown - head_c),
        clavicle_drop=float(neck[2] - H["LeftShoulder"][2]),
        clavicle=float(abs(H["LeftArm"][1] - H["LeftShoulder"][1])),
        upper_arm=n(H["LeftForeArm"], H["LeftArm"]), forearm=n(H["LeftHand"], H["LeftForeArm"]),
        hand=n(Tl["LeftHandFinger1"], H["LeftHand"]) + 30.0,
        hip_width=float(abs(H["LeftUpLeg"][1] - hip[1])), hip_drop=float(pelvis[2] - hip[2]),
        thigh=n(H["LeftLeg"], H["LeftUpLeg"]), shank=n(H["LeftFoot"], H["LeftLeg"]),
        ankle_height=float(ankle[2] - floor),
        foot_forward=float(foot_pts[:, 0].max() - ankle[0]), foot_back=float(ankle[0] - foot_pts[:, 0].min()),
    )


def _preskin():
    """Rest-pose vertices (V, 3) mm with the limbs straight down and the pelvis joint at the origin,
    the triangles, and per-vertex CMU-MB weights (V, B) with their bone names."""
    V, tris, H, Tl, X, bones, W, parents = _source()
    down = np.array([0.0, 0.0, -1.0])
    rot = {b: np.eye(3) for b in bones}
    for S in ("Left", "Right"):
        for b, nxt in ((f"{S}UpLeg", f"{S}Leg"), (f"{S}Leg", f"{S}Foot"), (f"{S}Arm", f"{S}ForeArm"),
                       (f"{S}ForeArm", f"{S}Hand")):
            rot[b] = _rotation_between(H[nxt] - H[b], down)
        hand_dir = Tl[f"{S}Hand"] - H[f"{S}Hand"]
        rot[f"{S}Hand"] = _rotation_between(hand_dir, down)
        for f in (f"{S}FingerBase", f"{S}HandFinger1", "LThumb" if S == "Left" else "RThumb"):
            rot[f] = rot[f"{S}Hand"]
        rot[f"{S}ToeBase"] = np.eye(3)
    # new bone heads: walk the rig from the root, each head moved by its parent's transform
    order, seen = [], set()

    def visit(b):
        if b in seen:
            return
        p = parents.get(b)
        if p:
            visit(p)
        seen.add(b)
        order.append(b)

    for b in bones:
        visit(b)
    new_head = {}
    for b in order:
        p = parents.get(b)
        new_head[b] = H[b] if not p else new_head[p] + rot[p] @ (H[b] - H[p])
    Vn = np.zeros_like(V)
    for k, b in enumerate(bones):
        w = W[:, k]
        m = w > 0
        if m.any():
            Vn[m] += w[m, None] * ((V[m] - H[b]) @ rot[b].T + new_head[b])
    tot = W.sum(axis=1)
    none = tot <= 1e-9
    Vn[~none] /= tot[~none, None]
    Vn[none] = V[none]
    origin = new_head["Hips"]
    return Vn - origin, tris, {b: new_head[b] - origin for b in bones}, bones, W


def _joint_weights(W: np.ndarray, bones: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V, 4) joint indices and weights for the project's joints, and each vertex's part name index."""
    from scenes.body import PART_NAMES

    Jw = np.zeros((W.shape[0], len(JOINTS)))
    part_of_bone = np.array([PART_NAMES.index(_BONE_PART.get(b, "chest")) for b in bones])
    for k, b in enumerate(bones):
        for j, share in _BONE_JOINT.get(b, [("torso", 1.0)]):
            Jw[:, JOINTS.index(j)] += share * W[:, k]
    empty = Jw.sum(axis=1) <= 1e-9
    Jw[empty, 0] = 1.0
    idx = np.argsort(-Jw, axis=1)[:, :4]
    w = np.take_along_axis(Jw, idx, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    vpart = part_of_bone[np.argmax(W, axis=1)]
    return idx.astype(np.int32), w.astype(np.float32), vpart


def _decimate(V, tris, W, target: int):
    """Quadric decimation to ~``target`` triangles; weights averaged over each kept vertex's absorbed set."""
    try:
        import fast_simplification
    except ImportError:
        raise ImportError("MH coarse body: needs the 'fast-simplification' package (pip install "
                          "fast-simplification)") from None
    _, _, collapses = fast_simplification.simplify(V.astype(np.float64), tris.astype(np.int64),
                                                   target_count=target, return_collapses=True)
    Vd, Fd, mapping = fast_simplification.replay_simplification(V.astype(np.float64), tris.astype(np.int64),
                                                                collapses)
    ok = mapping >= 0
    Wd = np.zeros((len(Vd), W.shape[1]))
    np.add.at(Wd, mapping[ok], W[ok])
    cnt = np.bincount(mapping[ok], minlength=len(Vd)).astype(float)
    Wd /= np.maximum(cnt, 1)[:, None]
    Fd = np.asarray(Fd, dtype=np.int64)
    Fd = Fd[(Fd[:, 0] != Fd[:, 1]) & (Fd[:, 1] != Fd[:, 2]) & (Fd[:, 0] != Fd[:, 2])]
    return np.asarray(Vd), Fd, Wd


def build_body(coarse: bool = False):
    """The MH :class:`scenes.body.BodyMesh` (full: 13,380 vertices, ~26.7k triangles; coarse: ~1.5k
    triangles). Fetches the ``makehuman`` asset on first use (FileNotFoundError/AssetError if it can't)."""
    from scenes.body import BodyMesh

    V, tris, heads, bones, W = _preskin()
    if coarse:
        V, tris, W = _decimate(V, tris, W, COARSE_TRIANGLES)
    idx, w, vpart = _joint_weights(W, bones)
    # face label: the most common part among its three vertices (ties: the first vertex's)
    fp = vpart[tris]
    lab = np.where((fp[:, 1] == fp[:, 2]) & (fp[:, 0] != fp[:, 1]), fp[:, 1], fp[:, 0])
    skel = Skeleton.from_subject(mh_subject())
    return BodyMesh("MH" + ("-coarse" if coarse else ""), skel, V, tris.astype(np.int32), idx, w,
                    (lab + 1).astype(np.uint8))


def joint_mismatch_mm() -> dict[str, float]:
    """Distance (mm) between each project joint of the MH skeleton's rest pose and the pre-skinned
    mesh's own rig joint it stands for (how well the fitted skeleton sits in the mesh)."""
    _, _, heads, *_ = _preskin()
    skel = Skeleton.from_subject(mh_subject())
    pairs = {"l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot", "l_shoulder": "LeftArm",
             "l_elbow": "LeftForeArm", "l_wrist": "LeftHand", "neck": "Neck", "l_clavicle": "LeftShoulder",
             "r_hip": "RightUpLeg", "r_knee": "RightLeg", "r_ankle": "RightFoot", "r_shoulder": "RightArm",
             "r_elbow": "RightForeArm", "r_wrist": "RightHand"}
    return {j: float(np.linalg.norm(skel.rest_positions[JOINTS.index(j)] - heads[b])) for j, b in pairs.items()}


__all__ = ["build_body", "mh_subject", "read_obj", "joint_mismatch_mm", "COARSE_TRIANGLES"]
