"""GIDRM: yaw wrap, save/load, CLI, and the real walking take (ring, reconstruction vs PCA, projection)."""
import os
from pathlib import Path

import numpy as np
import pytest

from estimator.gidrm import GIDRM, closure_gap, cycle_window, gait_period, root_features, root_from_features
from scenes import layout
from scenes.motion import Motion
from scenes.skeleton import Skeleton, markers

REPO = Path(__file__).resolve().parents[1]


def shared_data() -> Path:
    env = os.environ.get("GIDRMBO_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


def synth_walk(n, period=20, lap=80, R=1500.0, noise=0.003, seed=0):
    """A walk on a circle (heading passes +-pi every lap) with sinusoidal legs and arms."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    ph, th = 2 * np.pi * t / period, 2 * np.pi * t / lap
    Y = np.zeros((n, 40))
    Y[:, 0], Y[:, 1], Y[:, 2] = R * np.cos(th), R * np.sin(th), 1000 + 20 * np.cos(2 * ph)
    Y[:, 3] = layout.wrap_angle(th + np.pi / 2)
    Y[:, 4], Y[:, 5] = 0.05 + 0.02 * np.cos(2 * ph), 0.03 * np.sin(ph)
    ix = layout.index
    for side, sh in (("l", 0.0), ("r", np.pi)):
        Y[:, ix(f"{side}_hip.flexion")] = 0.4 * np.sin(ph + sh)
        Y[:, ix(f"{side}_knee.flexion")] = 0.5 + 0.5 * np.sin(ph + sh + 1.2)
        Y[:, ix(f"{side}_shoulder.flexion")] = -0.3 * np.sin(ph + sh)
        Y[:, ix(f"{side}_elbow.flexion")] = 0.4 + 0.1 * np.sin(ph + sh)
    Y[:, 6:] += noise * rng.standard_normal((n, 34))
    return Y


def ring_steps(X):
    """(max consecutive step / median step, start-to-end gap / median step)."""
    s = np.linalg.norm(np.diff(X, axis=0), axis=1)
    med = np.median(s)
    return s.max() / med, np.linalg.norm(X[-1] - X[0]) / med


@pytest.fixture(scope="module")
def synth_model():
    Y = synth_walk(160)
    return GIDRM(max_iter=60, cyclic="both").fit(Motion(Y[::2], 30.0, source="synth")), Y


def test_root_features_roundtrip_and_wrap():
    Yr = np.array([[10.0, -20.0, 950.0, np.pi - 1e-3, 0.1, -0.05], [0, 0, 900, -np.pi + 1e-3, 0, 0]])
    F = root_features(Yr, 1000.0)
    np.testing.assert_allclose(root_from_features(F, 1000.0), Yr, atol=1e-12)
    # two headings 2e-3 rad apart across the wrap are 2 mm apart in feature space
    assert np.linalg.norm(F[0, 3:5] - F[1, 3:5]) < 2.01


def test_yaw_wrap_keeps_the_root_ring_smooth(synth_model):
    """The paper's absolute root: yaw as (cos, sin) so that the ring does not tear where yaw wraps."""
    _, Y = synth_model
    model = GIDRM(max_iter=60, cyclic="both", root="absolute").fit(Motion(Y[::2], 30.0, source="synth"))
    assert np.abs(np.diff(Y[::2, layout.YAW])).max() > np.pi  # the training yaw does wrap
    smooth, gap = ring_steps(model.root_.X_)
    assert smooth < 3
    assert gap < 2  # two whole laps of a closed path, trained as a cycle
    held = Y[1::2]
    R = model.reconstruct(held)
    yaw_err = np.abs(layout.wrap_angle(R[:, layout.YAW] - held[:, layout.YAW]))
    assert yaw_err.max() < 0.1
    assert np.all((R[:, layout.YAW] >= -np.pi) & (R[:, layout.YAW] <= np.pi))


def test_transform_shapes_and_sub_vector_api(synth_model):
    model, Y = synth_model
    xr, xp = model.transform(Y[:5])
    assert xr.shape == (5, 3) and xp.shape == (5, 3)
    assert model.inverse_transform(xr, xp).shape == (5, 40)
    one = model.transform(Y[0])
    assert one[0].shape == (3,) and model.inverse_transform(*one).shape == (40,)
    assert model.pose_.inverse_transform(model.pose_.X_).shape == (len(model.pose_.X_), 34)
    assert model.pose_.next_latent(model.pose_.X_[0]).shape == (3,)
    with pytest.raises(ValueError, match=r"\(n, 40\)"):
        model.transform(np.zeros((2, 39)))
    with pytest.raises(ValueError, match="3 root latents but 2 pose latents"):
        model.inverse_transform(xr[:3], xp[:2])


def test_save_load_roundtrip_and_bad_files(synth_model, tmp_path):
    model, Y = synth_model
    path = tmp_path / "m.npz"
    model.save(path)
    m2 = GIDRM.load(path)
    for a, b in zip(model.transform(Y[:7]), m2.transform(Y[:7])):
        np.testing.assert_allclose(a, b)
    np.testing.assert_allclose(m2.reconstruct(Y[:7]), model.reconstruct(Y[:7]))
    assert m2.get_params() == model.get_params() and m2.training_[0]["source"] == "synth"
    with np.load(path, allow_pickle=False) as z:
        assert '"layout_version": "%s"' % layout.LAYOUT_VERSION in str(z["header"])

    motion = tmp_path / "motion.npz"
    Motion(Y, 30.0).save(motion)
    with pytest.raises(ValueError, match="'format'"):
        GIDRM.load(motion)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable GIDRM model npz"):
        GIDRM.load(junk)
    with pytest.raises(FileNotFoundError):
        GIDRM.load(tmp_path / "missing.npz")
    # a model written for another layout version is refused
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["header"] = np.array(str(arrays["header"]).replace(f'"layout_version": "{layout.LAYOUT_VERSION}"',
                                                              '"layout_version": "0.9"'))
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    with pytest.raises(ValueError, match="layout_version"):
        GIDRM.load(old)


def test_auto_cyclic_closes_only_sub_vectors_that_come_back():
    Y = synth_walk(100)  # gait period 20 frames, one lap of the circle = 80 frames
    lap = GIDRM(max_iter=5).fit(Y[:80])
    assert lap.root_.gpdm_.cyclic and lap.pose_.gpdm_.cyclic
    cycles = GIDRM(max_iter=5, root="absolute").fit(Y[:60])  # whole gait cycles, but 3/4 of a lap
    assert cycles.pose_.gpdm_.cyclic and not cycles.root_.gpdm_.cyclic
    # as motion (velocity in the heading frame, turn rate) the same 3/4 lap comes back: its root ring closes
    assert GIDRM(max_iter=5).fit(Y[:60]).root_.gpdm_.cyclic
    ragged = GIDRM(max_iter=5, root="absolute").fit(Y[:70])
    assert not ragged.pose_.gpdm_.cyclic and not ragged.root_.gpdm_.cyclic
    forced = GIDRM(max_iter=5, cyclic="none").fit(Y[:80])
    assert not forced.pose_.gpdm_.cyclic
    assert closure_gap(np.arange(10.0)[:, None]) == 9.0


def test_gait_period_and_cycle_window():
    Y = synth_walk(200, period=23, lap=10**6)
    assert gait_period(Y) == 23
    start, stop = cycle_window(Y, cycles=2, search=(0, 23))
    assert stop - start == 46


def test_cli_train_and_plot_latent(tmp_path, capsys):
    from tools.cli import main

    motion = tmp_path / "walk.npz"
    Motion(synth_walk(120), 30.0, source="synth-walk").save(motion)
    model = tmp_path / "model.npz"
    assert main(["train", "--motion", str(motion), "--window", "0:80", "--max-iter", "30", "--quiet", "--whole",
                 "--out", str(model)]) == 0
    m = GIDRM.load(model)
    assert len(m.pose_.X_) == 80 and m.training_[0]["source"] == "synth-walk[0:80]"
    assert m.root_.mode == "relative" and m.fps_ == 30.0
    # by default every source is cut into whole gait cycles (period 20 frames), one training sequence each
    assert main(["train", "--motion", str(motion), "--motion", str(motion), "--window", "0:80", "--max-iter", "30",
                 "--quiet", "--out", str(model)]) == 0
    m = GIDRM.load(model)
    assert len(m.pose_.lengths_) >= 4 and all(abs(n - 20) <= 3 for n in m.pose_.lengths_), m.pose_.lengths_
    png = tmp_path / "lat.png"
    assert main(["plot-latent", str(model), "--project", str(motion), "--window", "80:120", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000
    capsys.readouterr()
    # bad input: one line naming the problem, exit code 2
    for args, what in ((["train", "--motion", str(motion), "--window", "9:3", "--out", str(model)], "--window"),
                       (["train", "--motion", str(tmp_path / "none.npz"), "--out", str(model)], "none.npz"),
                       (["plot-latent", str(motion), "--out", str(png)], "'format'")):
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and what in err, err


# --- the real walking take ---------------------------------------------------------------------
WALK = "motions/deepmimic/humanoid3d_long_walk1.txt"


def _pca_reconstruct(model, Y_train, Y_test, k=3):
    """3-component PCA per sub-vector on the same features GIDRM uses (yaw back by atan2)."""
    out = np.empty_like(Y_test)
    for sub in (model.root_, model.pose_):
        F = sub.features(Y_train[:, sub.slice])
        mu = F.mean(axis=0)
        V = np.linalg.svd(F - mu, full_matrices=False)[2][:k].T
        out[:, sub.slice] = sub.from_features(mu + (sub.features(Y_test[:, sub.slice]) - mu) @ V @ V.T)
    return out


@pytest.fixture(scope="module")
def real_walk():
    path = shared_data() / WALK
    if not path.exists():
        pytest.skip(f"real walking take not found at {path} (set GIDRMBO_SHARED_DATA)")
    from scenes.deepmimic import load_deepmimic

    motion = load_deepmimic(path)
    Y = motion.poses
    stride = 4  # train at 30 Hz; the other 3 of every 4 frames are held out
    start, stop = cycle_window(Y, cycles=1, search=(1500, 1650), stride=stride)
    W = Y[start:stop]
    train = np.arange(0, len(W), stride)
    held = np.setdiff1d(np.arange(len(W)), train)
    # the paper's absolute root: these tests are about the GPDM and the back-mapping (see the relative test)
    model = GIDRM(max_iter=300, root="absolute").fit(Motion(W[train], motion.fps / stride, source="long_walk1"))
    return model, W[train], W[held], Skeleton.from_subject(motion.subject)


def test_real_walk_relative_root_reconstructs_a_held_out_sequence(real_walk):
    """The relative root: f(g(y)) of a held-out 30 Hz sequence (between the training frames) integrated
    from its first frame stays near the true path, and its pose part matches the absolute model's."""
    model_abs, Ytr, _, skel = real_walk
    path = shared_data() / WALK
    from scenes.deepmimic import load_deepmimic

    Y = load_deepmimic(path).poses
    start, stop = cycle_window(Y, cycles=1, search=(1500, 1650), stride=4)
    held = Y[start + 2:stop:4]  # 30 Hz, half a frame after each training frame
    model = GIDRM(max_iter=300).fit(Motion(Ytr, 30.0, source="long_walk1"))
    assert model.root_.relative and model.root_.gpdm_.cyclic  # one cycle of motion comes back
    R = model.reconstruct(held)
    err = np.linalg.norm(markers(R, skel) - markers(held, skel), axis=2).mean(axis=1)
    drift = np.linalg.norm(R[:, :2] - held[:, :2], axis=1)
    print(f"relative root, held-out cycle: marker error mean {err.mean():.1f} max {err.max():.1f} mm, "
          f"root drift at the end {drift[-1]:.0f} mm over {len(held)} frames")
    assert err.mean() < 40 and drift.max() < 100


def test_real_walk_pose_ring_closed_and_root_smooth(real_walk):
    model, Ytr, _, _ = real_walk
    smooth, gap = ring_steps(model.pose_.X_)
    print(f"pose ring: max step {smooth:.2f} x median, start-end gap {gap:.2f} x median")
    assert smooth < 3 and gap < 2
    smooth_r, _ = ring_steps(model.root_.X_)
    print(f"root trajectory: max step {smooth_r:.2f} x median")
    assert smooth_r < 3


def test_real_walk_held_out_reconstruction_beats_pca(real_walk):
    model, Ytr, Yho, skel = real_walk
    truth = markers(Yho, skel)
    err_gidrm = np.linalg.norm(markers(model.reconstruct(Yho), skel) - truth, axis=2).mean()
    err_pca = np.linalg.norm(markers(_pca_reconstruct(model, Ytr, Yho), skel) - truth, axis=2).mean()
    print(f"held-out 15-marker error: GIDRM f(g(y)) {err_gidrm:.1f} mm, PCA-3 {err_pca:.1f} mm")
    assert err_gidrm < err_pca


def test_real_walk_projections_lie_near_the_ring(real_walk):
    model, _, Yho, _ = real_walk
    for sub, X in zip((model.root_, model.pose_), model.transform(Yho)):
        ring = sub.X_
        spacing = np.median(np.linalg.norm(np.diff(ring, axis=0), axis=1))
        nearest = np.sqrt(((X[:, None, :] - ring[None]) ** 2).sum(-1)).min(axis=1)
        frac = np.mean(nearest < spacing)
        print(f"{sub.name}: {100 * frac:.0f} % of held-out g(y) within one ring spacing")
        assert frac > 0.8
        assert sub.backmap_.n_centres_ < len(ring) and sub.backmap_.converged_
