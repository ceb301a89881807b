"""Side-by-side benchmarks. ``bench_scorer``: hypotheses per second of every scorer backend.

One hypothesis = one 40-dim pose scored in every view (3 views of the humaneva3 rig). The
hypotheses are a tracker's: Gaussian perturbations (root 100 mm, joints 0.2 rad) of a pose whose own
rendering is the observation. All backends score the same hypotheses in one run; their counts are
compared, and the rates are reported with their ratio to ``reference`` (pyrender, one render per
hypothesis per view). Rates are wall-clock, the best of 5 repeats of at least ``min_time / 2`` s
(reference: best of 3 passes), so other load on the machine disturbs them as little as possible.
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np

MAIN_BACKENDS = ("cpu", "gl", "gl_single", "reference")
SWEEP_BATCHES = (1, 16, 64, 256, 1024)
SWEEP_RESOLUTIONS = ((64, 48), (128, 96), (160, 120), (240, 180), (320, 240))


def tracker_hypotheses(body, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(truth (40,), hypotheses (n, 40)) around a walking-like pose at the centre of the rig."""
    from scenes import layout
    from scenes.skeleton import standing_pose

    y = standing_pose(body.skeleton, x=200.0, y=-150.0, yaw=0.6)
    for name, v in (("l_hip.flexion", 0.35), ("r_hip.flexion", -0.2), ("l_knee.flexion", 0.5),
                    ("l_shoulder.flexion", -0.3), ("r_shoulder.flexion", 0.3), ("r_elbow.flexion", 0.6)):
        y[layout.index(name)] = v
    rng = np.random.default_rng(seed)
    Y = np.tile(y, (n, 1))
    Y[:, 0:3] += rng.normal(0.0, 100.0, (n, 3))
    Y[:, 3:] += rng.normal(0.0, 0.2, (n, 37))
    return y, layout.clip_to_limits(Y)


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


def _make(body, cams, res, backend, ctx=None):
    from render.scorer import Scorer

    if backend == "gl_single":
        return Scorer(body, cams, res, backend="gl", max_batch=1, ctx=ctx)
    if backend == "gl" and ctx is not None:
        return Scorer(body, cams, res, backend="gl", ctx=ctx)
    return Scorer(body, cams, res, backend=backend)


def bench_scorer(backends=MAIN_BACKENDS, subject: str = "S1", coarse: bool = True, resolution=(160, 120),
                 batch: int = 1024, min_time: float = 0.5, sweep: bool = True, reference_n: int = 24,
                 progress: bool = True, seed: int = 0) -> dict:
    """Measure the scorer backends side by side; returns a JSON-ready dict.

    Keys: ``hyp_per_s`` (per backend), ``ratio_vs_reference``, ``triangles``, ``vertices``, ``views``,
    ``resolution``, ``batch``, ``agreement`` (max |count difference| / silhouette area vs ``gl``),
    ``sweep_batch`` and ``sweep_resolution`` (``cpu`` and ``gl``), ``renderer``, ``skipped``.
    Backends that cannot run here (no pyrender, no GL 4.5) are listed in ``skipped`` with why.
    """
    from tqdm import tqdm

    from render.context import create_context, renderer_name
    from scenes.body import get_body
    from scenes.cameras import humaneva3

    body = get_body(subject, coarse=coarse)
    cams = humaneva3()
    truth, Y = tracker_hypotheses(body, batch, seed)
    res = tuple(resolution)
    out: dict = {"subject": subject, "coarse": coarse, "triangles": int(body.n_triangles),
                 "vertices": int(len(body.vertices)), "views": len(cams), "resolution": list(res), "batch": batch,
                 "hyp_per_s": {}, "ratio_vs_reference": {}, "agreement": {}, "sweep_batch": {},
                 "sweep_resolution": {}, "skipped": {}, "cpu_count": os.cpu_count(),
                 "machine": platform.processor() or platform.machine()}
    try:
        ctx = create_context()
        out["renderer"] = renderer_name(ctx)
    except RuntimeError as exc:
        ctx = None
        out["renderer"] = None
        out["skipped"]["gl"] = out["skipped"]["gl_single"] = str(exc)
    jobs = [("main", b, res, batch) for b in backends if b not in out["skipped"]]
    if sweep:
        for b in ("cpu", "gl"):
            if b in backends and b not in out["skipped"]:
                jobs += [("batch", b, res, m) for m in SWEEP_BATCHES]
                jobs += [("resolution", b, r, batch) for r in SWEEP_RESOLUTIONS]
    observed: dict = {}
    counts: dict = {}
    scorers: dict = {}
    bar = tqdm(jobs, desc="bench scorer", unit="run", disable=not progress, leave=False)
    try:
        for kind, b, r, m in bar:
            bar.set_postfix_str(f"{b} {r[0]}x{r[1]} n={m}")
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
            elif kind == "batch":
                out["sweep_batch"].setdefault(b, {})[str(m)] = _rate(lambda: s.counts(Yn), n, min_time / 2)
            else:
                out["sweep_resolution"].setdefault(b, {})[f"{r[0]}x{r[1]}"] = _rate(lambda: s.counts(Yn), n,
                                                                                    min_time / 2)
            if kind != "main" and (b, r) != (b, res):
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


def format_scorer(res: dict) -> str:
    """A plain-text table of a ``bench_scorer`` result."""
    w, h = res["resolution"]
    lines = [f"scorer benchmark: {res['subject']}{' coarse' if res['coarse'] else ''} body, "
             f"{res['triangles']} triangles, {res['views']} views of {w}x{h}, batch {res['batch']}; "
             f"GL: {res.get('renderer') or 'none'}; {res['cpu_count']} CPUs",
             f"{'backend':<12}{'hyp/s':>12}{'x reference':>14}{'max diff vs gl':>17}"]
    for b, rate in res["hyp_per_s"].items():
        ratio = res["ratio_vs_reference"].get(b)
        agree = res["agreement"].get(b)
        lines.append(f"{b:<12}{rate:>12,.0f}{(f'{ratio:,.1f}x' if ratio else '-'):>14}"
                     f"{(f'{100 * agree:.2f}%' if agree is not None else '-'):>17}")
    for title, key in (("batch size", "sweep_batch"), ("resolution", "sweep_resolution")):
        if res[key]:
            cols = list(next(iter(res[key].values())).keys())
            lines.append(f"hyp/s by {title}:")
            lines.append(f"{'':<12}" + "".join(f"{c:>11}" for c in cols))
            for b, row in res[key].items():
                lines.append(f"{b:<12}" + "".join(f"{row.get(c, float('nan')):>11,.0f}" for c in cols))
    for b, why in res["skipped"].items():
        lines.append(f"skipped {b}: {why}")
    return "\n".join(lines)
