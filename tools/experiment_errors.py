"""Experiment A of the paper (Fig. 5) on the real trials: per-frame 15-marker errors of GIDRMBO and of the
particle-filter baselines at an equal evaluation budget.

    from tools.experiment_errors import Settings, run_experiment
    results = run_experiment(Settings(out="runs/expA"))          # the full default setting
    results = run_experiment(Settings.quick_settings("runs/expA-quick"))  # a reduced one, under a minute

What it does, and where it keeps it (everything under ``out``; a rerun skips what exists):

- ``models/{walk,jog}.npz`` (+ ``.json``: how it was trained): the walking model for walk-*, the jogging
  model for jog-* (:func:`train_model`, from ``tools.training`` when that module exists);
- ``data/{trial}_{body}_{n}f_{W}x{H}_{fps}fps/``: each trial rendered for each truth body with the
  humaneva3 rig by ``gidrmbo generate`` itself (the trials are registered scenes), frame 0 plus the
  tracked frames;
- ``runs/{data}/{scorer}-{w}x{h}/{tracker}_b{budget}[_{params}][_swap][_restart]_s{seed}/``: one run directory per
  (trial, truth body, scorer body, tracker, budget, seed), written by :func:`tools.experiments.write_run`
  (atomic); a run whose ``run.json`` holds the same identity (``settings.key``) is not recomputed;
- ``results.json``, ``table.md``, ``errors_{trial}.png``, ``budget.png``, ``summary.png``,
  ``worst.png``, ``report.md`` and ``report.html`` (each written to a temporary name, then renamed).

Errors are the HumanEva ones (mean over 15 markers, mm) of frames 1.. (frame 0 comes from the truth, as
in the paper). Each row also gives the error against the left/right-mirrored truth
(``scenes.layout.mirror`` of the true poses), the frames where the estimate is closer to the mirrored
truth than to the truth ("swapped") and the frames above :data:`BAD_MM`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import html
import inspect
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.trackers import STYLE_FRAMES, TRACKER_NAMES, TRACKERS
from scenes import atomic

TRIALS = ("walk-1", "walk-2", "walk-3", "jog-1", "jog-2")
BODIES = ("S1", "S2", "S3", "MH")
BASE_TRACKERS = tuple(n for n, k in TRACKERS.items() if not k.options)  # gidrmbo and the random-walk baselines
CV_TRACKERS = tuple(n for n, k in TRACKERS.items() if k.options.get("motion") == "cv")  # pf-cv, apf-cv, gpf-cv
BUDGETS = (50, 100, 200, 500, 1000, 2000)
SCORER_CHOICES = ("s1", "matching", "both", "fitted", "all")
BAD_MM = 150.0  # a frame above this error counts as lost
MIN_GIDRMBO_BUDGET = 15  # n_ls 0, one round of one sample, no fine-tuning
COLOURS = {"gidrmbo": "#d62728", "pf": "#1f77b4", "apf": "#2ca02c", "gpf": "#9467bd",
           "pf-cv": "#17becf", "apf-cv": "#bcbd22", "gpf-cv": "#8c564b"}


# --- settings -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Settings:
    """What to run. ``frames`` tracked frames after frame 0 (fewer where a trial's window is shorter);
    ``resolution`` is the scorer's, ``data_resolution`` the rendered datasets'; ``budgets`` the
    evaluations per frame of the budget sweep on ``budget_case`` (empty: no sweep)."""

    out: str
    trials: tuple = TRIALS
    bodies: tuple = BODIES
    scorer_body: str = "all"  # S1, the truth's own body and S1 fitted to the first frame
    trackers: tuple | None = None  # None: every available tracker (the cv variants where present)
    seeds: tuple = (0, 1, 2)
    frames: int = 50
    fps: float = 30.0
    data_resolution: tuple = (640, 480)
    resolution: tuple = (160, 120)
    backend: str = "auto"
    budgets: tuple = BUDGETS
    budget_case: tuple = ("walk-1", "S1")
    budget_seeds: tuple | None = None  # seeds of the budget sweep (None: ``seeds``)
    workers: int = 1
    progress: bool = True
    quick: bool = False
    model_opts: dict = field(default_factory=dict)  # extra train_model arguments (e.g. max_frames, max_iter)
    rerun_stale: bool = False  # recompute runs and models that other code made (see code_fingerprint)
    restart: bool = True  # GIDRMBO starts again by itself when it loses the body (False: the paper's algorithm)
    side_by_side: int | None = None  # runs tracked together on one scorer (None: side_by_side_default)
    style_frames: int = STYLE_FRAMES  # GIDRMBO fits the subject's style after this many frames (0: off;
    # --no-fit-style)

    @classmethod
    def quick_settings(cls, out, **kw) -> "Settings":
        """The reduced setting of ``--quick``: walk-1 and jog-1, S1 only, 10 frames, 1 seed, 2 budgets,
        160x120 data scored at 80x60, models trained on at most 80 frames with 100 GPDM iterations (whatever
        tools.training's defaults are)."""
        base = dict(out=str(out), trials=("walk-1", "jog-1"), bodies=("S1",), scorer_body="s1", seeds=(0,),
                    frames=10, data_resolution=(160, 120), resolution=(80, 60), budgets=(50, 100), quick=True,
                    model_opts={"max_frames": 80, "max_iter": 100})
        base.update(kw)
        return cls(**base)


# sources whose code decides a run's numbers (a run records their fingerprint; --rerun-stale redoes
# runs and models made by other code)
CODE_GLOBS = ("estimator/*.py", "render/*.py", "render/backends/*.py", "render/shaders/*", "tools/experiments.py",
              "tools/training.py", "scenes/*.py")


def code_fingerprint() -> str:
    """sha256 (first 16 hex digits) of the sources that decide the numbers (:data:`CODE_GLOBS`)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pattern in CODE_GLOBS:
        for f in sorted(root.glob(pattern)):
            if f.is_file():
                h.update(str(f.relative_to(root)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _split(text: str, option: str) -> list[str]:
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    if not items:
        raise ValueError(f"{option}: expected a comma-separated list, got {text!r}")
    if len(set(items)) != len(items):
        raise ValueError(f"{option}: repeated entries in {text!r}")
    return items


def parse_choices(text: str, choices, option: str, case=str) -> tuple:
    """'a,b' -> ('a', 'b'), each one of ``choices`` (``case`` maps the spelling, e.g. str.upper)."""
    out = []
    for item in _split(text, option):
        v = case(item)
        if v not in choices:
            raise ValueError(f"{option}: unknown entry {item!r}; expected some of {', '.join(choices)}")
        out.append(v)
    return tuple(out)


def parse_ints(text: str, option: str, minimum: int = 0) -> tuple:
    """'0,1,2' -> (0, 1, 2), each an integer >= ``minimum``."""
    out = []
    for item in _split(text, option):
        try:
            v = int(item)
        except ValueError:
            raise ValueError(f"{option}: expected integers, got {item!r}") from None
        if v < minimum:
            raise ValueError(f"{option}: expected integers >= {minimum}, got {v}")
        out.append(v)
    return tuple(out)


def validate(s: Settings) -> Settings:
    """Check every field; a bad one raises ValueError naming its command-line option."""
    if not s.trials:
        raise ValueError("--trials: expected at least one trial")
    for t in s.trials:
        if t not in TRIALS:
            raise ValueError(f"--trials: unknown trial {t!r}; expected some of {', '.join(TRIALS)}")
    for b in s.bodies:
        if b not in BODIES:
            raise ValueError(f"--bodies: unknown body {b!r}; expected some of {', '.join(BODIES)}")
    if not s.bodies:
        raise ValueError("--bodies: expected at least one body")
    if s.side_by_side is not None and int(s.workers) > 1 and int(s.side_by_side) > 1:
        raise ValueError("--side-by-side: runs side by side share one scorer in one process; give it with "
                         "--workers 1, not with several workers")
    if s.scorer_body not in SCORER_CHOICES:
        raise ValueError(f"--scorer-body: expected one of {', '.join(SCORER_CHOICES)}, got {s.scorer_body!r}")
    for t in s.trackers or ():
        if t not in TRACKER_NAMES:
            raise ValueError(f"--trackers: unknown tracker {t!r}; expected some of {', '.join(TRACKER_NAMES)}")
    if s.trackers is not None and not s.trackers:
        raise ValueError("--trackers: expected at least one tracker")
    if not s.seeds or any(int(x) < 0 for x in s.seeds):
        raise ValueError(f"--seeds: expected one or more non-negative integers, got {s.seeds}")
    if int(s.frames) < 1:
        raise ValueError(f"--frames: expected at least 1 tracked frame, got {s.frames}")
    if not (np.isfinite(s.fps) and s.fps > 0):
        raise ValueError(f"--fps: expected a positive frame rate, got {s.fps}")
    for opt, res in (("--resolution", s.resolution), ("--data-resolution", s.data_resolution)):
        if len(res) != 2 or min(res) < 1:
            raise ValueError(f"{opt}: expected WIDTHxHEIGHT in px, got {res}")
    for b in s.budgets:
        if int(b) < MIN_GIDRMBO_BUDGET:
            raise ValueError(f"--budgets: expected budgets of at least {MIN_GIDRMBO_BUDGET} evaluations per "
                             f"frame (GIDRMBO's smallest), got {b}")
    if s.budgets and tuple(s.budget_case) not in {(t, b) for t in s.trials for b in s.bodies}:
        raise ValueError(f"--budgets: the budget sweep runs on {s.budget_case[0]} {s.budget_case[1]}, which is "
                         f"not among --trials/--bodies (or give --budgets none)")
    if s.budget_seeds is not None and (not s.budget_seeds or any(int(x) < 0 for x in s.budget_seeds)):
        raise ValueError(f"--budget-seeds: expected one or more non-negative integers, got {s.budget_seeds}")
    if int(s.workers) < 1:
        raise ValueError(f"--workers: expected a positive number of worker processes, got {s.workers}")
    from render.backends import check_name

    check_name(s.backend, "--backend")
    return s


# --- GIDRMBO at a budget ---------------------------------------------------------------------------------
FINE_KEYS = ("h_bar", "h_root")  # GIDRMBOTracker's fine-tuning sample counts (those its constructor takes)


def fine_defaults() -> dict:
    """GIDRMBOTracker's default fine-tuning sample counts, e.g. {"h_bar": 8, "h_root": 8}."""
    from estimator.trackers import GIDRMBOTracker

    sig = inspect.signature(GIDRMBOTracker.__init__).parameters
    return {k: int(_tracker_default(k)) for k in FINE_KEYS if k in sig}


def _tracker_default(name: str):
    """GIDRMBOTracker's default for the constructor option ``name``."""
    from estimator.trackers import GIDRMBOTracker

    return inspect.signature(GIDRMBOTracker.__init__).parameters[name].default


def gidrmbo_budget(params, fine: dict) -> int:
    """Objective evaluations per frame of GIDRMBO with ``params`` and ``fine`` (fine-tuning sample
    counts, keys of :func:`fine_defaults`), as ``GIDRMBOTracker.evaluations_per_frame`` counts them."""
    from estimator.trackers import GIDRMBOTracker

    return int(GIDRMBOTracker(None, None, params=params, **fine).evaluations_per_frame)


def _split_fine(total: int, defaults: dict) -> dict:
    """``total`` fine-tuning samples shared like the defaults (largest remainder)."""
    keys = list(defaults)
    if not keys:
        return {}
    w = np.array([defaults[k] for k in keys], dtype=float)
    w = np.full(len(keys), 1.0 / len(keys)) if w.sum() == 0 else w / w.sum()
    n = np.floor(total * w).astype(int)
    for i in np.argsort(-(total * w - n))[: total - int(n.sum())]:
        n[i] += 1
    return {k: int(v) for k, v in zip(keys, n)}


def gidrmbo_params_for_budget(target: int):
    """(MBOParams, fine, exact budget) for about ``target`` evaluations per frame; ``fine`` holds the
    fine-tuning sample counts (``h_bar``, and ``h_root`` where the tracker has it).

    Keeps the shape of the defaults (n_ls 3, 16 samples x 3 rounds, and the default fine-tuning): the
    linear search keeps n_ls = 3 unless it would take more than half the budget (then fewer interior
    points), the fine-tuning gets the defaults' share of the budget (split between its kinds as the
    defaults are), and the rest goes to the Boltzmann rounds, 3 of them (fewer when a round would get
    fewer than 4 samples); the fine-tuning absorbs the remainder, so every target from
    :data:`MIN_GIDRMBO_BUDGET` up is met exactly. The budget is counted by
    ``GIDRMBOTracker.evaluations_per_frame`` itself.
    """
    from estimator.mbo import MBOParams

    target = int(target)
    if target < MIN_GIDRMBO_BUDGET:
        raise ValueError(f"--budgets: GIDRMBO needs at least {MIN_GIDRMBO_BUDGET} evaluations per frame, "
                         f"got {target}")
    d = MBOParams()
    f_default = fine_defaults()
    zero = {k: 0 for k in f_default}
    per_frame_default = gidrmbo_budget(d, f_default)

    def one_round(n_ls, n_lns):
        return gidrmbo_budget(dataclasses.replace(d, n_ls=n_ls, n_lns=n_lns, rounds=1), zero)

    def base(n_ls):  # both sub-vector searches without Boltzmann samples or fine-tuning
        return 2 * one_round(n_ls, 1) - one_round(n_ls, 2)

    n_ls = d.n_ls
    while n_ls > 0 and base(n_ls) > target / 2:
        n_ls -= 1
    two = one_round(n_ls, 2) - one_round(n_ls, 1)  # evaluations per Boltzmann sample (both sub-vectors)
    h_target = int(round(target * sum(f_default.values()) / per_frame_default))
    rest = max(target - base(n_ls) - h_target, two)
    rounds = d.rounds
    while rounds > 1 and rest // (two * rounds) < 4:
        rounds -= 1
    n_lns = max(1, rest // (two * rounds))
    p = dataclasses.replace(d, n_ls=n_ls, n_lns=int(n_lns), rounds=int(rounds))
    fine = _split_fine(max(0, target - gidrmbo_budget(p, zero)), f_default)
    return p, fine, gidrmbo_budget(p, fine)


def default_budget() -> int:
    """GIDRMBO's evaluations per frame at its defaults: the equal budget of the baselines (as
    :func:`tools.experiments.run_estimation` uses)."""
    from estimator.trackers import GIDRMBOTracker

    return int(GIDRMBOTracker(None, None).evaluations_per_frame)


# --- models ------------------------------------------------------------------------------------------------
def _trainer():
    """tools.training when it exists (train_model and default_sources), else None."""
    try:
        from tools import training
    except ModuleNotFoundError as exc:
        if exc.name in ("tools.training",):
            return None
        raise
    if hasattr(training, "train_model") and hasattr(training, "default_sources"):
        return training
    return None


def train_model(kind: str, fps: float, seed: int = 0, **opts):
    """(fitted GIDRM, description) of the walking (``kind`` "walk") or jogging ("jog") model; ``opts``
    go to ``tools.training.train_model`` (the stand-in takes only ``max_iter``)."""
    tr = _trainer()
    extra = "".join(f", {k}={v!r}" for k, v in sorted(opts.items()))
    if tr is not None:
        model = tr.train_model(tr.default_sources(kind, fps=fps), seed=seed, **opts)
        return model, f"tools.training.train_model(default_sources({kind!r}, fps={fps:g}), seed={seed}{extra})"
    # stand-in until tools.training lands: one whole cycle of the training window
    from estimator.gidrm import GIDRM, cycle_window
    from scenes.trials import make_trial

    m = make_trial(f"{kind}-train", fps=fps)
    a, b = cycle_window(m.poses, cycles=1)
    kw = {"max_iter": opts["max_iter"]} if "max_iter" in opts else {}
    return (GIDRM(seed=seed, **kw).fit(m.window(a, b)),
            f"fallback: GIDRM({kw or ''}).fit({kind}-train window {a}:{b} at {fps:g} fps)")


def _sha256(path) -> str:
    return atomic.sha256_file(path)


def _atomic_text(path: Path, text: str) -> None:
    atomic.write_text(path, text)


def model_name(kind: str, opts: dict) -> str:
    return kind + "".join(f"_{k}{v}" for k, v in sorted(opts.items()))


def ensure_model(out: Path, kind: str, fps: float, log, opts: dict | None = None,
                 rerun_stale: bool = False, code: str | None = None) -> tuple[Path, str]:
    """``out/models/{kind}.npz`` (``{kind}_{opt}{value}...npz`` with ``opts``), trained once; retrained
    when it was the stand-in and tools.training has landed since, at another fps, when it no longer
    loads, or (``rerun_stale``) when other code trained it. Returns (path, sha256)."""
    from estimator.gidrm import GIDRM

    opts = dict(opts or {})
    d = out / "models"
    d.mkdir(parents=True, exist_ok=True)
    name = model_name(kind, opts)
    path, info = d / f"{name}.npz", d / f"{name}.json"
    trainer = "tools.training" if _trainer() is not None else "fallback"
    try:
        doc = json.loads(info.read_text())
    except (OSError, ValueError):
        doc = None
    code = code or code_fingerprint()
    if (path.is_file() and isinstance(doc, dict) and doc.get("trainer") == trainer and doc.get("fps") == fps
            and doc.get("opts", {}) == opts and doc.get("sha256") == _sha256(path)
            and (doc.get("code") == code or not rerun_stale)):
        try:
            GIDRM.load(path)
            return path, doc["sha256"]
        except (ValueError, KeyError, OSError) as exc:
            log(f"note: {path} no longer loads ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                f"retraining it")
    t0 = time.perf_counter()
    log(f"training the {kind} model ({trainer}) ...")
    model, desc = train_model(kind, fps, **opts)
    model.save(path)  # atomic
    sha = _sha256(path)
    _atomic_text(info, json.dumps({"trainer": trainer, "description": desc, "fps": fps, "opts": opts,
                                   "sha256": sha, "code": code, "seconds": time.perf_counter() - t0}, indent=2))
    log(f"trained the {kind} model in {time.perf_counter() - t0:.1f} s: {desc} -> {path}")
    return path, sha


# --- datasets -------------------------------------------------------------------------------------------
def trial_frames(trial: str, frames: int, fps: float) -> int:
    """Frames to render: frame 0 plus ``frames`` tracked ones, at most the trial's window."""
    from scenes.trials import source_window

    a, b = source_window(trial, fps)
    return min(int(frames) + 1, b - a)


def data_name(trial: str, body: str, n: int, res, fps: float) -> str:
    return f"{trial}_{body}_{n}f_{res[0]}x{res[1]}_{fps:g}fps"


def ensure_dataset(out: Path, trial: str, body: str, n: int, res, fps: float, workers: int = 1,
                   log=None) -> tuple[Path, str]:
    """The rendered dataset of ``trial`` for ``body`` (``gidrmbo generate --scene TRIAL``; resumes an
    unfinished one; re-renders one whose poses are no longer the trial's) and the sha256 of its poses."""
    from scenes.trials import make_trial
    from tools.cli import build_parser
    from tools.dataset import open_dataset

    path = out / "data" / data_name(trial, body, n, res, fps)
    want = np.ascontiguousarray(make_trial(trial, frames=n, fps=fps, subject=body).poses, dtype=np.float64)
    sha = hashlib.sha256(want.tobytes()).hexdigest()
    overwrite = []
    if path.exists():
        ds = open_dataset(path)
        if ds.n_frames != n or tuple(ds.resolution) != tuple(res) or ds.subject != body:
            raise ValueError(f"{path}: holds another dataset ({ds.n_frames} frames, {ds.resolution}, "
                             f"{ds.subject}); move it away or choose another --out")
        if np.array_equal(np.asarray(ds.poses[:], dtype=np.float64), want):
            return path, sha
        if log:
            log(f"note: {path}: its poses are no longer those of {trial} (scenes changed); rendering it again")
        overwrite = ["--overwrite"]
    path.parent.mkdir(parents=True, exist_ok=True)
    argv = ["generate", "--scene", trial, "--subject", body, "--frames", str(n), "--fps", repr(float(fps)),
            "--cameras", "humaneva3", "--resolution", f"{res[0]}x{res[1]}", "--seed", "0",
            "--out", str(path), "--quiet"] + overwrite + (["--workers", str(workers)] if workers > 1 else [])
    args = build_parser().parse_args(argv)
    rc = args.func(args)
    if rc:
        raise RuntimeError(f"gidrmbo {' '.join(argv)} failed (exit code {rc})")
    return path, sha


def body_available(body: str) -> str | None:
    """None when ``body`` can be built here, else why not (one line)."""
    try:
        from scenes.body import get_body

        get_body(body)
        get_body(body, coarse=True)
    except Exception as exc:  # an asset that cannot be fetched, a missing optional package ...
        text = str(exc).strip().splitlines()
        return f"{type(exc).__name__}: {text[0] if text else ''}"
    return None


# --- runs -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """One tracking run; plain data (picklable for Dask workers)."""

    kind: str  # "main" (equal budget) or "budget" (the sweep)
    trial: str
    truth: str
    scorer: str
    tracker: str  # gidrmbo, pf, apf, gpf, pf-cv, ...
    seed: int
    budget: int  # evaluations per frame (GIDRMBO: exact, from its params)
    dataset: str
    path: str
    resolution: tuple
    backend: str
    model: str | None = None
    model_sha256: str | None = None
    mbo: dict | None = None  # GIDRMBO: MBOParams fields
    fine: dict | None = None  # GIDRMBO: fine-tuning sample counts (h_bar, h_root)
    code: str | None = None  # code_fingerprint() of the planning process
    cv_impl: str | None = None  # -cv trackers: "make_tracker" (kept in key(): earlier runs stay valid)
    data_sha256: str | None = None  # of the dataset's poses
    restart: bool | None = None  # GIDRMBO: starts again by itself when it loses the body (None: baselines)
    swap_check: bool | None = None  # GIDRMBO: one fine-tuning sample is the left/right swap (None: baselines)
    style_frames: int | None = None  # GIDRMBO: frames after which the style offset is fitted (None/0: off)

    def key(self) -> dict:
        """The run's identity: a run directory whose settings.key equals this is not recomputed."""
        return {"experiment": "errors", "trial": self.trial, "truth_body": self.truth, "scorer_body": self.scorer,
                "tracker": self.tracker, "seed": int(self.seed), "budget": int(self.budget),
                "dataset": Path(self.dataset).name, "resolution": list(self.resolution), "backend": self.backend,
                "model_sha256": self.model_sha256, "mbo": self.mbo, "fine": self.fine, "cv_impl": self.cv_impl,
                "data_sha256": self.data_sha256, **({} if self.restart is None else {"restart": bool(self.restart)}),
                **({} if self.swap_check is None else {"swap_check": bool(self.swap_check)}),
                **({"style_frames": int(self.style_frames)} if self.style_frames else {})}


def run_name(tracker: str, budget: int, seed: int, mbo: dict | None = None, fine: dict | None = None,
             restart: bool | None = None, swap_check: bool | None = None, style_frames: int | None = None) -> str:
    p = "" if mbo is None else f"_ls{mbo['n_ls']}-lns{mbo['n_lns']}-r{mbo['rounds']}" + "".join(
        f"-{k.replace('_', '')}{v}" for k, v in (fine or {}).items())
    style = f"_style{int(style_frames)}" if style_frames else ""
    return f"{tracker}_b{budget}{p}{'_swap' if swap_check else ''}{style}{'_restart' if restart else ''}_s{seed}"


def is_done(spec: RunSpec, stale_ok: bool = True) -> bool:
    """The run exists with the same identity (and, unless ``stale_ok``, was made by the same code)."""
    try:
        doc = json.loads((Path(spec.path) / "run.json").read_text())
    except (OSError, ValueError):
        return False
    st = doc.get("settings", {}) if isinstance(doc, dict) else {}
    return (isinstance(doc, dict) and doc.get("format") == "gidrmbo-run" and st.get("key") == _jsonable(spec.key())
            and (stale_ok or st.get("code") == spec.code) and (Path(spec.path) / "estimates.npz").is_file())


def _jsonable(obj):
    return json.loads(json.dumps(obj))


_PROC: dict = {}  # per-process caches: the open scorer, the loaded dataset, models


def _release_scorer() -> None:
    old = _PROC.pop("scorer", None)
    if old is not None:
        old[1].release()


def scoring_body(name: str, dataset_path: str | None = None, ds=None):
    """(coarse body, shape-fit record or None) of scorer body ``name``: a subject's own, or for "S1-fitted"
    S1 fitted to the dataset's first frame (:func:`estimator.shape.fit_to_dataset`; once per process and
    dataset; deterministic)."""
    from estimator import shape
    from scenes.body import get_body

    base = shape.fitted_base(name)
    if base is None:
        return get_body(name, coarse=True), None
    shape.fittable(base)
    fits = _PROC.setdefault("fits", {})
    key = (str(dataset_path), name)
    if key not in fits:
        subject, info = shape.fit_to_dataset(base, ds if ds is not None else _dataset(dataset_path))
        fits[key] = (shape.shaped_body(subject), {"base": base, "at": "true pose", **info})
    return fits[key]


def _scorer(name: str, cameras, resolution, backend: str, dataset_path: str | None = None, ds=None):
    from render.scorer import Scorer
    from scenes.cameras import cameras_to_json

    body, fit = scoring_body(name, dataset_path, ds)
    key = (name, cameras_to_json(list(cameras)), tuple(resolution), backend, str(dataset_path) if fit else None)
    hit = _PROC.get("scorer")
    if hit is not None and hit[0] == key:
        return hit[1]
    _release_scorer()
    scorer = Scorer(body, cameras, resolution=tuple(resolution), backend=backend)
    _PROC["scorer"] = (key, scorer)
    return scorer


def _dataset(path: str):
    from tools.dataset import open_dataset

    hit = _PROC.get("dataset")
    if hit is not None and hit[0] == path:
        return hit[1]
    ds = open_dataset(path).load()
    _PROC["dataset"] = (path, ds)
    return ds


def _model(path: str, sha: str):
    from estimator.gidrm import GIDRM

    models = _PROC.setdefault("models", {})
    if (path, sha) not in models:
        models[(path, sha)] = GIDRM.load(path)
    return models[(path, sha)]


def make_run_tracker(spec: RunSpec, scorer, model, fps: float | None = None):
    """The tracker of ``spec``: GIDRMBO with its (budget) params and the data's ``fps``, or a baseline at
    ``spec.budget``."""
    from estimator.mbo import MBOParams
    from estimator.trackers import GIDRMBOTracker, make_tracker

    if spec.tracker == "gidrmbo":
        params = MBOParams(**spec.mbo) if spec.mbo is not None else MBOParams()
        trk = GIDRMBOTracker(model, scorer, params=params, seed=spec.seed, fps=fps, **(spec.fine or {}),
                             swap_check=bool(spec.swap_check), style_frames=int(spec.style_frames or 0))
        if trk.evaluations_per_frame != spec.budget:
            raise RuntimeError(f"gidrmbo: {trk.evaluations_per_frame} evaluations per frame, planned {spec.budget}")
        if spec.restart:
            from estimator.initialise import SelfStartingTracker

            trk = SelfStartingTracker(trk, restart=True, seed=spec.seed)
        return trk
    return make_tracker(spec.tracker, scorer, None, budget=spec.budget, seed=spec.seed)


def run_one(spec: RunSpec, stale_ok: bool = True) -> str:
    """Track one run and write its directory (atomic); returns its path. Safe to call in a worker
    process: the scorer (and any GL context) is created in the calling process."""
    from tools.experiments import write_run

    if is_done(spec, stale_ok):
        return spec.path
    ds = _dataset(spec.dataset)
    scorer = _scorer(spec.scorer, ds.cameras, spec.resolution, spec.backend, spec.dataset, ds)
    result, settings = _track_spec(spec, scorer, ds)
    write_run(spec.path, result, {**settings, "side_by_side": 1})
    return spec.path


def run_side_by_side(specs: list[RunSpec], stale_ok: bool = True) -> list[str]:
    """Track runs of one dataset and scorer side by side (:mod:`render.batching`: their hypotheses counted
    together, one backend call per round), each written as :func:`run_one` writes it, with the same numbers."""
    from render.batching import SharedScorer
    from tools.experiments import write_run

    todo = [sp for sp in specs if not is_done(sp, stale_ok)]
    if not todo:
        return [sp.path for sp in specs]
    keys = {(sp.dataset, sp.scorer, tuple(sp.resolution), sp.backend) for sp in todo}
    if len(keys) != 1:
        raise ValueError("run_side_by_side: the runs must share their dataset, scorer body, resolution and backend")
    ds = _dataset(todo[0].dataset)
    scorer = _scorer(todo[0].scorer, ds.cameras, todo[0].resolution, todo[0].backend, todo[0].dataset, ds)
    for spec in todo:  # the models are loaded here, not in the member threads
        if spec.tracker == "gidrmbo":
            _model(spec.model, spec.model_sha256)
    def job(view, spec):  # each run is written as soon as it ends (one failing run loses only itself)
        result, settings = _track_spec(spec, view, ds)
        write_run(spec.path, result, {**settings, "side_by_side": len(todo)})

    SharedScorer(scorer).run([lambda view, sp=sp: job(view, sp) for sp in todo])
    return [sp.path for sp in specs]


def _track_spec(spec: RunSpec, scorer, ds) -> tuple[dict, dict]:
    """Track one run on ``scorer`` (a Scorer or a side-by-side view): (result, settings) for write_run."""
    from tools.experiments import track

    model = _model(spec.model, spec.model_sha256) if spec.tracker == "gidrmbo" else None
    trk = make_run_tracker(spec, scorer, model, ds.fps)
    body, fit = scoring_body(spec.scorer, spec.dataset, ds)
    offset0 = getattr(scorer, "own_seconds_offset", 0.0)
    result = track(ds, trk, 0, ds.n_frames, body.skeleton, progress=False)
    # side by side (render.batching): the run's own time, not the time it waited for the other runs
    result["seconds"] = max(0.0, result["seconds"] + getattr(scorer, "own_seconds_offset", 0.0) - offset0)
    settings = {"dataset": str(Path(spec.dataset).resolve()), "tracker": spec.tracker, "model": spec.model,
                "frames": [0, int(ds.n_frames)], "resolution": list(spec.resolution),
                "backend": scorer.backend_name, "scorer_body": body.name, "truth_body": spec.truth,
                "trial": spec.trial, "seed": int(spec.seed), "budget": int(spec.budget), "kind": spec.kind,
                "mbo": spec.mbo, "fine": spec.fine, "restart": spec.restart, "style_frames": spec.style_frames,
                "code": spec.code,
                "key": _jsonable(spec.key())}
    if fit is not None:
        settings["shape_fit"] = _jsonable(fit)
    return result, settings


def _run_task(spec: RunSpec, stale_ok: bool = True) -> str:  # Dask task
    return run_one(spec, stale_ok)


def scorer_bodies(truth: str, choice: str) -> list[str]:
    """The scorer bodies of a truth body: "s1" S1; "matching" the truth's own; "both"; "fitted" S1 fitted to
    each dataset's first frame (:mod:`estimator.shape`, "S1-fitted"); "all" the three."""
    want = {"s1": ["S1"], "matching": [truth], "both": ["S1", truth], "fitted": ["S1-fitted"],
            "all": ["S1", truth, "S1-fitted"]}[choice]
    return list(dict.fromkeys(want))


def model_kind(trial: str) -> str:
    """The model a trial is tracked with: "jog" for jog-*, else "walk"."""
    return "jog" if trial.startswith("jog") else "walk"


def equal_budget(tracker: str) -> dict:
    """The equal-budget settings of a main run: budget (GIDRMBO's default evaluations per frame) and, for
    GIDRMBO, its default MBO parameters and fine-tuning counts."""
    from estimator.mbo import MBOParams

    if tracker == "gidrmbo":
        return {"budget": default_budget(), "mbo": dataclasses.asdict(MBOParams()), "fine": fine_defaults()}
    return {"budget": default_budget()}


def make_spec(out, kind: str, trial: str, truth: str, scorer: str, tracker: str, seed: int, budget: int,
              dataset: tuple, models: dict, resolution, backend: str, code: str, mbo: dict | None = None,
              fine: dict | None = None, restart: bool = True, style_frames: int = 0) -> RunSpec:
    """The RunSpec of one run on ``dataset`` = (path, sha256 of its poses), in
    ``out/runs/{dataset}/{scorer}-{w}x{h}-{backend}/{run_name}``; ``models[kind]`` = (path, sha256).
    ``restart``: GIDRMBO starts again by itself when it loses the body (ignored for the baselines)."""
    ds, dsha = dataset
    restart = bool(restart) if tracker == "gidrmbo" else None
    swap_check = _tracker_default("swap_check") if tracker == "gidrmbo" else None
    style_frames = int(style_frames) if tracker == "gidrmbo" and style_frames else None
    mpath, msha = models[model_kind(trial)] if tracker == "gidrmbo" else (None, None)
    res = tuple(int(v) for v in resolution)
    path = Path(out) / "runs" / Path(ds).name / f"{scorer}-{res[0]}x{res[1]}-{backend}" / run_name(
        tracker, budget, seed, mbo, fine, restart, swap_check, style_frames)
    cv_impl = "make_tracker" if tracker.endswith("-cv") else None
    return RunSpec(kind, trial, truth, scorer, tracker, int(seed), int(budget), str(ds), str(path), res, backend,
                   None if mpath is None else str(mpath), msha, mbo, fine, code, cv_impl, dsha, restart, swap_check,
                   style_frames)


def plan(s: Settings, datasets: dict, models: dict, bodies: list[str], code: str | None = None) -> list[RunSpec]:
    """Every run of the experiment (main runs, then the budget sweep), without duplicates.

    ``datasets[(trial, body)]`` = (dataset path, sha256 of its poses); ``models[kind]`` = (path, sha256).
    """
    trackers = s.trackers or TRACKER_NAMES
    code = code or code_fingerprint()
    specs: dict[str, RunSpec] = {}

    def add(kind, trial, truth, scorer, tracker, seed, budget, mbo=None, fine=None):
        spec = make_spec(s.out, kind, trial, truth, scorer, tracker, seed, budget, datasets[(trial, truth)], models,
                         s.resolution, s.backend, code, mbo, fine, s.restart, s.style_frames)
        specs.setdefault(spec.path, spec)

    for trial in s.trials:
        for truth in bodies:
            for scorer in scorer_bodies(truth, s.scorer_body):
                for tracker in trackers:
                    for seed in s.seeds:
                        add("main", trial, truth, scorer, tracker, seed, **equal_budget(tracker))
    trial, truth = s.budget_case
    if s.budgets and truth in bodies:
        for target in s.budgets:
            for tracker in trackers:
                for seed in (s.seeds if s.budget_seeds is None else s.budget_seeds):
                    if tracker == "gidrmbo":
                        p, h, exact = gidrmbo_params_for_budget(target)
                        add("budget", trial, truth, truth, tracker, seed, exact, dataclasses.asdict(p), h)
                    else:
                        add("budget", trial, truth, truth, tracker, seed, int(target))
    return list(specs.values())


def side_by_side_default(backend: str) -> int:
    """How many runs share one scorer by default (:func:`run_side_by_side`): 16 where the scorer is ``gl``
    (a GPU wants large batches), 1 on ``cpu``, where sharing gains nothing (measured with `gidrmbo bench
    side-by-side`: 0.9x on 2 cores)."""
    from render.scorer import resolve_backend

    return 16 if resolve_backend(backend) == "gl" else 1


def execute(specs: list[RunSpec], workers: int = 1, progress: bool = True, stale_ok: bool = True,
            desc: str = "experiment errors", side_by_side: int | None = None) -> dict:
    """Run every spec that is not done yet (``stale_ok`` False: also those other code made); returns
    {"computed": n, "skipped": n, "seconds": s}. ``desc`` labels the progress bar. ``side_by_side`` > 1 (with
    one worker): up to that many runs of one dataset and scorer tracked together on one scorer (None: by
    :func:`side_by_side_default` of the first run's backend)."""
    from tqdm.auto import tqdm

    todo = [sp for sp in specs if not is_done(sp, stale_ok)]
    # group by dataset and scorer so that each process opens them once
    todo.sort(key=lambda sp: (sp.dataset, sp.scorer, sp.tracker, sp.budget, sp.seed))
    t0 = time.perf_counter()
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", desc=desc,
               disable=(not progress) or None, file=sys.stderr)
    if side_by_side is None:
        side_by_side = side_by_side_default(todo[0].backend) if todo and workers <= 1 else 1
    try:
        if workers <= 1 and side_by_side > 1 and len(todo) > 1:
            groups: dict = {}
            for sp in todo:
                groups.setdefault((sp.dataset, sp.scorer, tuple(sp.resolution), sp.backend), []).append(sp)
            for runs in groups.values():
                for g0 in range(0, len(runs), side_by_side):
                    part = runs[g0:g0 + side_by_side]
                    bar.set_postfix_str(f"{part[0].trial} {part[0].truth}/{part[0].scorer}: {len(part)} runs side by "
                                        f"side", refresh=False)
                    run_side_by_side(part, stale_ok)
                    bar.update(len(part))
        elif workers <= 1 or len(todo) <= 1:
            for sp in todo:
                bar.set_postfix_str(f"{sp.trial} {sp.truth}/{sp.scorer} {sp.tracker} b{sp.budget} s{sp.seed}",
                                    refresh=False)
                run_one(sp, stale_ok)
                bar.update(1)
        else:
            from distributed import as_completed

            from tools.parallel import dask_client

            with dask_client(workers) as client:
                futures = [client.submit(_run_task, sp, stale_ok, key=f"gidrmbo-exp-{hashlib.sha1(sp.path.encode()).hexdigest()}",
                                         pure=False) for sp in todo]
                try:
                    for fut in as_completed(futures, loop=client.loop):
                        fut.result()
                        bar.update(1)
                finally:
                    client.cancel([f for f in futures if not f.done()])
    finally:
        bar.close()
        _release_scorer()
        _PROC.pop("dataset", None)
    return {"computed": len(todo), "skipped": len(specs) - len(todo), "seconds": time.perf_counter() - t0}


# --- results ------------------------------------------------------------------------------------------------
def run_metrics(spec: RunSpec) -> dict:
    """Per-frame errors (frames 1..) of a finished run, against the truth and the mirrored truth."""
    from scenes import layout
    from scenes.skeleton import Skeleton, markers

    from tools.experiments import read_run

    doc = read_run(spec.path)
    est, truth = doc["estimates"], doc["truth"]
    err = np.asarray(doc["errors_mm"], dtype=np.float64)[1:]
    from scenes.body import get_body

    from estimator import shape

    fit = doc["settings"].get("shape_fit")
    if shape.fitted_base(spec.scorer) is not None and fit is None:
        raise ValueError(f"{spec.path}: settings field 'shape_fit' is missing; a {spec.scorer} run records its fit")
    if fit is not None and not isinstance(fit, dict):
        raise ValueError(f"{spec.path}: settings field 'shape_fit': expected an object, got {type(fit).__name__}")
    try:
        sk_est = (Skeleton.from_subject(shape.subject_from_fit(fit.get("base"), fit)) if fit is not None
                  else get_body(spec.scorer, coarse=True).skeleton)
    except ValueError as e:
        raise ValueError(f"{spec.path}: settings field 'shape_fit': {e}") from None
    m_est = markers(est, sk_est)  # as tools.experiments.track
    sk_truth = Skeleton.from_subject(spec.truth)  # as gidrmbo generate's markers3d
    m_mir = markers(layout.mirror(truth), sk_truth)
    mir = np.linalg.norm(m_est - m_mir, axis=-1).mean(axis=-1)[1:]
    recheck = np.linalg.norm(m_est - markers(truth, sk_truth), axis=-1).mean(axis=-1)[1:]
    return {"errors": err, "mirror": mir, "recheck": recheck, "code": doc["settings"].get("code"),
            "evaluations_per_frame": float(doc["evaluations_per_frame"]),
            "seconds_per_frame": float(doc["seconds_per_frame"]), "backend": doc["settings"].get("backend")}


def _row(group: list[RunSpec], mets: list[dict]) -> dict:
    sp = group[0]
    E = np.concatenate([m["errors"] for m in mets])
    M = np.concatenate([m["mirror"] for m in mets])
    return {"trial": sp.trial, "truth_body": sp.truth, "scorer_body": sp.scorer, "tracker": sp.tracker,
            "budget": sp.budget, "seeds": [g.seed for g in group], "frames_per_run": int(len(mets[0]["errors"])),
            "mean_mm": float(E.mean()), "std_mm": float(E.std()), "max_mm": float(E.max()),
            "seed_means_mm": [float(m["errors"].mean()) for m in mets],
            "mirror_mean_mm": float(M.mean()), "swapped_frames": int((M < E).sum()),
            "frames_over_150": int((E > BAD_MM).sum()), "frames_total": int(E.size),
            "evaluations_per_frame": float(np.mean([m["evaluations_per_frame"] for m in mets])),
            "seconds_per_frame": float(np.mean([m["seconds_per_frame"] for m in mets])),
            "backend": mets[0]["backend"], "mbo": sp.mbo, "fine": sp.fine, "runs": [g.path for g in group]}


def aggregate(s: Settings, specs: list[RunSpec]) -> dict:
    """rows (main runs, one per trial x truth x scorer x tracker over the seeds), budget rows (the
    sweep's runs and the equal-budget runs of the budget case, over the budget seeds), curves."""
    groups: dict = {}
    bgroups: dict = {}
    bseeds = set(s.seeds if s.budget_seeds is None else s.budget_seeds)
    for sp in specs:
        if sp.kind == "main":
            groups.setdefault((sp.trial, sp.truth, sp.scorer, sp.tracker, sp.budget), []).append(sp)
        if (s.budgets and (sp.trial, sp.truth) == tuple(s.budget_case) and sp.scorer == sp.truth
                and sp.seed in bseeds):
            bgroups.setdefault((sp.tracker, sp.budget), []).append(sp)
    rows, budget_rows, curves = [], [], {}
    cache = {}
    for target, gs in ((rows, groups), (budget_rows, bgroups)):
        for group in gs.values():
            group.sort(key=lambda g: g.seed)
            target.append(_row(group, [cache.setdefault(g.path, run_metrics(g)) for g in group]))
    for group in groups.values():
        sp = group[0]
        curves[(sp.trial, sp.truth, sp.scorer, sp.tracker)] = np.array(
            [np.asarray(json.loads((Path(g.path) / "run.json").read_text())["errors_mm"]) for g in group])
    order = {t: i for i, t in enumerate(s.trackers or TRACKER_NAMES)}
    rows.sort(key=lambda r: (s.trials.index(r["trial"]), BODIES.index(r["truth_body"]),
                             r["scorer_body"] != "S1", order.get(r["tracker"], 99)))
    budget_rows.sort(key=lambda r: (order.get(r["tracker"], 99), r["budget"]))
    stale = sum(1 for sp in specs if sp.path in cache and cache[sp.path]["code"] != sp.code)
    return {"rows": rows, "budget_rows": budget_rows, "curves": curves, "stale_runs": stale}


def _fmt_table(head: list[str], rows: list[list[str]]) -> tuple[str, str]:
    md = "| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n"
    md += "".join("| " + " | ".join(r) + " |\n" for r in rows)
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    tr = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return md, f"<table><tr>{th}</tr>{tr}</table>"


def main_table(rows: list[dict]) -> tuple[str, str]:
    head = ["trial", "truth", "scorer", "tracker", "evals/frame", "mean mm", "std mm", "max mm", "mirror mm",
            "swapped", f">{BAD_MM:.0f} mm", "frames", "seeds", "s/frame"]
    body = [[r["trial"], r["truth_body"], r["scorer_body"], r["tracker"], f"{r['evaluations_per_frame']:.0f}",
             f"{r['mean_mm']:.1f}", f"{r['std_mm']:.1f}", f"{r['max_mm']:.1f}", f"{r['mirror_mean_mm']:.1f}",
             str(r["swapped_frames"]), str(r["frames_over_150"]), str(r["frames_total"]), str(len(r["seeds"])),
             f"{r['seconds_per_frame']:.3f}"] for r in rows]
    return _fmt_table(head, body)


def pivot_table(rows: list[dict], trackers: list[str], trials: list[str], where=None) -> tuple[str, str]:
    """tracker x trial: 'mean / max' mm (pooled over the rows ``where`` selects, e.g. truth S1 scored by S1)."""
    head = ["tracker"] + list(trials) + ["all"]
    body = []
    for t in trackers:
        cells, allm, allx = [t], [], []
        for tr in trials:
            sel = [r for r in rows if r["tracker"] == t and r["trial"] == tr and (where is None or where(r))]
            if not sel:
                cells.append("")
                continue
            n = np.array([r["frames_total"] for r in sel])
            mean = float(np.sum([r["mean_mm"] * k for r, k in zip(sel, n)]) / n.sum())
            mx = max(r["max_mm"] for r in sel)
            allm.append((mean, n.sum()))
            allx.append(mx)
            cells.append(f"{mean:.1f} / {mx:.1f}")
        if allm:
            m = sum(a * k for a, k in allm) / sum(k for _, k in allm)
            cells.append(f"{m:.1f} / {max(allx):.1f}")
        else:
            cells.append("")
        body.append(cells)
    return _fmt_table(head, body)


def budget_table(rows: list[dict]) -> tuple[str, str]:
    head = ["tracker", "budget", "evals/frame", "mean mm", "std mm", "max mm", f">{BAD_MM:.0f} mm", "frames",
            "GIDRMBO params", "s/frame"]
    body = []
    for r in rows:
        p = r.get("mbo")
        ps = "" if not p else f"n_ls {p['n_ls']}, n_lns {p['n_lns']}, rounds {p['rounds']}" + "".join(
            f", {k} {v}" for k, v in (r.get("fine") or {}).items())
        body.append([r["tracker"], str(r["budget"]), f"{r['evaluations_per_frame']:.0f}", f"{r['mean_mm']:.1f}",
                     f"{r['std_mm']:.1f}", f"{r['max_mm']:.1f}", str(r["frames_over_150"]), str(r["frames_total"]),
                     ps, f"{r['seconds_per_frame']:.3f}"])
    return _fmt_table(head, body)


# --- figures ----------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic.atomic_file(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp)


def plot_trial_curves(agg: dict, trial: str, trackers: list[str], path: Path) -> None:
    """Per-frame error of every tracker (mean over seeds, band = min..max over seeds), one panel per
    (truth body, scorer body)."""
    plt = _plt()
    combos = list(dict.fromkeys((k[1], k[2]) for k in agg["curves"] if k[0] == trial))
    n = len(combos)
    cols = 1 if n == 1 else 2
    rows_ = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows_, cols, figsize=(7.5 * cols, 3.2 * rows_), dpi=110, squeeze=False)
    for ax, (truth, scorer) in zip(axes.flat, combos):
        for t in trackers:
            C = agg["curves"].get((trial, truth, scorer, t))
            if C is None:
                continue
            x = np.arange(C.shape[1])
            m = C.mean(axis=0)
            ax.plot(x, m, color=COLOURS.get(t), lw=1.4, ls="--" if t.endswith("-cv") else "-",
                    label=f"{t}: {C[:, 1:].mean():.0f} / {C[:, 1:].max():.0f} mm")
            if len(C) > 1:
                ax.fill_between(x, C.min(axis=0), C.max(axis=0), color=COLOURS.get(t), alpha=0.12, lw=0)
        ax.axhline(BAD_MM, color="k", lw=0.6, ls=":")
        ax.set_title(f"{trial}: truth {truth}, scored with {scorer}", fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("15-marker error (mm)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="mean / max", title_fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_budget(rows: list[dict], trackers: list[str], case: tuple, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4), dpi=110)
    for t in trackers:
        sel = sorted((r for r in rows if r["tracker"] == t), key=lambda r: r["evaluations_per_frame"])
        if not sel:
            continue
        x = [r["evaluations_per_frame"] for r in sel]
        ls = "--" if t.endswith("-cv") else "-"
        ax.plot(x, [r["mean_mm"] for r in sel], marker="o", color=COLOURS.get(t), ls=ls, label=f"{t} mean")
        ax.plot(x, [r["max_mm"] for r in sel], marker="v", color=COLOURS.get(t), ls=":", lw=0.8, alpha=0.7)
    ax.set_xscale("log")
    ticks = sorted({int(r["budget"]) for r in rows})  # the planned budgets (re-starts spend a little more)
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("objective evaluations per frame (spent; ticks at the planned budgets)")
    ax.set_ylabel("15-marker error (mm)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"error against budget: {case[0]} {case[1]} (solid/dashed mean, dotted max)", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_summary(rows: list[dict], trackers: list[str], trials: list[str], path: Path) -> None:
    """Mean (bar) beside the worst frame (marker) per tracker and trial, over every body and scorer."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(7.5, 1.3 * len(trials) * max(1, len(trackers)) / 3), 4), dpi=110)
    w = 0.8 / max(1, len(trackers))
    for i, t in enumerate(trackers):
        means, maxes = [], []
        for tr in trials:
            sel = [r for r in rows if r["tracker"] == t and r["trial"] == tr]
            n = np.array([r["frames_total"] for r in sel]) if sel else np.array([1])
            means.append(float(np.sum([r["mean_mm"] * k for r, k in zip(sel, n)]) / n.sum()) if sel else np.nan)
            maxes.append(max((r["max_mm"] for r in sel), default=np.nan))
        x = np.arange(len(trials)) + (i - (len(trackers) - 1) / 2) * w
        ax.bar(x, means, w * 0.9, color=COLOURS.get(t), label=t, hatch="//" if t.endswith("-cv") else None)
        ax.plot(x, maxes, "v", color=COLOURS.get(t), mec="k", ms=6)
    ax.axhline(BAD_MM, color="k", lw=0.6, ls=":")
    ax.set_xticks(np.arange(len(trials)), trials)
    ax.set_yscale("log")  # a lost track (metres) must not flatten the rest
    ticks = [t for t in (10, 20, 50, 100, 150, 200, 500, 1000, 2000, 5000, 10000)
             if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
    ax.set_yticks(ticks, [str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_ylabel("15-marker error (mm, log scale)")
    ax.set_title("mean error (bars) and worst frame (triangles), all bodies and scorers pooled", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=min(4, len(trackers)))
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def worst_overlays(rows: list[dict], trackers: list[str], path: Path, width: int = 240) -> list[str]:
    """One row per tracker: observed vs estimated silhouettes of its worst frame over all main runs."""
    from tools.experiments import read_run
    from tools.report import overlay_rows

    images, labels = [], []
    for t in trackers:
        best = None
        for r in rows:
            if r["tracker"] != t:
                continue
            for p in r["runs"]:
                e = np.asarray(json.loads((Path(p) / "run.json").read_text())["errors_mm"])
                k = int(np.argmax(e))
                if best is None or e[k] > best[0]:
                    best = (float(e[k]), p, k)
        if best is None:
            continue
        run = read_run(best[1])
        row = overlay_rows(run, [best[2]], width)[0]
        s = run["settings"]
        label = (f"{t}: worst frame {best[2]} of {s['trial']} (truth {s['truth_body']}, scorer "
                 f"{s['scorer_body']}, seed {s['seed']}): {best[0]:.0f} mm")
        images.append(row)
        labels.append(label)
    save_labelled_rows(images, labels, path)
    return labels


def save_labelled_rows(rows: list[np.ndarray], labels: list[str], path: Path) -> None:
    """One PNG of RGB rows (H, W, 3) stacked, each under a white strip with its label (nothing if no rows)."""
    from PIL import Image, ImageDraw

    if not rows:
        return
    images = []
    for row, label in zip(rows, labels):
        tile = Image.new("RGB", (row.shape[1], 16), (255, 255, 255))
        ImageDraw.Draw(tile).text((4, 2), label, fill=(0, 0, 0))
        images.append(np.concatenate([np.asarray(tile), row], axis=0))
    W = max(i.shape[1] for i in images)
    img = np.concatenate([np.pad(i, ((0, 0), (0, W - i.shape[1]), (0, 0)), constant_values=255)
                          for i in images], axis=0)
    with atomic.atomic_file(path, suffix=".png") as tmp:
        Image.fromarray(img).save(tmp)


# --- the whole experiment -------------------------------------------------------------------------------
MARKER = "experiment.json"


def claim_out(out: Path) -> None:
    """Make ``out`` an experiment directory (marked by experiment.json); refuse a non-empty directory that
    is not one, so nothing of someone else's is overwritten."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out: {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise FileExistsError(f"--out: {out} exists, is not empty and is not a gidrmbo experiment directory "
                              f"(no {MARKER}); choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    if not (out / MARKER).is_file():
        _atomic_text(out / MARKER, json.dumps({"format": "gidrmbo-experiment", "version": 1}, indent=2))


def run_experiment(s: Settings, log=None) -> dict:
    """Train (or reuse) the models, render (or reuse) the datasets, run (or skip) every run, and write
    the tables, figures and report into ``s.out``. Returns the results document (results.json)."""
    s = validate(s)
    log = log or (lambda msg: print(msg, file=sys.stderr))
    out = Path(s.out)
    claim_out(out)
    t_start = time.perf_counter()
    code = code_fingerprint()  # of the sources as this process found them (modules load from them now)
    import tools.experiments  # noqa: F401  (the trackers, the scorer and the objective, loaded now)
    import render.scorer  # noqa: F401
    notes = []
    bodies = []
    for b in s.bodies:
        why = body_available(b)
        if why is None:
            bodies.append(b)
        else:
            notes.append(f"body {b} skipped: it cannot be built here ({why})")
            log(f"note: {notes[-1]}")
    if not bodies:
        raise ValueError(f"--bodies: none of {', '.join(s.bodies)} can be built here")
    trackers = list(s.trackers or TRACKER_NAMES)
    from scenes.trials import get_trial

    kinds = sorted({"jog" if t.startswith("jog") else "walk" for t in s.trials})
    models, model_info = {}, {}
    if "gidrmbo" in trackers:
        t0 = time.perf_counter()
        for k in kinds:
            models[k] = ensure_model(out, k, s.fps, log, s.model_opts, s.rerun_stale, code)
            model_info[k] = json.loads(models[k][0].with_suffix(".json").read_text())
        t_models = time.perf_counter() - t0
    else:
        t_models = 0.0
    t0 = time.perf_counter()
    datasets, frames = {}, {}
    from tqdm.auto import tqdm

    pairs = [(t, b) for t in s.trials for b in bodies]
    for trial, body in tqdm(pairs, desc="datasets", unit="dataset", disable=(not s.progress) or None, file=sys.stderr):
        n = trial_frames(trial, s.frames, s.fps)
        if n < s.frames + 1 and trial not in frames:
            notes.append(f"{trial}: its window has {n} frames at {s.fps:g} fps ({get_trial(trial).description}); "
                         f"tracked {n - 1} frames instead of {s.frames}")
            log(f"note: {notes[-1]}")
        if n < 2:
            raise ValueError(f"--frames: {trial} has no frame to track after frame 0 at {s.fps:g} fps")
        frames[trial] = n - 1
        datasets[(trial, body)] = ensure_dataset(out, trial, body, n, s.data_resolution, s.fps, s.workers, log)
    t_data = time.perf_counter() - t0
    specs = plan(s, datasets, models, bodies, code)
    stats = execute(specs, s.workers, s.progress, stale_ok=not s.rerun_stale, side_by_side=s.side_by_side)
    log(f"runs: {stats['computed']} computed, {stats['skipped']} already there ({stats['seconds']:.1f} s)")
    t0 = time.perf_counter()
    agg = aggregate(s, specs)
    if agg["stale_runs"]:
        notes.append(f"{agg['stale_runs']} of {len(specs)} runs were made by other code than this one "
                     f"(code {code}); --rerun-stale recomputes them")
        log(f"note: {notes[-1]}")
    if code_fingerprint() != code:
        notes.append(f"the sources changed while this ran (code {code} at the start, {code_fingerprint()} "
                     f"now); the runs computed here are of the code at the start")
        log(f"note: {notes[-1]}")
    stale_models = [k for k, v in model_info.items() if v.get("code") != code]
    if stale_models:
        notes.append(f"model(s) {', '.join(stale_models)} were trained by other code than this one; "
                     f"--rerun-stale retrains them")
        log(f"note: {notes[-1]}")
    results = {
        "format": "gidrmbo-experiment-errors", "version": 1,
        "settings": {**{k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(s).items()},
                     "trackers": trackers, "bodies_run": bodies, "equal_budget": default_budget(),
                     "tracked_frames": frames, "cameras": "humaneva3", "code": code},
        "models": model_info, "notes": notes, "rows": agg["rows"], "budget_rows": agg["budget_rows"],
        "timing_s": {"models": t_models, "datasets": t_data, "runs": stats["seconds"],
                     "runs_computed": stats["computed"], "runs_skipped": stats["skipped"]},
    }
    write_outputs(out, s, results, agg, trackers)
    results["timing_s"]["report"] = time.perf_counter() - t0
    results["timing_s"]["total"] = time.perf_counter() - t_start
    _atomic_text(out / "results.json", json.dumps(results, indent=2))
    return results


def write_outputs(out: Path, s: Settings, results: dict, agg: dict, trackers: list[str]) -> None:
    rows = results["rows"]
    trials = [t for t in s.trials if any(r["trial"] == t for r in rows)]
    md_main, html_main = main_table(rows)
    md_s1, html_s1 = pivot_table(rows, trackers, trials, where=lambda r: r["truth_body"] == "S1"
                                 and r["scorer_body"] == "S1")
    md_all, html_all = pivot_table(rows, trackers, trials)
    md_bud, html_bud = budget_table(results["budget_rows"])
    imgs = []
    for t in trials:
        plot_trial_curves(agg, t, trackers, out / f"errors_{t}.png")
        imgs.append((f"errors_{t}.png", f"per-frame error, {t} (mean over seeds; band: min..max over seeds)"))
    plot_summary(rows, trackers, trials, out / "summary.png")
    imgs.insert(0, ("summary.png", "mean error beside the worst frame, per tracker and trial"))
    if results["budget_rows"]:
        plot_budget(results["budget_rows"], trackers, s.budget_case, out / "budget.png")
        imgs.append(("budget.png", f"error against budget on {s.budget_case[0]} {s.budget_case[1]}"))
    worst = worst_overlays(rows, trackers, out / "worst.png")
    if worst:
        imgs.append(("worst.png", "the worst frame of each tracker (grey = observed and model, red = observed "
                                  "only, blue = model only)"))
    st = results["settings"]
    intro = (f"Experiment A (Fig. 5) on the real trials: {', '.join(trials)}; truth bodies {', '.join(st['bodies_run'])}; "
             f"scorer body: {s.scorer_body}; seeds {', '.join(map(str, s.seeds))}; up to {s.frames} tracked frames "
             f"after frame 0 (from the truth) at {s.fps:g} fps; humaneva3 rig at {s.data_resolution[0]}x"
             f"{s.data_resolution[1]}, scored at {s.resolution[0]}x{s.resolution[1]}; every tracker at "
             f"{st['equal_budget']} objective evaluations per frame (GIDRMBO's). Errors: mean 15-marker distance "
             f"(mm) of the tracked frames; 'mirror' = against the left/right-mirrored truth; 'swapped' = frames "
             f"closer to the mirrored truth than to the truth; '>{BAD_MM:.0f} mm' = frames counted as lost.")
    notes = "".join(f"- {n}\n" for n in results["notes"])
    models = "".join(f"- {k}: {v['description']}\n" for k, v in results["models"].items())
    table_md = (f"# Experiment A: tracking errors\n\n{intro}\n\n"
                f"## mean / max (mm), truth S1 scored with S1\n\n{md_s1}\n"
                f"## mean / max (mm), all bodies and scorers pooled\n\n{md_all}\n"
                f"## every tracker, trial and body\n\n{md_main}\n"
                + (f"## error against budget\n\n{md_bud}\n" if results["budget_rows"] else ""))
    _atomic_text(out / "table.md", table_md)
    report_md = (table_md.replace("# Experiment A: tracking errors", "# gidrmbo experiment errors", 1)
                 + (f"\n## notes\n\n{notes}" if notes else "") + (f"\n## models\n\n{models}" if models else "")
                 + "\n## figures\n\n" + "".join(f"![{c}]({i})\n\n*{c}*\n\n" for i, c in imgs))
    _atomic_text(out / "report.md", report_md)
    esc = html.escape
    page = ("<!doctype html><meta charset='utf-8'><title>gidrmbo experiment errors</title>"
            "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}td,th{padding:3px 8px;"
            "border-bottom:1px solid #ccc;text-align:right}th{background:#eee}table{border-collapse:collapse;"
            "margin-bottom:1.5em;font-size:0.9em}</style>"
            f"<h1>gidrmbo experiment errors</h1><p>{esc(intro)}</p>"
            + (f"<h2>notes</h2><ul>{''.join(f'<li>{esc(n)}</li>' for n in results['notes'])}</ul>" if notes else "")
            + "<h2>mean / max (mm), truth S1 scored with S1</h2>" + html_s1
            + "<h2>mean / max (mm), all bodies and scorers pooled</h2>" + html_all
            + "".join(f"<h3>{esc(c)}</h3><p><img src='{i}' style='max-width:100%'></p>" for i, c in imgs)
            + (f"<h2>error against budget</h2>{html_bud}" if results["budget_rows"] else "")
            + "<h2>every tracker, trial and body</h2>" + html_main
            + ("<h2>models</h2><ul>" + "".join(f"<li>{esc(k)}: {esc(v['description'])}</li>"
                                               for k, v in results["models"].items()) + "</ul>" if models else ""))
    _atomic_text(out / "report.html", page)


def table_json(results: dict) -> list[dict]:
    """The table rows for ``--json`` (without run paths)."""
    keep = ("trial", "truth_body", "scorer_body", "tracker", "budget", "evaluations_per_frame", "mean_mm",
            "std_mm", "max_mm", "mirror_mean_mm", "swapped_frames", "frames_over_150", "frames_total", "seeds",
            "seed_means_mm", "seconds_per_frame")
    return [{k: r[k] for k in keep} for r in results["rows"]]


__all__ = ["Settings", "RunSpec", "run_experiment", "validate", "plan", "execute", "aggregate",
           "gidrmbo_params_for_budget", "gidrmbo_budget", "default_budget",
           "ensure_model", "ensure_dataset", "train_model", "trial_frames", "run_one", "table_json",
           "parse_choices", "parse_ints"]
