"""Scorer backends: one registry and protocol, `auto` by a cached measurement, forward kinematics on the device."""
import json
from types import SimpleNamespace

import numpy as np
import pytest

from render import backends
from render.backends import auto
from render.backends.gl import GlBackend
from render.scorer import resolve_backend
from scenes.body import get_body
from scenes.cameras import humaneva3
from scenes.skeleton import skinning_matrices
from test_fk import random_poses  # tests/ is on sys.path (rootdir import mode)

RES = (160, 120)


@pytest.fixture(scope="module")
def body():
    return get_body("S1", coarse=True)


@pytest.fixture(scope="module")
def gl(body):
    be = GlBackend(body, humaneva3(*RES))
    yield be
    be.release()


def test_every_registered_backend_implements_the_protocol_and_the_cli_offers_it(body):
    from tools.cli import build_parser

    assert backends.CHOICES == ("auto",) + tuple(backends.REGISTRY)
    for name in ("cpu", "gl"):
        be = backends.backend_class(name)(body, humaneva3(*RES))
        try:
            assert isinstance(be, backends.ScorerBackend) and be.name == name
        finally:
            be.release()
    assert backends.backend_class("reference").__name__ == "ReferenceBackend"
    subcommands = next(a for a in build_parser()._actions if a.dest == "command").choices
    experiment = next(a for a in subcommands["experiment"]._actions if a.choices and "errors" in a.choices)
    for parser in (subcommands["estimate"], experiment.choices["errors"]):
        action = next(a for a in parser._actions if a.dest == "backend")
        assert tuple(action.choices) == backends.CHOICES
    with pytest.raises(ValueError, match="--backend: expected one of auto, cpu, gl, reference"):
        backends.check_name("vulkan", "--backend")


