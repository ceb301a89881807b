"""Side-by-side benchmarks. ``bench_scorer``: hypotheses per second of every scorer backend;
``bench_tracker``: frames per second of every tracker at one budget.

One hypothesis = one 40-dim pose scored in every view (3 views of the humaneva3 rig). The
hypotheses are a tracker's (:func:`render.backends.auto.workload`): Gaussian perturbations (root
100 mm, joints 0.2 rad) of a pose whose own rendering is the observation. All backends score the same hypotheses in one run; their counts are
compared, and the rates are reported with their ratio to ``reference`` (pyrender, one render per
hypothesis per view). Rates are wall-clock, the best of 5 repeats of at least ``min_time / 2`` s
(reference: best of 3 passes), so other load on the machine disturbs them as little as possible.
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np

from render import backends as _backends

# what `bench scorer` can measure: every registered backend, and two variants of gl
VARIANTS: dict[str, tuple[str, dict]] = {
    **{name: (name, {}) for name in _backends.NAMES},
    "gl_hostfk": ("gl", {"device_fk": False}),  # forward kinematics on the host, matrices uploaded
    "gl_single": ("gl", {"max_batch": 1}),  # one hypothesis per draw
}
MAIN_BACKENDS = ("cpu", "gl", "gl_hostfk", "gl_single", "reference")
SWEEP_BACKENDS = ("cpu", "gl", "gl_hostfk")
SWEEP_BATCHES = (1, 16, 64, 256, 1024, 4096, 16384, 65536)
SWEEP_RESOLUTIONS = ((64, 48), (128, 96), (160, 120), (240, 180), (320, 240))
MAX_CALL_S = 3.0  # a sweep stops before a batch predicted to take longer than this per call


def _rate(fn, n: int, min_time: float, repeats: int = 5) -> float:
    """Best hypotheses/s of fn() (which scores n hypotheses) over repeats lasting >= min_time s each.

    Best-of rather than the mean: on a shared machine the other processes only ever slow a repeat down.
    """
    rates = []
    for _ in range(repeats):
        calls, t0 = 0, time.perf_counter()
        while True:
            fn()
            calls += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        rates.append(calls * n / dt)
    return float(np.max(rates))


def _make(body, cams, res, variant, ctx=None):
    from render.scorer import Scorer

    backend, options = VARIANTS[variant]
    if backend == "gl" and ctx is not None:
        options = {**options, "ctx": ctx}
    return Scorer(body, cams, res, backend=backend, **options)


def device_info(ctx) -> dict:
    """The GL device: renderer, vendor, version strings, and whether it rasterises in software."""
    from render.context import is_software_renderer

    return {"renderer": str(ctx.info.get("GL_RENDERER", "")), "vendor": str(ctx.info.get("GL_VENDOR", "")),
            "version": str(ctx.info.get("GL_VERSION", "")), "software": bool(is_software_renderer(ctx))}


def bench_scorer(backends=MAIN_BACKENDS, subject: str = "S1", coarse: bool = True, resolution=(160, 120),
                 batch: int = 1024, min_time: float = 0.5, sweep: bool = True, reference_n: int = 24,
                 sweep_batches=SWEEP_BATCHES, max_call_s: float = MAX_CALL_S, progress: bool = True,
                 seed: int = 0) -> dict:
    """Measure the scorer backends (``VARIANTS``) side by side; returns a JSON-ready dict.

    Keys: ``hyp_per_s`` (per backend), ``ratio_vs_reference``, ``triangles``, ``vertices``, ``views``,
    ``resolution``, ``batch``, ``agreement`` (max |count difference| / silhouette area vs ``gl``),
    ``sweep_batch`` (``SWEEP_BACKENDS`` by hypotheses per call; a backend's sweep stops before a
    batch predicted to take over ``max_call_s`` per call, noted in ``sweep_cut``),
    ``sweep_resolution``, ``stages`` (gl variants: seconds per stage of one chunk, the device
    drained between stages, and their shares), ``device`` (GL renderer, vendor, version),
    ``renderer``, ``skipped``. Backends that cannot run here (no pyrender, no GL 4.5) are listed in
    ``skipped`` with why.
    """
    from tqdm import tqdm

    from render.backends.auto import workload
    from render.context import create_context

    unknown = [b for b in backends if b not in VARIANTS]
    if unknown:
        raise ValueError(f"backends: unknown backend {unknown[0]!r}; expected some of {', '.join(VARIANTS)}")
    res = tuple(resolution)
    n_max = max([batch, *(sweep_batches if sweep else ())])
    body, cams, truth, Y = workload(n_max, seed, subject=subject, coarse=coarse)
    out: dict = {"subject": subject, "coarse": coarse, "triangles": int(body.n_triangles),
                 "vertices": int(len(body.vertices)), "views": len(cams), "resolution": list(res), "batch": batch,
                 "hyp_per_s": {}, "ratio_vs_reference": {}, "agreement": {}, "sweep_batch": {}, "sweep_cut": {},
                 "sweep_resolution": {}, "stages": {}, "skipped": {}, "cpu_count": os.cpu_count(),
                 "machine": platform.processor() or platform.machine()}
    try:
        ctx = create_context()
        out["device"] = device_info(ctx)
        out["renderer"] = out["device"]["renderer"]
    except RuntimeError as exc:
        ctx = None
        out["device"] = out["renderer"] = None
        for b, (backend, _) in VARIANTS.items():
            if backend == "gl":
                out["skipped"][b] = str(exc)
    jobs = [("main", b, res, batch) for b in backends]
    if sweep:
        for b in SWEEP_BACKENDS:
            if b in backends:
                jobs += [("batch", b, res, m) for m in sweep_batches]
                jobs += [("resolution", b, r, batch) for r in SWEEP_RESOLUTIONS]
    observed: dict = {}
    counts: dict = {}
    scorers: dict = {}
    bar = tqdm(jobs, desc="bench scorer", unit="run", disable=not progress, leave=False)
    try:
        for kind, b, r, m in bar:
            if b in out["skipped"]:
                continue
            bar.set_postfix_str(f"{b} {r[0]}x{r[1]} n={m}")
            if kind == "batch":
                done = out["sweep_batch"].get(b, {})
                if b in out["sweep_cut"]:
                    continue
                if done and m / list(done.values())[-1] > max_call_s:
                    out["sweep_cut"][b] = m
                    continue
            key = (b, r)
            if key not in scorers:
                try:
                    scorers[key] = _make(body, cams, r, b, ctx)
                except (RuntimeError, ImportError) as exc:
                    out["skipped"][b] = str(exc).splitlines()[0]
                    continue
            s = scorers[key]
            if r not in observed:
                observed[r] = s.silhouettes(truth)[0]
            s.observe(observed[r])
            n = min(m, reference_n) if b == "reference" else m
            Yn = Y[:n]
            s.counts(Yn)  # warm-up: JIT or cache load, thread pool, shader compile, worker start
            if kind == "main":
                counts[b] = s.counts(Yn)
                if b == "reference":  # slow: three single passes over reference_n hypotheses
                    rate = _rate(lambda: s.counts(Yn), n, 0.0, 3)
                else:
                    rate = _rate(lambda: s.counts(Yn), n, min_time / 2)
                out["hyp_per_s"][b] = rate
                if hasattr(s.backend, "profile"):
                    out["stages"][b] = _stages(s.backend, Yn)
            elif kind == "batch":
                out["sweep_batch"].setdefault(b, {})[str(m)] = _rate(lambda: s.counts(Yn), n, min_time / 2)
            else:
                out["sweep_resolution"].setdefault(b, {})[f"{r[0]}x{r[1]}"] = _rate(lambda: s.counts(Yn), n,
                                                                                    min_time / 2)
            if kind != "main" and r != res:
                scorers.pop(key).release()
    finally:
        for s in scorers.values():
            s.release()
        if ctx is not None:
            ctx.release()
    ref = out["hyp_per_s"].get("reference")
    for b, rate in out["hyp_per_s"].items():
        out["ratio_vs_reference"][b] = rate / ref if ref else None
    if "gl" in counts:
        base = counts["gl"]
        for b, c in counts.items():
            k = len(c)
            area = np.maximum(base[:k, :, 1] + base[:k, :, 2], 1)
            out["agreement"][b] = float((np.abs(c - base[:k])[..., 1:].sum(-1) / area).max())
    return out


def _stages(backend, Y, repeats: int = 3) -> dict:
    """Seconds per stage of one chunk (best of ``repeats``; the device drained between stages) and shares."""
    runs = [backend.profile(Y) for _ in range(repeats)]
    best = {k: min(r[k] for r in runs) for k in runs[0] if k != "hypotheses"}
    total = sum(best.values())
    return {"hypotheses": runs[0]["hypotheses"], "seconds": best,
            "share": {k: v / total for k, v in best.items()} if total > 0 else {}}


def format_scorer(res: dict) -> str:
    """A plain-text table of a ``bench_scorer`` result."""
    w, h = res["resolution"]
    dev = res.get("device") or {}
    lines = [f"scorer benchmark: {res['subject']}{' coarse' if res['coarse'] else ''} body, "
             f"{res['triangles']} triangles, {res['views']} views of {w}x{h}, batch {res['batch']}; "
             f"{res['cpu_count']} CPUs ({res['machine']})",
             f"device: {dev.get('renderer') or 'no GL'}" + (f" ({dev['vendor']}, {dev['version']}"
                                                             f"{', software' if dev['software'] else ''})" if dev else ""),
             f"{'backend':<12}{'hyp/s':>12}{'x reference':>14}{'max diff vs gl':>17}"]
    for b, rate in res["hyp_per_s"].items():
        ratio = res["ratio_vs_reference"].get(b)
        agree = res["agreement"].get(b)
        lines.append(f"{b:<12}{rate:>12,.0f}{(f'{ratio:,.1f}x' if ratio else '-'):>14}"
                     f"{(f'{100 * agree:.2f}%' if agree is not None else '-'):>17}")
    for title, key in (("batch size", "sweep_batch"), ("resolution", "sweep_resolution")):
        if res[key]:
            cols = list(dict.fromkeys(c for row in res[key].values() for c in row))
            lines.append(f"hyp/s by {title}:")
            lines.append(f"{'':<12}" + "".join(f"{c:>11}" for c in cols))
            for b, row in res[key].items():
                lines.append(f"{b:<12}" + "".join(f"{row[c]:>11,.0f}" if c in row else f"{'-':>11}" for c in cols))
    peaks = [(b, max(row, key=row.get)) for b, row in res["sweep_batch"].items() if row]
    if peaks:
        lines.append("peak: " + ", ".join(f"{b} {res['sweep_batch'][b][m]:,.0f} hyp/s at batch {int(m):,}"
                                          for b, m in peaks))
    for b, m in res.get("sweep_cut", {}).items():
        lines.append(f"{b}: batch sweep stopped before {m:,} (predicted over {MAX_CALL_S:g} s per call)")
    for b, st in res.get("stages", {}).items():
        parts = ", ".join(f"{k} {100 * v:.1f}%" for k, v in st["share"].items())
        total = sum(st["seconds"].values())
        lines.append(f"{b} time per chunk of {st['hypotheses']:,} ({1e3 * total:.2f} ms, device drained "
                     f"between stages): {parts}")
    for b, why in res["skipped"].items():
        lines.append(f"skipped {b}: {why}")
    return "\n".join(lines)


# --- trackers ------------------------------------------------------------------------------------------
# what `bench tracker` compares: (label, tracker name, wrapped in the re-start logic)
TRACKER_VARIANTS = (("gidrmbo", "gidrmbo", True), ("gidrmbo --no-restart", "gidrmbo", False),
                    ("pf", "pf", False), ("apf", "apf", False), ("gpf", "gpf", False))


def _demo_inputs(workdir, fps: float, frames: int, seed: int):
    """The demo's inputs in ``workdir``: walk-loop seen by humaneva3 at 640x480, and a GIDRM trained on
    another lap (the defaults of `gidrmbo train`)."""
    from pathlib import Path

    from tools.generation import generate_dataset
    from tools.training import train_model
    from scenes.presets import make_scene

    d = Path(workdir) / "dataset"
    generate_dataset(d, scene="walk-loop", frames=frames, fps=fps, seed=seed + 1, progress=False)
    model = train_model(make_scene("walk-loop", fps=fps, seed=seed), fps=fps, seed=0)
    return d, model


def _tracking_inputs(tmp, dataset, model, frames: int, seed: int):
    """(dataset path, dataset held in memory, GIDRM, stop frame, coarse body) for the tracker benchmarks:
    the user's dataset and model, or the demo's built in ``tmp``."""
    from estimator.gidrm import GIDRM
    from scenes.body import get_body
    from tools.dataset import open_dataset

    if dataset is None:
        dataset, built = _demo_inputs(tmp, 30.0, frames + 1, seed)
        model = built if model is None else model
    if model is None:
        raise ValueError("--model: a dataset of your own needs its GIDRM model (gidrmbo train)")
    model = GIDRM.load(model) if not isinstance(model, GIDRM) else model
    ds = open_dataset(dataset).load()
    stop = min(ds.n_frames, frames + 1)
    if stop < 3:
        raise ValueError(f"--frames: expected at least 2 tracked frames, the dataset has {ds.n_frames}")
    return dataset, ds, model, stop, get_body(ds.subject, coarse=True)


def bench_tracker(dataset=None, model=None, frames: int = 50, repeats: int = 3, backend: str = "cpu",
                  resolution=(160, 120), seed: int = 0, progress: bool = True) -> dict:
    """Frames per second of every tracker (:data:`TRACKER_VARIANTS`) at GIDRMBO's budget, side by side on
    one dataset held in memory (reading excluded), the scorer shared. ``dataset``/``model`` default to the
    demo's (walk-loop, rendered and trained in a temporary folder). The repeats go round the trackers in
    turn, so a change of the machine's load hits them alike; the best repeat counts."""
    import tempfile

    from tqdm.auto import tqdm

    from estimator.initialise import SelfStartingTracker
    from estimator.trackers import make_tracker
    from render.scorer import Scorer
    from tools.experiments import track

    with tempfile.TemporaryDirectory(prefix="gidrmbo-bench-") as tmp:
        dataset, ds, model, stop, body = _tracking_inputs(tmp, dataset, model, frames, seed)
        best = {label: 0.0 for label, _, _ in TRACKER_VARIANTS}
        facts: dict = {}
        with Scorer(body, ds.cameras, resolution=resolution, backend=backend) as scorer:
            budget = make_tracker("gidrmbo", scorer, model).evaluations_per_frame
            bar = tqdm(total=repeats * len(TRACKER_VARIANTS), desc="bench tracker", unit="run",
                       disable=(not progress) or None)
            for _ in range(repeats):
                for label, name, restart in TRACKER_VARIANTS:
                    trk = make_tracker(name, scorer, model, budget=budget, seed=seed, fps=ds.fps)
                    if restart:
                        trk = SelfStartingTracker(trk, restart=True, seed=seed)
                    r = track(ds, trk, 0, stop, body.skeleton, progress=False)
                    best[label] = max(best[label], (stop - 1) / r["seconds"])
                    facts[label] = {"mean_mm": float(r["errors_mm"][1:].mean()),
                                    "evaluations_per_frame": float(np.mean(r["evaluations"][1:]))}
                    bar.update()
            bar.close()
            backend_name = scorer.backend_name
    ref = best["gidrmbo --no-restart"]
    return {"frames": int(stop - 1), "repeats": int(repeats), "backend": backend_name,
            "resolution": list(resolution), "budget": int(budget), "cpu_count": os.cpu_count(),
            "machine": platform.machine(), "dataset": str(dataset),
            "frames_per_s": best, "ratio_vs_gidrmbo_no_restart": {k: v / ref for k, v in best.items()},
            "hyp_per_s": {k: best[k] * facts[k]["evaluations_per_frame"] for k in best},
            "results": facts}


