"""`gidrmbo experiment errors` (Experiment A): the budget helper, argument errors, and a --quick run that
writes consistent outputs and resumes without recomputing."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from estimator.trackers import TRACKER_NAMES
from scenes.assets import shared_data_dir
from tools import experiment_errors as xe
from tools.cli import main

SHARED = shared_data_dir()
needs_dm = pytest.mark.skipif(SHARED is None or not (SHARED / "motions" / "deepmimic").is_dir(),
                              reason="shared DeepMimic clips absent (set GIDRMBO_SHARED_DATA or ../shared/data)")


@pytest.mark.parametrize("target", [15, 16, 50, 100, 149, 200, 500, 1000, 2000])
def test_gidrmbo_params_meet_every_budget_exactly(target):
    p, fine, exact = xe.gidrmbo_params_for_budget(target)
    assert exact == target == xe.gidrmbo_budget(p, fine)
    assert p.n_lns >= 1 and p.rounds >= 1 and set(fine) == set(xe.fine_defaults())
    assert all(v >= 0 for v in fine.values())


def test_gidrmbo_params_at_the_default_budget_are_the_defaults():
    from estimator.mbo import MBOParams

    B = xe.default_budget()
    p, h, exact = xe.gidrmbo_params_for_budget(B)
    assert exact == B
    assert (p, h) == (MBOParams(), xe.fine_defaults())  # the defaults themselves


def test_gidrmbo_budget_below_the_minimum_is_refused():
    with pytest.raises(ValueError, match="--budgets"):
        xe.gidrmbo_params_for_budget(xe.MIN_GIDRMBO_BUDGET - 1)


@pytest.mark.parametrize("argv, option", [
    (["--seeds", "0,x"], "--seeds"),
    (["--seeds", "-1"], "--seeds"),
    (["--trials", "walk-9"], "--trials"),
    (["--bodies", "S7"], "--bodies"),
    (["--trackers", "kalman"], "--trackers"),
    (["--budgets", "5,100"], "--budgets"),
    (["--frames", "0"], "--frames"),
    (["--resolution", "big"], "--resolution"),
    (["--data-resolution", "0x0"], "--data-resolution"),
    (["--workers", "0"], "--workers"),
    (["--trials", "jog-1", "--budgets", "50"], "--budgets"),  # the sweep's walk-1 is not among the trials
])
def test_bad_arguments_give_one_line_errors_naming_the_option(tmp_path, capsys, argv, option):
    rc = main(["experiment", "errors", "--out", str(tmp_path / "x"), "--quick", "--quiet"] + argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and option in err, err


def test_a_foreign_nonempty_out_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    rc = main(["experiment", "errors", "--quick", "--quiet", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--out" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_experiment_group_without_subcommand_prints_help(capsys):
    assert main(["experiment"]) == 1
    assert "errors" in capsys.readouterr().out


@needs_dm
@pytest.mark.slow
def test_quick_run_writes_consistent_outputs_and_resumes(tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(["experiment", "errors", "--quick", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)  # stdout is the table as JSON, nothing else
    for name in ("table.md", "results.json", "report.md", "report.html", "summary.png", "budget.png",
                 "errors_walk-1.png", "errors_jog-1.png", "worst.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    res = json.loads((out / "results.json").read_text())
    trackers = TRACKER_NAMES
    assert res["settings"]["trackers"] == list(trackers)
    rows = res["rows"]
    assert printed == xe.table_json(res)
    assert {(r["trial"], r["tracker"]) for r in rows} == {(t, k) for t in ("walk-1", "jog-1") for k in trackers}
    B = xe.default_budget()
    for r in rows:
        assert r["truth_body"] == r["scorer_body"] == "S1"
        assert r["frames_total"] == 10 and r["seeds"] == [0]
        if r["tracker"] == "gidrmbo":  # its budget per frame, plus the style fit (at frame 10) counted in
            assert r["evaluations_per_frame"] > B
        else:
            assert r["evaluations_per_frame"] == B  # equal budget
        for k in ("mean_mm", "std_mm", "max_mm", "mirror_mean_mm"):
            assert np.isfinite(r[k]) and r[k] >= 0, (k, r)
        assert 0 < r["mean_mm"] <= r["max_mm"]
        assert 0 <= r["frames_over_150"] <= r["frames_total"] and 0 <= r["swapped_frames"] <= r["frames_total"]
        for p in r["runs"]:
            doc = json.loads((Path(p) / "run.json").read_text())
            e = np.asarray(doc["errors_mm"])
            assert len(e) == 11 and e[0] < 1e-6 and np.isfinite(e).all() and (e[1:] > 0).all()
            assert abs(e[1:].mean() - r["mean_mm"]) < 1e-9
    # the mirrored-truth error is measured the way the run's own error was
    r = rows[0]
    spec = next(sp for sp in xe.plan(xe.validate(xe.Settings.quick_settings(out)),
                                     {(t, "S1"): (next(out.glob(f"data/{t}_S1_*")), None) for t in ("walk-1", "jog-1")},
                                     {k: (next(out.glob(f"models/{k}_*.npz")), None) for k in ("walk", "jog")},
                                     ["S1"])
                if sp.path == r["runs"][0])
    m = xe.run_metrics(spec)
    assert np.allclose(m["recheck"], m["errors"], atol=1e-6)
    # the budget sweep: every tracker at 50 and 100 (and the equal budget) on walk-1 S1, measured exactly
    br = res["budget_rows"]
    assert {(r["tracker"], r["budget"]) for r in br} >= {(k, b) for k in trackers for b in (50, 100)}
    for r in br:  # GIDRMBO: plus its style fit, counted in its evaluations
        assert r["evaluations_per_frame"] > r["budget"] if r["tracker"] == "gidrmbo" else \
            r["evaluations_per_frame"] == r["budget"]
    table = (out / "table.md").read_text()
    for k in trackers:
        assert f"| {k} |" in table
    # a rerun resumes: no run is recomputed, no run.json touched, the same table
    runs = sorted(out.glob("runs/**/run.json"))
    assert len(runs) == res["timing_s"]["runs_computed"] > 0
    mtimes = [p.stat().st_mtime_ns for p in runs]
    models = sorted(out.glob("models/*.npz"))
    model_mtimes = [p.stat().st_mtime_ns for p in models]
    data_mtimes = [p.stat().st_mtime_ns for p in out.glob("data/*/metadata.json")]
    assert main(["experiment", "errors", "--quick", "--out", str(out), "--quiet"]) == 0
    res2 = json.loads((out / "results.json").read_text())
    assert res2["timing_s"]["runs_computed"] == 0 and res2["timing_s"]["runs_skipped"] == len(runs)
    assert [p.stat().st_mtime_ns for p in runs] == mtimes
    assert [p.stat().st_mtime_ns for p in models] == model_mtimes
    assert [p.stat().st_mtime_ns for p in out.glob("data/*/metadata.json")] == data_mtimes
    assert xe.table_json(res2) == xe.table_json(res)
    # a run that other code made is reused with a note, and recomputed (alone) with --rerun-stale
    stale = runs[0]
    doc = json.loads(stale.read_text())
    doc["settings"]["code"] = "other"
    stale.write_text(json.dumps(doc))
    mtimes = [p.stat().st_mtime_ns for p in runs]
    assert main(["experiment", "errors", "--quick", "--out", str(out), "--quiet"]) == 0
    res3 = json.loads((out / "results.json").read_text())
    assert res3["timing_s"]["runs_computed"] == 0 and any("other code" in n for n in res3["notes"])
    assert main(["experiment", "errors", "--quick", "--out", str(out), "--quiet", "--rerun-stale"]) == 0
    res4 = json.loads((out / "results.json").read_text())
    assert res4["timing_s"]["runs_computed"] == 1 and not any("other code" in n for n in res4["notes"])
    after = [p.stat().st_mtime_ns for p in runs]
    assert after[0] != mtimes[0] and after[1:] == mtimes[1:]
    assert [p.stat().st_mtime_ns for p in models] == model_mtimes


@needs_dm
@pytest.mark.slow
def test_workers_give_the_same_runs_as_one_process(tmp_path):
    argv = ["experiment", "errors", "--quick", "--quiet", "--trials", "walk-1", "--trackers", "pf,gpf",
            "--budgets", "none", "--frames", "4"]
    assert main(argv + ["--out", str(tmp_path / "one")]) == 0
    assert main(argv + ["--out", str(tmp_path / "two"), "--workers", "2"]) == 0
    one, two = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("one", "two"))
    assert two["timing_s"]["runs_computed"] == len(one["rows"]) == 2
    assert xe.table_json(one) == [{**r, "seconds_per_frame": a["seconds_per_frame"]}
                                  for r, a in zip(xe.table_json(two), xe.table_json(one))]


def test_gidrmbo_runs_restart_by_default_and_no_restart_is_a_separate_run(tmp_path):
    """GIDRMBO's runs carry their re-start setting in their identity and directory name, so that the
    paper's algorithm alone (--no-restart) and the default never overwrite or satisfy each other; the
    baselines' runs do not depend on it (earlier baseline runs stay valid)."""
    data = {(t, "S1"): (str(tmp_path / f"data/{t}_S1"), "sha") for t in ("walk-1", "jog-1")}
    models = {k: (str(tmp_path / f"models/{k}.npz"), "msha") for k in ("walk", "jog")}
    on = xe.plan(xe.Settings.quick_settings(tmp_path), data, models, ["S1"], code="c")
    off = xe.plan(xe.Settings.quick_settings(tmp_path, restart=False), data, models, ["S1"], code="c")
    assert len(on) == len(off) > 0
    for a, b in zip(on, off):
        if a.tracker == "gidrmbo":
            assert a.restart is True and b.restart is False and a.swap_check is True
            assert a.path != b.path and a.key() != b.key() and "_restart_" in Path(a.path).name
        else:
            assert a.restart is None and a.path == b.path and a.key() == b.key()
            assert "restart" not in a.key() and "swap_check" not in a.key()


