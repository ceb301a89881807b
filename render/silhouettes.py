"""Off-screen rendering of a skinned body: silhouettes, camera depth (mm) and body-part labels.

One instanced draw covers many (frame, camera) pairs: skinning matrices of all frames live in a
float texture, each instance is one camera image placed in a cell of a large "atlas" framebuffer,
read back once per pass. The projection is exactly ``Camera.opengl_projection`` (pixel-centre
sampling, no multisampling), so a pixel is set iff its centre is covered by the posed body.

    with Renderer(get_body("S1"), humaneva3(160, 120)) as r:
        out = r.render(Y)               # out["silhouette"]: (n, C, H, W) bool

Create Renderers (and their GL context) inside the process that uses them (spawn workers).
"""
from __future__ import annotations

import time
from importlib import resources

import moderngl
import numpy as np

from render.context import create_context, renderer_name
from scenes import layout
from scenes.body import BodyMesh
from scenes.cameras import Camera
from scenes.skeleton import J, skinning_matrices

MAX_ATLAS = 4096  # px, each side of the atlas framebuffer (clamped to GL_MAX_TEXTURE_SIZE)
_LABEL_COLS = 4096


def load_shader(name: str) -> str:
    """Text of a GLSL file in render/shaders/."""
    return resources.files("render").joinpath("shaders", name).read_text()


