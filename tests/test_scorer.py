"""The projection scorer: backends agree with each other, F behaves, edge cases hold."""
import importlib.util
from types import SimpleNamespace

import numpy as np
import pytest

import render
from render.backends.cpu import CpuBackend
from render.backends.gl import GlBackend
from scenes import layout
from scenes.body import get_body
from scenes.cameras import Camera, humaneva3
from scenes.skeleton import Skeleton, skinning_matrices, standing_pose

RES = (160, 120)
HAS_PYRENDER = importlib.util.find_spec("pyrender") is not None


@pytest.fixture(scope="module")
def body():
    return get_body("S1", coarse=True)


@pytest.fixture(scope="module")
def cams():
    return humaneva3(*RES)


@pytest.fixture(scope="module")
def truth(body):
    y = standing_pose(body.skeleton, x=150.0, y=-200.0, yaw=0.4)
    y[layout.index("l_shoulder.abduction")] = 0.8
    y[layout.index("r_elbow.flexion")] = 1.2
    y[layout.index("l_hip.flexion")] = 0.5
    y[layout.index("l_knee.flexion")] = 0.6
    return y


@pytest.fixture(scope="module")
def hyps(body):
    """Diverse hypotheses: random joint angles within the limits, spread over the capture area."""
    rng = np.random.default_rng(7)
    n = 60
    lo, hi = layout.LOWER[layout.POSE], layout.UPPER[layout.POSE]
    Y = np.tile(standing_pose(body.skeleton), (n, 1))
    Y[:, layout.POSE] = rng.uniform(lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo), (n, 34))
    Y[:, 0:2] += rng.uniform(-1500, 1500, (n, 2))
    Y[:, layout.YAW] = rng.uniform(-np.pi, np.pi, n)
    return Y


@pytest.fixture(scope="module")
def gl_scorer(body, cams):
    with render.Scorer(body, cams, RES, backend="gl") as s:
        yield s


@pytest.fixture(scope="module")
def cpu_scorer(body, cams):
    with render.Scorer(body, cams, RES, backend="cpu") as s:
        yield s


@pytest.fixture(scope="module")
def observed(gl_scorer, truth):
    return gl_scorer.silhouettes(truth)[0]


def _both(gl_scorer, cpu_scorer, masks):
    for s in (gl_scorer, cpu_scorer):
        s.observe(masks)
    return gl_scorer, cpu_scorer


def test_gl_batched_equals_one_at_a_time(body, cams, gl_scorer, observed, hyps):
    gl_scorer.observe(observed)
    batched = gl_scorer.counts(hyps)
    with render.Scorer(body, cams, RES, backend="gl", max_batch=1, ctx=gl_scorer._backend.ctx) as single:
        assert single._backend.max_chunk == 1
        single.observe(observed)
        one = np.stack([single.counts(y)[0] for y in hyps[:20]])
    assert batched.shape == (len(hyps), 3, 3) and batched.dtype == np.int64
    np.testing.assert_array_equal(one, batched[:20])
    assert (batched[..., 1] + batched[..., 2]).sum() > 10000  # the bodies are actually drawn


def test_cpu_matches_gl_within_0p2_percent_per_view(gl_scorer, cpu_scorer, observed, hyps):
    g, c = _both(gl_scorer, cpu_scorer, observed)
    cg, cc = g.counts(hyps), c.counts(hyps)
    area = cg[..., 1] + cg[..., 2]  # model silhouette per hypothesis and view
    diff = np.abs(cg - cc)[..., 1:].sum(-1)
    assert area.min(axis=0).max() > 200
    # summed over the batch, per view: within 0.2 % of the silhouette area
    assert np.all(diff.sum(0) <= 0.002 * area.sum(0)), (diff.sum(0), area.sum(0))
    # and per hypothesis and view within 0.2 % or one rounding pixel
    assert np.all(diff <= 0.002 * area + 1)
    np.testing.assert_array_equal(cg[..., 0] + cg[..., 2], cc[..., 0] + cc[..., 2])  # R + H = |observed|


