import json

import numpy as np
import pytest

from scenes import cameras as cm


def test_humaneva3_rig_geometry():
    cams = cm.humaneva3()
    assert [c.name for c in cams] == ["C1", "C2", "C3"]
    centres = np.array([c.center for c in cams])
    dist = np.linalg.norm(centres[:, :2], axis=1)
    assert np.all((dist > 4000) & (dist < 5000))
    assert np.all((centres[:, 2] > 1500) & (centres[:, 2] < 2000))
    az = np.sort(np.degrees(np.arctan2(centres[:, 1], centres[:, 0])) % 360)
    gaps = np.diff(np.r_[az, az[0] + 360])
    assert gaps.min() < 0.7 * gaps.max()  # not evenly spaced
    for c in cams:
        fov = 2 * np.degrees(np.arctan(c.width / 2 / c.K[0, 0]))
        assert abs(fov - 50) < 1
        # the capture centre projects near the image centre
        u, v = c.project([0, 0, 1000])
        assert abs(u - (c.width - 1) / 2) < 1 and abs(v - (c.height - 1) / 2) < 1


def test_project_matches_opengl_projection():
    cam = cm.humaneva3()[1]
    X = np.random.default_rng(0).uniform(-1000, 1000, (50, 3)) + [0, 0, 1000]
    uv = cam.project(X)
    Xc = cam.to_camera(X)
    clip = np.c_[Xc, np.ones(len(X))] @ cam.opengl_projection().T
    ndc = clip[:, :2] / clip[:, 3:4]
    # NDC = (2u + 1)/w - 1 : GL pixel centre of column u is at u + 0.5
    np.testing.assert_allclose((ndc[:, 0] + 1) * cam.width / 2 - 0.5, uv[:, 0], atol=1e-9)
    np.testing.assert_allclose((ndc[:, 1] + 1) * cam.height / 2 - 0.5, uv[:, 1], atol=1e-9)


def test_scaled_keeps_pixel_centres():
    cam = cm.humaneva3()[0]
    small = cam.scaled(160, 120)
    X = np.array([[300.0, -200.0, 1500.0], [0, 0, 0]])
    uv, uv_s = cam.project(X), small.project(X)
    np.testing.assert_allclose((uv_s + 0.5) * 4, uv + 0.5, atol=1e-9)
    assert cm.humaneva3(160, 120)[0].resolution == (160, 120)


def test_json_round_trip(tmp_path):
    cams = cm.humaneva3()
    p = tmp_path / "cams.json"
    cm.save_cameras(cams, p)
    back = cm.load_cameras(p)
    for a, b in zip(cams, back):
        assert a.name == b.name and a.resolution == b.resolution
        for f in ("K", "R", "t", "dist"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("mutate,needle", [
    (lambda c: c.pop("K"), "missing field 'K'"),
    (lambda c: c.update(R=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "field 'R'"),
    (lambda c: c.update(t=[0, 0]), "field 't'"),
    (lambda c: c.update(width=-3), "'width'"),
    (lambda c: c.update(height=480.5), "'height'"),
    (lambda c: c.update(dist="abc"), "field 'dist'"),
    (lambda c: c.update(width=float("inf")), "'width'"),
    (lambda c: c.update(width=1e300), "'width'"),
])
def test_bad_camera_json_names_the_field(tmp_path, mutate, needle):
    data = json.loads(cm.cameras_to_json(cm.humaneva3()))
    mutate(data["cameras"][1])
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ValueError) as e:
        cm.load_cameras(p)
    msg = str(e.value)
    assert needle in msg and "cameras[1]" in msg and str(p) in msg and "\n" not in msg


def test_unknown_rig():
    with pytest.raises(KeyError, match="humaneva3"):
        cm.get_rig("nope")


def test_look_at_refuses_degenerate_views():
    with pytest.raises(ValueError, match="not vertical"):
        cm.look_at("top", [0, 0, 5000], [0, 0, 0])
    with pytest.raises(ValueError, match="away from the eye"):
        cm.look_at("here", [1, 2, 3], [1, 2, 3])
