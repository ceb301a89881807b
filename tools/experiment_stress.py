"""Stress experiments on the real trials with injected datasets (tools.inject): the paper's Experiment B
(Fig. 6, left/right ambiguity), Experiment C (Fig. 7, occlusion) and a robustness sweep.

    from tools.experiment_stress import StressSettings, run_stress
    run_stress(StressSettings(out="runs/stress", experiment="occlusion"))
    run_stress(StressSettings.quick_settings("runs/stress-quick", "ambiguity"))   # under a minute

Built on Experiment A's machinery (tools.experiment_errors): the same models (``models/``), clean datasets
(``data/{trial}_S1_...``, rendered by ``gidrmbo generate``), run directories and caching (a run whose
identity is unchanged is not recomputed), ``--workers``, code fingerprints. Injected datasets live beside
the clean ones (``data/{clean}__{condition}_{hash}``; the hash covers the injection steps, their seed and
the injector's source). Truth body S1, scored with the coarse S1; every tracker at GIDRMBO's default
budget. Each experiment writes ``{out}/{experiment}/``: results.json, table.md, report.md, report.html
and its figures; several experiments can share one ``--out`` (models, clean data and clean runs are
reused).

- ambiguity (Fig. 6): walking trials; the ``ambiguity`` injector keeps, on the frames where at least one
  view's silhouette hardly changes under the left/right mirror (IoU >= ``min_iou``), only those views.
  Per tracker: the share of those frames whose estimate is nearer the truth than the mirrored truth
  ("right way round"), and the mean error there; the same frames of the clean data beside them.
- occlusion (Fig. 7): every camera blacked out for ``gap`` frames from ``gap_start``: the error at the
  first frame after the gap and the frames needed to come back within 1.5x the run's unoccluded error (the
  same tracker and seed on the clean data, mean over its frames); and a person-sized blob that walks with
  the body between a camera and it, covering ``covers`` of the body in one (C1) or two (C1, C2) cameras:
  the mean error against the unoccluded one.
- robustness: error against strength for every noise kind, the calibration error (rotation, translation)
  and the occluded fraction (one camera); one curve per tracker.
"""
from __future__ import annotations

import dataclasses
import hashlib
import html
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tools import experiment_errors as xe

EXPERIMENTS = ("ambiguity", "occlusion", "robustness")
TRIALS = {"ambiguity": ("walk-1", "walk-2", "walk-3"), "occlusion": xe.TRIALS, "robustness": xe.TRIALS}
FRAMES = {"ambiguity": 50, "occlusion": 50, "robustness": 20}
RECOVERY_FACTOR = 1.5  # "back" = within this factor of the unoccluded error
TARGET_RIGHT_WAY = 0.95
TARGET_RECOVERY_FRAMES = 3
TARGET_OCCLUDER_INCREASE = 0.20
# robustness: the strengths of each curve (x = 0 is the clean data); noise strengths at 320x240 (px for
# erode / dilate)
STRENGTHS = {"erode": (1, 2, 4), "dilate": (1, 2, 4), "holes": (0.1, 0.2, 0.4), "speckle": (0.1, 0.2, 0.3),
             "shadow": (0.5, 1.0, 2.0), "drop": (0.1, 0.25, 0.5), "rotation": (0.5, 1.0, 2.0),
             "translation": (10.0, 25.0, 50.0), "occluded": (0.1, 0.25, 0.5)}
X_LABELS = {"erode": "erosion radius (px at 320x240)", "dilate": "dilation radius (px at 320x240)",
            "holes": "fraction of the silhouette cut out", "speckle": "pixel flip probability",
            "shadow": "shadow length / body height", "drop": "fraction of rows dropped",
            "rotation": "camera rotation error (deg)", "translation": "camera position error (mm)",
            "occluded": "occluded fraction of the body in C1"}


@dataclass(frozen=True)
class StressSettings(xe.Settings):
    """Experiment A's settings (trials, trackers, seeds, frames, resolutions, workers, ...) and the stress
    experiments' own: ``experiment``, ``min_iou`` (ambiguity), ``gap``/``gap_start``/``covers``
    (occlusion), ``strengths`` (robustness, default :data:`STRENGTHS`). ``trials``/``frames`` None: the
    experiment's defaults (:data:`TRIALS`, :data:`FRAMES`)."""

    experiment: str = "occlusion"
    trials: tuple | None = None
    frames: int | None = None
    trackers: tuple | None = xe.BASE_TRACKERS
    bodies: tuple = ("S1",)
    scorer_body: str = "s1"
    budgets: tuple = ()
    data_resolution: tuple = (320, 240)
    min_iou: float = 0.6
    min_views: int = 1
    gap: int = 15
    gap_start: int = 15
    covers: tuple = (0.25, 0.5)
    strengths: dict = field(default_factory=lambda: dict(STRENGTHS))

    @classmethod
    def quick_settings(cls, out, experiment: str = "occlusion", **kw) -> "StressSettings":
        """The reduced setting of ``--quick``: walk-1 only, 1 seed, 160x120 data scored at 80x60, models of
        at most 80 frames and 100 GPDM iterations; ambiguity 8 tracked frames, robustness 6, occlusion 12
        with a 4-frame gap from frame 3 and a 25 % occluder; robustness one strength per curve."""
        base = dict(out=str(out), experiment=experiment, trials=("walk-1",), seeds=(0,), data_resolution=(160, 120),
                    resolution=(80, 60), quick=True, model_opts={"max_frames": 80, "max_iter": 100},
                    frames={"occlusion": 12, "ambiguity": 8}.get(experiment, 6), gap=4, gap_start=3, covers=(0.25,),
                    strengths={k: (v[1] if k not in ("erode", "dilate") else 1,) for k, v in STRENGTHS.items()})
        base.update(kw)
        return cls(**base)


