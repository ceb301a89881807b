"""Run trackers on a rendered dataset against its ground truth; write and read run directories.

A run directory holds ``run.json`` (settings, per-frame errors in mm, evaluations, timing, summary)
and ``estimates.npz`` (estimated and true poses, no pickle). Runs are written atomically
(``RUN.partial`` then renamed).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from estimator import metrics
from estimator.gidrm import GIDRM
from estimator.mbo import MBOParams
from estimator.trackers import (TRACKER_NAMES, AnnealedParticleFilter, GaussianParticleFilter, GIDRMBOTracker,
                                ParticleFilter, layer_sizes)
from scenes import body as body_mod
from scenes import layout
from scenes.jsonio import read_json
from scenes.skeleton import Skeleton, markers
from tools import __version__
from tools.dataset import open_dataset
from tools.sources import parse_window


def make_tracker(name: str, scorer, model: GIDRM | None, budget: int | None = None, seed: int = 0,
                 fps: float | None = None, **opts):
    """A tracker by name (:data:`TRACKER_NAMES`): gidrmbo, pf, apf or gpf; ``-cv`` names the baselines
    with a constant-velocity motion model instead of the random walk. ``budget`` (objective evaluations per frame, default
    150) sizes the baselines so that they run at the same budget as GIDRMBO: pf and gpf draw ``budget``
    particles, apf spreads exactly ``budget`` over its layers (``layers`` in ``opts``, default 5)."""
    if budget is not None and int(budget) < 2:
        raise ValueError(f"--budget: expected at least 2 objective evaluations per frame, got {budget}")
    budget = 150 if budget is None else int(budget)
    if name in ("pf-cv", "apf-cv", "gpf-cv"):  # the baselines with a constant-velocity motion model
        # constant velocity of the root (place and heading) at gain 0.5: measured on walk-1 and walk-3 (PF,
        # seed 0) against 1.0 of every DOF (278 / - mm: joint velocities of noisy estimates overshoot), 0.3 of
        # every DOF (120 / 92), 1.0 of the root (120 / 113) and 0.5 of the root (129 / 90); the random walk 115 / -
        name, opts = name[:-3], {"motion": "cv", "velocity_dofs": "root", "velocity_gain": 0.5, **opts}
    if name == "gidrmbo":
        if model is None:
            raise ValueError("--model: the gidrmbo tracker needs a trained GIDRM model (gidrmbo train)")
        tk = {k: opts.pop(k) for k in ("h_bar", "sigma_fine", "h_root", "sigma_root", "anchor") if k in opts}
        return GIDRMBOTracker(model, scorer, params=MBOParams(**opts), seed=seed, fps=fps, **tk)
    if name == "pf":
        return ParticleFilter(scorer, n_particles=budget, seed=seed, **opts)
    if name == "apf":
        layers = int(opts.pop("layers", 5))
        return AnnealedParticleFilter(scorer, n_particles=layer_sizes(budget, layers), layers=layers,
                                      seed=seed, **opts)
    if name == "gpf":
        return GaussianParticleFilter(scorer, n_particles=budget, seed=seed, **opts)
    raise ValueError(f"--tracker: unknown tracker {name!r}; expected one of {', '.join(TRACKER_NAMES)}")


# GIDRMBO's search as the paper has it: the linear search centred by eq. 15 on g(previous estimate), all 16
# closing samples in the full space (eq. 23), no root-only ones; 149 evaluations per frame like the defaults
PAPER_SEARCH = {"anchor": "latent", "h_root": 0, "h_bar": 16}
INIT_MODES = ("truth", "auto")  # the first pose: from the truth (the paper's) or from the silhouettes alone
READ_BLOCK = 32  # frames of silhouettes decoded at once while tracking (a Zarr chunk holds several frames)


def track(dataset, tracker, start: int, stop: int, skeleton: Skeleton, progress: bool = True,
          occlude=None, init: str = "truth") -> dict:
    """Run ``tracker`` over frames [start, stop) of ``dataset``, initialised from the truth at ``start``
    (``init='truth'``, the paper's) or from that frame's silhouettes alone (``init='auto'``: a
    :class:`estimator.initialise.SelfStartingTracker`, whose start cost is frame 0's evaluations).

    The error of a frame is the HumanEva one: the 15 markers of the estimate (forward kinematics with
    the tracker's ``skeleton``) against the dataset's true 3D markers, mean distance in mm.
    ``occlude(t, masks) -> masks`` may blank or edit the observation of frame t.
    """
    truth = np.asarray(dataset.poses[start:stop])
    if init not in INIT_MODES:
        raise ValueError(f"--init: expected one of {', '.join(INIT_MODES)}, got {init!r}")
    if init == "auto":
        first = list(np.asarray(dataset.silhouettes[start]))
        est = [tracker.start(occlude(start, first) if occlude is not None else first)]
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
        masks = list(block[t - block_start])
        if occlude is not None:
            masks = occlude(t, masks)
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


def write_run(out, result: dict, settings: dict) -> Path:
    out = Path(out)
    if out.exists() and not _is_run_dir(out):
        raise FileExistsError(f"{out}: exists and is not a gidrmbo run directory; choose another --out")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))  # ours alone
    os.chmod(tmp, 0o755)
    try:
        _fill_run(tmp, result, settings)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():  # an earlier run of the same name: swap it out, then delete it
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.replace(out, old / "run")
        os.replace(tmp, out)
        shutil.rmtree(old)
    else:
        os.replace(tmp, out)
    return out


def _fill_run(tmp: Path, result: dict, settings: dict) -> None:
    np.savez_compressed(tmp / "estimates.npz", estimates=result["estimates"], truth=result["truth"])
    err = result["errors_mm"]
    frames = len(err) - 1
    doc = {"format": "gidrmbo-run", "version": 1, "software_version": __version__,
           "layout_version": layout.LAYOUT_VERSION, "settings": settings,
           "summary": metrics.summary(err[1:]) if frames else metrics.summary(err),
           "errors_mm": [float(e) for e in err], "evaluations": [int(e) for e in result["evaluations"]],
           "evaluations_per_frame": float(np.mean(result["evaluations"][1:])) if frames else 0.0,
           "seconds": result["seconds"], "seconds_per_frame": result["seconds"] / max(frames, 1)}
    if "starts" in result:  # the start's and every re-start's cost, counted in the budget comparison
        doc["starts"] = result["starts"]
        doc["restart_frames"] = [int(s["frame"]) for s in result["starts"] if s["reason"] != "start"]
        doc["evaluations_per_frame_with_starts"] = float(np.sum(result["evaluations"]) / max(frames, 1))
    if "activities" in result:  # the activity the tracker believes in, per frame
        doc["activities"] = result["activities"]
    (tmp / "run.json").write_text(json.dumps(doc, indent=2))


def _is_run_dir(path: Path) -> bool:
    try:
        return json.loads((path / "run.json").read_text()).get("format") == "gidrmbo-run"
    except (OSError, ValueError, AttributeError):
        return False


def read_run(path) -> dict:
    path = Path(path)
    f = path / "run.json"
    doc = read_json(f, "missing (not a gidrmbo run directory)")
    if doc.get("format") != "gidrmbo-run":
        raise ValueError(f"{f}: field 'format' must be 'gidrmbo-run'")
    with np.load(path / "estimates.npz", allow_pickle=False) as z:
        doc["estimates"], doc["truth"] = z["estimates"], z["truth"]
    doc["path"] = str(path)
    return doc


def run_estimation(dataset_dir, out, tracker: str = "gidrmbo", model_path=None, frames: str | None = None,
                   resolution=(160, 120), backend: str = "auto", subject: str | None = None, coarse: bool = True,
                   budget: int | None = None, seed: int = 0, progress: bool = True, paper_search: bool = False,
                   init: str = "truth", restart: bool = True) -> Path:
    """Library entry of `gidrmbo estimate`: track a dataset, write a run directory, return its path.

    The scorer's body is ``subject`` (default: the dataset's subject), coarse by default. ``paper_search``
    runs GIDRMBO's search as the paper has it (:data:`PAPER_SEARCH`; with a ``--root absolute`` model, the
    paper's setting). ``init='auto'`` starts GIDRMBO from the first frame's silhouettes alone and lets it
    start again by itself when it loses the body (``restart``; :mod:`estimator.initialise`).
    """
    from render.scorer import Scorer

    if Path(out).exists() and not _is_run_dir(Path(out)):  # before any work, not after
        raise FileExistsError(f"{out}: exists and is not a gidrmbo run directory; choose another --out")
    if init not in INIT_MODES:
        raise ValueError(f"--init: expected one of {', '.join(INIT_MODES)}, got {init!r}")
    if init == "auto" and tracker != "gidrmbo":
        raise ValueError(f"--init auto: needs --tracker gidrmbo (its model's training poses seed the search), "
                         f"got {tracker!r}")
    ds = open_dataset(dataset_dir)
    start, stop = parse_window(frames, ds.n_frames, "--frames")
    if stop - start < 2:
        raise ValueError(f"--frames: window {start}:{stop} has no frame to track after the first (needs >= 2 frames)")
    model = GIDRM.load(model_path) if model_path else None
    subj = subject or ds.subject
    body = body_mod.get_body(subj, coarse=coarse)
    with Scorer(body, ds.cameras, resolution=resolution, backend=backend) as scorer:
        if budget is None and tracker != "gidrmbo":
            budget = GIDRMBOTracker(model, scorer).evaluations_per_frame if model else 150
        opts = dict(PAPER_SEARCH) if paper_search and tracker == "gidrmbo" else {}
        trk = make_tracker(tracker, scorer, model, budget=budget, seed=seed, fps=ds.fps, **opts)
        if init == "auto":
            from estimator.initialise import SelfStartingTracker

            trk = SelfStartingTracker(trk, restart=restart, seed=seed)
        result = track(ds, trk, start, stop, body.skeleton, progress=progress, init=init)
        backend_name = scorer.backend_name
    settings = {"dataset": str(dataset_dir), "tracker": tracker, "model": str(model_path) if model_path else None,
                "frames": [start, stop], "resolution": list(resolution), "backend": backend_name,
                "scorer_body": body.name, "seed": seed, "budget": budget, "paper_search": bool(paper_search),
                "init": init, "restart": bool(restart and init == "auto")}
    return write_run(out, result, settings)
