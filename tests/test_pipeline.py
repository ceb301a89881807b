"""The main job end to end, small: generate -> train -> estimate (GIDRMBO and PF) -> report."""
import json

import numpy as np
import pytest

from tools.cli import main
from tools.experiments import read_run


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pipeline")
    assert main(["generate", "--scene", "walk-loop", "--frames", "10", "--fps", "20", "--resolution", "320x240",
                 "--seed", "1", "--out", str(d / "ds"), "--quiet"]) == 0
    assert main(["train", "--scene", "walk-loop", "--fps", "20", "--seed", "0", "--max-iter", "60",
                 "--out", str(d / "model.npz"), "--quiet"]) == 0
    return d


def test_gidrmbo_tracks_and_beats_the_particle_filter_at_equal_budget(workdir):
    for trk in ("gidrmbo", "pf"):
        assert main(["estimate", str(workdir / "ds"), "--tracker", trk, "--model", str(workdir / "model.npz"),
                     "--backend", "cpu", "--out", str(workdir / f"run_{trk}"), "--quiet"]) == 0
    g, p = read_run(workdir / "run_gidrmbo"), read_run(workdir / "run_pf")
    assert g["errors_mm"][0] == 0.0 and len(g["errors_mm"]) == 10
    assert g["evaluations_per_frame"] == p["evaluations_per_frame"]  # same budget
    assert g["summary"]["mean_mm"] < 60.0, g["summary"]
    assert g["summary"]["mean_mm"] < p["summary"]["mean_mm"]
    np.testing.assert_array_equal(g["truth"], p["truth"])
    # reproducible: the same seed gives the same estimates
    assert main(["estimate", str(workdir / "ds"), "--tracker", "gidrmbo", "--model", str(workdir / "model.npz"),
                 "--backend", "cpu", "--out", str(workdir / "run_again"), "--quiet"]) == 0
    np.testing.assert_array_equal(read_run(workdir / "run_again")["estimates"], g["estimates"])


def test_report_writes_pictures_and_tables(workdir):
    if not (workdir / "run_gidrmbo").exists():
        pytest.skip("needs the runs of the tracking test")
    out = workdir / "report"
    assert main(["report", str(workdir / "run_gidrmbo"), str(workdir / "run_pf"), "--out", str(out),
                 "--overlay-frames", "3", "--video"]) == 0
    import imageio.v3 as iio

    assert iio.imread(out / "tracking_run_gidrmbo.mp4").shape == (10, 240, 3 * 320, 3)  # every frame
    from PIL import Image

    assert Image.open(out / "errors.png").size[0] > 500
    ov = Image.open(out / "overlay_run_gidrmbo.png")
    assert ov.size == (3 * 320, 3 * 240)
    summary = json.loads((out / "summary.json").read_text())
    assert [s["settings"]["tracker"] for s in summary] == ["gidrmbo", "pf"]
    assert "gidrmbo" in (out / "report.html").read_text()