def resolve(s: StressSettings) -> StressSettings:
    """Fill the experiment's defaults and check every field (ValueError naming the option)."""
    if s.experiment not in EXPERIMENTS:
        raise ValueError(f"experiment: expected one of {', '.join(EXPERIMENTS)}, got {s.experiment!r}")
    s = dataclasses.replace(s, trials=TRIALS[s.experiment] if s.trials is None else tuple(s.trials),
                            frames=FRAMES[s.experiment] if s.frames is None else int(s.frames))
    xe.validate(s)
    if s.bodies != ("S1",) or s.scorer_body != "s1":
        raise ValueError("--bodies: the stress experiments run on the truth body S1 scored with S1")
    if s.experiment == "ambiguity":
        if any(not t.startswith("walk") for t in s.trials):
            raise ValueError(f"--trials: the ambiguity experiment runs on walking trials, got {', '.join(s.trials)}")
        if not 0.0 < s.min_iou <= 1.0:
            raise ValueError(f"--min-iou: expected an IoU in (0, 1], got {s.min_iou}")
    if s.experiment == "occlusion":
        if s.gap < 1 or s.gap_start < 1:
            raise ValueError(f"--gap: expected a gap of at least 1 frame from frame 1 on, got {s.gap} from {s.gap_start}")
        if s.gap_start + s.gap >= s.frames + 1:
            raise ValueError(f"--gap: frames {s.gap_start}:{s.gap_start + s.gap} leave no tracked frame after the gap "
                             f"in {s.frames} frames")
        for c in s.covers:
            if not 0.0 < c < 1.0:
                raise ValueError(f"--covers: expected fractions in (0, 1), got {c}")
    if s.experiment == "robustness":
        unknown = set(s.strengths) - set(STRENGTHS)
        if unknown:
            raise ValueError(f"--kinds: unknown curve(s) {', '.join(sorted(unknown))}; expected some of "
                             f"{', '.join(STRENGTHS)}")
        if not s.strengths:
            raise ValueError("--kinds: expected at least one curve")
    return s


# --- conditions: what is injected into a clean dataset --------------------------------------------------
@dataclass(frozen=True)
class Condition:
    """A stress: ``steps`` ((injector kind, options), ...) applied to a clean dataset. ``group`` names its
    table / curve, ``x`` its strength on the curve; ``seeded``: the injection seed is the run's seed (one
    dataset per seed), else 0."""

    name: str
    group: str
    x: float = 0.0
    steps: tuple = ()
    seeded: bool = False


CLEAN = Condition("clean", "clean")


def occluder_condition(cover: float, cameras: tuple, group: str = "occluder", x: float | None = None) -> Condition:
    """A person-sized blob that walks with the body between each of ``cameras`` and it, covering ``cover``
    of the body there."""
    name = f"blob{int(round(cover * 100))}-{'+'.join(cameras)}"
    opts = {"shape": "blob", "place": "auto", "camera": ",".join(cameras), "cover": float(cover), "follow": True}
    return Condition(name, group, cover if x is None else x, (("occluder", opts),))


def conditions(s: StressSettings) -> list[Condition]:
    """The stresses of the experiment, the clean data first."""
    if s.experiment == "ambiguity":
        return [CLEAN, Condition(f"ambiguity{s.min_iou:g}", "ambiguity", s.min_iou,
                                 (("ambiguity", {"min_iou": float(s.min_iou), "min_views": int(s.min_views)}),))]
    if s.experiment == "occlusion":
        gap = f"{s.gap_start}:{s.gap_start + s.gap}"
        out = [CLEAN, Condition(f"blackout{s.gap_start}-{s.gap_start + s.gap}", "blackout", s.gap,
                                (("blackout", {"frames": gap}),))]
        for cams in (("C1",), ("C1", "C2")):
            out += [occluder_condition(c, cams) for c in s.covers]
        return out
    out = [CLEAN]
    for group, xs in s.strengths.items():
        for x in xs:
            if group in _noise_kinds():
                out.append(Condition(f"{group}{x:g}", group, float(x),
                                     (("noise", {"which": group, "strength": float(x)}),), seeded=True))
            elif group == "rotation":
                out.append(Condition(f"rot{x:g}deg", group, float(x), (("calibration", {"rotation_deg": float(x)}),),
                                     seeded=True))
            elif group == "translation":
                out.append(Condition(f"move{x:g}mm", group, float(x),
                                     (("calibration", {"translation_mm": float(x)}),), seeded=True))
            else:
                out.append(occluder_condition(float(x), ("C1",), group="occluded"))
    return out