def format_tracker(res: dict) -> str:
    """A plain-text table of a ``bench_tracker`` result."""
    w, h = res["resolution"]
    lines = [f"tracker benchmark: {res['frames']} frames, {res['backend']} scorer at {w}x{h}, budget "
             f"{res['budget']} evaluations per frame, best of {res['repeats']} repeats; {res['cpu_count']} CPUs "
             f"({res['machine']})",
             f"{'tracker':<22}{'frames/s':>10}{'x no-restart':>14}{'evals/frame':>13}{'hyp/s':>10}{'mean mm':>9}"]
    for k, fps in res["frames_per_s"].items():
        f = res["results"][k]
        lines.append(f"{k:<22}{fps:>10.1f}{res['ratio_vs_gidrmbo_no_restart'][k]:>13.2f}x"
                     f"{f['evaluations_per_frame']:>13.0f}{res['hyp_per_s'][k]:>10,.0f}{f['mean_mm']:>9.1f}")
    return "\n".join(lines)


# --- trackers side by side on one scorer (render.batching) ---------------------------------------------
def bench_side_by_side(dataset=None, model=None, frames: int = 20, members=(4, 16), backends=("cpu", "gl"),
                       resolution=(160, 120), progress: bool = True) -> dict:
    """K GIDRMBO trackers (seeds 0..K-1, re-starts on) tracked one after another against the same K side by
    side on one shared scorer (:mod:`render.batching`: one backend call per round of requests), per backend:
    frames/s of both, their ratio, the mean hypotheses per backend call, and whether every track came out
    the same. ``dataset``/``model`` default to the demo's."""
    import tempfile

    from tqdm.auto import tqdm

    from estimator.initialise import SelfStartingTracker
    from estimator.trackers import GIDRMBOTracker
    from render.batching import run_side_by_side
    from render.scorer import Scorer
    from tools.experiments import track

    rows = []
    with tempfile.TemporaryDirectory(prefix="gidrmbo-bench-") as tmp:
        dataset, ds, model, stop, body = _tracking_inputs(tmp, dataset, model, frames, 0)

        def job(seed):
            return lambda sc: track(ds, SelfStartingTracker(GIDRMBOTracker(model, sc, seed=seed, fps=ds.fps),
                                                            restart=True, seed=seed), 0, stop, body.skeleton,
                                    progress=False)

        bar = tqdm(total=len(backends) * len(members), desc="bench side-by-side", unit="case",
                   disable=(not progress) or None)
        skipped = {}
        for backend in backends:
            try:
                scorer = Scorer(body, ds.cameras, resolution=resolution, backend=backend)
            except (RuntimeError, ImportError, OSError) as exc:  # e.g. no OpenGL 4.5 context here
                skipped[backend] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                bar.update(len(members))
                continue
            with scorer:
                job(10_000)(scorer)  # warm-up (kernels, GL objects)
                for k in members:
                    t0 = time.perf_counter()
                    alone = [job(s)(scorer) for s in range(k)]
                    t_alone = time.perf_counter() - t0
                    t0 = time.perf_counter()
                    together, st = run_side_by_side(scorer, [job(s) for s in range(k)])
                    t_together = time.perf_counter() - t0
                    n = k * (stop - 1)
                    rows.append({"backend": scorer.backend_name, "members": int(k),
                                 "one_after_another_frames_per_s": n / t_alone,
                                 "side_by_side_frames_per_s": n / t_together, "ratio": t_alone / t_together,
                                 "mean_batch": st["mean_batch"], "backend_calls": st["calls"],
                                 "identical": all(np.array_equal(a["estimates"], b["estimates"])
                                                  for a, b in zip(alone, together))})
                    bar.update()
        bar.close()
    return {"frames": int(stop - 1), "resolution": list(resolution), "cpu_count": os.cpu_count(),
            "machine": platform.machine(), "dataset": str(dataset), "rows": rows, "skipped": skipped}


def format_side_by_side(res: dict) -> str:
    """A plain-text table of a ``bench_side_by_side`` result."""
    w, h = res["resolution"]
    lines = [f"GIDRMBO trackers side by side on one scorer: {res['frames']} frames each at {w}x{h}; "
             f"{res['cpu_count']} CPUs ({res['machine']})",
             f"{'backend':<10}{'trackers':>9}{'alone fr/s':>12}{'together fr/s':>15}{'ratio':>8}{'hyp/call':>10}"
             f"{'same tracks':>13}"]
    for r in res["rows"]:
        lines.append(f"{r['backend']:<10}{r['members']:>9}{r['one_after_another_frames_per_s']:>12.1f}"
                     f"{r['side_by_side_frames_per_s']:>15.1f}{r['ratio']:>7.2f}x{r['mean_batch']:>10.0f}"
                     f"{'yes' if r['identical'] else 'NO':>13}")
    lines += [f"{b}: skipped ({why})" for b, why in res.get("skipped", {}).items()]
    return "\n".join(lines)
