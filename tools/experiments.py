"""Run trackers on a rendered dataset against its ground truth; write and read run directories.

A run directory holds ``run.json`` (settings, per-frame errors in mm, evaluations, timing, summary)
and ``estimates.npz`` (estimated and true poses, no pickle). Runs are written under a lock on
``RUN`` into a marked temporary ``.RUN.partial-*`` and swapped in (scenes.atomic); the settings
hold the dataset's absolute path, so a run can be reported from any directory.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from estimator import metrics
from estimator import shape as shape_mod
from estimator.activities import ActivityModel, load_model
from estimator.trackers import DEFAULT_BUDGET, STYLE_FRAMES, make_tracker
from scenes import body as body_mod
from scenes import atomic, layout
from scenes.jsonio import integer, number, read_json
from scenes.skeleton import Skeleton, get_subject, markers
from tools import __version__
from tools.dataset import open_dataset
from tools.sources import parse_window


# GIDRMBO's search as the paper has it: the linear search centred by eq. 15 on g(previous estimate), all 16
# closing samples in the full space (eq. 23), no root-only ones; 149 evaluations per frame like the defaults
PAPER_SEARCH = {"anchor": "latent", "h_root": 0, "h_bar": 16, "swap_check": False, "predict_pose": False}
INIT_MODES = ("truth", "auto")  # the first pose: from the truth (the paper's) or from the silhouettes alone
READ_BLOCK = 32  # frames of silhouettes decoded at once while tracking (a Zarr chunk holds several frames)


def track(dataset, tracker, start: int, stop: int, skeleton: Skeleton, progress: bool = True,
          occlude=None, init: str = "truth") -> dict:
    """Run ``tracker`` over frames [start, stop) of ``dataset``, initialised from the truth at ``start``
    (``init='truth'``, the paper's) or from that frame's silhouettes alone (``init='auto'``: a
    :class:`estimator.initialise.SelfStartingTracker`, whose start cost is frame 0's evaluations).

    The error of a frame is the HumanEva one: the 15 markers of the estimate (forward kinematics with
    the tracker's ``skeleton``) against the dataset's true 3D markers, mean distance in mm.
    A view the dataset marks as not observed (``observed`` of an injected dataset, tools.inject) is
    passed as None, so the scorer leaves it out. ``occlude(t, masks) -> masks`` may blank or edit the
    observation of frame t.
    """
    truth = np.asarray(dataset.poses[start:stop])
    if init not in INIT_MODES:
        raise ValueError(f"--init: expected one of {', '.join(INIT_MODES)}, got {init!r}")
    observed = getattr(dataset, "observed", None)
    observed = None if observed is None else np.asarray(observed[start:stop], bool)

    def view(t: int, masks: list) -> list:
        """Frame t's observation: the dataset's unobserved views as None, then ``occlude``."""
        if observed is not None:
            masks = [m if seen else None for m, seen in zip(masks, observed[t - start])]
        return occlude(t, masks) if occlude is not None else masks

    if init == "auto":
        est = [tracker.start(view(start, list(np.asarray(dataset.silhouettes[start]))))]
    else:
        tracker.init(truth[0])
        est = [truth[0].copy()]
    evals = [tracker.evaluations]
    t0 = time.perf_counter()
    block, block_start = None, None
    for t in tqdm(range(start + 1, stop), desc=type(tracker).__name__, disable=not progress, unit="frame"):
        if block is None or t >= block_start + len(block):  # one read per READ_BLOCK frames, not per frame
            block_start = t
            block = np.asarray(dataset.silhouettes[t:min(stop, t + READ_BLOCK)])
        masks = view(t, list(block[t - block_start]))
        before = tracker.evaluations
        est.append(tracker.step(masks))
        evals.append(tracker.evaluations - before)
    seconds = time.perf_counter() - t0
    est = np.array(est)
    true_markers = np.asarray(dataset.markers3d[start:stop])
    err = np.linalg.norm(markers(est, skeleton) - true_markers, axis=-1).mean(axis=-1)
    out = {"estimates": est, "truth": truth, "errors_mm": err, "evaluations": np.array(evals), "seconds": seconds}
    for key, attr in (("starts", "starts_"), ("activities", "activities_")):  # self-starting / multi-activity
        if hasattr(tracker, attr):
            out[key] = list(getattr(tracker, attr))
    return out


RUN_CONTENTS = ("run.json", "estimates.npz")  # what a run directory holds
RUN_FORMAT = "gidrmbo-run"


def write_run(out, result: dict, settings: dict) -> Path:
    """Write a run directory ``out`` (locked while it is written; an existing run is replaced, any
    other folder refused)."""
    with atomic.DirLock(out):
        return _write_run(Path(out), result, settings)


def _write_run(out: Path, result: dict, settings: dict) -> Path:
    for note in atomic.clean_stale(out):
        print(f"gidrmbo: {note}", file=sys.stderr)
    check_run_replaceable(out)
    tmp = atomic.make_temp_dir(out.parent, f".{out.name}.partial-")
    try:
        _fill_run(tmp, result, settings)
        return atomic.replace_dir(tmp, out)
    except BaseException:
        atomic.remove_temp(tmp)
        raise


def check_run_replaceable(out: Path) -> None:
    """Refuse (FileExistsError) an ``out`` that exists and is not a run directory holding only what
    gidrmbo writes there."""
    if not out.exists():
        return
    if not _is_run_dir(out):
        raise FileExistsError(f"{out}: exists and is not a gidrmbo run directory; choose another --out")
    extra = atomic.unexpected_entries(out, RUN_CONTENTS)
    if extra:
        raise FileExistsError(f"{out}: holds files gidrmbo did not write ({', '.join(extra[:3])}); choose another --out")


def _fill_run(tmp: Path, result: dict, settings: dict) -> None:
    atomic.save_npz(tmp / "estimates.npz", {"format": "gidrmbo-run-estimates"},
                    {"estimates": result["estimates"], "truth": result["truth"]})
    err = result["errors_mm"]
    frames = len(err) - 1
    doc = {"format": RUN_FORMAT, "version": 1, "software_version": __version__,
           "layout_version": layout.LAYOUT_VERSION, "settings": settings,
           "summary": metrics.summary(err[1:]) if frames else metrics.summary(err),
           "errors_mm": [float(e) for e in err], "evaluations": [int(e) for e in result["evaluations"]],
           "evaluations_per_frame": float(np.mean(result["evaluations"][1:])) if frames else 0.0,
           "seconds": result["seconds"], "seconds_per_frame": result["seconds"] / max(frames, 1)}
    if "starts" in result:  # the start's and every re-start's cost, counted in the budget comparison
        doc["starts"] = result["starts"]
        doc["restart_frames"] = [int(s["frame"]) for s in result["starts"]  # the re-starts it went on from
                                 if s["reason"] != "start" and s.get("taken", True)]
        doc["evaluations_per_frame_with_starts"] = float(np.sum(result["evaluations"]) / max(frames, 1))
    if "activities" in result:  # the activity the tracker believes in, per frame (and the truth, if known)
        from tools.activities import activity_accuracy, switch_delays

        doc["activities"] = result["activities"]
        if result.get("true_activities"):
            doc["true_activities"] = result["true_activities"]
            doc["activity_accuracy"] = activity_accuracy(result["true_activities"], result["activities"])
            doc["switch_delays"] = switch_delays(result["true_activities"], result["activities"])
    atomic.write_json(tmp / "run.json", doc)


def _is_run_dir(path: Path) -> bool:
    try:
        return read_json(path / "run.json", "missing").get("format") == RUN_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def read_run(path) -> dict:
    """A run directory's run.json with its arrays ``estimates`` and ``truth`` (T, 40) and ``path``;
    every field is checked (one ValueError naming the file and the field)."""
    from scenes.motion import check_poses

    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such run directory")
    f = path / "run.json"
    doc = read_json(f, "missing (not a gidrmbo run directory)")
    if not isinstance(doc, dict):
        raise ValueError(f"{f}: expected a JSON object")
    if doc.get("format") != RUN_FORMAT:
        raise ValueError(f"{f}: field 'format' must be {RUN_FORMAT!r}")
    integer(doc, "version", str(f), 1, 1)
    s = doc.get("settings")
    if not isinstance(s, dict):
        raise ValueError(f"{f}: field 'settings' must be an object")
    for key in ("dataset", "tracker", "backend"):
        if not isinstance(s.get(key), str) or not s[key]:
            raise ValueError(f"{f}: field 'settings.{key}' must be a non-empty string")
    win = s.get("frames")
    if not (isinstance(win, list) and len(win) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                            for v in win) and 0 <= win[0] < win[1]):
        raise ValueError(f"{f}: field 'settings.frames' must be [start, stop] frame numbers, 0 <= start < stop")
    n = win[1] - win[0]
    for key, kind in (("errors_mm", float), ("evaluations", int)):
        v = doc.get(key)
        if not isinstance(v, list) or len(v) != n:
            raise ValueError(f"{f}: field '{key}' must be a list of {n} numbers (one per frame of settings.frames)")
        for i, e in enumerate(v):
            ok = isinstance(e, (int, float)) and not isinstance(e, bool) and np.isfinite(e) and e >= 0
            if not ok or (kind is int and not isinstance(e, int)):
                raise ValueError(f"{f}: field '{key}' entry {i} must be a finite number >= 0, got {e!r}"[:200])
    summary = doc.get("summary")
    if not isinstance(summary, dict):
        raise ValueError(f"{f}: field 'summary' must be an object")
    for key in ("mean_mm", "std_mm", "max_mm"):
        number(summary, key, f"{f}: summary", 0.0)
    for key in ("evaluations_per_frame", "seconds", "seconds_per_frame"):
        number(doc, key, str(f), 0.0)
    header, arrays = atomic.load_npz(path / "estimates.npz", "run estimates", max_bytes=n * 40 * 8,
                                     require_header=False)  # runs before 0.x had none
    for key in ("estimates", "truth"):
        if key not in arrays:
            raise ValueError(f"{path / 'estimates.npz'}: missing array '{key}'")
        doc[key] = check_poses(arrays[key], f"{path / 'estimates.npz'}: array '{key}'", max_frames=n)
        if len(doc[key]) != n:
            raise ValueError(f"{path / 'estimates.npz'}: array '{key}' has {len(doc[key])} frames, settings.frames "
                             f"says {n}")
    doc["path"] = str(path)
    return doc


def run_estimation(dataset_dir, out, tracker: str = "gidrmbo", model_path=None, frames: str | None = None,
                   resolution=(160, 120), backend: str = "auto", subject: str | None = None, coarse: bool = True,
                   budget: int | None = None, seed: int = 0, progress: bool = True, paper_search: bool = False,
                   init: str = "truth", restart: bool | None = None, fit_shape: bool = False,
                   style_frames: int | None = None) -> Path:
    """Library entry of `gidrmbo estimate`: track a dataset, write a run directory, return its path.

    The scorer's body is ``subject`` (default: the dataset's subject), coarse by default. ``paper_search``
    runs GIDRMBO's search as the paper has it (:data:`PAPER_SEARCH`; with a ``--root absolute`` model, the
    paper's setting). ``init='auto'`` starts GIDRMBO from the first frame's silhouettes alone; ``restart``
    lets it start again by itself when it loses the body (:mod:`estimator.initialise`; default: on for
    GIDRMBO, except for the paper's setting, ``paper_search`` with ``init='truth'``). Measured on
    walk-1..3 (truth S1, 12 seeds, 50 frames): 36.2 -> 33.4 mm mean, worst frame 172 -> 120 mm, at 152-159
    instead of 149 evaluations per frame. ``style_frames`` > 0: GIDRMBO fits the subject's style after that
    many frames (:class:`estimator.trackers.GIDRMBOTracker`); 0: off; default (None): after
    :data:`~estimator.trackers.STYLE_FRAMES` for GIDRMBO with a single-activity model, off for the paper's
    search (``paper_search``) and the other trackers. ``fit_shape`` fits the scorer body's bone lengths and girth to the
    first frame before tracking (:mod:`estimator.shape`): at the true pose, or with ``init='auto'`` at the pose
    the start search finds (measured on walk-1..3, truth MH scored from S1, 3 seeds, mean after frame 10:
    91.7 -> 55.6 mm; with truth S1 it costs: 35.2 -> 42.8 mm, so use it for a person built unlike ``subject``).
    """
    out = Path(out)
    with atomic.DirLock(out):  # held from the first check to the last file: a second writer is refused
        check_run_replaceable(out)  # before any work, not after
        return _estimate(dataset_dir, out, tracker, model_path, frames, resolution, backend, subject, coarse,
                         budget, seed, progress, paper_search, init, restart, fit_shape, style_frames)


AUTO_FIT_ROUNDS = 2  # --fit-shape --init auto: start from the silhouettes, fit the body there, twice


def _fit_body(ds, frame: int, subject: str, init: str, tracker: str, model, resolution, backend: str, seed: int):
    """The scorer's subject fitted to frame ``frame`` (:mod:`estimator.shape`) and the fit's record: at the
    true pose (``init='truth'``), or with ``init='auto'`` at the pose the start search finds from the
    silhouettes, :data:`AUTO_FIT_ROUNDS` times (each round's search with the body of the round before;
    the searches' evaluations are in the record, ``start_evaluations``)."""
    from estimator.initialise import SelfStartingTracker
    from render.scorer import Scorer

    shape_mod.fittable(subject)
    if init == "truth":
        fitted, info = shape_mod.fit_to_dataset(subject, ds, frame=frame)
        return fitted, {"base": subject, "at": "true pose", **info}
    sil = shape_mod.frame_silhouettes(ds, frame)
    fitted, spent = get_subject(subject), 0
    for _ in range(AUTO_FIT_ROUNDS):
        with Scorer(shape_mod.shaped_body(fitted), ds.cameras, resolution=resolution, backend=backend) as sc:
            trk = SelfStartingTracker(make_tracker(tracker, sc, model, seed=seed, fps=ds.fps), restart=False,
                                      seed=seed)
            pose = trk.start(sil)
            spent += trk.evaluations
        fitted, info = shape_mod.fit_shape(get_subject(subject), ds.cameras, sil, pose)
    return fitted, {"base": subject, "at": f"start-search pose ({AUTO_FIT_ROUNDS} rounds)", **info,
                    "start_evaluations": int(spent)}


def _estimate(dataset_dir, out, tracker, model_path, frames, resolution, backend, subject, coarse, budget, seed,
              progress, paper_search, init, restart, fit_shape=False, style_frames=None) -> Path:
    from render.scorer import Scorer

    if init not in INIT_MODES:
        raise ValueError(f"--init: expected one of {', '.join(INIT_MODES)}, got {init!r}")
    if restart is None:  # the product's default: GIDRMBO re-starts; the paper's search alone does not
        restart = tracker == "gidrmbo" and (init == "auto" or not paper_search)
    restart = bool(restart)
    if (init == "auto" or restart) and tracker != "gidrmbo":
        raise ValueError(f"--init auto / --restart: needs --tracker gidrmbo (its model's training poses seed the "
                         f"search), got {tracker!r}")
    ds = open_dataset(dataset_dir)
    start, stop = parse_window(frames, ds.n_frames, "--frames")
    if stop - start < 2:
        raise ValueError(f"--frames: window {start}:{stop} has no frame to track after the first (needs >= 2 frames)")
    model = load_model(model_path) if model_path else None  # a GIDRM or an ActivityModel
    if style_frames is None:  # the product's default: GIDRMBO fits the style; the paper's search does not
        style_frames = STYLE_FRAMES if (tracker == "gidrmbo" and not paper_search
                                        and not isinstance(model, ActivityModel)) else 0
    subj = subject or ds.subject
    body, fit = body_mod.get_body(subj, coarse=coarse), None
    if fit_shape:
        fitted, fit = _fit_body(ds, start, subj, init, tracker, model, resolution, backend, seed)
        body = shape_mod.shaped_body(fitted) if coarse else body_mod.build_body(fitted)
    with Scorer(body, ds.cameras, resolution=resolution, backend=backend) as scorer:
        if budget is None and tracker != "gidrmbo":
            budget = make_tracker("gidrmbo", scorer, model).evaluations_per_frame if model else DEFAULT_BUDGET
        opts = dict(PAPER_SEARCH) if paper_search and tracker == "gidrmbo" else {}
        if style_frames:
            if tracker != "gidrmbo" or isinstance(model, ActivityModel):
                raise ValueError("--fit-style: needs --tracker gidrmbo with a single-activity model")
            opts["style_frames"] = int(style_frames)
        trk = make_tracker(tracker, scorer, model, budget=budget, seed=seed, fps=ds.fps, **opts)
        if init == "auto" or restart:
            from estimator.initialise import SelfStartingTracker

            trk = SelfStartingTracker(trk, restart=restart, seed=seed)
        result = track(ds, trk, start, stop, body.skeleton, progress=progress, init=init)
        backend_name = scorer.backend_name
    if "activities" in result:
        from tools.activities import true_activities

        result["true_activities"] = true_activities(ds, start, stop)
    settings = {"dataset": str(Path(dataset_dir).resolve()), "tracker": tracker,
                "activities": model.names if isinstance(model, ActivityModel) else None,
                "model": str(Path(model_path).resolve()) if model_path else None,
                "frames": [start, stop], "resolution": list(resolution), "backend": backend_name,
                "scorer_body": body.name, "seed": seed, "budget": budget, "paper_search": bool(paper_search),
                "init": init, "restart": restart}
    if fit is not None:
        settings["shape_fit"] = fit
    if tracker == "gidrmbo":  # where each frame's search starts (off in the paper's setting)
        inner = getattr(trk, "inner", trk)
        settings["predict_pose"] = bool(getattr(inner, "trackers", [inner])[0].predict_pose)
    if style_frames:
        inner = getattr(trk, "inner", trk)
        settings["style_frames"] = int(style_frames)
        settings["style_fit"] = getattr(inner, "style_record_", None)
    return _write_run(out, result, settings)