def _noise_kinds() -> tuple:
    from tools.inject import NOISE_KINDS

    return NOISE_KINDS


def _inject_source_sha() -> str:
    return hashlib.sha256((Path(__file__).resolve().parent / "inject.py").read_bytes()).hexdigest()


def ensure_injected(out: Path, clean: tuple, cond: Condition, seed: int) -> tuple:
    """The dataset of ``cond`` injected into the clean dataset ``clean`` = (path, sha256 of its poses), made
    once (tools.inject, written atomically); returns (path, sha256 of its poses)."""
    if not cond.steps:
        return clean
    from tools.dataset import open_dataset
    from tools.inject import apply, scene_from_dataset, write_scene

    seed = int(seed) if cond.seeded else 0
    ident = json.dumps({"steps": cond.steps, "seed": seed, "inject": _inject_source_sha(), "clean": clean[1]},
                       sort_keys=True, default=list)
    tag = hashlib.sha256(ident.encode()).hexdigest()[:10]
    path = out / "data" / f"{Path(clean[0]).name}__{cond.name}{f'_s{seed}' if cond.seeded else ''}_{tag}"
    if path.is_dir():
        return str(path), clean[1]
    scene = scene_from_dataset(open_dataset(clean[0]))
    for kind, opts in cond.steps:
        scene = apply(kind, scene, seed=seed, **opts)
    write_scene(scene, path, clean[0])
    return str(path), clean[1]


# --- the experiment ---------------------------------------------------------------------------------------
def run_stress(s: StressSettings, log=None) -> dict:
    """Train (or reuse) the models, render the clean datasets, inject the stresses, run every tracker on
    every one and write ``{out}/{experiment}/`` (tables, figures, report, results.json). Returns results."""
    from tqdm.auto import tqdm

    s = resolve(s)
    log = log or (lambda msg: print(msg, file=sys.stderr))
    out = Path(s.out)
    xe.claim_out(out)
    t_start = time.perf_counter()
    code = xe.code_fingerprint()
    import render.scorer  # noqa: F401  (loaded now: the fingerprint is of the code that runs)
    import tools.experiments  # noqa: F401

    notes = []
    models, model_info = {}, {}
    if "gidrmbo" in s.trackers:
        for k in sorted({xe.model_kind(t) for t in s.trials}):
            models[k] = xe.ensure_model(out, k, s.fps, log, s.model_opts, s.rerun_stale, code)
            model_info[k] = json.loads(models[k][0].with_suffix(".json").read_text())
    clean, frames = {}, {}
    for trial in s.trials:
        n = xe.trial_frames(trial, s.frames, s.fps)
        if n < s.frames + 1:
            notes.append(f"{trial}: its window has {n} frames at {s.fps:g} fps; tracked {n - 1} frames instead of "
                         f"{s.frames}")
        frames[trial] = n - 1
        clean[trial] = xe.ensure_dataset(out, trial, "S1", n, s.data_resolution, s.fps, s.workers, log)
    conds = conditions(s)
    seeds_of = {c.name: (s.seeds if c.seeded else (0,)) for c in conds}
    data = {}
    jobs = [(t, c, seed) for t in s.trials for c in conds for seed in seeds_of[c.name]]
    for trial, cond, seed in tqdm(jobs, desc="inject", unit="dataset", disable=(not s.progress) or None,
                                  file=sys.stderr):
        data[(trial, cond.name, seed)] = ensure_injected(out, clean[trial], cond, seed)
    specs = {}
    for trial in s.trials:
        for cond in conds:
            for tracker in s.trackers:
                for seed in s.seeds:
                    ds = data[(trial, cond.name, seed if cond.seeded else 0)]
                    sp = xe.make_spec(out, cond.name, trial, "S1", "S1", tracker, seed, dataset=ds, models=models,
                                      resolution=s.resolution, backend=s.backend, code=code,
                                      restart=s.restart, style_frames=s.style_frames, **xe.equal_budget(tracker))
                    specs[(trial, cond.name, tracker, seed)] = sp
    stats = xe.execute(list(specs.values()), s.workers, s.progress, stale_ok=not s.rerun_stale,
                       desc=f"experiment {s.experiment}", side_by_side=s.side_by_side)
    log(f"runs: {stats['computed']} computed, {stats['skipped']} already there ({stats['seconds']:.1f} s)")
    mets = {k: xe.run_metrics(sp) for k, sp in specs.items()}
    stale = sum(1 for k, sp in specs.items() if mets[k]["code"] != sp.code)
    if stale:
        notes.append(f"{stale} of {len(specs)} runs were made by other code than this one (code {code}); "
                     f"--rerun-stale recomputes them")
    if xe.code_fingerprint() != code:
        notes.append(f"the sources changed while this ran (code {code} at the start, {xe.code_fingerprint()} now)")
    for n_ in notes:
        log(f"note: {n_}")
    exp_dir = out / s.experiment
    exp_dir.mkdir(parents=True, exist_ok=True)
    ctx = Context(s, conds, specs, mets, data, frames)
    analysis = {"ambiguity": analyse_ambiguity, "occlusion": analyse_occlusion,
                "robustness": analyse_robustness}[s.experiment](ctx)
    results = {
        "format": f"gidrmbo-experiment-{s.experiment}", "version": 1,
        "settings": {**{k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(s).items()},
                     "equal_budget": xe.default_budget(), "tracked_frames": frames, "cameras": "humaneva3",
                     "truth_body": "S1", "scorer_body": "S1 (coarse)", "code": code},
        "models": model_info, "notes": notes, **analysis["results"],
        "timing_s": {"runs": stats["seconds"], "runs_computed": stats["computed"], "runs_skipped": stats["skipped"]},
    }
    write_report(exp_dir, s, results, analysis)
    results["timing_s"]["total"] = time.perf_counter() - t_start
    xe._atomic_text(exp_dir / "results.json", json.dumps(results, indent=2))
    return results


