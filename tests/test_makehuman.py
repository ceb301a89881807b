"""The MH body: MakeHuman mesh bound to the project's skeleton, rest pose, weights, coarse variant."""
from __future__ import annotations

import numpy as np
import pytest

from scenes import assets


def _have_mh():
    try:
        assets.path("makehuman", progress=False)
        return True, ""
    except Exception as e:  # offline and not cached
        return False, str(e)


_OK, _WHY = _have_mh()
pytestmark = pytest.mark.skipif(not _OK, reason=f"MakeHuman asset not cached and not fetchable: {_WHY}")


@pytest.fixture(scope="module")
def mh():
    from scenes import makehuman

    return makehuman.build_body(False), makehuman.build_body(True)


def test_mesh_and_subject(mh):
    from scenes import makehuman
    from scenes.body import PART_NAMES

    full, coarse = mh
    assert full.n_vertices == 13380 and 26000 < full.n_triangles < 27000
    assert 1000 <= coarse.n_triangles < 2000
    s = makehuman.mh_subject()
    assert 1600 < s.height < 1800 and 380 < s.thigh < 460 and 340 < s.shank < 430
    for b in (full, coarse):
        assert np.allclose(b.bone_weight.sum(1), 1.0, atol=1e-5)
        assert set(np.unique(b.face_part)) == set(range(1, len(PART_NAMES) + 1))  # every part labelled
        V = b.vertices
        # rest pose stands on the floor: lowest vertex at -(standing pelvis height) within a few mm
        assert abs(V[:, 2].min() + s.standing_pelvis_height) < 5.0
        # faces point outward: the signed volume is positive (CCW seen from outside)
        tri = V[b.faces]
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
        assert vol > 0.04e9  # ~ 60-80 litres for an adult (mm^3); the decimated body too


def test_limbs_hang_straight_down_in_the_rest_pose(mh):
    """The A-pose is pre-skinned away: hands beside the hips, feet under the hips, joints inside."""
    from scenes import makehuman
    from scenes.skeleton import JOINTS

    full, _ = mh
    skel = full.skeleton
    V, part = full.vertices, full.face_part
    from scenes.body import PART_NAMES

    for side, sg in (("l", 1), ("r", -1)):
        hv = np.unique(full.faces[part == PART_NAMES.index(f"{side}_hand") + 1])
        hand = V[hv]
        wrist = skel.rest_positions[JOINTS.index(f"{side}_wrist")]
        shoulder = skel.rest_positions[JOINTS.index(f"{side}_shoulder")]
        assert hand[:, 2].max() < wrist[2] + 40.0 and hand[:, 2].min() < wrist[2] - 120.0  # hanging down
        assert 120 < sg * hand[:, 1].mean() < 320  # beside the thigh (A-pose: ~430 mm out to the side)
        assert np.allclose(wrist[:2], shoulder[:2])  # straight down
    mism = makehuman.joint_mismatch_mm()
    for j, d in mism.items():
        assert d < (60.0 if "clavicle" in j else 10.0), (j, d)


def test_weights_follow_the_skeleton(mh):
    """Bending a knee moves the shank and foot and leaves the head and the other leg alone."""
    from scenes import layout
    from scenes.body import PART_NAMES
    from scenes.skeleton import standing_pose

    full, coarse = mh
    for b in (full, coarse):
        y0 = standing_pose(b.skeleton)
        y1 = y0.copy()
        y1[layout.index("l_knee.flexion")] = np.deg2rad(90)
        P0, P1 = b.pose(np.stack([y0, y1]))
        d = np.linalg.norm(P1 - P0, axis=1)
        vpart = np.zeros(b.n_vertices, dtype=int)
        vpart[b.faces.ravel()] = np.repeat(b.face_part, 3)
        foot = vpart == PART_NAMES.index("l_foot") + 1
        head = vpart == PART_NAMES.index("head") + 1
        other = vpart == PART_NAMES.index("r_foot") + 1
        assert np.median(d[foot]) > 300.0 and d[head].max() < 1e-6
        assert np.median(d[other]) < 1e-6 and d[other].max() < 5.0  # decimation may blend a seam vertex
