"""Batched GL scorer backend (moderngl, OpenGL 4.5 core): many hypotheses x views in one instanced draw.

Per chunk of hypotheses: the (chunk, 17, 3, 4) bone matrices go into a float texture (one row per
hypothesis), the view matrices sit in a uniform block; one instanced draw of the rest mesh
(instance = hypothesis x view) skins the vertices in the vertex shader (only as many influences as
the body uses), projects them with the view's matrix and writes ``gl_Layer`` = instance, so each
(hypothesis, view) lands in its own layer (back faces culled, no depth test, pixel-centre
sampling). The draw needs no colour target: the fragment shader sets the pixel's bit in a layered
r32ui bitmask image (``imageAtomicOr``, so overlapping triangles count once). A compute pass then,
per (layer, row), popcounts the bits against the observed bitmask of the layer's view, adds B and H
to the layer's counts and zeroes the bits it read (no clearing pass). Only the counts (8 bytes per
layer) are read back. Chunks are bounded by GL_MAX_ARRAY_TEXTURE_LAYERS, GL_MAX_TEXTURE_SIZE, the
compute work-group count and ``max_layer_bytes``.

On llvmpipe the CPU time goes to vertex processing and triangle setup on the application thread
(~75 %: 1,160 triangles per hypothesis and view, most under 2 px), the fragment pass (~20 %) and
the reduction (~3 %).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

SHADERS = Path(__file__).resolve().parent.parent / "shaders"


def _shader(name: str) -> str:
    return (SHADERS / name).read_text()


def _create_context():
    from render.context import create_context

    return create_context()


class GlBackend:
    """R, B, H counts with OpenGL. ``cameras`` already at the scoring resolution.

    ``max_batch`` caps the hypotheses per draw (1 gives the one-at-a-time variant).
    """

    name = "gl"

    def __init__(self, body, cameras, near: float = 100.0, far: float = 20000.0, ctx=None,
                 max_batch: int | None = None, max_layer_bytes: int = 64 << 20):
        self.nv = len(cameras)
        self.width, self.height = cameras[0].width, cameras[0].height
        self._own_ctx = ctx is None
        self.ctx = _create_context() if ctx is None else ctx
        ctx = self.ctx
        try:
            if ctx.version_code < 450:
                raise RuntimeError(f"the gl scorer needs OpenGL 4.5 (compute shaders, storage buffers); this "
                                   f"context offers {ctx.version_code // 100}.{ctx.version_code % 100 // 10}; "
                                   f"use backend='cpu'")
            with ctx:
                self._setup(body, cameras, near, far, max_batch, max_layer_bytes)
        except BaseException:  # an owned context takes every object made so far with it
            if self._own_ctx:
                ctx.release()
            self.ctx = None
            raise

    def _setup(self, body, cameras, near, far, max_batch, max_layer_bytes):
        import moderngl

        ctx = self.ctx
        self.n_joints = len(body.skeleton.offsets)
        max_layers = int(ctx.info["GL_MAX_ARRAY_TEXTURE_LAYERS"])
        max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        max_views = min(max_layers, int(ctx.info["GL_MAX_UNIFORM_BLOCK_SIZE"]) // 64)
        if self.nv > max_views:
            raise ValueError(f"cameras: the gl scorer takes at most {max_views} views here "
                             f"(GL_MAX_ARRAY_TEXTURE_LAYERS, GL_MAX_UNIFORM_BLOCK_SIZE), got {self.nv}")
        per_layer = ((self.width + 31) // 32) * 4 * self.height
        layers = max(self.nv, min(max_layers, max_layer_bytes // per_layer))
        layers = min(layers, 65535 * 64 // self.height)  # reduction work groups (64 rows each) <= 65535
        self.max_chunk = max(1, min(layers // self.nv, max_size))
        if max_batch is not None:
            self.max_chunk = max(1, min(self.max_chunk, int(max_batch)))

        # each vertex's weights in decreasing order: the shader blends only the first `influences`
        weight = np.asarray(body.bone_weight, np.float32)
        order = np.argsort(-weight, axis=1, kind="stable")
        weight = np.take_along_axis(weight, order, axis=1)
        bone = np.take_along_axis(np.asarray(body.bone_index, np.int32), order, axis=1)
        self.influences = max(1, int((weight != 0).sum(axis=1).max()))
        if 3 * self.n_joints > max_size:
            raise ValueError(f"body: the gl scorer takes at most {max_size // 3} joints here, got {self.n_joints}")

        vs = _shader("scorer_skin.vert").replace("#extension GL_ARB_shader_viewport_layer_array : require",
                                                  "#extension GL_ARB_shader_viewport_layer_array : require\n"
                                                  f"#define INFLUENCES {self.influences}\n"
                                                  f"#define N_VIEWS {self.nv}", 1)
        self.prog = ctx.program(vertex_shader=vs, fragment_shader=_shader("scorer_count.frag"))
        self.mask_prog = ctx.program(vertex_shader=vs, fragment_shader=_shader("scorer_mask.frag"))
        vp = np.stack([(c.opengl_projection(near, far) @ c.view_matrix()).T for c in cameras])  # columns
        self.viewproj = ctx.buffer(np.ascontiguousarray(vp, np.float32).tobytes())  # std140 mat4[n_views]
        self.bones = ctx.texture((3 * self.n_joints, self.max_chunk), 4, dtype="f4")
        self.bones.filter = (moderngl.NEAREST, moderngl.NEAREST)
        for prog in (self.prog, self.mask_prog):
            prog["n_views"].value = self.nv
            prog["bones"].value = 2
            prog["Views"].binding = 0

        self.vbo_pos = ctx.buffer(np.ascontiguousarray(body.vertices, np.float32).tobytes())
        self.vbo_bone = ctx.buffer(np.ascontiguousarray(bone, np.int32).tobytes())
        self.vbo_w = ctx.buffer(np.ascontiguousarray(weight, np.float32).tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(body.faces, np.int32).tobytes())
        attrs = [(self.vbo_pos, "3f", "in_pos"), (self.vbo_bone, "4i", "in_bone"), (self.vbo_w, "4f", "in_weight")]
        self.vao = ctx.vertex_array(self.prog, attrs, index_buffer=self.ibo, index_element_size=4)
        self.mask_vao = ctx.vertex_array(self.mask_prog, attrs, index_buffer=self.ibo, index_element_size=4)
        self.words = (self.width + 31) // 32
        self.reduce = ctx.compute_shader(_shader("scorer_reduce.comp"))
        self.reduce["n_views"].value = self.nv
        self.reduce["words"].value = self.words
        self.reduce["height"].value = self.height
        cap = self.max_chunk * self.nv
        # the coverage bitmask starts clear and the reduction pass clears every layer it counts
        self.visited = ctx.texture_array((self.words, self.height, cap), 1,
                                         bytes(self.words * self.height * cap * 4), dtype="u4")
        self.visited_fbo = ctx.empty_framebuffer((self.width, self.height), layers=cap)
        self.counts_buf = ctx.buffer(reserve=cap * 8)
        self.obs_bits = ctx.texture_array((self.words, self.height, self.nv), 1, dtype="u4")
        self._targets: dict[int, tuple] = {}  # layer capacity -> (texture array, framebuffer)
        self.set_observed(np.zeros((self.nv, self.height, self.width), bool))

    def _set_observed(self, masks: np.ndarray) -> None:
        """masks (Nv, H, W) bool at the scoring resolution (row v = image row v)."""
        m = np.zeros((self.nv, self.height, 32 * self.words), bool)
        m[..., :self.width] = np.asarray(masks, bool)
        bits = np.packbits(m, axis=-1, bitorder="little")  # bit x & 31 of word x >> 5 = pixel x
        self.obs_bits.write(np.ascontiguousarray(bits).tobytes())
        self.obs_area = m.reshape(self.nv, -1).sum(axis=1).astype(np.int64)

    def _capacity(self, layers: int) -> int:
        cap = 1 << max(0, int(layers - 1).bit_length())  # next power of two, so clears stay small
        return max(min(cap, self.max_chunk * self.nv), layers)

    def _target(self, layers: int):
        import moderngl

        cap = self._capacity(layers)
        if cap not in self._targets:
            tex = self.ctx.texture_array((self.width, self.height, cap), 1, dtype="f1")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._targets[cap] = (tex, self.ctx.framebuffer([tex]))
        return self._targets[cap]

    def _write_bones(self, S: np.ndarray) -> None:
        """Upload the bone matrices (m, n_joints, 3, 4) of one chunk (rows 0..m-1) and bind the matrix textures."""
        m = len(S)
        self.bones.write(np.ascontiguousarray(S, np.float32).tobytes(), viewport=(0, 0, 3 * self.n_joints, m))
        self.bones.use(2)
        self.viewproj.bind_to_uniform_block(0)

    def _counts(self, S: np.ndarray) -> np.ndarray:
        """Bone matrices (n, 17, 3, 4) -> counts (n, Nv, 3) int64 in the order R, B, H."""
        import moderngl

        S = np.asarray(S)
        n = S.shape[0]
        out = np.zeros((n, self.nv, 3), np.int64)
        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.enable(moderngl.CULL_FACE)
        ctx.front_face = "cw"
        ctx.cull_face = "back"
        for s0 in range(0, n, self.max_chunk):
            s1 = min(n, s0 + self.max_chunk)
            m = s1 - s0
            layers = m * self.nv
            self._write_bones(S[s0:s1])
            self.visited.bind_to_image(0, read=True, write=True)
            self.visited_fbo.use()
            self.visited_fbo.viewport = (0, 0, self.width, self.height)
            try:
                self.vao.render(moderngl.TRIANGLES, instances=layers)
                ctx.memory_barrier()  # the bits are visible to the reduction
                self.obs_bits.bind_to_image(1, read=True, write=False)
                self.counts_buf.clear(size=layers * 8)
                self.counts_buf.bind_to_storage_buffer(1)
                self.reduce["layers"].value = layers
                self.reduce.run(group_x=(layers * self.height + 63) // 64)
                ctx.memory_barrier()
            except BaseException:  # (e.g. KeyboardInterrupt) the bits may be left set: clear them all
                self.visited.write(bytes(self.words * self.height * self.visited.layers * 4))
                raise
            bh = np.frombuffer(self.counts_buf.read(size=layers * 8), np.uint32).reshape(m, self.nv, 2)
            out[s0:s1, :, 1] = bh[..., 0]
            out[s0:s1, :, 2] = bh[..., 1]
            out[s0:s1, :, 0] = self.obs_area[None, :] - bh[..., 1]
        return out

    def _render_layers(self, S: np.ndarray) -> np.ndarray:
        """Model silhouettes (n, Nv, H, W) bool for at most one chunk of hypotheses (diagnostics, tests)."""
        import moderngl

        S = np.asarray(S)
        n = S.shape[0]
        if n > self.max_chunk:
            raise ValueError(f"hypotheses: render_layers takes at most {self.max_chunk}, got {n}")
        layers = n * self.nv
        tex, fbo = self._target(layers)
        self._write_bones(S)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        self.ctx.enable(moderngl.CULL_FACE)
        self.ctx.front_face = "cw"
        self.ctx.cull_face = "back"
        fbo.use()
        fbo.viewport = (0, 0, self.width, self.height)
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.mask_vao.render(moderngl.TRIANGLES, instances=layers)
        img = np.frombuffer(tex.read(), np.uint8).reshape(tex.layers, self.height, self.width)[:layers]
        return img.reshape(n, self.nv, self.height, self.width) > 0

    # every entry point makes this backend's context current (several contexts may live in a process)
    def set_observed(self, masks: np.ndarray) -> None:
        """masks (Nv, H, W) bool at the scoring resolution (row v = image row v)."""
        with self.ctx:
            self._set_observed(masks)

    def counts(self, S: np.ndarray) -> np.ndarray:
        """Bone matrices (n, 17, 3, 4) -> counts (n, Nv, 3) int64 in the order R, B, H."""
        with self.ctx:
            return self._counts(S)

    def render_layers(self, S: np.ndarray) -> np.ndarray:
        """Model silhouettes (n, Nv, H, W) bool for at most one chunk of hypotheses (diagnostics, tests)."""
        with self.ctx:
            return self._render_layers(S)

    def release(self) -> None:
        if self.ctx is None:
            return
        with self.ctx:
            self._release_objects()
        if self._own_ctx:
            self.ctx.release()
        self.ctx = None

    def _release_objects(self) -> None:
        for tex, fbo in self._targets.values():
            fbo.release()
            tex.release()
        self._targets.clear()
        for obj in (self.vao, self.mask_vao, self.vbo_pos, self.vbo_bone, self.vbo_w, self.ibo, self.bones, self.viewproj,
                    self.counts_buf, self.obs_bits, self.visited, self.visited_fbo, self.reduce, self.prog,
                    self.mask_prog):
            obj.release()