@dataclass
class Context:
    s: StressSettings
    conds: list
    specs: dict  # (trial, condition, tracker, seed) -> RunSpec
    mets: dict  # same keys -> xe.run_metrics (errors and mirror errors of frames 1..)
    data: dict  # (trial, condition, injection seed) -> (dataset path, sha)
    frames: dict

    def errors(self, trial, cond, tracker, seed) -> np.ndarray:
        """Errors (mm) of frames 1.. of one run (index i = frame i + 1)."""
        return self.mets[(trial, cond, tracker, seed)]["errors"]

    def record(self, trial, cond: Condition, seed: int = 0) -> dict:
        """The last injection record of a condition's dataset."""
        from tools.dataset import open_dataset

        path = self.data[(trial, cond.name, seed if cond.seeded else 0)][0]
        return open_dataset(path).metadata["injections"][-1]


def _pct(v) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"


def _mm(v) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.1f}"


# --- Experiment B: ambiguity ------------------------------------------------------------------------------
def analyse_ambiguity(ctx: Context) -> dict:
    s = ctx.s
    amb = ctx.conds[1]
    chosen = {t: [f for f in ctx.record(t, amb)["chosen_frames"] if f >= 1] for t in s.trials}
    ious = {t: np.array(ctx.record(t, amb)["iou"]) for t in s.trials}
    kept = {t: [len(ctx.record(t, amb)["kept_views"][str(f)]) for f in chosen[t]] for t in s.trials}
    rows = []
    for tracker in s.trackers:
        for trial in list(s.trials) + ["all"]:
            trials = s.trials if trial == "all" else (trial,)
            views = [k for t in trials for k in kept[t]]
            cell = {"tracker": tracker, "trial": trial, "frames": 0,
                    "views_kept": float(np.mean(views)) if views else None}
            for cond, tag in ((amb.name, ""), ("clean", "clean_")):
                right, err, n, worst = 0, [], 0, []
                for t in trials:
                    idx = np.array(chosen[t], int) - 1
                    for seed in s.seeds:
                        if not len(idx):
                            continue
                        m = ctx.mets[(t, cond, tracker, seed)]
                        e, mir = m["errors"][idx], m["mirror"][idx]
                        right += int((e < mir).sum())
                        n += len(idx)
                        err.append(e)
                        worst.append(float(e.max()))
                cell["frames"] = n
                cell[f"{tag}right_way"] = right / n if n else None
                cell[f"{tag}mean_mm"] = float(np.concatenate(err).mean()) if err else None
                cell[f"{tag}max_mm"] = max(worst) if worst else None
            rows.append(cell)
    g = next(r for r in rows if r["tracker"] == "gidrmbo" and r["trial"] == "all") if "gidrmbo" in s.trackers else None
    targets = []
    if g is not None and g["right_way"] is not None:
        targets.append(f"GIDRMBO puts the legs the right way round on {_pct(g['right_way'])} of the {g['frames']} "
                       f"ambiguous frame-runs (target >= {100 * TARGET_RIGHT_WAY:.0f} %): "
                       f"{'met' if g['right_way'] >= TARGET_RIGHT_WAY else 'NOT met'}")
    iou_all = np.concatenate([ious[t][1:].ravel() for t in s.trials])
    summary = {"ambiguous_frames": {t: chosen[t] for t in s.trials},
               "mirror_iou": {"mean": float(iou_all.mean()), "p10": float(np.percentile(iou_all, 10)),
                              "p50": float(np.median(iou_all)), "p90": float(np.percentile(iou_all, 90)),
                              "max": float(iou_all.max())}}
    head = ["tracker", "trial", "frame-runs", "views kept (mean)", "right way round", "mean mm", "max mm",
            "clean: right way round", "clean: mean mm"]
    body = [[r["tracker"], r["trial"], str(r["frames"]), "-" if r["views_kept"] is None else f"{r['views_kept']:.2f}",
             _pct(r["right_way"]), _mm(r["mean_mm"]), _mm(r["max_mm"]), _pct(r["clean_right_way"]),
             _mm(r["clean_mean_mm"])] for r in rows]
    tables = [("ambiguous frames: only the views whose mirror IoU is >= "
               f"{s.min_iou:g} are kept ({', '.join(f'{t}: {len(chosen[t])}' for t in s.trials)} frames); 'clean' = "
               "the same frames with every view", xe._fmt_table(head, body))]
    figures = [("ambiguity_overlays.png", ambiguity_overlays(ctx, amb, chosen))]
    figures.append(("ambiguity_curves.png", plot_curves(ctx, [amb.name, "clean"], "ambiguity_curves.png",
                                                        shade={t: chosen[t] for t in s.trials})))
    return {"results": {"rows": rows, "targets": targets, "summary": summary}, "tables": tables,
            "figures": figures, "targets": targets}


