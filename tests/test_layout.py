import json

import numpy as np
import pytest

from scenes import layout


def test_table_shape_and_slices():
    assert len(layout.DOFS) == 40 and layout.NAMES[layout.YAW] == "root_rot.yaw"
    assert layout.GROUPS["l_hip"] == slice(28, 31) and layout.GROUPS["r_ankle"] == slice(38, 40)
    assert layout.GROUPS["l_clavicle"] == slice(12, 14) and layout.GROUPS["r_wrist"] == slice(26, 28)
    assert layout.index("l_knee.flexion") == 31 and layout.index("r_knee.flexion") == 37
    assert np.all(layout.LOWER < layout.UPPER)


def test_mirror_is_an_involution_and_swaps_sides():
    rng = np.random.default_rng(1)
    Y = rng.uniform(-1, 1, (20, 40))
    for world in (False, True):
        np.testing.assert_array_equal(layout.mirror(layout.mirror(Y, world), world), Y)
    M = layout.mirror(Y)
    np.testing.assert_array_equal(M[:, layout.GROUPS["r_hip"]], Y[:, layout.GROUPS["l_hip"]])
    np.testing.assert_array_equal(M[:, :6], Y[:, :6])
    np.testing.assert_array_equal(M[:, layout.index("torso.twist")], -Y[:, layout.index("torso.twist")])
    W = layout.mirror(Y, world=True)
    np.testing.assert_array_equal(W[:, 1], -Y[:, 1])
    np.testing.assert_array_equal(W[:, layout.YAW], -Y[:, layout.YAW])


def test_validate_poses_errors_name_the_field():
    with pytest.raises(ValueError, match=r"expected shape \(n, 40\)"):
        layout.validate_poses(np.zeros(39))
    y = np.zeros(40)
    y[31] = np.nan
    with pytest.raises(ValueError, match="l_knee.flexion"):
        layout.validate_poses(y, "poses")


def test_wrap_and_clip():
    np.testing.assert_allclose(layout.wrap_angle([np.pi + 0.1, -np.pi - 0.1]), [-np.pi + 0.1, np.pi - 0.1])
    y = np.zeros(40)
    y[31], y[layout.YAW] = 5.0, 4.0
    c = layout.clip_to_limits(y)
    assert c[31] == layout.UPPER[31] and abs(c[layout.YAW] - (4.0 - 2 * np.pi)) < 1e-12


def test_layout_json_is_complete():
    d = json.loads(layout.layout_json())
    assert d["layout_version"] == layout.LAYOUT_VERSION and len(d["dofs"]) == 40
    assert d["dofs"][0]["lower"] is None and len(d["markers"]) == 15
