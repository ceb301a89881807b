"""Parametric mesh bodies: closed parts, triangle budgets, skinning weights, joints that do not crack."""
import sys
import types

import numpy as np
import pytest

from scenes import body as body_mod
from scenes import layout
from scenes.body import PART_NAMES, BodyMesh, get_body
from scenes.cameras import humaneva3
from scenes.skeleton import JOINTS, SUBJECTS, markers, standing_pose

VARIANTS = [(s, c) for s in SUBJECTS for c in (False, True)]


@pytest.mark.parametrize("subject,coarse", VARIANTS)
def test_every_part_is_closed_and_outward(subject, coarse):
    b = get_body(subject, coarse)
    assert sorted(np.unique(b.face_part)) == list(range(1, len(PART_NAMES) + 1))
    for part in PART_NAMES:
        m = b.part_mesh(part)
        assert m.is_watertight and m.is_winding_consistent, part
        assert m.volume > 0, f"{part}: faces point inward"


@pytest.mark.parametrize("subject,coarse", VARIANTS)
def test_triangle_budget_and_weights(subject, coarse):
    b = get_body(subject, coarse)
    if coarse:
        assert 800 <= b.n_triangles < 2000
    else:
        assert 3000 <= b.n_triangles <= 10000
    assert b.name == subject + ("-coarse" if coarse else "")
    np.testing.assert_allclose(b.bone_weight.sum(1), 1.0, atol=1e-6)
    assert (b.bone_weight >= 0).all()
    assert b.faces.dtype == np.int32 and b.bone_index.dtype == np.int32 and b.face_part.dtype == np.uint8
    assert not b.vertices.flags.writeable  # shared through the cache


def test_subjects_differ_and_stand_on_the_floor_facing_x():
    heights = {}
    for s in SUBJECTS:
        b = get_body(s)
        v = b.vertices + standing_pose(b.skeleton)[:3]
        assert abs(v[:, 2].min()) < 2.0, "soles on the floor (z = 0) in the standing zero pose"
        heights[s] = v[:, 2].max()
        assert abs(heights[s] - b.skeleton.subject.height) < 0.05 * b.skeleton.subject.height
        toe = b.vertices[b.faces[b.face_part == PART_NAMES.index("l_foot") + 1].ravel()]
        ankle = b.skeleton.rest_positions[JOINTS.index("l_ankle")]
        assert toe[:, 0].max() - ankle[0] > 100 and ankle[0] - toe[:, 0].min() < 80  # toes point +x
        width = v[:, 1].max() - v[:, 1].min()
        assert 0.2 < width / heights[s] < 0.35  # shoulders, not a stick
    assert len({round(h) for h in heights.values()}) == 3


def test_skinning_is_rigid_away_from_the_joints():
    b = get_body("S1")
    y = standing_pose(b.skeleton)
    y2 = y.copy()
    y2[layout.index("l_elbow.flexion")] = 1.2
    v0, v1 = b.pose(np.stack([y, y2]))
    moved = np.linalg.norm(v1 - v0, axis=1) > 1e-6
    parts = {PART_NAMES[p - 1] for p in np.unique(b.face_part[moved[b.faces].any(1)])}
    assert parts == {"l_upper_arm", "l_forearm", "l_hand"}
    hand = np.unique(b.faces[b.face_part == PART_NAMES.index("l_hand") + 1])
    d0 = np.linalg.norm(v0[hand][:, None] - v0[hand][None], axis=-1)
    d1 = np.linalg.norm(v1[hand][:, None] - v1[hand][None], axis=-1)
    np.testing.assert_allclose(d1, d0, atol=1e-6)  # the hand moves as a rigid body
    # the zero pose at the origin is the rest mesh
    np.testing.assert_allclose(b.pose(np.zeros(40))[0], b.vertices, atol=1e-9)


def test_deep_bends_do_not_crack():
    """Knees and elbows bent to 150 degrees: points along each bone near the joint stay covered."""
    from render.silhouettes import Renderer

    b = get_body("S1", coarse=True)
    y = standing_pose(b.skeleton)
    for n in ("l_knee.flexion", "r_knee.flexion", "l_elbow.flexion", "r_elbow.flexion"):
        y[layout.index(n)] = np.deg2rad(150)
    y[layout.index("l_hip.flexion")] = np.deg2rad(100)
    y[layout.index("r_shoulder.abduction")] = np.deg2rad(90)
    m = markers(y, b.skeleton)[0]
    M = {k: m[i] for i, k in enumerate(layout.MARKERS)}
    pts = []
    for side in "lr":
        for a, j, c in (("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist")):
            A, Jt, C = M[f"{side}_{a}"], M[f"{side}_{j}"], M[f"{side}_{c}"]
            t = np.linspace(0, 0.35, 6)[:, None]
            pts += [Jt + t * (A - Jt), Jt + t * (C - Jt)]
    pts = np.concatenate(pts)
    cams = humaneva3(320, 240)
    with Renderer(b, cams) as r:
        sil = r.render(y)["silhouette"][0]
    for c, cam in enumerate(cams):
        uv = np.rint(cam.project(pts)).astype(int)
        assert sil[c][uv[:, 1], uv[:, 0]].all(), cam.name
    # the body is one connected blob in every camera (nothing detached at the joints)
    import cv2
    for c in range(len(cams)):
        n_lab, _ = cv2.connectedComponents(sil[c].astype(np.uint8), connectivity=8)
        assert n_lab == 2


def test_bad_input_names_the_field():
    b = get_body("S1", coarse=True)
    with pytest.raises(ValueError, match=r"poses: expected shape \(n, 40\)"):
        b.pose(np.zeros(39))
    y = np.zeros(40)
    y[layout.index("r_knee.flexion")] = np.nan
    with pytest.raises(ValueError, match="r_knee.flexion"):
        b.pose(y)
    with pytest.raises(KeyError) as e:
        get_body("S9")
    msg = e.value.args[0]
    assert "S9" in msg and "S1" in msg and "MH" in msg and "\n" not in msg
    with pytest.raises(ValueError, match="bone_weight"):
        BodyMesh("bad", b.skeleton, b.vertices, b.faces, b.bone_index, b.bone_weight * 2, b.face_part)


def test_external_bodies_are_imported_only_when_asked(monkeypatch):
    calls = []
    src = get_body("S2", coarse=True)

    def build_body(coarse: bool):
        calls.append(coarse)
        return src

    mod = types.ModuleType("fake_body_factory")
    mod.build_body = build_body
    monkeypatch.setitem(sys.modules, "fake_body_factory", mod)
    monkeypatch.setitem(body_mod.EXTERNAL_BODIES, "FAKE", "fake_body_factory:build_body")
    get_body.cache_clear()
    try:
        assert calls == []
        assert get_body("FAKE", True) is src and get_body("FAKE", True) is src
        assert calls == [True]  # cached
    finally:
        get_body.cache_clear()
