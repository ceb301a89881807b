"""Compiled CPU scorer backend: numba rasteriser that counts R, B, H in the same loop as it draws.

Parallel over hypotheses (``prange`` over blocks of hypotheses, scratch buffers per block). Per
hypothesis: linear-blend skinning of the rest mesh with the (17, 3, 4) bone matrices, projection to
each view, back-face culling, and rasterisation at pixel centres with the rule a GL rasteriser uses:
window coordinates snapped to 1/256 px (8 sub-pixel bits), exact integer edge functions and a
top-left fill convention, so shared edges are drawn once and the result matches ``gl`` to a handful
of pixels. Two exact paths give the same pixels:

- contour (closed 2-manifold meshes, the default): only the contour edges (between a front and a
  back face, ~220 of 1,740 edges for the coarse body) are walked; each adds +-1 where it crosses a
  sample row and a prefix sum along the row gives the number of front faces over every pixel
  centre (the winding number); silhouette = count > 0. Edges shared by two front faces cancel
  exactly because both use the same integer edge test.
- triangles (open meshes, views where some vertex needs clipping): every front face is rasterised
  into a coverage buffer (branch-free OR), counted and cleared over the union box.

Either way each pixel counts once per (hypothesis, view) with no depth test.

Triangles that cross the near (100 mm) or far (20 m) plane are clipped in homogeneous coordinates
like GL does; window coordinates are clamped to +-2**21 px so absurd poses cannot overflow int64.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from render.backends import HostKinematics

SHIFT = 8
SUB = 1 << SHIFT  # sub-pixel steps per pixel (8 bits, as llvmpipe and most GPUs)
_CLAMP = float(1 << 29)  # fixed-point clamp, 2**21 px


@nb.njit(cache=True, inline="always")
def _fix(x, w):
    """Homogeneous image coordinate x/w (pixel centres at integers) -> fixed-point window coordinate."""
    return _fix_inv(x, 1.0 / w)


@nb.njit(cache=True, inline="always")
def _fix_inv(x, inv_w):
    f = (x * inv_w + 0.5) * SUB
    if f > _CLAMP:
        f = _CLAMP
    elif f < -_CLAMP:
        f = -_CLAMP
    return np.int64(np.floor(f + 0.5))


@nb.njit(cache=True, inline="always")
def _raster(x0, y0, x1, y1, x2, y2, W, Hh, cov, bb):
    """Set cov[v * W + u] = 1 for every pixel centre inside a front-facing triangle (fixed-point window
    coordinates); grow the union box bb = [u0, u1, v0, v1]. Front faces have negative area in image
    (u right, v down) coordinates; the caller culls the others. Branch-free per pixel: covered pixels
    are OR-ed in, so overlapping triangles need no depth test and count once.
    """
    # swap to positive orientation
    x1, y1, x2, y2 = x2, y2, x1, y1
    minx = min(x0, min(x1, x2))
    maxx = max(x0, max(x1, x2))
    miny = min(y0, min(y1, y2))
    maxy = max(y0, max(y1, y2))
    half = SUB // 2
    # pixel i samples at SUB*i + half; >> is floor division
    i0 = -((half - minx) >> SHIFT)
    i1 = (maxx - half) >> SHIFT
    j0 = -((half - miny) >> SHIFT)
    j1 = (maxy - half) >> SHIFT
    if i0 < 0:
        i0 = 0
    if j0 < 0:
        j0 = 0
    if i1 > W - 1:
        i1 = W - 1
    if j1 > Hh - 1:
        j1 = Hh - 1
    if i0 > i1 or j0 > j1:
        return
    if i0 < bb[0]:
        bb[0] = i0
    if i1 > bb[1]:
        bb[1] = i1
    if j0 < bb[2]:
        bb[2] = j0
    if j1 > bb[3]:
        bb[3] = j1
    # edge e(P) = (xb-xa)*(Py-ya) - (yb-ya)*(Px-xa) >= 0 inside (positive orientation); a sample
    # exactly on an edge belongs to it only for one direction class (bias -1 for the others): the
    # fill convention that matched llvmpipe on triangles with vertices on pixel centres.
    a01 = y0 - y1
    b01 = x1 - x0
    a12 = y1 - y2
    b12 = x2 - x1
    a20 = y2 - y0
    b20 = x0 - x2
    bias0 = 0 if (a12 > 0 or (a12 == 0 and b12 > 0)) else -1
    bias1 = 0 if (a20 > 0 or (a20 == 0 and b20 > 0)) else -1
    bias2 = 0 if (a01 > 0 or (a01 == 0 and b01 > 0)) else -1
    px = SUB * i0 + half
    py = SUB * j0 + half
    w0r = a12 * (px - x1) + b12 * (py - y1) + bias0
    w1r = a20 * (px - x2) + b20 * (py - y2) + bias1
    w2r = a01 * (px - x0) + b01 * (py - y0) + bias2
    sa12 = a12 * SUB
    sa20 = a20 * SUB
    sa01 = a01 * SUB
    sb12 = b12 * SUB
    sb20 = b20 * SUB
    sb01 = b01 * SUB
    for j in range(j0, j1 + 1):
        w0 = w0r
        w1 = w1r
        w2 = w2r
        row = j * W
        for i in range(i0, i1 + 1):
            cov[row + i] |= np.uint8(((w0 | w1 | w2) >> 63) + 1)  # 1 inside, 0 outside
            w0 += sa12
            w1 += sa20
            w2 += sa01
        w0r += sb12
        w1r += sb20
        w2r += sb01


@nb.njit(cache=True)
def _clip_draw(h0, h1, h2, near, far, W, Hh, cov, bb):
    """Clip a triangle given as homogeneous (x, y, w) rows against near <= w <= far, then draw the fan."""
    poly = np.empty((8, 3))
    tmp = np.empty((8, 3))
    poly[0] = h0
    poly[1] = h1
    poly[2] = h2
    n = 3
    for plane in range(2):
        m = 0
        for a in range(n):
            b = (a + 1) % n
            da = poly[a, 2] - near if plane == 0 else far - poly[a, 2]
            db = poly[b, 2] - near if plane == 0 else far - poly[b, 2]
            if da >= 0:
                tmp[m] = poly[a]
                m += 1
            if (da >= 0) != (db >= 0):
                t = da / (da - db)
                tmp[m] = poly[a] + t * (poly[b] - poly[a])
                m += 1
        n = m
        for a in range(n):
            poly[a] = tmp[a]
        if n < 3:
            return
    x0 = _fix(poly[0, 0], poly[0, 2])
    y0 = _fix(poly[0, 1], poly[0, 2])
    for a in range(1, n - 1):
        x1 = _fix(poly[a, 0], poly[a, 2])
        y1 = _fix(poly[a, 1], poly[a, 2])
        x2 = _fix(poly[a + 1, 0], poly[a + 1, 2])
        y2 = _fix(poly[a + 1, 1], poly[a + 1, 2])
        if (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0) < 0:
            _raster(x0, y0, x1, y1, x2, y2, W, Hh, cov, bb)


@nb.njit(cache=True)
def _skin(S_h, rest, bidx, bw, verts):
    """Linear-blend skinning of the rest vertices with one hypothesis' (J, 3, 4) matrices."""
    for v in range(rest.shape[0]):
        rx = rest[v, 0]
        ry = rest[v, 1]
        rz = rest[v, 2]
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for q in range(4):
            wq = bw[v, q]
            if wq == 0.0:
                continue
            M = S_h[bidx[v, q]]
            sx += wq * (M[0, 0] * rx + M[0, 1] * ry + M[0, 2] * rz + M[0, 3])
            sy += wq * (M[1, 0] * rx + M[1, 1] * ry + M[1, 2] * rz + M[1, 3])
            sz += wq * (M[2, 0] * rx + M[2, 1] * ry + M[2, 2] * rz + M[2, 3])
        verts[v, 0] = sx
        verts[v, 1] = sy
        verts[v, 2] = sz


