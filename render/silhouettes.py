"""Off-screen rendering of a skinned body: silhouettes, camera depth (mm) and body-part labels.

One instanced draw covers many (frame, camera) images: the skinning matrices of all frames live in
a float texture, each instance is one camera image drawn into its own layer of a layered
framebuffer (``gl_Layer``), read back once per pass. Every image has the same window origin, so
its bytes do not depend on the batch it was rendered in. The projection is exactly
``Camera.opengl_projection`` (pixel-centre sampling, no multisampling): a pixel is set iff its
centre is covered by the posed body. The nearest surface is kept by MIN blending of one float key
per pixel (camera z with the part label in its low mantissa bits), so no depth buffer is needed
and the result does not depend on the drawing order.

    with Renderer(get_body("S1"), humaneva3(160, 120)) as r:
        out = r.render(Y)               # out["silhouette"]: (n, C, H, W) bool

Create Renderers (and their GL context) inside the process that uses them (spawn workers).
"""
from __future__ import annotations

from importlib import resources

import moderngl
import numpy as np

from render.context import create_context, renderer_name
from scenes import layout
from scenes.body import BodyMesh
from scenes.cameras import Camera
from render.kinematics import skinning_matrices
from scenes.skeleton import J

MAX_PASS_BYTES = 64 << 20  # read-back size of one pass (float32 per pixel)
_LABEL_COLS = 4096
_LABEL_BITS = 31  # low mantissa bits of the key holding the part label
_BACKGROUND = np.float32(3.0e38)


def load_shader(name: str) -> str:
    """Text of a GLSL file in render/shaders/."""
    return resources.files("render").joinpath("shaders", name).read_text()


