"""The scorer body fitted to the person in the images (estimator.shape): bone lengths and girth from the
first frame's silhouettes at its known pose."""
import json

import numpy as np
import pytest

from estimator.shape import GROUPS, fit_shape, fitted_base, shaped_subject, subject_from_fit
from scenes.cameras import humaneva3
from scenes.skeleton import Skeleton, get_subject, markers, standing_pose

RES = (320, 240)


def _walking_pose(subject: str) -> np.ndarray:
    y = standing_pose(Skeleton.from_subject(subject), x=200.0, y=-100.0, yaw=0.6)
    y[[28, 34]] = 0.35, -0.3  # hips flexed, one forward and one back; elbows bent
    y[[19, 25]] = 0.5
    return y


def _silhouettes(subject: str, y: np.ndarray):
    from render.silhouettes import Renderer
    from scenes.body import get_body

    with Renderer(get_body(subject), humaneva3(*RES)) as r:
        return list(r.render(y[None])["silhouette"][0])


@pytest.mark.parametrize("truth", ["S3", "S1"])
def test_fitting_s1_to_a_body_recovers_its_build(truth):
    """S1 fitted to S3 (short and heavy: lengths x0.925, girth x1.22) comes out shorter and heavier; fitted
    to S1 itself (rendered with the full mesh) it stays near S1. The markers of the fitted skeleton come
    closer to the truth's."""
    y = _walking_pose(truth)
    subject, info = fit_shape(get_subject("S1"), humaneva3(*RES), _silhouettes(truth, y), y)
    lengths = [info["scales"][g] for g in GROUPS if g != "girth"]
    assert info["F"] > info["F_base"] and info["evaluations"] <= 400
    err = {name: np.linalg.norm(markers(y[None], Skeleton.from_subject(s))[0]
                                - markers(y[None], Skeleton.from_subject(truth))[0], axis=-1).mean()
           for name, s in (("base", "S1"), ("fitted", subject))}
    if truth == "S3":
        assert 0.85 < np.median(lengths) < 0.97 and info["scales"]["girth"] > 1.1, info["scales"]
        assert err["fitted"] < 0.6 * err["base"], err
    else:
        assert all(0.93 <= v <= 1.07 for v in lengths), info["scales"]
        assert err["fitted"] < 15.0, err


def test_shaped_subjects_and_their_records():
    s = shaped_subject(get_subject("S1"), {"thigh": 0.9, "girth": 1.2})
    assert s.thigh == pytest.approx(387.0) and s.r_chest == pytest.approx((132.0, 192.0)) and s.shank == 420.0
    again = subject_from_fit("S1", json.loads(json.dumps({"scales": {"thigh": 0.9, "girth": 1.2}})))
    assert again == s
    assert fitted_base("S1-fitted") == "S1" and fitted_base("S1") is None and fitted_base("-fitted") is None
    for bad, match in (({"tail": 1.1}, "unknown group 'tail'"), ({"thigh": 0.0}, "positive factor")):
        with pytest.raises(ValueError, match=match):
            shaped_subject(get_subject("S1"), bad)


def test_estimate_fit_shape_records_the_fit_and_reads_markers_from_it(tmp_path, capsys):
    """`estimate --subject S1 --fit-shape` on a person built like S3: the run stores the fit, and the first
    frame (the true pose) already errs less with the fitted skeleton."""
    from tools.cli import main
    from tools.experiments import read_run

    assert main(["generate", "--scene", "walk-loop", "--subject", "S3", "--frames", "4", "--fps", "20",
                 "--resolution", "320x240", "--out", str(tmp_path / "ds"), "--quiet"]) == 0
    common = ["estimate", str(tmp_path / "ds"), "--tracker", "pf", "--budget", "20", "--subject", "S1",
              "--backend", "cpu", "--quiet"]
    assert main(common + ["--out", str(tmp_path / "plain")]) == 0
    assert main(common + ["--fit-shape", "--out", str(tmp_path / "fit")]) == 0
    plain, fit = read_run(tmp_path / "plain"), read_run(tmp_path / "fit")
    rec = fit["settings"]["shape_fit"]
    assert rec["base"] == "S1" and set(rec["scales"]) == set(GROUPS) and "shape_fit" not in plain["settings"]
    assert fit["errors_mm"][0] < 0.6 * plain["errors_mm"][0]
    assert rec["at"] == "true pose"


def test_a_damaged_fit_record_is_one_clear_error():
    for info, base in (({"scales": {"thigh": "long"}}, "S1"), ({"scales": {"thigh": 9.0}}, "S1"),
                       ({"scales": {}}, "S1"), ([], "S1"), ({"scales": {"thigh": 0.9}}, "S9")):
        with pytest.raises(ValueError, match="shape fit: field '(scales|base)'"):
            subject_from_fit(base, info)


@pytest.mark.slow
def test_estimate_fit_shape_without_the_first_pose_fits_at_the_start_search_pose(tmp_path):
    """With --init auto the body is fitted at the pose the start search finds (twice), and the run records
    the searches' cost."""
    from tools.cli import main
    from tools.experiments import AUTO_FIT_ROUNDS, read_run

    assert main(["train", "--scene", "walk-loop", "--fps", "20", "--max-iter", "40", "--out",
                 str(tmp_path / "m.npz"), "--quiet"]) == 0
    assert main(["generate", "--scene", "walk-loop", "--subject", "S3", "--frames", "3", "--fps", "20", "--seed", "1",
                 "--resolution", "320x240", "--out", str(tmp_path / "ds"), "--quiet"]) == 0
    assert main(["estimate", str(tmp_path / "ds"), "--model", str(tmp_path / "m.npz"), "--subject", "S1",
                 "--init", "auto", "--fit-shape", "--backend", "cpu", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    rec = read_run(tmp_path / "run")["settings"]["shape_fit"]
    assert rec["at"].startswith("start-search pose") and rec["start_evaluations"] >= AUTO_FIT_ROUNDS * 100
    assert np.median([v for g, v in rec["scales"].items() if g != "girth"]) < 1.0  # S3 is shorter than S1


def test_the_fit_sees_only_what_the_tracker_sees_and_refuses_fixed_meshes():
    from types import SimpleNamespace

    from estimator.shape import fittable, frame_silhouettes

    sil = np.ones((2, 3, 4, 5), bool)
    ds = SimpleNamespace(silhouettes=sil, observed=np.array([[True, False, True], [True, True, True]]))
    got = frame_silhouettes(ds, 0)
    assert got[1] is None and got[0].shape == (4, 5) and got[2] is not None
    assert all(m is not None for m in frame_silhouettes(SimpleNamespace(silhouettes=sil), 0))
    fittable("S2")
    with pytest.raises(ValueError, match="--fit-shape: .*'MH' is a fixed mesh"):
        fittable("MH")
    with pytest.raises(ValueError, match="bound"):
        fit_shape(get_subject("S1"), humaneva3(*RES), [None] * 3, _walking_pose("S1"), bound=0.8)
