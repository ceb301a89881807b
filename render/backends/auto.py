"""``backend="auto"``: the fastest scorer backend on this machine, measured once and cached.

The first time, every registry candidate (``BackendInfo.auto_candidate``) scores the benchmark
workload (:func:`workload`: ``AUTO_BATCH`` tracker-like hypotheses of the coarse S1 body in the 3
humaneva views at 160x120): one warm-up call (JIT / cache load, shader compile), then the best of
``AUTO_REPEATS`` timed calls. The fastest wins. Rates, choice and the machine's fingerprint (host,
CPU, usable cores, numba threads, GL renderer, a hash of the backends' code) go to
``<cache>/scorer_auto.json`` (see :func:`scenes.assets.cache_dir`), written atomically; a later
run with the same fingerprint takes the choice from there without measuring (a few ms). A
candidate that cannot start here (no GL context, GL < 4.5) is recorded with its reason and left out.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from render import backends as _registry

AUTO_BATCH = 256  # hypotheses per timed call: between a tracker's iteration (16-20) and a particle set
AUTO_REPEATS = 3
CACHE_NAME = "scorer_auto.json"
FORMAT = 1


def workload(n: int, seed: int = 0, subject: str = "S1", coarse: bool = True, resolution=(160, 120)):
    """(body, cameras, truth (40,), hypotheses (n, 40)): the benchmark's scoring problem.

    The hypotheses are a tracker's: Gaussian perturbations (root 100 mm, joints 0.2 rad) of a
    walking-like pose at the centre of the humaneva3 rig, clipped to the joint limits; the truth's
    own rendering is the observation.
    """
    from scenes import layout
    from scenes.body import get_body
    from scenes.cameras import humaneva3
    from scenes.skeleton import standing_pose

    body = get_body(subject, coarse=coarse)
    y = standing_pose(body.skeleton, x=200.0, y=-150.0, yaw=0.6)
    for name, v in (("l_hip.flexion", 0.35), ("r_hip.flexion", -0.2), ("l_knee.flexion", 0.5),
                    ("l_shoulder.flexion", -0.3), ("r_shoulder.flexion", 0.3), ("r_elbow.flexion", 0.6)):
        y[layout.index(name)] = v
    rng = np.random.default_rng(seed)
    Y = np.tile(y, (n, 1))
    Y[:, 0:3] += rng.normal(0.0, 100.0, (n, 3))
    Y[:, 3:] += rng.normal(0.0, 0.2, (n, 37))
    return body, humaneva3(*resolution), y, layout.clip_to_limits(Y)


def _code_hash() -> str:
    """sha1 (12 hex) of the candidate backends' sources and shaders: new code is measured again."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for p in sorted([*here.glob("*.py"), *(here.parent / "shaders").glob("*"), here.parent / "kinematics.py"]):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def fingerprint() -> dict:
    """What the choice depends on: host, CPU, usable cores, numba threads, GL renderer, code."""
    import numba

    from render.context import create_context, renderer_name

    try:
        ctx = create_context()
        try:
            renderer = f"{renderer_name(ctx)} / GL {ctx.version_code}"
        finally:
            ctx.release()
    except RuntimeError:
        renderer = None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"format": FORMAT, "host": platform.node(), "cpu": platform.processor() or platform.machine(),
            "cores": cores, "numba_threads": int(numba.config.NUMBA_NUM_THREADS), "renderer": renderer,
            "code": _code_hash()}


def measure(batch: int = AUTO_BATCH, repeats: int = AUTO_REPEATS) -> dict:
    """{"rates": {name: hyp/s}, "skipped": {name: why}, "batch": n} for every auto candidate."""
    body, cams, truth, Y = workload(batch)
    rates, skipped = {}, {}
    observed = None
    for name, info in _registry.REGISTRY.items():
        if not info.auto_candidate:
            continue
        try:  # the backend itself, as the Scorer builds it (render.scorer depends on this module)
            backend = _registry.backend_class(name)(body, cams, near=100.0, far=20000.0)
        except (RuntimeError, ImportError, ValueError) as exc:
            skipped[name] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            continue
        try:
            if observed is None:
                observed = backend.silhouettes(truth[None])[0]
            backend.set_observed(observed)
            backend.counts(Y)  # warm-up
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                backend.counts(Y)
                best = min(best, time.perf_counter() - t0)
        finally:
            backend.release()
        rates[name] = batch / best
    return {"rates": rates, "skipped": skipped, "batch": batch}


def cache_path() -> Path:
    from scenes.assets import cache_dir

    return cache_dir() / CACHE_NAME


def _read(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # missing or unreadable: measure again
    return data if isinstance(data, dict) else None


def _write(path: Path, data: dict) -> None:
    """Write JSON atomically (temporary name in the same folder, then rename); a read-only cache is
    not an error (the choice is then measured again next time)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".scorer_auto.", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
        os.replace(tmp, path)
    except OSError:
        pass


def choose(refresh: bool = False) -> dict:
    """The cached (or, when missing, stale or ``refresh``, freshly measured) choice of this machine:
    {"backend": name, "rates", "skipped", "batch", "fingerprint", "measured_at", "cached": bool}."""
    path = cache_path()
    fp = fingerprint()
    data = None if refresh else _read(path)
    if data is not None and data.get("fingerprint") == fp and data.get("backend") in _registry.NAMES:
        return {**data, "cached": True}
    m = measure()
    if not m["rates"]:
        raise RuntimeError("backend auto: no scorer backend could start here: "
                           + "; ".join(f"{k}: {v}" for k, v in m["skipped"].items()))
    data = {"backend": max(m["rates"], key=m["rates"].get), **m, "fingerprint": fp,
            "measured_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    _write(path, data)
    return {**data, "cached": False}