class Renderer:
    """Renders one body seen by cameras of a common resolution; owns its GL objects.

    ``near``/``far`` clip planes in mm. If ``ctx`` is None a standalone EGL context is created and
    released with the renderer.
    """

    def __init__(self, body: BodyMesh, cameras: list[Camera], ctx: moderngl.Context | None = None,
                 near: float = 100.0, far: float = 20000.0, max_atlas: int = MAX_ATLAS):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("cameras: expected at least one camera")
        res = {c.resolution for c in cameras}
        if len(res) != 1:
            raise ValueError(f"cameras: all cameras must share one resolution, got {sorted(res)}")
        if not 0 < near < far:
            raise ValueError(f"near/far: expected 0 < near < far (mm), got {near}, {far}")
        self.body, self.cameras = body, cameras
        self.width, self.height = res.pop()
        self._own_ctx = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        ctx = self.ctx
        limit = min(int(max_atlas), int(ctx.info["GL_MAX_TEXTURE_SIZE"]))
        if self.width > limit or self.height > limit:
            raise ValueError(f"cameras: resolution {self.width}x{self.height} exceeds the GL limit {limit} px")
        self.cols = max(1, limit // self.width)
        self.rows_max = max(1, limit // self.height)
        self._objects: list = []
        self._fbos: dict = {}

        self.prog = self._keep(ctx.program(vertex_shader=load_shader("body.vert"),
                                           fragment_shader=load_shader("body.frag")))
        b = body
        self._vbo = self._keep(ctx.buffer(np.ascontiguousarray(b.vertices, dtype="f4")))
        self._bbo = self._keep(ctx.buffer(np.ascontiguousarray(b.bone_index, dtype="i4")))
        self._wbo = self._keep(ctx.buffer(np.ascontiguousarray(b.bone_weight, dtype="f4")))
        self._ibo = self._keep(ctx.buffer(np.ascontiguousarray(b.faces, dtype="u4")))
        self.vao = self._keep(ctx.vertex_array(
            self.prog, [(self._vbo, "3f", "in_pos"), (self._bbo, "4i", "in_bone"), (self._wbo, "4f", "in_weight")],
            index_buffer=self._ibo, index_element_size=4))
        F = b.n_triangles
        lab = np.zeros(((F + _LABEL_COLS - 1) // _LABEL_COLS) * _LABEL_COLS, np.uint8)
        lab[:F] = b.face_part
        self._labels = self._keep(ctx.texture((_LABEL_COLS, len(lab) // _LABEL_COLS), 1, lab.tobytes(), dtype="u1"))
        PV = np.stack([c.opengl_projection(near, far) @ c.view_matrix() for c in cameras])  # (C, 4, 4)
        self._cams = self._keep(ctx.texture((4, len(cameras)), 4, PV.astype("f4").tobytes(), dtype="f4"))
        for t in (self._labels, self._cams):
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._bones = None
        self.prog["n_cams"].value = len(cameras)
        self.prog["tile_size"].value = (self.width, self.height)
        self.prog["atlas_cols"].value = self.cols
        self.prog["bones"].value, self.prog["cams"].value, self.prog["face_part"].value = 0, 1, 2

    # -- resources -------------------------------------------------------------------------------
    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def _fbo(self, rows: int, depth: bool):
        key = (rows, depth)
        if key not in self._fbos:
            size = (self.cols * self.width, rows * self.height)
            label = self._keep(self.ctx.texture(size, 1, dtype="u1"))
            att = [label]
            if depth:
                att.append(self._keep(self.ctx.texture(size, 1, dtype="f4")))
            zbuf = self._keep(self.ctx.depth_renderbuffer(size))
            self._fbos[key] = (self._keep(self.ctx.framebuffer(att, zbuf)), att)
        return self._fbos[key]

    def release(self) -> None:
        """Free every GL object (and the context if this renderer created it). Idempotent."""
        for obj in reversed(self._objects):
            obj.release()
        self._objects.clear()
        self._fbos.clear()
        if self._own_ctx and self.ctx is not None:
            self.ctx.release()
        self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    # -- rendering -------------------------------------------------------------------------------
    def render(self, Y, depth: bool = False, parts: bool = False) -> dict:
        """Render poses (n, 40) (or one (40,)) in every camera.

        Returns ``"silhouette"`` (n, C, H, W) bool, plus ``"depth"`` (n, C, H, W) float32 camera z in
        mm (0 on the background) if ``depth``, and ``"parts"`` (n, C, H, W) uint8 labels (0 =
        background, i + 1 = ``PART_NAMES[i]``) if ``parts``.
        """
        if self.ctx is None:
            raise RuntimeError("Renderer: render() after release()")
        Y = layout.validate_poses(Y, "poses")
        n, C, H, W = len(Y), len(self.cameras), self.height, self.width
        lab = np.empty((n * C, H, W), np.uint8)
        zc = np.empty((n * C, H, W), np.float32) if depth else None
        S = skinning_matrices(Y, self.body.skeleton).astype("f4")  # (n, J, 3, 4)
        per_pass = self.cols * self.rows_max
        frames_per_tex = max(1, min(n, 4096, int(self.ctx.info["GL_MAX_TEXTURE_SIZE"])))
        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.front_face, ctx.cull_face = "cw", "back"
        for f0 in range(0, n, frames_per_tex):
            f1 = min(n, f0 + frames_per_tex)
            self._upload_bones(S[f0:f1])
            self.prog["first_frame"].value = f0
            for t0 in range(f0 * C, f1 * C, per_pass):
                count = min(per_pass, f1 * C - t0)
                rows = -(-count // self.cols)
                fbo, att = self._fbo(rows, depth)
                fbo.use()
                fbo.clear(depth=1.0)
                self._bones.use(0)
                self._cams.use(1)
                self._labels.use(2)
                self.prog["first_tile"].value = t0
                self.prog["atlas_size"].value = fbo.size
                self.vao.render(moderngl.TRIANGLES, instances=count)
                lab[t0:t0 + count] = self._untile(att[0].read(alignment=1), np.uint8, rows, count)
                if depth:
                    zc[t0:t0 + count] = self._untile(att[1].read(alignment=1), np.float32, rows, count)
        out = {"silhouette": (lab != 0).reshape(n, C, H, W)}
        if depth:
            out["depth"] = zc.reshape(n, C, H, W)
        if parts:
            out["parts"] = lab.reshape(n, C, H, W)
        return out

    def _upload_bones(self, S: np.ndarray) -> None:
        data = np.ascontiguousarray(S.reshape(len(S), J * 3, 4))
        size = (J * 3, len(S))
        if self._bones is None or self._bones.size != size:
            if self._bones is not None:
                self._objects.remove(self._bones)
                self._bones.release()
            self._bones = self._keep(self.ctx.texture(size, 4, dtype="f4"))
            self._bones.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._bones.write(data.tobytes())

    def _untile(self, raw: bytes, dtype, rows: int, count: int) -> np.ndarray:
        H, W = self.height, self.width
        a = np.frombuffer(raw, dtype).reshape(rows, H, self.cols, W).transpose(0, 2, 1, 3)
        return a.reshape(rows * self.cols, H, W)[:count]


def measure_throughput(subject: str = "S1", coarse: bool = False, width: int = 640, height: int = 480,
                       frames: int = 60, repeats: int = 3, depth: bool = False, seed: int = 0) -> dict:
    """Rendering speed of the humaneva3 rig for random walking-range poses, best of ``repeats``.

    Returns a dict with ``frames_per_s`` (frames x all cameras each), ``images_per_s``, the
    triangle count and the GL renderer. Times include skinning-matrix computation and read-back.
    """
    from scenes.body import get_body
    from scenes.cameras import humaneva3
    from scenes.skeleton import standing_pose

    body = get_body(subject, coarse)
    rng = np.random.default_rng(seed)
    Y = np.tile(standing_pose(body.skeleton), (frames, 1))
    Y[:, layout.POSE] = rng.uniform(-0.3, 0.3, (frames, layout.POSE.stop - layout.POSE.start))
    Y[:, layout.YAW] = rng.uniform(-np.pi, np.pi, frames)
    Y = layout.clip_to_limits(Y)
    cams = humaneva3(width, height)
    with Renderer(body, cams) as r:
        r.render(Y[:2])  # warm-up: shader compile, framebuffer allocation
        best = np.inf
        for _ in range(repeats):
            t = time.perf_counter()
            r.render(Y, depth=depth)
            best = min(best, time.perf_counter() - t)
        gl = renderer_name(r.ctx)
    return {"body": body.name, "triangles": body.n_triangles, "resolution": f"{width}x{height}",
            "cameras": len(cams), "frames": frames, "seconds": best, "frames_per_s": frames / best,
            "images_per_s": frames * len(cams) / best, "renderer": gl}