@needs_dm
def test_runs_side_by_side_give_the_same_numbers_as_one_after_another(tmp_path):
    """--side-by-side N tracks the runs of a dataset together on one scorer (their hypotheses counted in one
    call): every run's errors come out exactly as when they run one after another."""
    argv = ["experiment", "errors", "--quick", "--quiet", "--trials", "walk-1", "--trackers", "gidrmbo,pf,gpf",
            "--budgets", "none", "--frames", "4", "--backend", "cpu"]
    assert main(argv + ["--out", str(tmp_path / "one"), "--side-by-side", "1"]) == 0
    assert main(argv + ["--out", str(tmp_path / "three"), "--side-by-side", "3"]) == 0
    one, three = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("one", "three"))
    assert three["timing_s"]["runs_computed"] == len(one["rows"]) == 3
    assert xe.table_json(one) == [{**r, "seconds_per_frame": a["seconds_per_frame"]}
                                  for r, a in zip(xe.table_json(three), xe.table_json(one))]
    runs = sorted((tmp_path / "three" / "runs").rglob("run.json"))
    assert len(runs) == 3 and all(json.loads(p.read_text())["settings"]["side_by_side"] == 3 for p in runs)
    with pytest.raises(ValueError, match="--side-by-side: .*--workers 1"):
        xe.validate(xe.Settings.quick_settings(tmp_path / "x", workers=2, side_by_side=4))