def ambiguity_overlays(ctx: Context, amb: Condition, chosen: dict, n_frames: int = 3, width: int = 160) -> str:
    """The paper's overlay (grey = both, red = observed only, blue = model only) of a few ambiguous frames,
    one row per tracker and frame (first trial with ambiguous frames, first seed). Returns the caption."""
    from tools.experiments import read_run
    from tools.report import overlay_rows

    s = ctx.s
    trial = next((t for t in s.trials if chosen[t]), None)
    if trial is None:
        return "no ambiguous frame"
    picks = [chosen[trial][i] for i in np.unique(np.linspace(0, len(chosen[trial]) - 1, n_frames).round().astype(int))]
    rows, labels = [], []
    seed = s.seeds[0]
    for tracker in s.trackers:
        run = read_run(ctx.specs[(trial, amb.name, tracker, seed)].path)
        m = ctx.mets[(trial, amb.name, tracker, seed)]
        for f, row in zip(picks, overlay_rows(run, picks, width)):
            e, mir = m["errors"][f - 1], m["mirror"][f - 1]
            rows.append(row)
            labels.append(f"{tracker}, {trial} frame {f}: {e:.0f} mm to the truth, {mir:.0f} mm to the mirror: "
                          f"{'right way round' if e < mir else 'SWAPPED'}")
    xe.save_labelled_rows(rows, labels, Path(s.out) / s.experiment / "ambiguity_overlays.png")
    return (f"{trial}, seed {seed}: ambiguous frames {', '.join(map(str, picks))} as each tracker saw them (dropped "
            f"views are empty); grey = observed and model, red = observed only, blue = model only")


# --- Experiment C: occlusion ------------------------------------------------------------------------------
def recovery(errors: np.ndarray, first_after: int, reference: float, factor: float = RECOVERY_FACTOR):
    """Frames after a gap until the error (mm, ``errors[i]`` of frame i + 1) is within ``factor`` x
    ``reference``: 1 when the first frame after the gap (``first_after``) already is; None if never."""
    tail = errors[first_after - 1:]
    ok = np.nonzero(tail <= factor * reference)[0]
    return int(ok[0]) + 1 if len(ok) else None


