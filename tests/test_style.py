"""GIDRMBO's style fit (GIDRMBOTracker style_frames): a constant offset of torso lean, shoulders and elbows
fitted to the first frames' silhouettes, for a person who jogs otherwise than the training take's."""
import shutil

import numpy as np
import pytest

from scenes.assets import shared_data_dir
from estimator.trackers import STYLE_FRAMES
from tools.cli import main

SHARED = shared_data_dir()
needs_takes = pytest.mark.skipif(
    SHARED is None or not (SHARED / "motions" / "deepmimic").is_dir() or not (SHARED / "motions" / "cmu").is_dir(),
    reason="shared DeepMimic and CMU takes absent (set GIDRMBO_SHARED_DATA or ../shared/data)")


@pytest.fixture(scope="module")
def workdir(real_jog):
    """The real jog-1 and a model of CMU subject 2's jog (conftest.real_jog)."""
    return real_jog


def _track(workdir, style_frames, seed):
    from estimator.gidrm import GIDRM
    from estimator.trackers import GIDRMBOTracker
    from render.scorer import Scorer
    from scenes.body import get_body
    from tools.dataset import open_dataset
    from tools.experiments import track

    ds = open_dataset(workdir / "ds").load()
    body = get_body("S1", coarse=True)
    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as sc:
        trk = GIDRMBOTracker(GIDRM.load(workdir / "model.npz"), sc, seed=seed, fps=ds.fps, style_frames=style_frames)
        r = track(ds, trk, 0, ds.n_frames, body.skeleton, progress=False)
    return trk, r


@needs_takes
def test_the_style_fit_brings_another_persons_jog_closer(workdir):
    """After 6 frames the fitted offset holds the arms further out and forward than CMU's jogger (DeepMimic's
    jogger carries them so), it explains those frames' silhouettes better, and its cost is in the tracker's
    evaluations (2 seeds). The gain in mm is measured in Experiment A (`experiment errors --fit-style`)."""
    for seed in (0, 1):
        plain, r0 = _track(workdir, 0, seed)
        styled, r1 = _track(workdir, 6, seed)
        rec = styled.style_record_
        assert plain.style_record_ is None and rec["frame_count"] == 6 and rec["F_after"] > rec["F_before"] + 1.0
        off = rec["offset_deg"]
        assert off["l_shoulder.abduction"] + off["r_shoulder.abduction"] > 10, off
        assert off["l_shoulder.flexion"] + off["r_shoulder.flexion"] > 10, off
        assert rec["evaluations"] > 100 and styled.evaluations > plain.evaluations + rec["evaluations"] // 2
        assert np.isfinite(r1["errors_mm"]).all() and r1["errors_mm"].max() < 250


@needs_takes
def test_estimate_fit_style_records_the_style(workdir, capsys):
    from tools.experiments import read_run

    # on by default for GIDRMBO with a single-activity model; --no-fit-style and --paper-search turn it off
    assert main(["estimate", str(workdir / "ds"), "--model", str(workdir / "model.npz"),
                 "--frames", f"0:{STYLE_FRAMES + 2}", "--backend", "cpu", "--out", str(workdir / "run"), "--quiet"]) == 0
    s = read_run(workdir / "run")["settings"]
    assert s["style_frames"] == STYLE_FRAMES and s["style_fit"]["evaluations"] > 0
    assert s["style_fit"]["frame_count"] == STYLE_FRAMES
    for off in (["--no-fit-style"], ["--paper-search"]):
        assert main(["estimate", str(workdir / "ds"), "--model", str(workdir / "model.npz"), *off,
                     "--frames", f"0:{STYLE_FRAMES + 2}", "--backend", "cpu", "--out", str(workdir / "run0"),
                     "--quiet"]) == 0
        assert "style_frames" not in read_run(workdir / "run0")["settings"]
        shutil.rmtree(workdir / "run0")
    assert main(["estimate", str(workdir / "ds"), "--tracker", "pf", "--frames", "0:3", "--backend", "cpu",
                 "--out", str(workdir / "run_pf"), "--quiet"]) == 0  # the baselines: off, no error
    assert "style_frames" not in read_run(workdir / "run_pf")["settings"]
    assert main(["estimate", str(workdir / "ds"), "--tracker", "pf", "--fit-style", "--out",
                 str(workdir / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--fit-style" in err and "\n" not in err and not (workdir / "x").exists()