def test_cpu_contour_path_equals_triangle_path(body, cams, observed, hyps):
    """The winding-number (contour edge) rasteriser gives exactly the triangles' silhouettes."""
    tri = CpuBackend(body, cams, method="triangles")
    con = CpuBackend(body, cams)
    assert con.method == "contour" and tri.method == "triangles"
    for be in (tri, con):
        be.set_observed(observed)
    S = skinning_matrices(hyps, body.skeleton)
    np.testing.assert_array_equal(con.render(S), tri.render(S))
    np.testing.assert_array_equal(con.counts_skinned(S), tri.counts_skinned(S))
    np.testing.assert_array_equal(con.counts(hyps), con.counts_skinned(S))  # poses in: the same FK
    # an open mesh (a face removed) cannot use contours: it falls back to triangles
    open_mesh = SimpleNamespace(**{**{k: getattr(body, k) for k in ("vertices", "bone_index", "bone_weight",
                                                                    "skeleton")}, "faces": body.faces[1:]})
    assert CpuBackend(open_mesh, cams).method == "triangles"


def test_fill_rule_draws_shared_edges_once():
    """A rectangle tiled by triangles whose vertices sit on pixel centres: every edge passes through
    sample points, yet each pixel is covered by exactly one triangle (top-left rule) in both backends."""
    W, H = 48, 40
    cam = Camera("grid", np.array([[1000.0, 0, 0], [0, 1000.0, 0], [0, 0, 1]]), np.eye(3), np.zeros(3), W, H)
    rng = np.random.default_rng(5)
    xs = np.array([3.0, 9, 14, 22, 30, 37, 44])
    ys = np.array([2.0, 8, 15, 19, 27, 36])
    tris = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            a, b, c, d = (xs[i], ys[j]), (xs[i + 1], ys[j]), (xs[i + 1], ys[j + 1]), (xs[i], ys[j + 1])
            tris += [(a, b, c), (a, c, d)] if rng.random() < 0.5 else [(a, b, d), (b, c, d)]
    P = np.array(tris).reshape(-1, 2)
    V = np.column_stack([P, np.full(len(P), 1000.0)])  # u = x, v = y at z = 1 m
    F = np.arange(len(V)).reshape(-1, 3)
    area = (P[1::3, 0] - P[::3, 0]) * (P[2::3, 1] - P[::3, 1]) - (P[2::3, 0] - P[::3, 0]) * (P[1::3, 1] - P[::3, 1])
    F[area > 0] = F[area > 0][:, [0, 2, 1]]  # all front facing (negative area in image coordinates)
    skel = Skeleton.from_subject("S1")
    mesh = SimpleNamespace(vertices=V, faces=F.astype(np.int32), bone_index=np.zeros((len(V), 4), np.int32),
                           bone_weight=np.tile(np.float32([1, 0, 0, 0]), (len(V), 1)), skeleton=skel)
    S = np.zeros((1, 17, 3, 4))
    S[0, :, :, :3] = np.eye(3)
    cpu = CpuBackend(mesh, [cam])
    expected = (xs[-1] - xs[0]) * (ys[-1] - ys[0])
    per_tri = sum(CpuBackend(SimpleNamespace(**{**vars(mesh), "faces": F[t:t + 1]}), [cam]).render(S).sum()
                  for t in range(len(F)))
    assert per_tri == expected  # no pixel on a shared edge is drawn twice, none is missed
    gl = GlBackend(mesh, [cam])
    try:
        img_gl, img_cpu = gl.render(S)[0, 0], cpu.render(S)[0, 0]
    finally:
        gl.release()
    assert img_cpu.sum() == expected
    np.testing.assert_array_equal(img_cpu, img_gl)


@pytest.mark.skipif(not HAS_PYRENDER, reason="pyrender (extra 'reference') is not installed")
def test_reference_matches_gl_within_0p5_percent(body, cams, gl_scorer, observed, hyps, truth):
    gl_scorer.observe(observed)
    sub = hyps[:12]
    with render.Scorer(body, cams, RES, backend="reference") as ref:
        ref.observe(observed)
        cr = ref.counts(sub)
        fr = ref.score(np.vstack([truth, sub]))
        raw = render.Scorer(body, cams, RES, backend="reference", sample_offset=(0.0, 0.0))
        try:
            raw.observe(observed)
            c_raw = raw.counts(sub)
        finally:
            raw.release()
    cg = gl_scorer.counts(sub)
    area = cg[..., 1] + cg[..., 2]
    diff = np.abs(cg - cr)[..., 1:].sum(-1)
    assert np.all(diff <= 0.005 * area), (diff, area)
    assert fr[0] == 0.0
    np.testing.assert_allclose(fr[1:], gl_scorer.score(sub), atol=0.2)
    # without the MSAA sample offset pyrender is measurably off: the offset is what makes it agree
    assert np.abs(cg - c_raw)[..., 1:].sum() > 5 * max(1, diff.sum())