def analyse_occlusion(ctx: Context) -> dict:
    s = ctx.s
    black = ctx.conds[1]
    occs = ctx.conds[2:]
    g0, g1 = s.gap_start, s.gap_start + s.gap
    rows, occ_rows = [], []
    for tracker in s.trackers:
        for trial in list(s.trials) + ["all"]:
            trials = s.trials if trial == "all" else (trial,)
            after, rec, clean_m, gap_m = [], [], [], []
            for t in trials:
                for seed in s.seeds:
                    ref = float(ctx.errors(t, "clean", tracker, seed).mean())
                    e = ctx.errors(t, black.name, tracker, seed)
                    after.append(float(e[g1 - 1]))
                    rec.append(recovery(e, g1, ref))
                    clean_m.append(ref)
                    gap_m.append(float(e[g0 - 1:g1 - 1].mean()))
            got = [r for r in rec if r is not None]
            rows.append({"tracker": tracker, "trial": trial, "runs": len(rec), "clean_mean_mm": float(np.mean(clean_m)),
                         "gap_mean_mm": float(np.mean(gap_m)), "after_mean_mm": float(np.mean(after)),
                         "after_max_mm": float(np.max(after)),
                         "recovery_median": float(np.median(got)) if len(got) == len(rec) else None,
                         "recovery_max": max(got) if len(got) == len(rec) else None,
                         "never_recovered": len(rec) - len(got),
                         "within_3": sum(1 for r in got if r <= TARGET_RECOVERY_FRAMES) / len(rec)})
        for cond in occs:
            for trial in list(s.trials) + ["all"]:
                trials = s.trials if trial == "all" else (trial,)
                o = [float(ctx.errors(t, cond.name, tracker, seed).mean()) for t in trials for seed in s.seeds]
                c = [float(ctx.errors(t, "clean", tracker, seed).mean()) for t in trials for seed in s.seeds]
                fr = [ctx.record(t, cond)["mean_occluded_fraction"] for t in trials]
                cams = cond.steps[0][1]["camera"].split(",")
                incs = [a / b - 1 for a, b in zip(o, c)]
                occ_rows.append({"tracker": tracker, "condition": cond.name, "cover": cond.x, "cameras": cams,
                                 "trial": trial, "occluded_fraction": {k: float(np.mean([f[k] for f in fr]))
                                                                       for k in fr[0]},
                                 "clean_mean_mm": float(np.mean(c)), "mean_mm": float(np.mean(o)),
                                 "increase": float(np.mean(o) / np.mean(c) - 1), "worst_increase": float(max(incs))})
    targets = []
    if "gidrmbo" in s.trackers:
        g = next(r for r in rows if r["tracker"] == "gidrmbo" and r["trial"] == "all")
        ok = g["never_recovered"] == 0 and g["recovery_max"] is not None and g["recovery_max"] <= TARGET_RECOVERY_FRAMES
        targets.append(f"after a {s.gap}-frame blackout GIDRMBO is back within {RECOVERY_FACTOR:g}x its unoccluded "
                       f"error in {_frames(g['recovery_median'])} (median), {_frames(g['recovery_max'])} at worst, "
                       f"{g['never_recovered']} of {g['runs']} runs never (target <= {TARGET_RECOVERY_FRAMES} frames): "
                       f"{'met' if ok else 'NOT met'}")
        c25 = [r for r in occ_rows if r["tracker"] == "gidrmbo" and r["trial"] == "all" and r["cameras"] == ["C1"]
               and abs(r["cover"] - 0.25) < 1e-9]
        if c25:
            r = c25[0]
            targets.append(f"a 25 % occluder in one camera raises GIDRMBO's mean error by {100 * r['increase']:.1f} % "
                           f"({r['clean_mean_mm']:.1f} -> {r['mean_mm']:.1f} mm; worst trial and seed "
                           f"{100 * r['worst_increase']:.1f} %) (target < {100 * TARGET_OCCLUDER_INCREASE:.0f} %): "
                           f"{'met' if r['increase'] < TARGET_OCCLUDER_INCREASE else 'NOT met'}")
    head = ["tracker", "trial", "runs", "unoccluded mm", "during gap mm", "first after gap mm (mean / max)",
            "frames to recover (median / max)", "never", f"back in <= {TARGET_RECOVERY_FRAMES}"]
    body = [[r["tracker"], r["trial"], str(r["runs"]), _mm(r["clean_mean_mm"]), _mm(r["gap_mean_mm"]),
             f"{_mm(r['after_mean_mm'])} / {_mm(r['after_max_mm'])}",
             f"{_frames(r['recovery_median'], bare=True)} / {_frames(r['recovery_max'], bare=True)}",
             str(r["never_recovered"]), _pct(r["within_3"])] for r in rows]
    head2 = ["tracker", "occluder", "trial", "occluded fraction", "unoccluded mm", "occluded mm", "increase",
             "worst run"]
    body2 = [[r["tracker"], r["condition"], r["trial"],
              ", ".join(f"{k} {v:.2f}" for k, v in r["occluded_fraction"].items()),
              _mm(r["clean_mean_mm"]), _mm(r["mean_mm"]), _pct(r["increase"]), _pct(r["worst_increase"])]
             for r in occ_rows if r["trial"] == "all"]
    body3 = [[r["tracker"], r["condition"], r["trial"],
              ", ".join(f"{k} {v:.2f}" for k, v in r["occluded_fraction"].items()),
              _mm(r["clean_mean_mm"]), _mm(r["mean_mm"]), _pct(r["increase"]), _pct(r["worst_increase"])]
             for r in occ_rows if r["trial"] != "all"]
    tables = [(f"blackout: every camera sees nothing in frames {g0}:{g1}; recovery = frames after the gap until the "
               f"error is within {RECOVERY_FACTOR:g}x the same run's unoccluded mean (1 = the first frame after)",
               xe._fmt_table(head, body)),
              ("3-D occluders (a person-sized blob walking with the body between the camera(s) and it), pooled over "
               "trials and seeds", xe._fmt_table(head2, body2)),
              ("3-D occluders per trial", xe._fmt_table(head2, body3))]
    figures = [("blackout_curves.png", plot_curves(ctx, [black.name, "clean"], "blackout_curves.png",
                                                   shade={t: list(range(g0, g1)) for t in s.trials})),
               ("occluders.png", plot_occluders(ctx, occ_rows, "occluders.png"))]
    return {"results": {"blackout_rows": rows, "occluder_rows": occ_rows, "targets": targets}, "tables": tables,
            "figures": figures, "targets": targets}


def _frames(v, bare: bool = False) -> str:
    if v is None:
        return "never" if bare else "never (some runs)"
    return f"{v:g}" if bare else f"{v:g} frame{'s' if v != 1 else ''}"


