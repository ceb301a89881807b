"""Batched GL scorer backend (moderngl, OpenGL 4.5 core): many hypotheses x views in one instanced draw.

Per chunk of hypotheses, only the poses go up and only the counts come back:

1. forward kinematics (``scorer_fk.comp``, one invocation per hypothesis, float32) turns the
   (chunk, 40) poses into the 3x4 skinning matrices of every joint, written straight into the
   float texture the draw reads (one row per hypothesis). With ``device_fk=False`` the host
   computes them instead (:mod:`render.kinematics`) and uploads the matrices.
2. one instanced draw of the rest mesh (instance = hypothesis x view) skins the vertices in the
   vertex shader (only as many influences as the body uses), projects them with the view's matrix
   (a uniform block) and writes ``gl_Layer`` = instance, so each (hypothesis, view) lands in its own
   layer (back faces culled, no depth test, pixel-centre sampling). The draw needs no colour target:
   the fragment shader sets the pixel's bit in a layered r32ui bitmask image (``imageAtomicOr``, so
   overlapping triangles count once).
3. a compute pass, per (layer, row), popcounts the bits against the observed bitmask of the layer's
   view, adds B and H to the layer's counts and zeroes the bits it read (no clearing pass).
4. the counts (8 bytes per layer) are read back.

Chunks are bounded by GL_MAX_ARRAY_TEXTURE_LAYERS, GL_MAX_TEXTURE_SIZE, the compute work-group count
and ``max_layer_bytes``. Poses, bone texture and counts buffer are double-buffered: chunk k+1 is
uploaded and queued before chunk k's counts are read back, so the device works on one chunk while
the host waits for (and, with host FK, prepares) the other.

On llvmpipe the CPU time goes to vertex processing and triangle setup on the application thread
(~75 %: 1,160 triangles per hypothesis and view, most under 2 px), the fragment pass (~20 %) and
the reduction (~3 %).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from render.backends import HostKinematics

SHADERS = Path(__file__).resolve().parent.parent / "shaders"
STAGES = ("fk", "upload", "draw", "reduce", "readback")  # the phases `profile` times


def _shader(name: str) -> str:
    return (SHADERS / name).read_text()


def _with_defines(source: str, **defines) -> str:
    """GLSL source with ``#define NAME value`` lines inserted after the #version / #extension lines."""
    lines = source.splitlines()
    at = max(i for i, ln in enumerate(lines) if ln.startswith(("#version", "#extension"))) + 1
    return "\n".join(lines[:at] + [f"#define {k} {v}" for k, v in defines.items()] + lines[at:]) + "\n"


def _create_context():
    from render.context import create_context

    return create_context()


def rig_buffer_bytes(skeleton) -> bytes:
    """The FK pass's joint table (std430 ``Joint[J]``, 96 bytes each): DOF slots + parent, slot axes,
    offset and rest position (mm), as float32 / int32."""
    from scenes import skeleton as sk

    J = len(skeleton.offsets)
    rec = np.zeros(J, np.dtype([("dof", "<i4", 4), ("axis", "<f4", (3, 4)), ("offset", "<f4", 4),
                                ("rest", "<f4", 4)]))
    rec["dof"][:, :3] = sk.SLOT_DOF
    rec["dof"][:, 3] = sk.PARENT
    rec["axis"][..., :3] = sk.SLOT_AXIS
    rec["offset"][:, :3] = skeleton.offsets
    rec["rest"][:, :3] = skeleton.rest_positions
    assert rec.itemsize == 96
    return rec.tobytes()


class _Slot:
    """One of the two in-flight chunk buffers: poses (device FK), bone texture, counts."""

    def __init__(self, ctx, n_joints: int, chunk: int, layers: int, dim: int):
        import moderngl

        self.poses = ctx.buffer(reserve=chunk * dim * 4)
        self.which = ctx.buffer(bytes(chunk * 4))  # observation set per hypothesis (int32), zeros
        self.which_dirty = False  # True while `which` holds a grouped call's sets (else all zeros)
        self.bones = ctx.texture((3 * n_joints, chunk), 4, dtype="f4")
        self.bones.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.counts = ctx.buffer(reserve=layers * 8)

    def release(self):
        for obj in (self.poses, self.which, self.bones, self.counts):
            obj.release()


