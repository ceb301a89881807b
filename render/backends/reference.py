"""Reference scorer backend: pyrender, one ``OffscreenRenderer`` render per hypothesis per view.

This is the scorer a user would write by hand and the yardstick of ``gidrmbo bench scorer``; it is
slow on purpose. pyrender runs in its own spawned process (pyrender and moderngl do not share a
process well); the hypotheses' posed vertices are sent to it and the counts come back.

Install: ``pip install pyrender==0.1.45`` then ``pip install -U 'PyOpenGL>=3.1.7,<3.2'`` (pyrender
pins PyOpenGL 3.1.0, which cannot open EGL/OSMesa contexts on current Mesa). The worker sets
``np.infty = np.inf`` before importing pyrender (NumPy 2 removed it; pyrender's bounds code uses it)
and ``PYOPENGL_PLATFORM=egl`` unless it is set already (``osmesa`` works too with Debian
``libosmesa6``).

Sampling: pyrender draws with 4x MSAA and its depth read-back keeps sample 0, which lies at
(0.375, 0.125) of the pixel in GL window coordinates (origin at the pixel's bottom-left corner,
y up), i.e. (-0.125, +0.375) px from the centre in image coordinates (v down). ``sample_offset``
shifts the principal point by that much, so the reference samples at pixel centres like the other
backends (measured: identical masks to ``gl``); ``sample_offset=(0, 0)`` gives raw pyrender.
"""
from __future__ import annotations

import multiprocessing as mp
import os

import numpy as np

from render.backends import HostKinematics

# where pyrender's kept sample lies relative to the pixel centre, in image px (u right, v down)
SAMPLE0_OFFSET = (0.375 - 0.5, 0.5 - 0.125)