# --- robustness -------------------------------------------------------------------------------------------
def analyse_robustness(ctx: Context) -> dict:
    s = ctx.s
    rows = []
    for cond in ctx.conds:
        for tracker in s.trackers:
            per = [float(ctx.errors(t, cond.name, tracker, seed).mean()) for t in s.trials for seed in s.seeds]
            allv = np.concatenate([ctx.errors(t, cond.name, tracker, seed) for t in s.trials for seed in s.seeds])
            rows.append({"group": cond.group, "x": cond.x, "condition": cond.name, "tracker": tracker,
                         "mean_mm": float(allv.mean()), "worst_run_mm": float(max(per)), "max_mm": float(allv.max()),
                         "frames_over_150": int((allv > xe.BAD_MM).sum()), "frames": int(allv.size)})
    occ = [c for c in ctx.conds if c.group == "occluded"]
    achieved = {c.name: float(np.mean([ctx.record(t, c)["mean_occluded_fraction"]["C1"] for t in s.trials]))
                for c in occ}
    head = ["stress", "strength"] + list(s.trackers)
    body = []
    groups = [g for g in s.strengths]
    clean = {r["tracker"]: r for r in rows if r["group"] == "clean"}
    body.append(["none", "0"] + [f"{clean[t]['mean_mm']:.1f} / {clean[t]['worst_run_mm']:.1f}" for t in s.trackers])
    for g in groups:
        for x in s.strengths[g]:
            sel = {r["tracker"]: r for r in rows if r["group"] == g and abs(r["x"] - x) < 1e-12}
            label = f"{x:g}" + (f" (achieved {achieved[sel[s.trackers[0]]['condition']]:.2f})" if g == "occluded" else "")
            body.append([g, label] + [f"{sel[t]['mean_mm']:.1f} / {sel[t]['worst_run_mm']:.1f}" for t in s.trackers])
    tables = [("mean error / worst run's mean (mm) over trials and seeds; strengths: " + "; ".join(
        f"{g}: {X_LABELS[g]}" for g in groups), xe._fmt_table(head, body))]
    figures = [("robustness.png", plot_robustness(ctx, rows, "robustness.png"))]
    return {"results": {"rows": rows, "achieved_occluded_fraction": achieved, "targets": []}, "tables": tables,
            "figures": figures, "targets": []}