class Renderer:
    """Renders one body seen by cameras of a common resolution; owns its GL objects.

    ``near``/``far`` clip planes in mm. If ``ctx`` is None a standalone EGL context is created and
    released with the renderer.
    """

    def __init__(self, body: BodyMesh, cameras: list[Camera], ctx: moderngl.Context | None = None,
                 near: float = 100.0, far: float = 20000.0, max_layers: int | None = None):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("cameras: expected at least one camera")
        res = {c.resolution for c in cameras}
        if len(res) != 1:
            raise ValueError(f"cameras: all cameras must share one resolution, got {sorted(res)}")
        if not 0 < near < far:
            raise ValueError(f"near/far: expected 0 < near < far (mm), got {near}, {far}")
        if body.n_triangles and int(body.face_part.max()) > _LABEL_BITS:
            raise ValueError(f"body {body.name}: field 'face_part' must hold labels <= {_LABEL_BITS}")
        self.body, self.cameras = body, cameras
        self.width, self.height = res.pop()
        self._own_ctx = ctx is None
        self._objects: list = []
        self._fbos: dict = {}
        self.ctx = create_context() if ctx is None else ctx
        try:
            with self.ctx:  # make it current: another context may have been created since
                self._build(body, cameras, near, far, max_layers)
        except BaseException:
            self.release()
            raise

    def _build(self, body: BodyMesh, cameras: list[Camera], near: float, far: float, max_layers) -> None:
        """Shaders, buffers and textures of this renderer (its context is current)."""
        ctx = self.ctx
        if "GL_ARB_shader_viewport_layer_array" not in ctx.extensions:
            raise RuntimeError(f"Renderer: the GL driver ({renderer_name(ctx)}) lacks "
                               "GL_ARB_shader_viewport_layer_array (Mesa >= 18 or a recent GPU driver has it)")
        limit = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        if self.width > limit or self.height > limit:
            raise ValueError(f"cameras: resolution {self.width}x{self.height} exceeds the GL limit {limit} px")
        layers = min(int(ctx.info["GL_MAX_ARRAY_TEXTURE_LAYERS"]), MAX_PASS_BYTES // (4 * self.width * self.height))
        self.max_layers = max(1, min(layers, max_layers or layers))  # images per pass

        vert = load_shader("body.vert")
        self.prog = self._keep(ctx.program(vertex_shader=vert, fragment_shader=load_shader("body.frag")))
        self.mask_prog = self._keep(ctx.program(vertex_shader=vert, fragment_shader=load_shader("body_mask.frag")))
        b = body
        self._vbo = self._keep(ctx.buffer(np.ascontiguousarray(b.vertices, dtype="f4")))
        self._bbo = self._keep(ctx.buffer(np.ascontiguousarray(b.bone_index, dtype="i4")))
        self._wbo = self._keep(ctx.buffer(np.ascontiguousarray(b.bone_weight, dtype="f4")))
        self._ibo = self._keep(ctx.buffer(np.ascontiguousarray(b.faces, dtype="u4")))
        attrs = [(self._vbo, "3f", "in_pos"), (self._bbo, "4i", "in_bone"), (self._wbo, "4f", "in_weight")]
        self.vao, self.mask_vao = (self._keep(ctx.vertex_array(p, attrs, index_buffer=self._ibo, index_element_size=4))
                                   for p in (self.prog, self.mask_prog))
        F = b.n_triangles
        lab = np.zeros(((F + _LABEL_COLS - 1) // _LABEL_COLS) * _LABEL_COLS, np.uint8)
        lab[:F] = b.face_part
        self._labels = self._keep(ctx.texture((_LABEL_COLS, len(lab) // _LABEL_COLS), 1, lab.tobytes(), dtype="u1"))
        PV = np.stack([c.opengl_projection(near, far) @ c.view_matrix() for c in cameras])  # (C, 4, 4)
        self._cams = self._keep(ctx.texture((4, len(cameras)), 4, PV.astype("f4").tobytes(), dtype="f4"))
        for t in (self._labels, self._cams):
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._bones = None
        for p in (self.prog, self.mask_prog):
            p["n_cams"].value = len(cameras)
            p["bones"].value, p["cams"].value = 0, 1
        self.prog["face_part"].value = 2

    # -- resources -------------------------------------------------------------------------------
    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def _fbo(self, layers: int, keyed: bool):
        """Layered framebuffer: float32 keys (depth + label) or one-byte masks."""
        if (layers, keyed) not in self._fbos:
            tex = self._keep(self.ctx.texture_array((self.width, self.height, layers), 1,
                                                    dtype="f4" if keyed else "f1"))
            self._fbos[layers, keyed] = (self._keep(self.ctx.framebuffer([tex])), tex)
        return self._fbos[layers, keyed]

    def release(self) -> None:
        """Free every GL object (and the context if this renderer created it). Idempotent."""
        alive = self.ctx is not None and not isinstance(self.ctx.mglo, moderngl.InvalidObject)
        if self._objects and alive:  # a shared context released first took our objects with it
            with self.ctx:
                for obj in reversed(self._objects):
                    obj.release()
        self._objects.clear()
        self._fbos.clear()
        if self._own_ctx and alive:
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
        with self.ctx:  # current for this call, whatever context was used last in this thread
            return self._render(Y, depth, parts)

    def _render(self, Y, depth: bool, parts: bool) -> dict:
        Y = layout.validate_poses(Y, "poses")
        n, C, H, W = len(Y), len(self.cameras), self.height, self.width
        keyed = depth or parts
        sil = np.empty((n * C, H, W), bool)
        z = np.empty((n * C, H, W), np.float32) if depth else None
        lab = np.empty((n * C, H, W), np.uint8) if parts else None
        prog, vao = (self.prog, self.vao) if keyed else (self.mask_prog, self.mask_vao)
        S = skinning_matrices(Y, self.body.skeleton).astype("f4")  # (n, J, 3, 4)
        ctx = self.ctx
        frames_per_tex = max(1, min(n, int(ctx.info["GL_MAX_TEXTURE_SIZE"])))
        layers = min(self.max_layers, 1 << (n * C - 1).bit_length())  # powers of two: few framebuffers
        ctx.disable(moderngl.DEPTH_TEST)
        ctx.enable(moderngl.CULL_FACE | moderngl.BLEND)
        ctx.front_face, ctx.cull_face = "cw", "back"
        ctx.blend_equation = moderngl.MIN
        ctx.blend_func = moderngl.ONE, moderngl.ONE
        for f0 in range(0, n, frames_per_tex):
            f1 = min(n, f0 + frames_per_tex)
            self._upload_bones(S[f0:f1])
            prog["first_frame"].value = f0
            for i0 in range(f0 * C, f1 * C, layers):
                count = min(layers, f1 * C - i0)
                fbo, tex = self._fbo(layers, keyed)
                fbo.use()
                fbo.clear(float(_BACKGROUND) if keyed else 1.0)
                self._bones.use(0)
                self._cams.use(1)
                self._labels.use(2)
                prog["first_image"].value = i0
                vao.render(moderngl.TRIANGLES, instances=count)
                raw = tex.read(alignment=1)
                sl = slice(i0, i0 + count)
                if not keyed:
                    sil[sl] = np.frombuffer(raw, np.uint8, count * H * W).reshape(count, H, W) == 0
                    continue
                key = np.frombuffer(raw, np.float32, count * H * W).reshape(count, H, W)
                sil[sl] = fg = key < _BACKGROUND
                bits = key.view(np.uint32)
                if depth:
                    np.multiply((bits & ~np.uint32(_LABEL_BITS)).view(np.float32), fg, out=z[sl])
                if parts:
                    np.multiply(bits & _LABEL_BITS, fg, out=lab[sl], casting="unsafe")
        ctx.disable(moderngl.BLEND)
        out = {"silhouette": sil.reshape(n, C, H, W)}
        if depth:
            out["depth"] = z.reshape(n, C, H, W)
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
