"""Off-screen renderer: exact projection, sphere vs its analytic conic, determinism, headless runs."""
import os
import subprocess
import sys

import numpy as np
import pytest

from render.context import DEBIAN_PACKAGES, create_context, is_software_renderer, renderer_name
from render.silhouettes import Renderer
from scenes import layout
from scenes.body import PART_NAMES, BodyMesh, get_body
from scenes.cameras import humaneva3
from scenes.skeleton import Skeleton, markers, standing_pose
from test_fk import random_poses  # tests/ is on sys.path under pytest's default rootdir import mode


@pytest.fixture(scope="module")
def ctx():
    c = create_context()
    yield c
    c.release()


def sphere_body(radius: float, subdivisions: int = 4) -> BodyMesh:
    """An icosphere (mm) centred on the pelvis joint, rigidly bound to it."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    V = len(s.vertices)
    idx = np.zeros((V, 4), np.int32)
    w = np.zeros((V, 4), np.float32)
    w[:, 0] = 1
    return BodyMesh("sphere", Skeleton.from_subject("S1"), s.vertices, s.faces, idx, w,
                    np.ones(len(s.faces), np.uint8))


def analytic_sphere_mask(cam, centre, radius):
    """Pixels whose centre ray meets the sphere: the interior of its projected conic."""
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    d = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(cam.K).T  # ray directions, camera frame
    c = cam.to_camera(centre)
    cross = np.cross(d, c)
    return (np.einsum("...i,...i", cross, cross) <= radius ** 2 * np.einsum("...i,...i", d, d)) & (d @ c > 0)


def test_sphere_matches_its_analytic_projection(ctx):
    cams = humaneva3(160, 120)
    radius = 250.0
    centres = np.array([[0, 0, 1000], [800, -600, 400], [-1200, 900, 1500.0]])
    Y = np.zeros((len(centres), 40))
    Y[:, :3] = centres
    Y[:, layout.YAW] = [0.0, 1.0, -2.0]  # a sphere does not care
    with Renderer(sphere_body(radius), cams, ctx=ctx) as r:
        out = r.render(Y, depth=True)
    for i, c in enumerate(centres):
        for k, cam in enumerate(cams):
            want = analytic_sphere_mask(cam, c, radius)
            got = out["silhouette"][i, k]
            iou = (want & got).sum() / (want | got).sum()
            assert iou >= 0.98, (i, cam.name, iou)
            # depth: the nearest point of the sphere along the central ray is z_c - r (within a mm)
            uv = np.rint(cam.project(c)).astype(int)
            zc = cam.to_camera(c)
            d = np.linalg.inv(cam.K) @ [uv[0], uv[1], 1.0]
            d /= np.linalg.norm(d)
            t = d @ zc - np.sqrt((d @ zc) ** 2 - zc @ zc + radius ** 2)
            assert abs(out["depth"][i, k, uv[1], uv[0]] - t * d[2]) < 1.0
            assert (out["depth"][i, k][~got] == 0).all()


@pytest.mark.parametrize("subject,coarse,res", [("S1", False, (160, 120)), ("S2", True, (160, 120)),
                                                 ("S3", True, (640, 480))])
def test_projected_markers_fall_inside_the_silhouette(ctx, subject, coarse, res):
    body = get_body(subject, coarse)
    cams = humaneva3(*res)
    Y = random_poses(12, seed=5)
    Y[:, :2] *= 0.5  # keep the whole body in every camera's view
    M = markers(Y, body.skeleton)
    with Renderer(body, cams, ctx=ctx) as r:
        sil = r.render(Y)["silhouette"]
    import cv2
    for k, cam in enumerate(cams):
        uv = np.rint(cam.project(M)).astype(int)  # (n, 15, 2)
        assert (uv >= 0).all() and (uv[..., 0] < cam.width).all() and (uv[..., 1] < cam.height).all()
        for i in range(len(Y)):
            grown = cv2.dilate(sil[i, k].astype(np.uint8), np.ones((3, 3), np.uint8))  # "within 1 px"
            inside = grown[uv[i, :, 1], uv[i, :, 0]] > 0
            assert inside.all(), (cam.name, i, [layout.MARKERS[j] for j in np.flatnonzero(~inside)])


def test_outputs_are_consistent_and_deterministic(ctx):
    body = get_body("S1", coarse=True)
    cams = humaneva3(160, 120)
    Y = random_poses(7, seed=6)
    Y[:, :2] *= 0.5
    with Renderer(body, cams, ctx=ctx) as r:
        a = r.render(Y, depth=True, parts=True)
        b = r.render(Y, depth=True, parts=True)
        only = r.render(Y)
    with Renderer(body, cams, ctx=ctx, max_layers=4) as r2:  # 4 images per pass: frames split over passes
        c = r2.render(Y, depth=True, parts=True)
    for k in ("silhouette", "depth", "parts"):
        assert a[k].tobytes() == b[k].tobytes() == c[k].tobytes(), k
    assert set(only) == {"silhouette"} and only["silhouette"].tobytes() == a["silhouette"].tobytes()
    with Renderer(body, cams, ctx=ctx) as r3:  # another batch: each frame alone, and reversed
        single = np.concatenate([r3.render(y, depth=True, parts=True)["parts"] for y in Y])
        rev = r3.render(Y[::-1], depth=True)["depth"][::-1]
    assert single.tobytes() == a["parts"].tobytes() and rev.tobytes() == a["depth"].tobytes()
    assert a["silhouette"].shape == (7, 3, 120, 160) and a["silhouette"].dtype == bool
    assert a["depth"].dtype == np.float32 and a["parts"].dtype == np.uint8
    np.testing.assert_array_equal(a["parts"] > 0, a["silhouette"])
    np.testing.assert_array_equal(a["depth"] > 0, a["silhouette"])
    z = a["depth"][a["silhouette"]]
    assert 2500 < z.min() and z.max() < 7500  # the body is 3-7 m from the humaneva3 cameras
    assert a["silhouette"].sum((2, 3)).min() > 100
    # the head is drawn above the feet
    head, foot = PART_NAMES.index("head") + 1, PART_NAMES.index("l_foot") + 1
    rows = np.arange(120)[:, None]
    for img in a["parts"][:, 0]:
        if (img == head).any() and (img == foot).any():
            r = np.broadcast_to(rows, img.shape)
            assert r[img == head].mean() < r[img == foot].mean()


def test_images_do_not_leak_into_each_other(ctx):
    """A body cut by the image border in one camera renders like that camera alone."""
    body = get_body("S1", coarse=True)
    cams = humaneva3(160, 120)
    y = standing_pose(body.skeleton, x=3900.0, y=300.0)  # close to C1: cut off at its image border
    with Renderer(body, cams, ctx=ctx) as r:
        all3 = r.render(np.stack([y, y]))["silhouette"]
    for k, cam in enumerate(cams):
        with Renderer(body, [cam], ctx=ctx) as r:
            alone = r.render(y)["silhouette"][0, 0]
        np.testing.assert_array_equal(all3[0, k], alone)
        np.testing.assert_array_equal(all3[1, k], alone)
    assert all3[0, 0, -1].any() and all3[0, 0, :, -1].any()  # C1's view really is cut (bottom, right)


def test_renders_headless_in_a_subprocess_without_display(ctx):
    body = get_body("S2", coarse=True)
    cams = humaneva3(64, 48)
    y = standing_pose(body.skeleton, yaw=0.4)
    with Renderer(body, cams, ctx=ctx) as r:
        here = r.render(y, parts=True)["parts"]
    code = ("import numpy as np, sys; from render.silhouettes import Renderer; from scenes.body import get_body;"
            "from scenes.cameras import humaneva3; from scenes.skeleton import standing_pose;"
            "b = get_body('S2', True); r = Renderer(b, humaneva3(64, 48));"
            "sys.stdout.write(r.render(standing_pose(b.skeleton, yaw=0.4), parts=True)['parts'].tobytes().hex());"
            "r.release()")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert bytes.fromhex(p.stdout) == here.tobytes()


def test_bad_input(ctx):
    body = get_body("S1", coarse=True)
    cams = humaneva3(160, 120)
    with pytest.raises(ValueError, match="resolution"):
        Renderer(body, [cams[0], humaneva3(320, 240)[1]], ctx=ctx)
    with pytest.raises(ValueError, match="cameras"):
        Renderer(body, [], ctx=ctx)
    r = Renderer(body, cams, ctx=ctx)
    with pytest.raises(ValueError, match=r"poses: expected shape \(n, 40\)"):
        r.render(np.zeros((2, 41)))
    y = np.zeros(40)
    y[layout.index("l_hip.abduction")] = np.inf
    with pytest.raises(ValueError, match="l_hip.abduction"):
        r.render(y)
    r.release()
    r.release()  # idempotent
    with pytest.raises(RuntimeError, match="release"):
        r.render(np.zeros(40))
    assert ctx.info["GL_RENDERER"]  # a shared context survives a renderer's release


def test_context_helpers(ctx):
    assert is_software_renderer(ctx) == any(s in renderer_name(ctx).lower() for s in ("llvmpipe", "softpipe", "swrast"))
    with pytest.raises(RuntimeError) as e:
        create_context(backend="no-such-backend")
    assert DEBIAN_PACKAGES in str(e.value) and "\n" not in str(e.value)


def test_renderer_makes_its_context_current_after_other_contexts():
    """Creating another GL context (e.g. a Scorer's) must not change what a Renderer draws."""
    from render.context import create_context
    from scenes.body import get_body
    from scenes.cameras import humaneva3
    from scenes.skeleton import standing_pose
    from render.silhouettes import Renderer

    body = get_body("S1", coarse=True)
    y = standing_pose(body.skeleton)
    with Renderer(body, humaneva3(160, 120)) as r:
        before = r.render(y)["silhouette"]
        other = create_context()
        with other:
            other.clear()
        after = r.render(y)["silhouette"]
        other.release()
        again = r.render(y)["silhouette"]
    assert 500 < before.sum() < 0.2 * before.size
    np.testing.assert_array_equal(after, before)
    np.testing.assert_array_equal(again, before)


def test_release_after_the_shared_context_is_gone():
    ctx = create_context()
    r = Renderer(get_body("S1", coarse=True), humaneva3(64, 48), ctx=ctx)
    ctx.release()
    r.release()  # nothing left to free, and no error
    with pytest.raises(RuntimeError, match="after release"):
        r.render(np.zeros(40))
