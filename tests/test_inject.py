"""Stress injectors (tools.inject, `gidrmbo inject`): pure and seeded, occluders cut by depth, blackout
views left out of the objective, composition, and one-line errors for bad options."""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from scenes import layout
from tools import inject as inj
from tools.cli import main
from tools.dataset import open_dataset


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Path:
    """8 frames of the procedural walk, humaneva3 at 96x72, with depth."""
    out = tmp_path_factory.mktemp("inject") / "walk"
    rc = main(["generate", "--scene", "walk-loop", "--frames", "8", "--fps", "30", "--cameras", "humaneva3",
               "--resolution", "96x72", "--chunk", "4", "--depth", "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def tree_digest(path: Path) -> dict:
    """sha256 of every file under ``path``, by relative name."""
    return {str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(path.rglob("*")) if f.is_file()}


def scene(path):
    return inj.scene_from_dataset(open_dataset(path))


ARGS = {
    "blackout": ["--frames", "2:5", "--cameras", "C1,C3"],
    "noise": ["--noise", "speckle", "--strength", "0.05"],
    "calibration": ["--rotation", "2", "--translation", "30"],
    "occluder": ["--shape", "blob", "--camera", "C1", "--cover", "0.3", "--follow"],
    "ambiguity": ["--min-iou", "0.3"],
}


@pytest.mark.parametrize("kind", sorted(ARGS))
def test_injector_never_changes_its_input_and_one_seed_gives_the_same_bytes(walk, tmp_path, kind):
    before = tree_digest(walk)
    outs = []
    for name, seed in (("a", "7"), ("b", "7"), ("c", "8")):
        out = tmp_path / name
        assert main(["inject", kind, str(walk), "--out", str(out), "--seed", seed, "--quiet"] + ARGS[kind]) == 0
        outs.append(tree_digest(out))
    assert tree_digest(walk) == before
    assert outs[0] == outs[1]
    if kind in ("noise", "calibration"):  # the seeded ones
        assert outs[0] != outs[2]
    rec = open_dataset(tmp_path / "a").metadata["injections"][-1]
    assert rec["kind"] == kind and rec["seed"] == 7


def test_blackout_frames_carry_no_silhouette_and_the_changed_masks_are_what_went(walk):
    src = scene(walk)
    out = inj.blackout(src, frames="2:5", cameras="C1,C3")
    assert not out.silhouettes[2:5, [0, 2]].any()
    assert not out.observed[2:5, [0, 2]].any() and out.observed[2:5, 1].all() and out.observed[:2].all()
    np.testing.assert_array_equal(out.silhouettes[2:5, 1], src.silhouettes[2:5, 1])
    np.testing.assert_array_equal(out.arrays["changed"][2:5, [0, 2]], src.silhouettes[2:5, [0, 2]])
    assert not out.arrays["changed"][:2].any() and not out.arrays["changed"][5:].any()
    assert src.observed.all() and src.silhouettes[2:5].any()  # the input scene is untouched


def test_the_scorer_leaves_blackout_views_out(walk, tmp_path):
    """A blacked-out view does not count in F: the score equals that of a scorer without that camera."""
    from render.scorer import Scorer
    from scenes.body import get_body
    from tools.experiments import track

    out = tmp_path / "dark"
    assert main(["inject", "blackout", str(walk), "--out", str(out), "--frames", "1:8", "--cameras", "C2",
                 "--quiet"]) == 0
    ds = open_dataset(out)
    body = get_body("S1", coarse=True)
    Y = np.asarray(ds.poses[3:4]) + 0.05
    seen = []

    class Probe:  # records what track() hands the tracker
        evaluations = 0

        def init(self, y0):
            self.y = y0

        def step(self, masks):
            seen.append(masks)
            return self.y

    track(ds, Probe(), 0, 8, body.skeleton, progress=False)
    assert all(m[1] is None and m[0] is not None and m[2] is not None for m in seen)
    with Scorer(body, ds.cameras, resolution=(48, 36), backend="cpu") as all3, \
            Scorer(body, [ds.cameras[0], ds.cameras[2]], resolution=(48, 36), backend="cpu") as two:
        all3.observe(seen[2])  # frame 3
        two.observe([seen[2][0], seen[2][2]])
        assert list(all3.valid) == [True, False, True]
        np.testing.assert_allclose(all3.score(Y), two.score(Y))
        # an empty mask instead of None would have scored the view against nothing: here it is left out too
        all3.observe([seen[2][0], np.zeros_like(seen[2][0]), seen[2][2]])
        np.testing.assert_allclose(all3.score(Y), two.score(Y))


def test_occluder_wholly_in_front_empties_the_view_and_wholly_behind_changes_nothing(walk):
    src = scene(walk)
    c1 = src.true_cameras[0]
    body = src.arrays["poses"][:, :2].mean(axis=0)
    front = c1.center[:2] + 0.25 * (body - c1.center[:2])  # a quarter of the way from C1 to the body
    out = inj.occluder(src, shape="pillar", size=(500.0, 3000.0), position=tuple(front))
    assert src.silhouettes[:, 0].any() and not out.silhouettes[:, 0].any()
    frac = np.array(out.metadata["injections"][-1]["occluded_fraction"])
    np.testing.assert_allclose(frac[:, 0], 1.0)
    behind = body + 1.5 * (body - c1.center[:2]) / np.linalg.norm(body - c1.center[:2]) * 1000.0
    out = inj.occluder(src, shape="box", size=(400.0, 400.0, 2500.0), position=tuple(behind),
                       yaw_deg=20.0)
    seen_c1 = np.array(out.metadata["injections"][-1]["occluded_fraction"])[:, 0]
    np.testing.assert_array_equal(out.silhouettes[:, 0], src.silhouettes[:, 0])
    assert not seen_c1.any() and not out.arrays["changed"][:, 0].any()


def test_auto_occluder_covers_the_asked_fraction(walk):
    out = inj.occluder(scene(walk), shape="blob", place="auto", camera="C2", cover=0.4, follow=True)
    rec = out.metadata["injections"][-1]
    assert abs(rec["mean_occluded_fraction"]["C2"] - 0.4) < 0.1, rec["mean_occluded_fraction"]


def test_mirroring_twice_is_the_identity():
    rng = np.random.default_rng(0)
    Y = layout.clip_to_limits(rng.uniform(-1, 1, (20, layout.STATE_DIM)) * 500)
    for world in (False, True):
        np.testing.assert_allclose(layout.mirror(layout.mirror(Y, world), world), Y, atol=1e-12)
        assert not np.allclose(layout.mirror(Y, world), Y)


def test_ambiguity_keeps_only_the_views_above_the_iou(walk):
    src = scene(walk)
    iou = inj.mirror_iou(src)
    assert iou.shape == (8, 3) and ((iou > 0) & (iou <= 1)).all()
    thr = float(np.median(iou))
    out = inj.ambiguity(src, min_iou=thr)
    rec = out.metadata["injections"][-1]
    np.testing.assert_allclose(rec["iou"], np.round(iou, 5))
    for t in range(8):
        if t in rec["chosen_frames"]:
            np.testing.assert_array_equal(out.observed[t], iou[t] >= thr)
        else:
            assert out.observed[t].all() and not (iou[t] >= thr).any()
    assert rec["chosen_frames"]


@pytest.mark.parametrize("which, strength", [("erode", 2), ("dilate", 2), ("holes", 0.3), ("speckle", 0.02),
                                             ("shadow", 1.0), ("drop", 0.4)])
def test_blackout_after_noise_equals_noise_after_blackout(walk, which, strength):
    src = scene(walk)
    a = inj.blackout(inj.noise(src, which, strength, seed=3), frames="3:6", cameras="C2")
    b = inj.noise(inj.blackout(src, frames="3:6", cameras="C2"), which, strength, seed=3)
    for name in ("silhouettes", "observed", "changed"):
        np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name)
    assert a.arrays["changed"].any()


def test_noise_kinds_do_what_they_say(walk):
    src = scene(walk)
    sil = src.silhouettes
    assert (inj.noise(src, "erode", 1).silhouettes <= sil).all()
    assert (inj.noise(src, "dilate", 1).silhouettes >= sil).all()
    holes = inj.noise(src, "holes", 0.3).silhouettes
    assert (holes <= sil).all() and 0.6 <= holes.sum() / sil.sum() <= 0.75
    shadow = inj.noise(src, "shadow", 1.5, azimuth_deg=30.0).silhouettes
    assert (shadow >= sil).all() and shadow.sum() > sil.sum()
    assert (inj.noise(src, "drop", 0.5).silhouettes <= sil).all()
    assert inj.noise(src, "speckle", 0.0).silhouettes.tolist() == sil.tolist()


def test_calibration_perturbs_the_estimators_cameras_only(walk, tmp_path):
    out = tmp_path / "cal"
    assert main(["inject", "calibration", str(walk), "--out", str(out), "--rotation", "3", "--translation", "50",
                 "--cameras", "C1", "--quiet"]) == 0
    ds, src = open_dataset(out), open_dataset(walk)
    c_new, c_old = ds.cameras[0], src.cameras[0]
    ang = np.rad2deg(np.arccos(np.clip((np.trace(c_new.R @ c_old.R.T) - 1) / 2, -1, 1)))
    assert ang == pytest.approx(3.0, abs=1e-6)
    assert np.linalg.norm(c_new.center - c_old.center) == pytest.approx(50.0, abs=1e-6)
    np.testing.assert_allclose(ds.cameras[1].R, src.cameras[1].R)
    np.testing.assert_array_equal(np.asarray(ds.silhouettes), np.asarray(src.silhouettes))
    np.testing.assert_array_equal(np.asarray(ds.markers2d), np.asarray(src.markers2d))
    assert np.allclose(ds.metadata["true_cameras"][0]["R"], c_old.R)


@pytest.mark.parametrize("argv, option", [
    (["blackout", "--frames", "3:99"], "--frames"),
    (["blackout", "--cameras", "C9"], "--cameras"),
    (["noise", "--noise", "holes", "--strength", "1.5"], "--strength"),
    (["noise", "--noise", "erode", "--strength", "-1"], "--strength"),
    (["calibration", "--rotation", "90"], "--rotation"),
    (["ambiguity", "--min-iou", "1.2"], "--min-iou"),
    (["occluder", "--shape", "pillar", "--position", "4600,0"], "--position"),  # C1 stands at (4600, 0)
    (["occluder", "--shape", "pillar", "--size", "100"], "--size"),
    (["occluder", "--shape", "blob", "--camera", "C1", "--cover", "0.99", "--size", "20,20,20"], "--cover"),
])
def test_bad_options_give_one_line_exit_2_and_no_output(walk, tmp_path, capsys, argv, option):
    out = tmp_path / "x"
    kind, rest = argv[0], argv[1:]
    rc = main(["inject", kind, str(walk), "--out", str(out)] + rest)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and option in err, err
    assert not out.exists() and not (tmp_path / "x.partial").exists()


def test_injectors_compose_and_record_every_step(walk, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["inject", "noise", str(walk), "--out", str(a), "--noise", "dilate", "--strength", "1",
                 "--quiet"]) == 0
    assert main(["inject", "blackout", str(a), "--out", str(b), "--frames", "0:2", "--quiet"]) == 0
    ds = open_dataset(b)
    assert [r["kind"] for r in ds.metadata["injections"]] == ["noise", "blackout"]
    clean = np.asarray(open_dataset(walk).silhouettes)
    np.testing.assert_array_equal(np.asarray(ds.silhouettes) ^ np.asarray(ds.changed), clean)


def test_depth_is_read_block_by_block_with_the_same_cut(walk):
    """Depth and part labels stay in the dataset (never held whole): the occluder reads the body's depth a
    block of frames at a time, and cuts exactly what it cuts with the whole depth array in memory; with
    no depth stored, the rendered depth is the stored one."""
    sc = scene(walk)
    assert not isinstance(sc.arrays["depth"], np.ndarray) and isinstance(sc.silhouettes, np.ndarray)
    depth = np.asarray(open_dataset(walk).arrays["depth"][:])
    lazy = inj.BodyDepth(sc, cache=3)
    ts = [7, 1, 4, 1, 0, 6, 5]
    np.testing.assert_array_equal(lazy[ts], depth[ts])
    np.testing.assert_array_equal(lazy.for_cameras(slice(1, 2))[[2, 3]], depth[[2, 3]][:, 1:2])
    assert len(lazy._frames) <= 3
    occ = inj.Occluder("pillar", inj.OCCLUDER_SIZES["pillar"], np.tile([1500.0, 200.0], (8, 1)), 0.0)
    cut_lazy, frac_lazy = inj.occlusion_masks(sc, [occ], inj.BodyDepth(sc), (0, 8))
    cut_whole, frac_whole = inj.occlusion_masks(sc, [occ], depth, (0, 8))
    assert cut_whole.any()  # the pillar is in front of the body somewhere
    np.testing.assert_array_equal(cut_lazy, cut_whole)
    np.testing.assert_array_equal(frac_lazy, frac_whole)
    rendered = inj.BodyDepth(inj.replace(sc, arrays={k: v for k, v in sc.arrays.items() if k != "depth"}))
    np.testing.assert_allclose(rendered[[0, 5]], depth[[0, 5]], atol=1e-3)
