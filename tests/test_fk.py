"""Forward kinematics: rest skeleton, mirror map, yaw wrap-around."""
import numpy as np
import pytest

from scenes import layout
from scenes.body import get_body
from scenes.skeleton import (JOINTS, SUBJECTS, Skeleton, forward_kinematics, markers, site_positions,
                             standing_pose)


def random_poses(n, seed=0, scale=0.6):
    """Poses inside the joint limits, root anywhere in the capture area, any heading."""
    rng = np.random.default_rng(seed)
    lo, hi = layout.LOWER.copy(), layout.UPPER.copy()
    Y = np.empty((n, layout.STATE_DIM))
    Y[:, 0:2] = rng.uniform(-1500, 1500, (n, 2))
    Y[:, 2] = rng.uniform(850, 1000, n)
    mid = 0.5 * (lo[3:] + hi[3:])
    Y[:, 3:] = mid + scale * (rng.random((n, 37)) - 0.5) * (hi[3:] - lo[3:])
    Y[:, layout.YAW] = rng.uniform(-np.pi, np.pi, n)
    return Y


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_zero_pose_gives_rest_skeleton(name):
    sk = Skeleton.from_subject(name)
    root = np.array([120.0, -340.0, 910.0])
    y = np.zeros(40)
    y[:3] = root
    Rg, pg = forward_kinematics(y, sk)
    np.testing.assert_allclose(pg[0], sk.rest_positions + root, atol=1e-9)
    np.testing.assert_allclose(Rg[0], np.broadcast_to(np.eye(3), (len(JOINTS), 3, 3)), atol=1e-12)
    m = markers(y, sk)[0]
    for i, name_m in enumerate(layout.MARKERS):
        want = (sk.rest_positions[JOINTS.index("neck")] + sk.sites["head_centre"][1] if name_m == "head"
                else sk.rest_positions[JOINTS.index("neck" if name_m == "thorax" else name_m)])
        np.testing.assert_allclose(m[i], want + root, atol=1e-9, err_msg=name_m)
    # the zero pose stands: the skeleton's lowest site (heel/toe) at the floor
    sp = standing_pose(sk)
    Rg, pg = forward_kinematics(sp, sk)
    j, off = sk.sites["l_toe"]
    assert abs((pg[0, j] + Rg[0, j] @ off)[2]) < 1e-9


def test_mirror_is_an_involution():
    Y = random_poses(200, seed=1)
    for world in (False, True):
        np.testing.assert_array_equal(layout.mirror(layout.mirror(Y, world), world), Y)
        assert not np.allclose(layout.mirror(Y, world), Y)


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_mirrored_pose_gives_mirrored_markers(name):
    """mirror(y) puts every marker at the reflection of its left/right partner in the body's
    sagittal plane (through the pelvis, spanned by the body's forward and up axes)."""
    sk = Skeleton.from_subject(name)
    Y = random_poses(50, seed=2)
    sites = ["l_toe", "r_toe", "l_heel", "r_heel", "l_hand_tip", "r_hand_tip", "crown"]  # cover ankles, wrists
    swap = np.r_[layout.MARKER_MIRROR, len(layout.MARKERS) + np.array([1, 0, 3, 2, 5, 4, 6])]

    def points(Y):
        Rg, pg = forward_kinematics(Y, sk)
        extra = np.stack([site_positions(Rg, pg, sk, n) for n in sites], axis=1)
        return np.concatenate([markers(Y, sk), extra], axis=1), Rg, pg

    (m, Rg, pg), (mm, _, _) = points(Y), points(layout.mirror(Y))
    R0, p = Rg[:, 0], pg[:, :1]
    P = np.diag([1.0, -1.0, 1.0])
    reflect = np.einsum("nab,bc,ndc->nad", R0, P, R0)  # R0 P R0^T
    want = p + np.einsum("nab,nkb->nka", reflect, m - p)
    np.testing.assert_allclose(mm[:, swap], want, atol=1e-6)
    # world mirror: the whole scene reflected in the x-z plane
    mw = markers(layout.mirror(Y, world=True), sk)
    np.testing.assert_allclose(mw[:, layout.MARKER_MIRROR], markers(Y, sk) * [1, -1, 1], atol=1e-6)


def test_yaw_full_turn_gives_the_same_mesh():
    body = get_body("S1")
    Y = random_poses(8, seed=3)
    Y2 = Y.copy()
    Y2[:, layout.YAW] += 2 * np.pi
    np.testing.assert_allclose(body.pose(Y2), body.pose(Y), atol=1e-6)
    # and a continuous turn moves every vertex continuously (no jump at +-pi)
    yaws = np.linspace(np.pi - 0.02, np.pi + 0.02, 5)
    Yt = np.tile(Y[0], (5, 1))
    Yt[:, layout.YAW] = yaws
    V = body.pose(Yt)
    assert np.abs(np.diff(V, axis=0)).max() < 30.0  # 0.01 rad at < 2 m from the root


def test_head_nod_leaves_the_arms_alone():
    sk = Skeleton.from_subject("S1")
    y = standing_pose(sk)
    y2 = y.copy()
    y2[layout.index("head.flexion")] = 0.6
    m, m2 = markers(y, sk)[0], markers(y2, sk)[0]
    moved = np.linalg.norm(m2 - m, axis=1) > 1e-9
    assert [layout.MARKERS[i] for i in np.flatnonzero(moved)] == ["head"]


def test_compiled_skinning_matches_the_numpy_definition():
    from render.kinematics import PARALLEL_FROM, skinning_matrices as compiled
    from scenes.skeleton import skinning_matrices

    for subject in ("S1", "S3"):
        skel = Skeleton.from_subject(subject)
        for n in (1, PARALLEL_FROM + 3):  # the serial and the parallel kernel
            Y = random_poses(n, seed=n)
            np.testing.assert_allclose(compiled(Y, skel), skinning_matrices(Y, skel), atol=1e-9, rtol=0)
    with pytest.raises(ValueError, match="l_knee.flexion"):
        y = np.zeros(40)
        y[31] = np.nan
        compiled(y, Skeleton.from_subject("S1"))