def test_estimate_bad_input_is_one_line(workdir, capsys):
    assert main(["estimate", str(workdir / "ds"), "--tracker", "gidrmbo", "--out", str(workdir / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--model" in err and "\n" not in err
    assert main(["estimate", str(workdir / "ds"), "--tracker", "pf", "--frames", "5:99",
                 "--out", str(workdir / "x")]) == 2
    assert "--frames" in capsys.readouterr().err
    assert not (workdir / "x").exists()


@pytest.mark.parametrize("tracker", ["gidrmbo", "pf", "apf", "gpf"])
def test_all_cameras_blocked_for_some_frames(workdir, tracker):
    """Experiment C's situation: every view empty for frames 3-5; the run goes on without scoring
    those frames and picks the body up again afterwards."""
    from estimator.gidrm import GIDRM
    from render.scorer import Scorer
    from scenes.body import get_body
    from tools.dataset import open_dataset
    from estimator.trackers import make_tracker
    from tools.experiments import track

    ds = open_dataset(workdir / "ds")
    body = get_body("S1", coarse=True)
    model = GIDRM.load(workdir / "model.npz")

    def blind(t, masks):
        return [None] * len(masks) if 3 <= t <= 5 else masks

    with Scorer(body, ds.cameras, resolution=(160, 120), backend="cpu") as sc:
        trk = make_tracker(tracker, sc, model, budget=149, seed=0)
        r = track(ds, trk, 0, 10, body.skeleton, progress=False, occlude=blind)
    assert list(r["evaluations"][3:6]) == [0, 0, 0]
    assert all(e > 0 for e in r["evaluations"][6:])
    assert [h.get("observed", True) for h in trk.history_] == [t not in (3, 4, 5) for t in range(1, 10)]
    assert np.isfinite(r["estimates"]).all()
    if tracker == "gidrmbo":  # the latent dynamics carry it through the gap
        assert r["errors_mm"][6:].mean() < 80.0, r["errors_mm"]


def test_estimate_never_deletes_a_folder_that_is_not_a_run(workdir, capsys):
    victim = workdir / "precious"
    victim.mkdir()
    (victim / "thesis.txt").write_text("years of work")
    assert main(["estimate", str(workdir / "ds"), "--tracker", "pf", "--frames", "0:3", "--out", str(victim),
                 "--quiet"]) == 2
    assert "not a gidrmbo run directory" in capsys.readouterr().err
    assert (victim / "thesis.txt").read_text() == "years of work"
    # a run directory is replaced by a new run of the same name
    run = workdir / "run_twice"
    for frames in ("0:3", "0:4"):
        assert main(["estimate", str(workdir / "ds"), "--tracker", "pf", "--frames", frames, "--out", str(run),
                     "--quiet"]) == 0
    assert len(read_run(run)["errors_mm"]) == 4
    assert not [p.name for p in workdir.iterdir() if p.name.startswith(".run_twice")]  # no temporaries left
    # folders named like our temporaries are the user's: never touched
    (workdir / "run_twice.old").mkdir()
    (workdir / "run_twice.old" / "notes.txt").write_text("mine")
    assert main(["estimate", str(workdir / "ds"), "--tracker", "pf", "--frames", "0:3", "--out", str(run),
                 "--quiet"]) == 0
    assert (workdir / "run_twice.old" / "notes.txt").read_text() == "mine"


def test_gidrmbo_restarts_by_default_and_the_papers_setting_does_not(workdir):
    """Re-starts are the product's default for GIDRMBO; --paper-search (with the true first pose) and
    --no-restart are the paper's algorithm alone; baselines never re-start."""
    cases = {"default": [], "paper": ["--paper-search"], "off": ["--no-restart"], "pf": ["--tracker", "pf"]}
    for name, extra in cases.items():
        argv = ["estimate", str(workdir / "ds"), "--model", str(workdir / "model.npz"), "--frames", "0:3",
                "--backend", "cpu", "--out", str(workdir / f"rs_{name}"), "--quiet"]
        assert main(argv + (extra if "--tracker" in extra else ["--tracker", "gidrmbo", *extra])) == 0
    restart = {name: read_run(workdir / f"rs_{name}")["settings"]["restart"] for name in cases}
    assert restart == {"default": True, "paper": False, "off": False, "pf": False}


def test_bench_tracker_compares_every_tracker_at_one_budget(workdir, capsys):
    assert main(["bench", "tracker", "--dataset", str(workdir / "ds"), "--model", str(workdir / "model.npz"),
                 "--frames", "4", "--repeats", "1", "--json", "--no-progress"]) == 0
    res = json.loads(capsys.readouterr().out)
    labels = ["gidrmbo", "gidrmbo --no-restart", "pf", "apf", "gpf"]
    assert list(res["frames_per_s"]) == labels and res["frames"] == 4
    for k in labels:
        assert res["frames_per_s"][k] > 0 and res["results"][k]["evaluations_per_frame"] == res["budget"]
    assert res["ratio_vs_gidrmbo_no_restart"]["gidrmbo --no-restart"] == 1.0
    # nothing is lost in 4 frames: the re-start logic leaves GIDRMBO's estimates as they are
    assert res["results"]["gidrmbo"]["mean_mm"] == res["results"]["gidrmbo --no-restart"]["mean_mm"]
    assert main(["bench", "tracker", "--dataset", str(workdir / "ds"), "--frames", "4"]) == 2
    assert "--model" in capsys.readouterr().err


def test_bench_side_by_side_gives_the_same_tracks_and_larger_batches(workdir, capsys):
    assert main(["bench", "side-by-side", "--dataset", str(workdir / "ds"), "--model", str(workdir / "model.npz"),
                 "--frames", "3", "--members", "1,3", "--backends", "cpu", "--json", "--no-progress"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["members"] for r in rows] == [1, 3] and all(r["identical"] and r["backend"] == "cpu" for r in rows)
    assert rows[1]["mean_batch"] > 2 * rows[0]["mean_batch"]  # three trackers' requests in each call
    for bad in (["--members", "0"], ["--backends", "vulkan"]):
        assert main(["bench", "side-by-side", "--dataset", str(workdir / "ds"), "--model",
                     str(workdir / "model.npz"), *bad]) == 2
        assert bad[0] in capsys.readouterr().err
