"""Parametric, watertight, skinned mesh bodies built from a subject's lengths and girths (mm).

Every body part is a closed tapered capsule with elliptic cross-sections (a UV-sphere-like grid:
a rounded cap, a swept middle, a rounded cap), so parts overlap at the joints and never crack when
bent. Vertices are bound to the skeleton's joints by linear-blend weights: rigid on the part's own
bone, blending smoothly (smoothstep) into the child bone over a short band (about one limb radius)
that ends at the joint; the child part is rigid, its rounded cap centred on the joint.
The rest (zero) pose has the pelvis joint at the origin, z up, facing +x, left = +y.

``get_body("S1")`` is the full body (~6k triangles), ``get_body("S1", coarse=True)`` the scorer's
body (~1.2k triangles). Other bodies (e.g. ``"MH"``) come from factories in other modules, imported
only when asked for.
"""
from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass

import numpy as np

from scenes import layout
from scenes.skeleton import JOINTS, SUBJECTS, Skeleton, Subject, skinning_matrices

PART_NAMES: tuple[str, ...] = (
    "pelvis", "abdomen", "chest", "neck", "head",
    "l_upper_arm", "l_forearm", "l_hand", "r_upper_arm", "r_forearm", "r_hand",
    "l_thigh", "l_shank", "l_foot", "r_thigh", "r_shank", "r_foot",
)
"""Body-part labels: label value ``i + 1`` is ``PART_NAMES[i]``; 0 is the background."""

# Bodies built elsewhere: subject -> "module:function"; function(coarse: bool) -> BodyMesh.
EXTERNAL_BODIES: dict[str, str] = {"MH": "scenes.makehuman:build_body"}

_MAX_INFLUENCES = 4


@dataclass(frozen=True, eq=False)
class BodyMesh:
    """A skinned triangle mesh bound to a skeleton. Arrays are read-only; units mm."""

    name: str
    skeleton: Skeleton
    vertices: np.ndarray  # (V, 3) float64 rest pose, pelvis joint at the origin
    faces: np.ndarray  # (F, 3) int32, counter-clockwise seen from outside
    bone_index: np.ndarray  # (V, 4) int32 indices into skeleton.JOINTS
    bone_weight: np.ndarray  # (V, 4) float32, rows sum to 1
    face_part: np.ndarray  # (F,) uint8 labels 1..len(PART_NAMES)

    def __post_init__(self):
        conv = {"vertices": np.float64, "faces": np.int32, "bone_index": np.int32,
                "bone_weight": np.float32, "face_part": np.uint8}
        for k, dt in conv.items():
            a = np.array(getattr(self, k), dtype=dt)
            a.setflags(write=False)
            object.__setattr__(self, k, a)
        V, F = len(self.vertices), len(self.faces)
        checks = [("vertices", self.vertices.shape == (V, 3)), ("faces", self.faces.shape == (F, 3)),
                  ("faces", F == 0 or (self.faces.min() >= 0 and self.faces.max() < V)),
                  ("bone_index", self.bone_index.shape == (V, _MAX_INFLUENCES)),
                  ("bone_index", V == 0 or (self.bone_index.min() >= 0 and self.bone_index.max() < len(JOINTS))),
                  ("bone_weight", self.bone_weight.shape == (V, _MAX_INFLUENCES)),
                  ("bone_weight", np.allclose(self.bone_weight.sum(1), 1.0, atol=1e-5)),
                  ("face_part", self.face_part.shape == (F,))]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"body {self.name}: field '{name}' is malformed "
                                 f"(V={V}, F={F}; see BodyMesh for shapes and ranges)")

    @property
    def n_triangles(self) -> int:
        return int(len(self.faces))

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    def weight_matrix(self) -> np.ndarray:
        """Dense (V, J) float64 skinning weights."""
        W = np.zeros((self.n_vertices, len(JOINTS)))
        np.add.at(W, (np.arange(self.n_vertices)[:, None], self.bone_index), self.bone_weight)
        return W

    def pose(self, Y, chunk: int = 64) -> np.ndarray:
        """Posed vertices (n, V, 3), world mm, for poses (n, 40) or (40,) (linear-blend skinning)."""
        Y = layout.validate_poses(Y)
        W = self.weight_matrix()
        vh = np.concatenate([self.vertices, np.ones((self.n_vertices, 1))], axis=1)
        out = np.empty((len(Y), self.n_vertices, 3))
        for s in range(0, len(Y), chunk):
            S = skinning_matrices(Y[s:s + chunk], self.skeleton)  # (n, J, 3, 4)
            M = np.einsum("vj,njab->nvab", W, S)
            out[s:s + chunk] = np.einsum("nvab,vb->nva", M, vh)
        return out

    def to_trimesh(self, y=None):
        """The rest body (``y=None``) or the body posed by one pose ``y`` (40,) as a trimesh.Trimesh."""
        import trimesh

        v = self.vertices if y is None else self.pose(y)[0]
        return trimesh.Trimesh(vertices=v, faces=self.faces, process=False)

    def part_mesh(self, part: str, y=None):
        """One body part as a trimesh.Trimesh (unused vertices dropped)."""
        m = self.to_trimesh(y)
        mask = self.face_part == PART_NAMES.index(part) + 1
        sub = m.submesh([np.flatnonzero(mask)], append=True)
        return sub