@nb.njit(cache=True)
def _project(verts, Pk, near, far, fx, fy, hw):
    """Project posed vertices with Pk = K [R|t]: homogeneous rows hw, fixed-point window coordinates
    fx, fy. Returns True when some vertex lies outside near <= z <= far (clipping needed)."""
    anyclip = False
    for v in range(verts.shape[0]):
        x = verts[v, 0]
        y = verts[v, 1]
        z = verts[v, 2]
        hx = Pk[0, 0] * x + Pk[0, 1] * y + Pk[0, 2] * z + Pk[0, 3]
        hy = Pk[1, 0] * x + Pk[1, 1] * y + Pk[1, 2] * z + Pk[1, 3]
        hz = Pk[2, 0] * x + Pk[2, 1] * y + Pk[2, 2] * z + Pk[2, 3]
        hw[v, 0] = hx
        hw[v, 1] = hy
        hw[v, 2] = hz
        if hz < near or hz > far:
            anyclip = True
            fx[v] = 0
            fy[v] = 0
        else:
            inv = 1.0 / hz
            fx[v] = _fix_inv(hx, inv)
            fy[v] = _fix_inv(hy, inv)
    return anyclip


@nb.njit(cache=True)
def _triangles(faces, near, far, W, Hh, cov, bb, fx, fy, hw, anyclip):
    """Draw every front face into cov (H*W uint8, zero on entry); bb = [u0, u1, v0, v1] grows to
    the union box of the drawn pixels. Faces crossing a clip plane are clipped when anyclip."""
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        if anyclip:
            za = hw[a, 2]
            zb = hw[b, 2]
            zc = hw[c, 2]
            if za < near or za > far or zb < near or zb > far or zc < near or zc > far:
                _clip_draw(hw[a], hw[b], hw[c], near, far, W, Hh, cov, bb)
                continue
        x0 = fx[a]
        y0 = fy[a]
        x1 = fx[b]
        y1 = fy[b]
        x2 = fx[c]
        y2 = fy[c]
        if (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0) >= 0:
            continue  # back face (or degenerate): culled before the call
        _raster(x0, y0, x1, y1, x2, y2, W, Hh, cov, bb)


