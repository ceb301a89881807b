"""`gidrmbo generate / show / layout` through tools.cli.main: round trip, bad input, pictures."""
import json

import numpy as np
import pytest

from scenes import layout
from scenes.cameras import humaneva3, save_cameras
from scenes.presets import make_scene
from scenes.skeleton import Skeleton, markers
from tools import dataset as D
from tools.cli import main

SMALL = ["--frames", "6", "--resolution", "160x120", "--chunk", "4", "--quiet"]


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "walk"
    rc = main(["generate", "--scene", "walk-loop", "--subject", "S2", "--seed", "5", "--depth", "--parts",
               "--out", str(out)] + SMALL)
    assert rc == 0
    return out


def test_generate_round_trip_bit_for_bit(small_dataset):
    from render.silhouettes import Renderer
    from scenes.body import get_body

    ds = D.load_dataset(small_dataset)
    ref = make_scene("walk-loop", frames=6, subject="S2", seed=5)
    np.testing.assert_array_equal(ds.poses, ref.poses)
    np.testing.assert_array_equal(ds.markers3d, markers(ref.poses, Skeleton.from_subject("S2")))
    cams = humaneva3(160, 120)
    for c, (a, b) in enumerate(zip(ds.cameras, cams)):
        assert a.name == b.name and a.resolution == (160, 120)
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(ds.markers2d[:, c], b.project(ds.markers3d))
    with Renderer(get_body("S2"), ds.cameras) as r:
        fresh = r.render(ds.poses, depth=True, parts=True)
    np.testing.assert_array_equal(ds.silhouettes, fresh["silhouette"])
    np.testing.assert_array_equal(ds.depth, fresh["depth"])
    np.testing.assert_array_equal(ds.parts, fresh["parts"])
    assert ds.silhouettes.any(axis=(2, 3)).all()  # the body is in view in every camera and frame
    m = ds.metadata
    assert m["seed"] == 5 and m["subject"] == "S2" and m["layout_version"] == layout.LAYOUT_VERSION
    assert m["software_version"] and "--scene walk-loop" in m["command_line"] and m["attributions"]
    assert m["source"] == {"type": "scene", "name": "walk-loop", "description": "walk-loop"}


def test_generate_from_motion_file_and_overwrite(tmp_path):
    ref = make_scene("jog-loop", frames=5, subject="S3")
    path = tmp_path / "jog.npz"
    ref.save(path)
    out = tmp_path / "ds"
    assert main(["generate", "--motion", str(path), "--out", str(out)] + SMALL[2:]) == 0
    ds = D.load_dataset(out)
    np.testing.assert_array_equal(ds.poses, ref.poses)
    assert ds.subject == "S3" and ds.metadata["source"]["type"] == "motion" and ds.depth is None
    assert main(["generate", "--motion", str(path), "--frames", "3", "--out", str(out)] + SMALL[2:]) == 2
    assert main(["generate", "--motion", str(path), "--frames", "3", "--overwrite", "--out", str(out)]
                + SMALL[2:]) == 0
    assert D.open_dataset(out).n_frames == 3


def _bad_motion(tmp_path, poses):
    p = tmp_path / "bad.npz"
    np.savez(p, poses=poses, header=np.array(json.dumps({"fps": 60.0, "subject": "S1", "source": "bad"})))
    return ["--motion", str(p)]


@pytest.mark.parametrize("case,field", [
    ("short_pose", "expected (T, 40)"), ("nan_pose", "non-finite value at row 2, DOF 7 (torso.lateral)"),
    ("camera_missing_field", "missing field 'K'"), ("unknown_subject", "unknown subject 'S7'"),
    ("unknown_scene", "unknown scene 'moonwalk'"), ("bad_resolution", "--resolution"),
])
def test_bad_input_one_line_error_exit_2_nothing_left(tmp_path, capsys, case, field):
    out = tmp_path / "out"
    args = ["--scene", "walk-loop"]
    if case == "short_pose":
        args = _bad_motion(tmp_path, np.zeros((4, 39)))
    elif case == "nan_pose":
        P = np.zeros((4, 40))
        P[2, 7] = np.nan
        args = _bad_motion(tmp_path, P)
    elif case == "camera_missing_field":
        cams = tmp_path / "cams.json"
        save_cameras(humaneva3(160, 120), cams)
        d = json.loads(cams.read_text())
        del d["cameras"][2]["K"]
        cams.write_text(json.dumps(d))
        args += ["--cameras", str(cams)]
    elif case == "unknown_subject":
        args += ["--subject", "S7"]
    elif case == "unknown_scene":
        args = ["--scene", "moonwalk"]
    rest = SMALL if case != "bad_resolution" else ["--resolution", "160by120"]
    rc = main(["generate"] + args + ["--out", str(out)] + rest)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert field in err and len(err.splitlines()) == 1 and err.startswith("gidrmbo generate: error:")
    assert not out.exists() and not D.partial_path(out).exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("out")) == []


def test_show_writes_png_of_expected_size(small_dataset, tmp_path):
    import imageio.v3 as iio

    png = tmp_path / "sheet.png"
    assert main(["show", str(small_dataset), "--out", str(png), "--frames", "0:6:2", "--scale", "0.5"]) == 0
    img = iio.imread(png)
    assert img.shape == (3 * 60, 3 * 80, 3)
    # silhouettes are drawn (grey) and both limb colours appear
    assert (img == 200).all(axis=2).any()
    assert ((img[..., 0] > 200) & (img[..., 2] < 80)).any() and ((img[..., 2] > 200) & (img[..., 0] < 80)).any()
    assert main(["show", str(small_dataset), "--out", str(tmp_path / "all.png"), "--every", "2"]) == 0
    assert iio.imread(tmp_path / "all.png").shape == (3 * 120, 3 * 160, 3)
    gif = tmp_path / "clip.gif"
    assert main(["show", str(small_dataset), "--out", str(gif)]) == 0
    assert iio.imread(gif, index=None).shape[0] == 6
    assert main(["show", str(tmp_path / "nope"), "--out", str(png)]) == 2


def test_layout_command(capsys):
    assert main(["layout"]) == 0
    text = capsys.readouterr().out
    assert text.rstrip("\n") == layout.format_table() and "l_knee.flexion" in text
    assert main(["layout", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["state_dim"] == 40 and len(data["dofs"]) == 40