# --- geometry ----------------------------------------------------------------------------------
def _frame(axis: np.ndarray, hint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (e1, e2) perpendicular to ``axis``; e1 is ``hint`` made perpendicular."""
    e1 = hint - axis * (hint @ axis)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def capsule(a, b, r0, r1, cap0: float, cap1: float, hint, m: int, n_cap: int, n_body: int):
    """A closed tapered capsule from ``a`` to ``b`` (mm), outward-facing CCW triangles.

    Cross-sections are ellipses with half axes ``r0`` at ``a`` and ``r1`` at ``b`` (along
    (e1, e2), e1 = ``hint`` made perpendicular to the axis), linearly tapered in between; the ends
    are semi-ellipsoid caps reaching ``cap0`` before ``a`` and ``cap1`` past ``b``. ``m`` vertices
    per ring, ``n_cap`` rings per cap, ``n_body`` rings strictly between a and b. Returns
    (vertices (V, 3), faces (F, 3)) with F = 2 m (2 n_cap + n_body).
    """
    a, b, r0, r1 = (np.asarray(x, float) for x in (a, b, np.broadcast_to(r0, 2), np.broadcast_to(r1, 2)))
    d = b - a
    L = np.linalg.norm(d)
    axis = d / L if L > 1e-9 else np.array([0.0, 0.0, 1.0])  # a zero-length capsule is an ellipsoid about z
    e1, e2 = _frame(axis, np.asarray(hint, float))
    th = np.linspace(0, np.pi / 2, n_cap + 1)[1:]  # cap ring angles from the pole, equator last
    s = np.linspace(0, 1, n_body + 2)[1:-1]
    centres = np.concatenate([a - np.outer(np.cos(th), axis) * cap0, a + np.outer(s, d),
                              b + np.outer(np.cos(th[::-1]), axis) * cap1])
    radii = np.concatenate([np.outer(np.sin(th), r0), (1 - s)[:, None] * r0 + s[:, None] * r1,
                            np.outer(np.sin(th[::-1]), r1)])
    phi = 2 * np.pi * np.arange(m) / m
    ring = (centres[:, None, :] + radii[:, None, 0:1] * np.cos(phi)[None, :, None] * e1
            + radii[:, None, 1:2] * np.sin(phi)[None, :, None] * e2)  # (R, m, 3)
    R = len(centres)
    verts = np.concatenate([[a - axis * cap0], ring.reshape(-1, 3), [b + axis * cap1]])
    j = np.arange(m)
    jn = (j + 1) % m
    idx = 1 + np.arange(R)[:, None] * m + j  # ring r, vertex j
    idn = 1 + np.arange(R)[:, None] * m + jn
    # phi turns e1 -> e2 (right-handed about the axis), so (p[r, j], p[r, j+1], p[r+1, j]) faces outward
    quads = np.stack([idx[:-1], idn[:-1], idx[1:], idn[:-1], idn[1:], idx[1:]], -1).reshape(-1, 3)
    fan0 = np.stack([np.zeros(m, int), idn[0], idx[0]], -1)
    last = len(verts) - 1
    fan1 = np.stack([np.full(m, last), idx[-1], idn[-1]], -1)
    faces = np.concatenate([fan0, quads, fan1])
    return verts, faces


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


@dataclass
class _Part:
    name: str
    joint: str  # bone that carries the part rigidly
    verts: np.ndarray
    faces: np.ndarray
    blends: list  # (child joint, joint centre (3,), unit direction towards the child, band length mm)


def _skin(part: _Part) -> tuple[np.ndarray, np.ndarray]:
    """(V, 4) joint indices and weights: own bone, fading into the child bone just before each joint.

    The weight of the child goes 0 -> 1 (smoothstep) over the band ``[-band, 0]`` mm before the
    joint plane; everything past the joint follows the child rigidly. The child part itself is
    rigid, so its rounded cap centred on the joint keeps the joint covered at any bend, and the
    blended (LBS-thinned) stretch of the parent lies inside that cap.
    """
    V = len(part.verts)
    idx = np.zeros((V, _MAX_INFLUENCES), np.int32)
    w = np.zeros((V, _MAX_INFLUENCES))
    idx[:, 0] = JOINTS.index(part.joint)
    for k, (child, c, u, band) in enumerate(part.blends, start=1):
        idx[:, k] = JOINTS.index(child)
        w[:, k] = _smoothstep((part.verts - c) @ u / band + 1.0)
    w[:, 0] = 1.0 - w[:, 1:].sum(1)
    if (w[:, 0] < -1e-9).any():
        raise ValueError(f"body part {part.name}: overlapping blend bands")
    return idx, w


# per-variant tessellation: (ring vertices, cap rings, body rings per 100 mm) by part kind
_RES = {False: {"torso": (24, 5, 1.5), "limb": (16, 4, 1.5), "small": (12, 3, 1.0), "head": (20, 7, 0)},
        True: {"torso": (10, 2, 0.3), "limb": (8, 2, 0.25), "small": (6, 1, 0), "head": (10, 3, 0)}}


def build_parts(subject: Subject, coarse: bool = False) -> tuple[Skeleton, list[_Part]]:
    """The skeleton and the body parts (geometry + blend bands) of a subject, rest pose, mm."""
    s = subject
    sk = Skeleton.from_subject(s)
    P = {n: sk.rest_positions[i] for i, n in enumerate(JOINTS)}
    res = _RES[coarse]
    X, Y, Z = np.eye(3)
    parts: list[_Part] = []

    def add(name, joint, kind, a, b, r0, r1, cap0, cap1, hint=X, blends=()):
        m, nc, per100 = res[kind]
        nb = int(round(per100 * np.linalg.norm(np.subtract(b, a)) / 100.0))
        v, f = capsule(a, b, r0, r1, cap0, cap1, hint, m, nc, nb)
        parts.append(_Part(name, joint, v, f, list(blends)))

    lum, nb_ = P["torso"], P["neck"]
    rp, rw, rc = np.array(s.r_pelvis), np.array(s.r_waist), np.array(s.r_chest)
    # pelvis: hip level up to the lumbar joint; rounded bottom forms the crotch
    add("pelvis", "pelvis", "torso", (0, 0, -s.hip_drop), lum - 0.35 * s.pelvis_to_lumbar * Z, rp, 0.5 * (rp + rw),
        0.8 * rp[0], 0.5 * rw[0], blends=[("torso", lum, Z, 0.6 * rw[0])])
    z_mid = lum + 0.42 * s.spine * Z
    add("abdomen", "torso", "torso", lum, z_mid, rw, 0.5 * (rw + rc), 0.5 * rw[0], 0.5 * rc[0])
    top = nb_ - 0.55 * rc[0] * Z
    add("chest", "torso", "torso", z_mid - 0.1 * s.spine * Z, top, 0.5 * (rw + rc) * (1.0, 1.02), rc,
        0.4 * rc[0], 0.55 * rc[0])
    head_c = sk.sites["head_centre"][1] + nb_
    add("neck", "neck", "small", nb_ - 0.8 * s.r_neck * Z, head_c - 0.6 * s.r_head[2] * Z, s.r_neck, 0.95 * s.r_neck,
        0.5 * s.r_neck, 0.5 * s.r_neck)
    hc = head_c + 0.12 * s.r_head[0] * X
    add("head", "neck", "head", hc, hc, s.r_head[:2], s.r_head[:2], s.r_head[2], s.r_head[2])
    for side in "lr":
        J = lambda n: P[f"{side}_{n}"]  # noqa: E731
        j = lambda n: f"{side}_{n}"  # noqa: E731
        ua0, ua1 = s.r_upper_arm
        add(f"{side}_upper_arm", j("shoulder"), "limb", J("shoulder"), J("elbow"), ua0, ua1, ua0, ua1,
            blends=[(j("elbow"), J("elbow"), -Z, ua1)])
        fa0, fa1 = s.r_forearm
        add(f"{side}_forearm", j("elbow"), "limb", J("elbow"), J("wrist"), fa0, fa1, fa0, fa1,
            blends=[(j("wrist"), J("wrist"), -Z, fa1)])
        rh = s.r_hand
        add(f"{side}_hand", j("wrist"), "small", J("wrist") - 0.15 * s.hand * Z, J("wrist") - 0.62 * s.hand * Z,
            (1.25 * rh, 0.6 * rh), (1.45 * rh, 0.5 * rh), 0.3 * s.hand, 0.38 * s.hand)
        th0, th1 = s.r_thigh
        add(f"{side}_thigh", j("hip"), "limb", J("hip"), J("knee"), th0, th1, th0, th1,
            blends=[(j("knee"), J("knee"), -Z, th1)])
        sh0, sh1 = s.r_shank
        add(f"{side}_shank", j("knee"), "limb", J("knee"), J("ankle"), sh0, sh1, sh0, sh1,
            blends=[(j("ankle"), J("ankle"), -Z, sh1)])
        rf = s.r_foot
        floor = J("ankle") - s.ankle_height * Z
        h0, h1 = 0.85 * rf, 0.5 * rf  # half heights at heel and toe
        heel = floor + (-s.foot_back + h0) * X + h0 * Z
        toe = floor + (s.foot_forward - 0.8 * h1 - 0.4 * rf) * X + h1 * Z
        add(f"{side}_foot", j("ankle"), "small", heel, toe, (h0, 0.95 * rf), (h1, 1.2 * rf), h0,
            0.8 * h1 + 0.4 * rf, hint=Z)
    return sk, parts


def build_body(subject: Subject | str, coarse: bool = False) -> BodyMesh:
    """Assemble the parametric body of a subject (a Subject or a name in SUBJECTS)."""
    s = SUBJECTS[subject] if isinstance(subject, str) else subject
    sk, parts = build_parts(s, coarse)
    verts, faces, fpart, bidx, bw = [], [], [], [], []
    off = 0
    for p in parts:
        i, w = _skin(p)
        verts.append(p.verts)
        faces.append(p.faces + off)
        fpart.append(np.full(len(p.faces), PART_NAMES.index(p.name) + 1))
        bidx.append(i)
        bw.append(w)
        off += len(p.verts)
    w = np.concatenate(bw)
    return BodyMesh(s.name + ("-coarse" if coarse else ""), sk, np.concatenate(verts), np.concatenate(faces),
                    np.concatenate(bidx), (w / w.sum(1, keepdims=True)).astype(np.float32),
                    np.concatenate(fpart))


@functools.lru_cache(maxsize=None)
def get_body(subject: str = "S1", coarse: bool = False) -> BodyMesh:
    """The (cached) body of a built-in subject S1-S3 or of an external one such as "MH"."""
    if subject in SUBJECTS:
        return build_body(subject, coarse)
    if subject in EXTERNAL_BODIES:
        mod, fn = EXTERNAL_BODIES[subject].split(":")
        return getattr(importlib.import_module(mod), fn)(coarse=coarse)
    raise KeyError(f"subject: unknown subject {subject!r}; expected one of "
                   f"{', '.join(list(SUBJECTS) + list(EXTERNAL_BODIES))}")


__all__ = ["PART_NAMES", "EXTERNAL_BODIES", "BodyMesh", "capsule", "build_parts", "build_body", "get_body"]