@nb.njit(cache=True)
def _contour(faces, edges, W, Hh, fx, fy, front, diff, obs_k, cov, write_cov, acc):
    """Silhouette of a closed mesh from its contour edges only (no clipping needed in this view).

    The number of front faces covering a pixel centre is the winding number of the contour (edges
    between a front and a back face): each contour edge adds +1 / -1 to the first pixel of every
    sample row it crosses on its inner side (the same integer edge test and fill rule as
    ``_raster``, so edges shared by two front faces cancel exactly), and a prefix sum along the row
    gives the count. Counts B, H into acc (and writes cov when write_cov). diff (H*W int32) is zero
    on entry and on exit.
    """
    half = SUB // 2
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        front[f] = (fx[b] - fx[a]) * (fy[c] - fy[a]) - (fx[c] - fx[a]) * (fy[b] - fy[a]) < 0
    j_lo = Hh
    j_hi = -1
    i_lo = W
    i_hi = -1
    for e in range(edges.shape[0]):
        f0 = front[edges[e, 2]]
        if f0 == front[edges[e, 3]]:
            continue
        # the edge as the rasteriser sees it: positive orientation of the front face
        if f0:
            vs = edges[e, 1]
            ve = edges[e, 0]
        else:
            vs = edges[e, 0]
            ve = edges[e, 1]
        xs = fx[vs]
        ys = fy[vs]
        xe = fx[ve]
        ye = fy[ve]
        ea = ys - ye
        if ea == 0:
            continue  # horizontal: no sample row crosses it
        eb = xe - xs
        lo = min(ys, ye)
        hi = max(ys, ye)
        j0 = -((half - lo) >> SHIFT)  # first sample row with py >= lo
        j1 = -((half - hi) >> SHIFT) - 1  # last sample row with py < hi
        if j0 < 0:
            j0 = 0
        if j1 > Hh - 1:
            j1 = Hh - 1
        if j0 > j1:
            continue
        if j0 < j_lo:
            j_lo = j0
        if j1 > j_hi:
            j_hi = j1
        for j in range(j0, j1 + 1):
            py = SUB * j + half
            if ea > 0:  # inner side to the right: +1 from the first inside pixel
                t = -eb * (py - ys)  # bias 0
                pmin = xs - ((-t) // ea)  # xs + ceil(t / ea)
                i = -((half - pmin) >> SHIFT)
                step = 1
            else:  # inner side to the left: -1 from the first pixel outside
                t = -eb * (py - ys) + 1  # bias -1
                pmax = xs + ((-t) // (-ea))  # xs + floor(-t / -ea)
                i = ((pmax - half) >> SHIFT) + 1
                step = -1
            if i < 0:
                i = 0
            if i >= W:
                continue
            diff[j * W + i] += step
            if i < i_lo:
                i_lo = i
            if i > i_hi:
                i_hi = i
    nb_ = 0
    nh = 0
    for j in range(j_lo, j_hi + 1):
        row = j * W
        run = 0
        for i in range(i_lo, i_hi + 1):
            run += diff[row + i]
            diff[row + i] = 0
            inside = np.uint8(run > 0)
            nb_ += inside
            nh += inside & obs_k[row + i]
            if write_cov:
                cov[row + i] = inside
        if run > 0:  # the silhouette runs off the right border
            for i in range(i_hi + 1, W):
                nb_ += 1
                nh += obs_k[row + i]
                if write_cov:
                    cov[row + i] = 1
    acc[0] = nb_ - nh
    acc[1] = nh


@nb.njit(cache=True)
def _count_clear(cov, obs_k, bb, W, acc):
    """acc = (B, H) over the box bb of cov against obs_k; cov is zeroed again there."""
    nb_ = 0
    nh = 0
    for j in range(bb[2], bb[3] + 1):
        row = j * W
        for i in range(bb[0], bb[1] + 1):
            c = cov[row + i]
            nb_ += c
            nh += c & obs_k[row + i]
            cov[row + i] = 0
    acc[0] = nb_ - nh
    acc[1] = nh


@nb.njit(cache=True, inline="always")
def _reset_box(bb, W, Hh):
    bb[0] = W
    bb[1] = -1
    bb[2] = Hh
    bb[3] = -1


@nb.njit(cache=True)
def _view(verts, Pk, faces, edges, near, far, W, Hh, obs_k, fx, fy, hw, front, diff, cov, bb, write_cov, acc):
    """B, H of one view into acc; the contour path unless the mesh is not closed (edges empty) or
    a vertex needs clipping, then the triangle path. cov is (H*W) zero on entry; with write_cov it
    holds the silhouette on exit, otherwise it is zero again."""
    anyclip = _project(verts, Pk, near, far, fx, fy, hw)
    if edges.shape[0] > 0 and not anyclip:
        _contour(faces, edges, W, Hh, fx, fy, front, diff, obs_k, cov, write_cov, acc)
        return
    _reset_box(bb, W, Hh)
    _triangles(faces, near, far, W, Hh, cov, bb, fx, fy, hw, anyclip)
    if write_cov:  # cov keeps the silhouette; counts are not needed
        acc[0] = 0
        acc[1] = 0
        return
    _count_clear(cov, obs_k, bb, W, acc)


@nb.njit(cache=True)
def _render_kernel(S, rest, bidx, bw, faces, edges, P, W, Hh, near, far, out):
    """Silhouettes (n, Nv, H*W) uint8 drawn with exactly the counting rasteriser."""
    V = rest.shape[0]
    verts = np.empty((V, 3))
    fx = np.empty(V, np.int64)
    fy = np.empty(V, np.int64)
    hw = np.empty((V, 3))
    front = np.empty(faces.shape[0], np.bool_)
    diff = np.zeros(W * Hh, np.int32)
    ones = np.ones(W * Hh, np.uint8)
    bb = np.empty(4, np.int64)
    acc = np.zeros(2, np.int64)
    for h in range(S.shape[0]):
        _skin(S[h], rest, bidx, bw, verts)
        for k in range(P.shape[0]):
            _view(verts, P[k], faces, edges, near, far, W, Hh, ones, fx, fy, hw, front, diff, out[h, k], bb,
                  True, acc)


@nb.njit(cache=True)
def _count_range(start, stop, S, rest, bidx, bw, faces, edges, P, obs, obs_area, which, W, Hh, near, far, out):
    """Counts for hypotheses start..stop-1 with scratch buffers of their own (one thread); hypothesis h
    is counted against observation set ``which[h]`` (rows which[h] * Nv + view of ``obs``)."""
    V = rest.shape[0]
    verts = np.empty((V, 3))
    fx = np.empty(V, np.int64)
    fy = np.empty(V, np.int64)
    hw = np.empty((V, 3))
    front = np.empty(faces.shape[0], np.bool_)
    diff = np.zeros(W * Hh, np.int32)
    cov = np.zeros(W * Hh, np.uint8)
    bb = np.empty(4, np.int64)
    acc = np.zeros(2, np.int64)
    nv = P.shape[0]
    for h in range(start, stop):
        _skin(S[h], rest, bidx, bw, verts)
        o = which[h] * nv
        for k in range(nv):
            _view(verts, P[k], faces, edges, near, far, W, Hh, obs[o + k], fx, fy, hw, front, diff, cov, bb, False,
                  acc)
            out[h, k, 0] = obs_area[o + k] - acc[1]
            out[h, k, 1] = acc[0]
            out[h, k, 2] = acc[1]


@nb.njit(parallel=True, cache=True)
def _counts_kernel(S, rest, bidx, bw, faces, edges, P, obs, obs_area, which, W, Hh, near, far, out, nblocks):
    """S (n,J,3,4), rest (V,3), bidx (V,4), bw (V,4), faces (F,3), edges (E,4), P (Nv,3,4) = K [R|t],
    obs (K*Nv, H*W) uint8, obs_area (K*Nv,), which (n,) observation set per hypothesis -> out (n, Nv, 3)
    R, B, H; blocks of hypotheses in parallel."""
    n = S.shape[0]
    per = (n + nblocks - 1) // nblocks
    for blk in nb.prange(nblocks):
        start = blk * per
        stop = min(n, start + per)
        if start < stop:
            _count_range(start, stop, S, rest, bidx, bw, faces, edges, P, obs, obs_area, which, W, Hh, near, far,
                         out)


def closed_mesh_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 4) int64 rows (a, b, f0, f1): face f0 has the directed edge a->b, face f1 has b->a.

    Empty (0, 4) when the mesh is not closed and 2-manifold (an edge with other than exactly two
    faces, or two faces using it in the same direction); the contour path is then not used.
    """
    F = np.asarray(faces, np.int64)
    nf = len(F)
    d = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    fid = np.tile(np.arange(nf), 3)
    key = np.sort(d, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, d, fid = key[order], d[order], fid[order]
    if len(d) % 2 or len(d) == 0:
        return np.zeros((0, 4), np.int64)
    k0, k1 = key[0::2], key[1::2]
    if not np.array_equal(k0, k1) or (len(k0) > 1 and np.any(np.all(k0[1:] == k0[:-1], axis=1))):
        return np.zeros((0, 4), np.int64)
    d0, d1 = d[0::2], d[1::2]
    if not np.array_equal(d0, d1[:, ::-1]):
        return np.zeros((0, 4), np.int64)
    return np.ascontiguousarray(np.column_stack([d0, fid[0::2], fid[1::2]]), np.int64)


class CpuBackend(HostKinematics):
    """R, B, H counts on the CPU. ``cameras`` already at the scoring resolution."""

    name = "cpu"

    def __init__(self, body, cameras, near: float = 100.0, far: float = 20000.0, threads: int | None = None,
                 method: str = "contour"):
        self.width, self.height = cameras[0].width, cameras[0].height
        self.near, self.far = float(near), float(far)
        self.skeleton = body.skeleton
        self.rest = np.ascontiguousarray(body.vertices, np.float64)
        self.faces = np.ascontiguousarray(body.faces, np.int64)
        if method not in ("contour", "triangles"):
            raise ValueError(f"method: expected 'contour' or 'triangles', got {method!r}")
        self.edges = closed_mesh_edges(self.faces) if method == "contour" else np.zeros((0, 4), np.int64)
        self.method = "contour" if len(self.edges) else "triangles"
        self.bidx = np.ascontiguousarray(body.bone_index, np.int64)
        self.bw = np.ascontiguousarray(body.bone_weight, np.float64)
        self.P = np.ascontiguousarray(np.stack([c.K @ np.hstack([c.R, c.t[:, None]]) for c in cameras]))
        self.nv = len(cameras)
        self.threads = threads
        self.parallel_from = 16  # hypotheses per call from which the parallel kernel is used
        self.set_observed(np.zeros((self.nv, self.height, self.width), bool))

    def set_observed(self, masks: np.ndarray) -> None:
        """masks (Nv, H, W) bool at the scoring resolution."""
        m = np.ascontiguousarray(masks, np.uint8).reshape(self.nv, -1)
        self.obs = m
        self.obs_area = m.sum(axis=1, dtype=np.int64)

    def counts_skinned(self, S: np.ndarray, observations: np.ndarray | None = None,
                       which: np.ndarray | None = None) -> np.ndarray:
        """Bone matrices (n, 17, 3, 4) -> counts (n, Nv, 3) int64 in the order R, B, H; against the
        observed masks, or with ``observations`` (K, Nv, H, W) bool, hypothesis i against set ``which[i]``."""
        S = np.ascontiguousarray(S, np.float64)
        n = S.shape[0]
        out = np.zeros((n, self.nv, 3), np.int64)
        if n == 0:
            return out
        if observations is None:
            obs, area, which = self.obs, self.obs_area, np.zeros(n, np.int64)
        else:
            obs = np.ascontiguousarray(observations, np.uint8).reshape(-1, self.width * self.height)
            area, which = obs.sum(axis=1, dtype=np.int64), np.ascontiguousarray(which, np.int64)
        args = (S, self.rest, self.bidx, self.bw, self.faces, self.edges, self.P, obs, area, which,
                self.width, self.height, self.near, self.far, out)
        threads = self.threads or nb.get_num_threads()
        if threads == 1 or n < self.parallel_from:
            _count_range(0, n, *args)  # small batches: waking the thread pool costs more than it saves
        else:
            _counts_kernel(*args, max(1, min(n, 4 * threads)))
        return out

    def counts_grouped(self, Y: np.ndarray, observations: np.ndarray, which: np.ndarray) -> np.ndarray:
        """Poses (n, 40), observation sets (K, Nv, H, W) bool, ``which`` (n,) in [0, K) -> counts (n, Nv, 3):
        the hypotheses of several frames (or trackers) in one parallel call."""
        return self.counts_skinned(self._skin(Y), observations, which)

    def render(self, S: np.ndarray) -> np.ndarray:
        """Model silhouettes (n, Nv, H, W) bool drawn by the counting rasteriser (diagnostics, tests)."""
        S = np.ascontiguousarray(S, np.float64)
        out = np.zeros((S.shape[0], self.nv, self.width * self.height), np.uint8)
        if S.shape[0]:
            _render_kernel(S, self.rest, self.bidx, self.bw, self.faces, self.edges, self.P, self.width, self.height,
                           self.near, self.far, out)
        return out.reshape(S.shape[0], self.nv, self.height, self.width).astype(bool)

    def release(self) -> None:
        pass
