"""`gidrmbo experiment ambiguity|occlusion|robustness` (tools.experiment_stress): option errors, the recovery
count, and --quick runs whose tables agree with their run directories."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from scenes.assets import shared_data_dir
from tools import experiment_stress as xs
from tools.cli import main
from tools.dataset import open_dataset

SHARED = shared_data_dir()
needs_dm = pytest.mark.skipif(SHARED is None or not (SHARED / "motions" / "deepmimic").is_dir(),
                              reason="shared DeepMimic clips absent (set GIDRMBO_SHARED_DATA or ../shared/data)")


def test_recovery_counts_the_frames_after_the_gap():
    e = np.array([10, 10, 90, 90, 90, 40, 20, 12, 11.0])  # frames 1..9; gap 3:6, first after = 6
    assert xs.recovery(e, 6, 10.0) == 3  # frame 8 (12 <= 15) is the third after the gap
    assert xs.recovery(e, 6, 30.0) == 1  # 40 <= 45 at once
    assert xs.recovery(e, 6, 5.0) is None


@pytest.mark.parametrize("argv, option", [
    (["ambiguity", "--min-iou", "1.5"], "--min-iou"),
    (["ambiguity", "--trials", "jog-1"], "--trials"),
    (["occlusion", "--gap", "20"], "--gap"),
    (["occlusion", "--covers", "0.25,1.5"], "--covers"),
    (["occlusion", "--covers", "half"], "--covers"),
    (["robustness", "--kinds", "fog"], "--kinds"),
    (["robustness", "--trackers", "kalman"], "--trackers"),
    (["robustness", "--seeds", "x"], "--seeds"),
])
def test_bad_arguments_give_one_line_errors_naming_the_option(tmp_path, capsys, argv, option):
    rc = main(["experiment", argv[0], "--out", str(tmp_path / "x"), "--quick", "--quiet"] + argv[1:])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and option in err, err
    assert not (tmp_path / "x").exists()


def runs_of(out: Path, data_pattern: str) -> dict:
    """tracker -> run.json of the runs on the datasets matching ``data_pattern``."""
    docs = [json.loads(p.read_text()) for p in out.glob(f"runs/{data_pattern}/*/*/run.json")]
    return {d["settings"]["tracker"]: d for d in docs}


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("stress") / "exp"


@needs_dm
def test_quick_occlusion_blackout_costs_nothing_and_the_table_is_the_runs(out, capsys):
    argv = ["experiment", "occlusion", "--out", str(out), "--quick", "--trackers", "gidrmbo,pf", "--json", "--quiet"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    res = json.loads((out / "occlusion" / "results.json").read_text())
    assert doc["blackout_rows"] == res["blackout_rows"]
    for f in ("table.md", "report.html", "report.md", "blackout_curves.png", "occluders.png"):
        assert (out / "occlusion" / f).is_file(), f
    s = res["settings"]
    g0, g1 = s["gap_start"], s["gap_start"] + s["gap"]
    n = s["tracked_frames"]["walk-1"] + 1
    dark_runs = runs_of(out, f"walk-1_S1_{n}f_*__blackout{g0}-{g1}_*")
    clean_runs = runs_of(out, f"walk-1_S1_{n}f_*fps")
    for tracker in ("gidrmbo", "pf"):
        dark, clean = dark_runs[tracker], clean_runs[tracker]
        assert dark["evaluations"][g0:g1] == [0] * s["gap"]  # no camera sees anything: nothing to score
        assert all(e > 0 for e in dark["evaluations"][g1:])
        e, ref = np.array(dark["errors_mm"][1:]), float(np.mean(clean["errors_mm"][1:]))
        row = next(r for r in res["blackout_rows"] if r["tracker"] == tracker and r["trial"] == "all")
        assert row["after_mean_mm"] == pytest.approx(e[g1 - 1])
        assert row["clean_mean_mm"] == pytest.approx(ref)
        assert row["recovery_max"] == xs.recovery(e, g1, ref)
    occ = [r for r in res["occluder_rows"] if r["trial"] == "all" and r["cameras"] == ["C1"]]
    assert occ and all(abs(r["occluded_fraction"]["C1"] - 0.25) < 0.1 for r in occ)
    assert main(argv) == 0  # a rerun reuses every run
    capsys.readouterr()
    assert json.loads((out / "occlusion" / "results.json").read_text())["timing_s"]["runs_computed"] == 0


@needs_dm
def test_quick_ambiguity_counts_the_right_way_round_frames(out, capsys):
    assert main(["experiment", "ambiguity", "--out", str(out), "--quick", "--trackers", "gidrmbo,pf",
                 "--quiet"]) == 0
    res = json.loads((out / "ambiguity" / "results.json").read_text())
    assert (out / "ambiguity" / "ambiguity_overlays.png").is_file()
    amb = next(p for p in (out / "data").iterdir() if "__ambiguity" in p.name)
    rec = open_dataset(amb).metadata["injections"][-1]
    chosen = [f for f in rec["chosen_frames"] if f >= 1]
    assert res["summary"]["ambiguous_frames"]["walk-1"] == chosen
    iou = np.array(rec["iou"])
    obs = np.asarray(open_dataset(amb).observed)
    for f in chosen:
        np.testing.assert_array_equal(obs[f], iou[f] >= res["settings"]["min_iou"])
    row = next(r for r in res["rows"] if r["tracker"] == "gidrmbo" and r["trial"] == "all")
    assert row["frames"] == len(chosen)
    if chosen:
        assert 0.0 <= row["right_way"] <= 1.0


@needs_dm
def test_quick_robustness_has_one_curve_per_tracker(out):
    assert main(["experiment", "robustness", "--out", str(out), "--quick", "--trackers", "gidrmbo,pf",
                 "--kinds", "holes,rotation", "--quiet"]) == 0
    res = json.loads((out / "robustness" / "results.json").read_text())
    groups = {(r["group"], r["tracker"]) for r in res["rows"]}
    assert groups == {(g, t) for g in ("clean", "holes", "rotation") for t in ("gidrmbo", "pf")}
    assert (out / "robustness" / "robustness.png").is_file()
    rot = [p for p in (out / "data").iterdir() if "__rot" in p.name]
    assert rot and open_dataset(rot[0]).metadata["injections"][-1]["kind"] == "calibration"