def test_device_fk_matches_the_numpy_definition_to_float32_rounding(body, gl):
    """The compute pass's skinning matrices against scenes.skeleton's (float64): rotations within
    1e-6 (absolute, float32 eps is 6e-8), translations within 1e-6 of the largest one (~2.5 m
    here: 2.5e-3 mm; float32 rounding of the values alone is ~1.2e-4 mm, llvmpipe gives ~4.5e-4)."""
    Y = random_poses(1500, seed=11)  # > one chunk: rows beyond the first chunk are written too
    Y[:5, 0:2] = [[2400.0, -2400.0], [-2400.0, 2400.0], [0.0, 0.0], [1.0, 1.0], [-3000.0, 0.0]]
    got = gl.fk_matrices(Y).astype(np.float64)
    want = skinning_matrices(Y, body.skeleton)
    assert got.shape == want.shape == (1500, 17, 3, 4)
    scale = np.abs(want[..., 3]).max()
    np.testing.assert_allclose(got[..., :3], want[..., :3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got[..., 3], want[..., 3], rtol=0, atol=1e-6 * scale)
    # not trivially equal: the device really computes in float32 (exact float64 would be 0 apart)
    assert np.abs(got - want).max() > 0


def test_device_fk_counts_match_host_fk_and_chunks_overlap_correctly(body, gl):
    """Counts from device FK equal those from host matrices up to rounding pixels; splitting the
    batch into many double-buffered chunks (readback one chunk behind) changes nothing."""
    _, cams, truth, Y = auto.workload(300, seed=3)
    host = GlBackend(body, cams, device_fk=False, ctx=gl.ctx)
    small = GlBackend(body, cams, ctx=gl.ctx, max_batch=7)  # 43 chunks, two in flight
    try:
        obs = gl.silhouettes(truth[None])[0]
        np.testing.assert_array_equal(obs, host.silhouettes(truth[None])[0])
        for be in (gl, host, small):
            be.set_observed(obs)
        dev, hst, chunked = gl.counts(Y), host.counts(Y), small.counts(Y)
    finally:
        host.release()
        small.release()
    np.testing.assert_array_equal(chunked, dev)
    area = dev[..., 1] + dev[..., 2]
    assert area.min() > 100
    diff = np.abs(dev - hst)[..., 1:].sum(-1)
    assert np.all(diff <= 2), diff.max()  # a sample exactly on an edge may flip: float32 vs float64 FK
    assert diff.sum() <= 1e-4 * area.sum()


def test_gl_needs_gl45_and_says_so(body, monkeypatch):
    released = []
    old = SimpleNamespace(version_code=330, release=lambda: released.append(True))
    monkeypatch.setattr("render.backends.gl._create_context", lambda: old)
    with pytest.raises(RuntimeError, match="needs OpenGL 4.5.*offers 3.3.*backend='cpu'"):
        GlBackend(body, humaneva3(*RES))
    assert released == [True]  # the context it opened is closed again
    # auto leaves such a backend out, with the reason, and measures the others
    m = auto.measure(batch=8, repeats=1)
    assert set(m["rates"]) == {"cpu"} and "OpenGL 4.5" in m["skipped"]["gl"]


def test_auto_measures_once_then_reads_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GIDRMBO_CACHE", str(tmp_path))
    calls = []

    def fake_measure(rates):
        def measure(batch=auto.AUTO_BATCH, repeats=auto.AUTO_REPEATS):
            calls.append(rates)
            return {"rates": dict(rates), "skipped": {}, "batch": batch}
        return measure

    monkeypatch.setattr(auto, "measure", fake_measure({"cpu": 100.0, "gl": 250.0}))
    first = auto.choose()
    assert first["backend"] == "gl" and not first["cached"] and len(calls) == 1
    stored = json.loads((tmp_path / auto.CACHE_NAME).read_text())
    assert stored["backend"] == "gl" and stored["fingerprint"] == auto.fingerprint()
    assert resolve_backend("auto") == "gl" and len(calls) == 1  # from the cache
    # another machine (fingerprint) or a broken file: measured again
    monkeypatch.setattr(auto, "measure", fake_measure({"cpu": 300.0, "gl": 250.0}))
    stored["fingerprint"]["renderer"] = "some other GPU"
    (tmp_path / auto.CACHE_NAME).write_text(json.dumps(stored))
    assert auto.choose()["backend"] == "cpu" and len(calls) == 2
    (tmp_path / auto.CACHE_NAME).write_text("{not json")
    assert auto.choose()["backend"] == "cpu" and len(calls) == 3
    assert auto.choose()["cached"] and len(calls) == 3
    assert not list(tmp_path.glob(".scorer_auto.*"))  # no temporary files left behind


def test_auto_measurement_is_real_and_short(tmp_path, monkeypatch):
    monkeypatch.setenv("GIDRMBO_CACHE", str(tmp_path))
    m = auto.measure(batch=16, repeats=1)
    assert set(m["rates"]) == {"cpu", "gl"} and all(r > 0 for r in m["rates"].values())


def test_warmup_compiles_every_kernel_signature_the_scorer_then_uses():
    """In a new process: after render.warmup's compile step (what the set-up command runs, which
    numba caches), scoring like an estimate does -- cpu backend, full and coarse body, small and
    large batches, FK from a worker thread -- needs no kernel signature that was not compiled."""
    import os
    import subprocess
    import sys

    probe = (
        "import json, threading\n"
        "import numba\n"
        "from render import Scorer, kinematics, warmup\n"
        "from render.backends import cpu\n"
        "from render.backends.auto import workload\n"
        "from scenes.body import get_body\n"
        "ks = [v for m in (kinematics, cpu) for v in vars(m).values()\n"
        "      if isinstance(v, numba.core.registry.CPUDispatcher)]\n"
        "warmup.compile_kernels()\n"
        "before = {k.py_func.__name__: sorted(map(str, k.signatures)) for k in ks}\n"
        "body, cams, truth, Y = workload(100)\n"
        "for b in (body, get_body('S2', coarse=False)):\n"
        "    with Scorer(b, cams, backend='cpu') as s:\n"
        "        s.observe(s.silhouettes(truth)[0]); s.counts(Y[:3]); s.score(Y)\n"
        "t = threading.Thread(target=kinematics.skinning_matrices, args=(Y, body.skeleton)); t.start(); t.join()\n"
        "after = {k.py_func.__name__: sorted(map(str, k.signatures)) for k in ks}\n"
        "print(json.dumps([before, after]))\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", probe], cwd=root, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    before, after = json.loads(out.stdout.strip().splitlines()[-1])
    for entry in ("_skin_serial", "_skin_parallel", "_count_range", "_counts_kernel", "_render_kernel"):
        assert before[entry], entry  # the hot path's entry points are compiled by the warm-up
    assert after == before


def _observation_sets(body, cams, k: int, seed: int = 3):
    """k observation sets (k, Nv, H, W): the silhouettes of k random poses, drawn by the cpu backend."""
    from render.backends.cpu import CpuBackend

    be = CpuBackend(body, cams)
    Y = random_poses(k, seed=seed)
    Y[:, 0:2] = 0.0
    return be.render(skinning_matrices(Y, body.skeleton)), Y


@pytest.mark.parametrize("name", ["cpu", "gl"])
def test_counts_grouped_equal_one_observation_at_a_time(body, name):
    """The hypotheses of several observation sets (frames or trackers) in one call give the counts each
    gets against its own set alone; gl also with more sets than its first observation texture holds."""
    cams = humaneva3(*RES)
    obs, Y0 = _observation_sets(body, cams, 9)
    rng = np.random.default_rng(4)
    which = rng.integers(0, 9, 70)
    H = Y0[which] + rng.normal(size=(70, 40)) * 0.05
    be = backends.backend_class(name)(body, cams)
    try:
        got = backends.counts_grouped(be, H, obs, which)
        want = np.zeros_like(got)
        for k in range(9):
            be.set_observed(obs[k])
            want[which == k] = be.counts(H[which == k])
        np.testing.assert_array_equal(got, want)
        assert (want[..., 2] > 0).any() and (want[..., 0] > 0).any()  # hits and misses both counted
    finally:
        be.release()


def test_trackers_side_by_side_on_one_scorer_track_as_they_do_alone(body):
    """render.batching: three trackers on their own frames share one scorer and one backend call per round,
    and every track is the same bit for bit as alone; a tracker that raises stops only itself."""
    from estimator.trackers import ParticleFilter
    from render.batching import SharedScorer, run_side_by_side
    from render.scorer import Scorer

    cams = humaneva3(*RES)
    obs, Y0 = _observation_sets(body, cams, 6, seed=8)

    def job(seed, frames):
        def run(scorer):
            trk = ParticleFilter(scorer, n_particles=30, seed=seed)
            trk.init(Y0[frames[0]])
            return np.array([trk.step(list(obs[f])) for f in frames[1:]])
        return run

    plans = [(0, [0, 1, 2, 3]), (1, [2, 3, 4, 5, 1]), (2, [5, 4])]
    with Scorer(body, cams, resolution=RES, backend="cpu") as sc:
        alone = [job(s, f)(sc) for s, f in plans]
        together, stats = run_side_by_side(sc, [job(s, f) for s, f in plans])
        for a, b in zip(alone, together):
            np.testing.assert_array_equal(a, b)
        assert stats["calls"] == 4 and stats["hypotheses"] == 30 * (3 + 4 + 1)  # rounds: the longest track

        def broken(scorer):
            scorer.observe(list(obs[0]))
            scorer.score(np.zeros((2, 39)))  # wrong shape: a ValueError in this member only

        with pytest.raises(ValueError, match="hypotheses"):
            SharedScorer(sc).run([job(0, [0, 1, 2]), broken])


def test_side_by_side_stops_cleanly_when_the_serving_call_is_interrupted(body):
    """An interrupt inside the shared backend call (Ctrl-C) ends run() with it, and no member thread is left
    waiting: every one gets an error and is joined."""
    import threading

    from render.batching import SharedScorer

    class Interrupting:
        nv = 3

        def counts_grouped(self, Y, observations, which):
            raise KeyboardInterrupt

    fake = SimpleNamespace(body=body, cameras=humaneva3(*RES), resolution=RES, S=100.0, alpha=0.5,
                           backend_name="fake", backend=Interrupting())
    obs, Y0 = _observation_sets(body, humaneva3(*RES), 1)

    def job(view):
        view.observe(list(obs[0]))
        return view.score(Y0)

    before = threading.active_count()
    with pytest.raises(KeyboardInterrupt):
        SharedScorer(fake).run([job, job, job])
    assert threading.active_count() == before