# --- figures ----------------------------------------------------------------------------------------------
def plot_curves(ctx: Context, conds: list[str], name: str, shade: dict) -> str:
    """Per-frame error of every tracker (mean over seeds) on each trial: solid under the stress, thin dashed
    on the clean data; the frames of ``shade[trial]`` shaded. Returns the caption."""
    plt = xe._plt()
    s = ctx.s
    fig, axes = plt.subplots(len(s.trials), 1, figsize=(8, 2.8 * len(s.trials)), dpi=110, squeeze=False)
    for ax, trial in zip(axes[:, 0], s.trials):
        for f in shade.get(trial, []):
            ax.axvspan(f - 0.5, f + 0.5, color="0.85", lw=0)
        for tracker in s.trackers:
            for cond, ls, lw in ((conds[0], "-", 1.4), (conds[1], "--", 0.7)):
                E = np.array([ctx.errors(trial, cond, tracker, seed) for seed in s.seeds])
                x = np.arange(1, E.shape[1] + 1)
                ax.plot(x, E.mean(axis=0), ls=ls, lw=lw, color=xe.COLOURS.get(tracker),
                        label=f"{tracker}" + ("" if cond == conds[0] else " (clean)"))
        ax.axhline(xe.BAD_MM, color="k", lw=0.6, ls=":")
        ax.set_yscale("log")
        ax.set_title(f"{trial}: {conds[0]} (solid) and clean (dashed); shaded: the stressed frames", fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("error (mm, log)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=4)
    fig.tight_layout()
    xe._save(fig, Path(s.out) / s.experiment / name)
    plt.close(fig)
    return f"per-frame error, mean over seeds {', '.join(map(str, s.seeds))}: {conds[0]} against clean"


def plot_occluders(ctx: Context, occ_rows: list[dict], name: str) -> str:
    plt = xe._plt()
    s = ctx.s
    conds = list(dict.fromkeys(r["condition"] for r in occ_rows))
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(conds)), 3.6), dpi=110)
    w = 0.8 / len(s.trackers)
    for i, tracker in enumerate(s.trackers):
        v = [next(r["increase"] for r in occ_rows if r["tracker"] == tracker and r["condition"] == c
                  and r["trial"] == "all") * 100 for c in conds]
        ax.bar(np.arange(len(conds)) + (i - (len(s.trackers) - 1) / 2) * w, v, w * 0.9, color=xe.COLOURS.get(tracker),
               label=tracker)
    ax.axhline(100 * TARGET_OCCLUDER_INCREASE, color="k", lw=0.6, ls=":")
    ax.set_xticks(np.arange(len(conds)), conds, fontsize=8)
    ax.set_ylabel("mean error increase over unoccluded (%)")
    ax.set_title("3-D occluders: blob covering N % of the body in the named camera(s)", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    xe._save(fig, Path(s.out) / s.experiment / name)
    plt.close(fig)
    return "increase of the mean error over the unoccluded one, every trial and seed pooled (dotted: the 20 % target)"


def plot_robustness(ctx: Context, rows: list[dict], name: str) -> str:
    plt = xe._plt()
    s = ctx.s
    groups = list(s.strengths)
    cols = min(3, len(groups))
    nrow = (len(groups) + cols - 1) // cols
    fig, axes = plt.subplots(nrow, cols, figsize=(4.2 * cols, 3.2 * nrow), dpi=110, squeeze=False)
    clean = {r["tracker"]: r["mean_mm"] for r in rows if r["group"] == "clean"}
    for ax, g in zip(axes.flat, groups):
        for tracker in s.trackers:
            sel = sorted((r for r in rows if r["group"] == g and r["tracker"] == tracker), key=lambda r: r["x"])
            ax.plot([0] + [r["x"] for r in sel], [clean[tracker]] + [r["mean_mm"] for r in sel], marker="o", ms=3,
                    color=xe.COLOURS.get(tracker), label=tracker)
        ax.set_xlabel(X_LABELS[g], fontsize=8)
        ax.set_ylabel("mean error (mm)", fontsize=8)
        ax.set_ylim(bottom=0)
        ax.set_title(g, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(groups):]:
        ax.axis("off")
    fig.tight_layout()
    xe._save(fig, Path(s.out) / s.experiment / name)
    plt.close(fig)
    return "mean error against strength, every trial and seed pooled (strength 0: the clean data)"


# --- report -----------------------------------------------------------------------------------------------
TITLES = {"ambiguity": "Experiment B (Fig. 6): left/right ambiguity", "occlusion": "Experiment C (Fig. 7): occlusion",
          "robustness": "Robustness: segmentation noise, calibration error, occluded fraction"}


def write_report(exp_dir: Path, s: StressSettings, results: dict, analysis: dict) -> None:
    st = results["settings"]
    intro = (f"{TITLES[s.experiment]} on {', '.join(s.trials)} (truth S1, scored with the coarse S1), trackers "
             f"{', '.join(s.trackers)} at {st['equal_budget']} objective evaluations per frame each, seeds "
             f"{', '.join(map(str, s.seeds))}; up to {s.frames} tracked frames after frame 0 (from the truth) at "
             f"{s.fps:g} fps; humaneva3 rig at {s.data_resolution[0]}x{s.data_resolution[1]}, scored at "
             f"{s.resolution[0]}x{s.resolution[1]}. Errors: mean 15-marker distance (mm).")
    md = f"# {TITLES[s.experiment]}\n\n{intro}\n\n"
    if analysis["targets"]:
        md += "## targets\n\n" + "".join(f"- {t}\n" for t in analysis["targets"]) + "\n"
    for caption, (tmd, _) in analysis["tables"]:
        md += f"## {caption}\n\n{tmd}\n"
    xe._atomic_text(exp_dir / "table.md", md)
    notes = "".join(f"- {n}\n" for n in results["notes"])
    report = (md + (f"\n## notes\n\n{notes}" if notes else "") + "\n## figures\n\n"
              + "".join(f"![{c}]({i})\n\n*{c}*\n\n" for i, c in analysis["figures"]))
    xe._atomic_text(exp_dir / "report.md", report)
    esc = html.escape
    page = ("<!doctype html><meta charset='utf-8'><title>gidrmbo experiment " + esc(s.experiment) + "</title>"
            "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}td,th{padding:3px 8px;"
            "border-bottom:1px solid #ccc;text-align:right}th{background:#eee}table{border-collapse:collapse;"
            "margin-bottom:1.5em;font-size:0.9em}</style>"
            f"<h1>{esc(TITLES[s.experiment])}</h1><p>{esc(intro)}</p>"
            + ("<h2>targets</h2><ul>" + "".join(f"<li>{esc(t)}</li>" for t in analysis["targets"]) + "</ul>"
               if analysis["targets"] else "")
            + "".join(f"<h2>{esc(c)}</h2>{th}" for c, (_, th) in analysis["tables"])
            + (f"<h2>notes</h2><ul>{''.join(f'<li>{esc(n)}</li>' for n in results['notes'])}</ul>" if notes else "")
            + "".join(f"<h3>{esc(c)}</h3><p><img src='{i}' style='max-width:100%'></p>" for i, c in analysis["figures"]))
    xe._atomic_text(exp_dir / "report.html", page)


def table_json(results: dict) -> dict:
    """What ``--json`` prints: the targets and the experiment's rows."""
    keep = {k: v for k, v in results.items() if k.endswith("rows") or k in ("targets", "summary",
                                                                          "achieved_occluded_fraction")}
    return keep


__all__ = ["StressSettings", "Condition", "conditions", "run_stress", "resolve", "recovery", "ensure_injected",
           "table_json", "EXPERIMENTS"]