def _worker(conn, width, height, faces, cams, near, far, platform):
    """Process body: owns the pyrender context. cams = [(fx, fy, cx, cy, pose 4x4)]."""
    os.environ.setdefault("PYOPENGL_PLATFORM", platform)
    try:
        np.infty = np.inf  # NumPy 2 removed it; pyrender 0.1.45 uses it
        import pyrender
        import trimesh

        renderer = pyrender.OffscreenRenderer(width, height)
        scene = pyrender.Scene()
        cam_nodes = []
        for fx, fy, cx, cy, pose in cams:
            cam = pyrender.IntrinsicsCamera(fx, fy, cx, cy, znear=near, zfar=far)
            cam_nodes.append(scene.add(cam, pose=pose))
        conn.send(("ready", None))
    except Exception as exc:  # report the first line to the parent
        conn.send(("error", f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"))
        return
    obs = np.zeros((len(cams), height, width), bool)
    flags = pyrender.RenderFlags.DEPTH_ONLY
    while True:
        cmd, arg = conn.recv()
        if cmd == "close":
            renderer.delete()
            conn.send(("ok", None))
            return
        if cmd == "observe":
            obs = arg
            conn.send(("ok", None))
            continue
        verts = arg  # (n, V, 3) float32, posed, world mm
        n, nv = len(verts), len(cams)
        if cmd == "render":
            out = np.zeros((n, nv, height, width), bool)
        else:
            out = np.zeros((n, nv, 3), np.int64)
        for i in range(n):
            mesh = pyrender.Mesh.from_trimesh(trimesh.Trimesh(verts[i], faces, process=False), smooth=False)
            node = scene.add(mesh)
            for k, cn in enumerate(cam_nodes):
                scene.main_camera_node = cn
                sil = renderer.render(scene, flags=flags) > 0
                if cmd == "render":
                    out[i, k] = sil
                else:
                    h = int(np.count_nonzero(sil & obs[k]))
                    out[i, k] = (int(np.count_nonzero(obs[k])) - h, int(np.count_nonzero(sil)) - h, h)
            scene.remove_node(node)
        conn.send(("ok", out))


class ReferenceBackend(HostKinematics):
    """R, B, H counts with pyrender in a spawned worker process. ``cameras`` at the scoring resolution."""

    name = "reference"

    def __init__(self, body, cameras, near: float = 100.0, far: float = 20000.0,
                 sample_offset: tuple[float, float] = SAMPLE0_OFFSET, platform: str = "egl", timeout: float = 120.0):
        self.nv = len(cameras)
        self.width, self.height = cameras[0].width, cameras[0].height
        self.timeout = timeout
        self.skeleton = body.skeleton
        self.rest = np.asarray(body.vertices, np.float64)
        self.bidx = np.asarray(body.bone_index, np.int64)
        self.bw = np.asarray(body.bone_weight, np.float64)
        flip = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV camera axes -> OpenGL camera axes
        cams = []
        for c in cameras:
            if abs(c.K[0, 1]) > 1e-9:
                raise ValueError(f"camera {c.name}: field 'K' has skew; the reference backend (pyrender) cannot draw it")
            # pyrender: window x = cx + fx X/Z with pixel centres at +0.5; image coords have centres at integers
            cx = c.K[0, 2] + 0.5 + sample_offset[0]
            cy = c.K[1, 2] + 0.5 + sample_offset[1]
            cams.append((c.K[0, 0], c.K[1, 1], cx, cy, np.linalg.inv(c.view_matrix()) @ flip))
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_worker, daemon=True,
                                 args=(child, self.width, self.height, np.asarray(body.faces, np.int64), cams,
                                       float(near), float(far), platform))
        self._proc.start()
        child.close()
        status, msg = self._recv()
        if status != "ready":
            self.release()
            raise RuntimeError(f"reference backend: pyrender could not start ({msg}); install it with "
                               f"pip install pyrender==0.1.45 && pip install -U 'PyOpenGL>=3.1.7,<3.2'")
        self.obs_area = np.zeros(self.nv, np.int64)

    def _recv(self):
        if not self._conn.poll(self.timeout):
            raise RuntimeError(f"reference backend: the pyrender worker did not answer within {self.timeout:.0f} s")
        return self._conn.recv()

    def _call(self, cmd, arg):
        self._conn.send((cmd, arg))
        status, out = self._recv()
        if status != "ok":
            raise RuntimeError(f"reference backend: {out}")
        return out

    def set_observed(self, masks: np.ndarray) -> None:
        m = np.ascontiguousarray(masks, bool)
        self.obs_area = m.reshape(self.nv, -1).sum(axis=1).astype(np.int64)
        self._call("observe", m)

    def _posed(self, S: np.ndarray) -> np.ndarray:
        rest_h = np.concatenate([self.rest, np.ones((len(self.rest), 1))], axis=1)
        per_bone = np.einsum("njab,vb->njva", S, rest_h)  # (n, J, V, 3)
        v = np.arange(len(self.rest))
        out = np.zeros((S.shape[0], len(self.rest), 3))
        for q in range(self.bidx.shape[1]):
            out += self.bw[None, :, q, None] * per_bone[:, self.bidx[:, q], v]
        return out.astype(np.float32)

    def counts_skinned(self, S: np.ndarray) -> np.ndarray:
        """Bone matrices (n, 17, 3, 4) -> counts (n, Nv, 3) int64 in the order R, B, H."""
        S = np.asarray(S, np.float64)
        parts = [self._call("counts", self._posed(S[i:i + 32])) for i in range(0, S.shape[0], 32)]
        return np.concatenate(parts) if parts else np.zeros((0, self.nv, 3), np.int64)

    def render(self, S: np.ndarray) -> np.ndarray:
        """Model silhouettes (n, Nv, H, W) bool as pyrender draws them."""
        S = np.asarray(S, np.float64)
        if S.shape[0] == 0:
            return np.zeros((0, self.nv, self.height, self.width), bool)
        return self._call("render", self._posed(S))

    def release(self) -> None:
        if self._proc is None:
            return
        try:
            if self._proc.is_alive():
                self._conn.send(("close", None))
                self._conn.poll(10)
        except (OSError, EOFError, BrokenPipeError):
            pass
        self._proc.join(10)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
        self._conn.close()
        self._proc = None