def test_true_pose_scores_zero_and_falls_with_root_shift(gl_scorer, cpu_scorer, observed, truth):
    g, c = _both(gl_scorer, cpu_scorer, observed)
    shifts = np.array([0.0, 10, 20, 50, 100, 200])  # mm: 0, 1, 2, 5, 10, 20 cm
    for direction in ([1.0, 0, 0], [0, 1.0, 0], [0.6, -0.8, 0]):
        Y = np.tile(truth, (len(shifts), 1))
        Y[:, 0:3] += shifts[:, None] * np.array(direction)
        fg, fc = g.score(Y), c.score(Y)
        assert fg[0] == 0.0 and fc[0] == 0.0
        assert np.all(np.diff(fg) < 0), fg
        assert np.all(np.diff(fc) < 0), fc
        np.testing.assert_allclose(fc, fg, atol=0.3)
        assert fg[-1] < -20  # a 20 cm shift is a clearly worse fit


def test_outside_the_image_and_behind_the_camera(gl_scorer, cpu_scorer, observed, truth, cams):
    g, c = _both(gl_scorer, cpu_scorer, observed)
    area = observed.reshape(3, -1).sum(1)
    far_away = truth.copy()
    far_away[0] += 40000.0  # beyond the far plane of every camera
    aside = truth.copy()
    aside[1] += 6000.0  # off to the side: outside some images, partly inside others
    at_camera = truth.copy()
    at_camera[0:3] = cams[0].center + np.array([0.0, 0.0, -800.0])  # straddles C1's near plane
    Y = np.vstack([far_away, aside, at_camera])
    cg, cc = g.counts(Y), c.counts(Y)
    np.testing.assert_array_equal(cg[0], np.column_stack([area, np.zeros(3, int), np.zeros(3, int)]))
    np.testing.assert_array_equal(cc[0], cg[0])
    assert g.score(far_away)[0] == pytest.approx(-100.0)
    area_g = cg[1:, :, 1] + cg[1:, :, 2]
    assert np.all(np.abs(cg[1:] - cc[1:])[..., 1:].sum(-1) <= 0.002 * area_g + 2)


def test_clip_planes_cut_the_body_alike(body, cams, gl_scorer, truth):
    """A far plane through the body (at its distance from C1; C3 is farther and sees nothing): triangles are clipped (not dropped) the same way on cpu and gl."""
    dist = np.linalg.norm(cams[0].center - truth[0:3])
    kw = dict(near=100.0, far=float(dist))
    with render.Scorer(body, cams, RES, backend="gl", ctx=gl_scorer._backend.ctx, **kw) as g, \
            render.Scorer(body, cams, RES, backend="cpu", **kw) as c:
        cg, cc = g.counts(truth), c.counts(truth)
    full = gl_scorer.counts(truth)
    drawn, drawn_full = cg[0, :, 1] + cg[0, :, 2], full[0, :, 1] + full[0, :, 2]
    assert 0.2 * drawn_full[0] < drawn[0] < drawn_full[0]  # C1: the far plane cuts through the body
    np.testing.assert_allclose(cc[0, :, 1] + cc[0, :, 2], drawn, rtol=0.002, atol=1)


def test_empty_or_missing_view_is_left_out(gl_scorer, cpu_scorer, observed, truth, hyps):
    for s in (gl_scorer, cpu_scorer):
        s.observe([observed[0], None, np.zeros(RES[::-1], bool)])
        assert s.valid.tolist() == [True, False, False]
        f = s.score(hyps[:10])
        s.observe(observed)
        full = s.counts(hyps[:10])
        term = (0.5 * full[:, 0, 1] / np.maximum(full[:, 0, 1] + full[:, 0, 2], 1)
                + 0.5 * full[:, 0, 0] / (full[:, 0, 0] + full[:, 0, 2]))
        term[full[:, 0, 1] + full[:, 0, 2] == 0] = 0.5 + 0.5  # nothing drawn: both terms worst
        np.testing.assert_allclose(f, -100.0 * term)
        s.observe([None, None, None])
        with pytest.raises(ValueError, match="silhouette"):
            s.score(truth)
        s.observe(observed)


def test_zero_and_many_hypotheses(gl_scorer, cpu_scorer, observed, hyps):
    g, c = _both(gl_scorer, cpu_scorer, observed)
    for s in (g, c):
        assert s.counts(np.zeros((0, 40))).shape == (0, 3, 3)
        assert s.score(np.zeros((0, 40))).shape == (0,)
    base = hyps[:8]
    Y = np.tile(base, (625, 1))  # 5000 hypotheses: several GL chunks, many CPU blocks
    ref_g, ref_c = g.counts(base), c.counts(base)
    big_g, big_c = g.counts(Y), c.counts(Y)
    assert big_g.shape == big_c.shape == (5000, 3, 3)
    np.testing.assert_array_equal(big_g, np.tile(ref_g, (625, 1, 1)))
    np.testing.assert_array_equal(big_c, np.tile(ref_c, (625, 1, 1)))