class GlBackend(HostKinematics):
    """R, B, H counts with OpenGL. ``cameras`` already at the scoring resolution.

    ``max_batch`` caps the hypotheses per draw (1 gives the one-at-a-time variant); ``device_fk``
    (default True) runs the forward kinematics on the device, False computes it on the host.
    """

    name = "gl"

    def __init__(self, body, cameras, near: float = 100.0, far: float = 20000.0, ctx=None,
                 max_batch: int | None = None, max_layer_bytes: int = 64 << 20, device_fk: bool = True):
        self.nv = len(cameras)
        self.width, self.height = cameras[0].width, cameras[0].height
        self.skeleton = body.skeleton
        self.device_fk = bool(device_fk)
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
        from scenes import layout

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

        vs = _with_defines(_shader("scorer_skin.vert"), INFLUENCES=self.influences, N_VIEWS=self.nv)
        self.prog = ctx.program(vertex_shader=vs, fragment_shader=_shader("scorer_count.frag"))
        self.mask_prog = ctx.program(vertex_shader=vs, fragment_shader=_shader("scorer_mask.frag"))
        vp = np.stack([(c.opengl_projection(near, far) @ c.view_matrix()).T for c in cameras])  # columns
        self.viewproj = ctx.buffer(np.ascontiguousarray(vp, np.float32).tobytes())  # std140 mat4[n_views]
        for prog in (self.prog, self.mask_prog):
            prog["n_views"].value = self.nv
            prog["bones"].value = 2
            prog["Views"].binding = 0
        self.fk = ctx.compute_shader(_with_defines(_shader("scorer_fk.comp"), N_JOINTS=self.n_joints,
                                                   STATE_DIM=layout.STATE_DIM))
        self.rig = ctx.buffer(rig_buffer_bytes(body.skeleton))
        self.state_dim = layout.STATE_DIM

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
        self._slots = [_Slot(ctx, self.n_joints, self.max_chunk, cap, self.state_dim) for _ in range(2)]
        self.max_sets = max(1, max_layers // self.nv)  # observation sets one call can hold
        self.obs_bits = ctx.texture_array((self.words, self.height, self.nv), 1, dtype="u4")
        self._targets: dict[int, tuple] = {}  # layer capacity -> (texture array, framebuffer)
        self.set_observed(np.zeros((self.nv, self.height, self.width), bool))

    def _set_observed(self, masks: np.ndarray) -> None:
        """masks (Nv, H, W) bool at the scoring resolution (row v = image row v); or (K, Nv, H, W):
        K observation sets (:meth:`counts_grouped`)."""
        masks = np.asarray(masks, bool)
        sets = 1 if masks.ndim == 3 else masks.shape[0]
        m = np.zeros((sets * self.nv, self.height, 32 * self.words), bool)
        m[..., :self.width] = masks.reshape(sets * self.nv, self.height, self.width)
        bits = np.packbits(m, axis=-1, bitorder="little")  # bit x & 31 of word x >> 5 = pixel x
        if self.obs_bits.layers < sets * self.nv:  # grow (powers of two) to hold every set
            layers = min(self.max_sets, 1 << int(sets - 1).bit_length()) * self.nv
            self.obs_bits.release()
            self.obs_bits = self.ctx.texture_array((self.words, self.height, layers), 1, dtype="u4")
        self.obs_bits.write(np.ascontiguousarray(bits).tobytes(), viewport=(0, 0, 0, self.words, self.height,
                                                                             sets * self.nv))
        self.obs_area = m.reshape(sets, self.nv, -1).sum(axis=2).astype(np.int64)  # (K, Nv)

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

    # --- the stages of one chunk (m hypotheses in `slot`) ---------------------------------------------
    def _upload(self, slot: _Slot, chunk: np.ndarray) -> None:
        """Poses (m, 40) (device FK) or bone matrices (m, J, 3, 4) (host FK) of one chunk into the slot."""
        data = np.ascontiguousarray(chunk, np.float32)
        if chunk.ndim == 2:
            slot.poses.write(data.tobytes())
        else:
            slot.bones.write(data.tobytes(), viewport=(0, 0, 3 * self.n_joints, len(chunk)))

    def _fk(self, slot: _Slot, m: int) -> None:
        """The FK pass: the slot's m poses -> its bone texture rows 0..m-1."""
        self.rig.bind_to_storage_buffer(2)
        slot.poses.bind_to_storage_buffer(3)
        slot.bones.bind_to_image(3, read=False, write=True)
        self.fk["n_hyp"].value = m
        self.fk.run(group_x=(m + 63) // 64)
        self.ctx.memory_barrier()  # the matrices are visible to the draw's texel fetches

    def _bind_draw_state(self, slot: _Slot) -> None:
        import moderngl

        slot.bones.use(2)
        self.viewproj.bind_to_uniform_block(0)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        self.ctx.enable(moderngl.CULL_FACE)
        self.ctx.front_face = "cw"
        self.ctx.cull_face = "back"

    def _draw(self, slot: _Slot, m: int) -> None:
        """The coverage draw of m hypotheses x views into the bitmask."""
        import moderngl

        self._bind_draw_state(slot)
        self.visited.bind_to_image(0, read=True, write=True)
        self.visited_fbo.use()
        self.visited_fbo.viewport = (0, 0, self.width, self.height)
        self.vao.render(moderngl.TRIANGLES, instances=m * self.nv)
        self.ctx.memory_barrier()  # the bits are visible to the reduction

    def _reduce(self, slot: _Slot, m: int) -> None:
        """Popcount the bitmask against the observation into the slot's counts (and clear it)."""
        layers = m * self.nv
        slot.which.bind_to_storage_buffer(4)
        self.obs_bits.bind_to_image(1, read=True, write=False)
        self.visited.bind_to_image(0, read=True, write=True)
        slot.counts.clear(size=layers * 8)
        slot.counts.bind_to_storage_buffer(1)
        self.reduce["layers"].value = layers
        self.reduce.run(group_x=(layers * self.height + 63) // 64)
        self.ctx.memory_barrier()

    def _readback(self, slot: _Slot, m: int, out: np.ndarray, which: np.ndarray | None = None) -> None:
        """The slot's counts (m, Nv) -> out (m, Nv, 3) R, B, H (``which``: the chunk's observation sets)."""
        bh = np.frombuffer(slot.counts.read(size=m * self.nv * 8), np.uint32).reshape(m, self.nv, 2)
        out[:, :, 1] = bh[..., 0]
        out[:, :, 2] = bh[..., 1]
        out[:, :, 0] = (self.obs_area[0][None, :] if which is None else self.obs_area[which]) - bh[..., 1]

    def _set_which(self, slot: _Slot, which: np.ndarray | None, m: int) -> None:
        """The chunk's observation set per hypothesis into the slot (zeros: the one observation)."""
        if which is None:
            if slot.which_dirty:
                slot.which.write(bytes(slot.which.size))
                slot.which_dirty = False
            return
        slot.which.write(np.ascontiguousarray(which, np.int32).tobytes())
        slot.which_dirty = True

    def _prepare(self, Y: np.ndarray) -> np.ndarray:
        """What goes up for a chunk: the poses themselves (device FK) or their bone matrices (host)."""
        return Y if self.device_fk else self._skin(Y)

    def _load(self, slot: _Slot, Y: np.ndarray) -> None:
        self._upload(slot, self._prepare(Y))
        if self.device_fk:
            self._fk(slot, len(Y))

    def _counts(self, Y: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        n = len(Y)
        out = np.zeros((n, self.nv, 3), np.int64)
        pending = None

        def read(p):
            slot, a, b = p
            self._readback(slot, b - a, out[a:b], None if which is None else which[a:b])

        try:
            for k, s0 in enumerate(range(0, n, self.max_chunk)):
                s1 = min(n, s0 + self.max_chunk)
                slot = self._slots[k % 2]
                self._load(slot, Y[s0:s1])
                self._set_which(slot, None if which is None else which[s0:s1], s1 - s0)
                self._draw(slot, s1 - s0)
                self._reduce(slot, s1 - s0)
                if pending is not None:  # chunk k is queued: now wait for chunk k-1's counts
                    read(pending)
                pending = (slot, s0, s1)
            if pending is not None:
                read(pending)
        except BaseException:  # (e.g. KeyboardInterrupt) the bits may be left set: clear them all
            self.visited.write(bytes(self.words * self.height * self.visited.layers * 4))
            raise
        return out

    def _render_chunk(self, slot: _Slot, m: int) -> np.ndarray:
        """Model silhouettes (m, Nv, H, W) bool of the m hypotheses loaded in ``slot``."""
        import moderngl

        layers = m * self.nv
        tex, fbo = self._target(layers)
        self._bind_draw_state(slot)
        fbo.use()
        fbo.viewport = (0, 0, self.width, self.height)
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.mask_vao.render(moderngl.TRIANGLES, instances=layers)
        img = np.frombuffer(tex.read(), np.uint8).reshape(tex.layers, self.height, self.width)[:layers]
        return img.reshape(m, self.nv, self.height, self.width) > 0

    def _silhouettes(self, Y: np.ndarray, host_matrices: bool = False) -> np.ndarray:
        parts = []
        for s0 in range(0, len(Y), self.max_chunk):
            chunk = Y[s0:s0 + self.max_chunk]
            if host_matrices:
                self._upload(self._slots[0], chunk)
            else:
                self._load(self._slots[0], chunk)
            parts.append(self._render_chunk(self._slots[0], len(chunk)))
        return np.concatenate(parts)

    def _profile(self, Y: np.ndarray) -> dict:
        """Seconds per stage (``STAGES``) for one chunk of Y, the device drained after each stage."""
        Y = Y[:self.max_chunk]
        m, slot, ctx = len(Y), self._slots[0], self.ctx
        self._set_which(slot, None, m)  # against the one observation
        out = np.zeros((m, self.nv, 3), np.int64)
        t = {}

        def timed(stage, fn, *a):
            ctx.finish()
            t0 = time.perf_counter()
            r = fn(*a)
            ctx.finish()
            t[stage] = t.get(stage, 0.0) + time.perf_counter() - t0
            return r

        if self.device_fk:
            timed("upload", self._upload, slot, Y)
            timed("fk", self._fk, slot, m)
        else:
            S = timed("fk", self._skin, Y)
            timed("upload", self._upload, slot, S)
        timed("draw", self._draw, slot, m)
        timed("reduce", self._reduce, slot, m)
        timed("readback", self._readback, slot, m, out)
        return {"hypotheses": m, **{s: t[s] for s in STAGES}}

    # every entry point makes this backend's context current (several contexts may live in a process)
    def set_observed(self, masks: np.ndarray) -> None:
        """masks (Nv, H, W) bool at the scoring resolution (row v = image row v)."""
        with self.ctx:
            self._set_observed(masks)
            self._grouped = False

    def counts(self, Y: np.ndarray) -> np.ndarray:
        """Poses (n, 40) -> counts (n, Nv, 3) int64 in the order R, B, H."""
        with self.ctx:
            if getattr(self, "_grouped", False):
                raise RuntimeError("gl: counts() after counts_grouped(); call set_observed() first")
            return self._counts(np.asarray(Y))

    def counts_grouped(self, Y: np.ndarray, observations: np.ndarray, which: np.ndarray) -> np.ndarray:
        """Poses (n, 40), observation sets (K, Nv, H, W) bool, ``which`` (n,) in [0, K) -> counts (n, Nv, 3):
        the hypotheses of several frames (or trackers) in one draw. Replaces the observed masks (call
        :meth:`set_observed` before the next :meth:`counts`)."""
        observations = np.asarray(observations, bool)
        which = np.asarray(which, np.int64)
        if observations.shape[0] > self.max_sets:  # more sets than layers: in groups of max_sets
            out = np.zeros((len(Y), self.nv, 3), np.int64)
            for g0 in range(0, observations.shape[0], self.max_sets):
                sel = (which >= g0) & (which < g0 + self.max_sets)
                if sel.any():
                    out[sel] = self.counts_grouped(np.asarray(Y)[sel], observations[g0:g0 + self.max_sets],
                                                   which[sel] - g0)
            return out
        with self.ctx:
            self._set_observed(observations)
            self._grouped = True
            return self._counts(np.asarray(Y), which)

    def silhouettes(self, Y: np.ndarray) -> np.ndarray:
        """Poses (n, 40) -> model silhouettes (n, Nv, H, W) bool (FK where ``device_fk`` says)."""
        with self.ctx:
            return self._silhouettes(np.asarray(Y))

    def render(self, S: np.ndarray) -> np.ndarray:
        """Bone matrices (n, J, 3, 4) from the host -> model silhouettes (n, Nv, H, W) bool (tests)."""
        with self.ctx:
            return self._silhouettes(np.asarray(S), host_matrices=True)

    def profile(self, Y: np.ndarray) -> dict:
        """{"hypotheses": m, stage: seconds} for one chunk of poses Y (the first ``max_chunk``), with
        the device drained between stages, so the split is the device's (benchmarks)."""
        with self.ctx:
            return self._profile(np.asarray(Y))

    def fk_matrices(self, Y: np.ndarray) -> np.ndarray:
        """The device FK pass's skinning matrices (n, J, 3, 4) float32 for poses Y (tests)."""
        out = []
        with self.ctx:
            for s0 in range(0, len(Y), self.max_chunk):
                chunk = np.asarray(Y[s0:s0 + self.max_chunk])
                self._upload(self._slots[0], chunk)
                self._fk(self._slots[0], len(chunk))
                rows = np.frombuffer(self._slots[0].bones.read(), np.float32)
                out.append(rows.reshape(self.max_chunk, self.n_joints, 3, 4)[:len(chunk)].copy())
        return np.concatenate(out)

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
        for slot in self._slots:
            slot.release()
        for obj in (self.vao, self.mask_vao, self.vbo_pos, self.vbo_bone, self.vbo_w, self.ibo, self.viewproj,
                    self.obs_bits, self.visited, self.visited_fbo, self.reduce, self.fk, self.rig, self.prog,
                    self.mask_prog):
            obj.release()
