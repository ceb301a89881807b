import json

import numpy as np
import pytest

from scenes import layout
from scenes.motion import Motion


def test_round_trip_and_resample(tmp_path):
    Y = np.zeros((61, 40))
    Y[:, layout.YAW] = np.linspace(3.0, 3.6, 61)  # crosses +pi
    Y[:, layout.YAW] = layout.wrap_angle(Y[:, layout.YAW])
    m = Motion(Y, 60.0, "S2", "test", {"k": 1})
    m.save(tmp_path / "m.npz")
    back = Motion.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.poses, Y)
    assert (back.fps, back.subject, back.source, back.meta) == (60.0, "S2", "test", {"k": 1})
    r = m.resample(30.0)
    assert len(r) == 31 and abs(r.duration - m.duration) < 1e-9
    np.testing.assert_allclose(np.unwrap(r.poses[:, layout.YAW]), np.linspace(3.0, 3.6, 31), atol=1e-9)


def _write(path, header, poses=np.zeros((3, 40))):
    np.savez(path, poses=poses, header=np.array(json.dumps(header)))


@pytest.mark.parametrize("header,needle", [
    ({"subject": "S1"}, "'fps'"),
    ([1, 2], "header must be a JSON object"),
    ({"fps": "fast"}, "'fps' must be a number"),
    ({"fps": 0}, "'fps' must be a number in [1, 10000]"),
    ({"fps": 30, "subject": ["S1"]}, "'subject' must be a string"),
    ({"fps": 30, "layout_version": "2.0"}, "'layout_version'"),
])
def test_bad_motion_files_name_the_field(tmp_path, header, needle):
    p = tmp_path / "bad.npz"
    _write(p, header)
    with pytest.raises(ValueError) as e:
        Motion.load(p)
    assert needle in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


def test_pickled_npz_is_refused_without_advice_to_unpickle(tmp_path):
    p = tmp_path / "evil.npz"
    np.savez(p, poses=np.array([object()], dtype=object), header=np.array(json.dumps({"fps": 30})))
    with pytest.raises(ValueError) as e:
        Motion.load(p)
    assert "allow_pickle" not in str(e.value) and "array 'poses': holds Python objects" in str(e.value)


def test_wrong_shape_and_nan_poses(tmp_path):
    p = tmp_path / "short.npz"
    _write(p, {"fps": 30}, np.zeros((3, 39)))
    with pytest.raises(ValueError, match=r"shape \(3, 39\), expected \(T, 40\)"):
        Motion.load(p)
    Y = np.zeros((3, 40))
    Y[1, 31] = np.nan
    _write(p, {"fps": 30}, Y)
    with pytest.raises(ValueError, match="l_knee.flexion"):
        Motion.load(p)