def test_cameras_and_masks_at_another_resolution(body, gl_scorer, cpu_scorer, observed, hyps):
    cpu_scorer.observe(observed)
    expect = cpu_scorer.counts(hyps[:10])
    with render.Scorer(body, humaneva3(640, 480), RES, backend="cpu") as s:
        assert all(cam.resolution == RES for cam in s.cameras)
        s.observe(observed)
        np.testing.assert_array_equal(s.counts(hyps[:10]), expect)
        big = np.repeat(np.repeat(observed, 4, axis=1), 4, axis=2)  # the same masks at 640x480
        s.observe(list(big))
        np.testing.assert_array_equal(s.counts(hyps[:10]), expect)


def test_bad_input(body, cams, cpu_scorer):
    with pytest.raises(ValueError, match="backend: expected one of auto, cpu, gl, reference"):
        render.Scorer(body, cams, RES, backend="vulkan")
    with pytest.raises(ValueError, match="resolution"):
        render.Scorer(body, cams, (0, 120), backend="cpu")
    with pytest.raises(ValueError, match="one mask"):
        cpu_scorer.observe([None, None])
    with pytest.raises(ValueError, match="hypotheses"):
        cpu_scorer.counts(np.zeros((3, 39)))
    with pytest.raises(ValueError, match=r"silhouettes\[1\]"):
        cpu_scorer.observe([None, np.zeros(5), None])


def test_bench_scorer_reports_rates_and_ratios():
    from tools.bench import bench_scorer, format_scorer

    res = bench_scorer(backends=("cpu", "gl", "gl_hostfk"), batch=32, min_time=0.05, sweep=True,
                       sweep_batches=(1, 4, 16), progress=False)
    assert set(res["hyp_per_s"]) == {"cpu", "gl", "gl_hostfk"} and all(v > 0 for v in res["hyp_per_s"].values())
    assert res["ratio_vs_reference"] == {"cpu": None, "gl": None, "gl_hostfk": None}  # no reference measured
    assert res["agreement"]["cpu"] <= 0.002 + 1 / 200
    assert res["agreement"]["gl_hostfk"] <= 0.002 + 1 / 200
    assert list(res["sweep_batch"]["gl"]) == ["1", "4", "16"]
    for b in ("gl", "gl_hostfk"):  # gl's time per stage, shares summing to 1
        st = res["stages"][b]
        assert set(st["share"]) == {"fk", "upload", "draw", "reduce", "readback"} and st["hypotheses"] == 32
        assert sum(st["share"].values()) == pytest.approx(1.0)
    text = format_scorer(res)
    assert res["device"]["renderer"] and "device:" in text
    best = max(res["sweep_batch"]["gl"], key=res["sweep_batch"]["gl"].get)
    assert f"gl {res['sweep_batch']['gl'][best]:,.0f} hyp/s at batch {best}" in text  # the peak line
    assert res["triangles"] == get_body("S1", coarse=True).n_triangles
    assert "hyp/s" in format_scorer(res)


def test_gl_takes_more_than_16_views_and_counts_each_like_its_camera(body, cams, gl_scorer, observed, hyps):
    """20 views (the 3 rig cameras repeated): every view's counts equal those of its camera alone, in
    one batch and across several chunks, and the counting pass leaves no bits behind between calls."""
    gl_scorer.observe(observed)
    expect = gl_scorer.counts(hyps[:12])
    rig = [cams[k % 3] for k in range(20)]
    with render.Scorer(body, rig, RES, backend="gl", ctx=gl_scorer._backend.ctx, max_batch=5) as s:
        masks = [observed[k % 3] for k in range(20)]
        masks[4] = None  # a camera without a mask: R = 0 there, B counts the whole model
        s.observe(masks)
        got = s.counts(hyps[:12])
        again = s.counts(hyps[:12])
    assert got.shape == (12, 20, 3)
    np.testing.assert_array_equal(again, got)
    for k in range(20):
        if k == 4:
            np.testing.assert_array_equal(got[:, k, 0], 0)
            np.testing.assert_array_equal(got[:, k, 1], expect[:, 1, 1] + expect[:, 1, 2])
        else:
            np.testing.assert_array_equal(got[:, k], expect[:, k % 3])
