"""Real motion capture into the 40-dim state: DeepMimic JSON clips and BVH files, retargeted.

``load_motion(path, fps=None, subject="S1")`` dispatches on extension and content:
``.npz`` (a saved :class:`scenes.motion.Motion`), DeepMimic JSON (``{"Loop", "Frames"}``, any
extension, usually ``.txt``), BVH (``HIERARCHY`` ... ``MOTION``).

How the retarget works (all formats)
------------------------------------
1. The source file becomes a :class:`SourceTake`: its skeleton (joint names, parents, rest offsets)
   and per-frame local joint rotations and root positions, already turned into the project's axes
   (z up, the body faces +x, left +y) and millimetres. Resampling to another rate happens here, on
   the source's own joints: quaternion slerp for rotations, linear for the root position.
2. Source forward kinematics gives every source joint's global rotation and position.
3. Every project joint is driven by one source joint (a :class:`Drive`): its target global rotation
   is the source joint's rotation times a constant rest correction ``Q`` that turns the project's
   rest bone direction onto the source's rest bone direction (``aim``; this is how the CMU T-pose
   arms and splayed thighs are accounted for; DeepMimic's rest pose equals the project's, ``Q = I``),
   followed by the shortest rotation that lays the bone exactly along the source bone this frame.
   Hips and shoulders are then twisted about their bone so that the knee/elbow hinge axis is
   normal to the source's thigh-shank (arm-forearm) plane, and the knee/elbow angle is measured in
   that plane: thighs, shanks, upper arms and forearms point exactly along the source's bones.
4. Each joint's local rotation (relative to its *actually posed* parent) is decomposed into the
   joint's DOFs in the table's order (``scenes.layout``: intrinsic ``R = R(d0) R(d1) R(d2)``, root
   ``Rz(yaw) Ry(pitch) Rx(roll)``). 2-DOF joints drop the remaining, innermost rotation (ankle:
   toe-in/out about the foot's vertical axis; wrist: pronation about the forearm axis; clavicle:
   spin about its own axis); children are solved against the parent as posed, so nothing accumulates.
   Angles are unwrapped over time (continuous); root yaw is wrapped to [-pi, pi) as the table says.
5. The root is placed so that the project's hip centre sits on the source's hip centre scaled by
   ``s = (thigh + shank)_subject / (thigh + shank)_source`` (so stance feet do not skate on a
   body with other leg lengths), then lifted so that the lowest foot point (toe/heel sites) is at
   z = 0 in its 5th-percentile frame (``floor="auto"``; ``floor=None`` keeps the scaled height).

What each DOF comes from is in :data:`DOF_SOURCES` (per format) and in every Motion's
``meta["dof_sources"]``.
"""
from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from scenes import layout
from scenes.motion import Motion
from scenes.skeleton import (JOINTS, PARENT, Skeleton, axis_angle_matrices, forward_kinematics, get_subject,
                             site_positions)

# ------------------------------------------------------------------------------------------------
# rotation helpers (vectorised, matrices (..., 3, 3), quaternions w x y z)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) in w, x, y, z order -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), w x y z, w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    xyzw = Rotation.from_matrix(flat).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(R.shape[:-2] + (4,))


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) with weights t broadcast to (...,)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64).copy()
    dot = np.sum(q0 * q1, axis=-1)
    q1[dot < 0] *= -1.0  # shortest path
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), dot.shape)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-9
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, s))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, s))
    out = w0[..., None] * q0 + w1[..., None] * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations (..., 3, 3) taking unit vectors a onto unit vectors b (broadcast)."""
    a, b = np.broadcast_arrays(_unit(np.asarray(a, float)), _unit(np.asarray(b, float)))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    # antiparallel: any axis perpendicular to a
    helper = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    perp = np.cross(a, helper)
    axis = np.where((s < 1e-12)[..., None], _unit(perp), axis / np.where(s > 1e-12, s, 1.0)[..., None])
    return axis_angle_matrices(axis, np.arctan2(s, c))


def _signed_angle(u: np.ndarray, v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle (radians) rotating u to v about ``axis`` (all (..., 3)); components along axis ignored."""
    return np.arctan2(np.sum(np.cross(u, v) * axis, axis=-1), np.sum(u * v, axis=-1))


# ------------------------------------------------------------------------------------------------
# the project's joints: DOF axes, rest bone directions, hinges

def _axis_vec(axis: str) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(axis[1])] = 1.0 if axis[0] == "+" else -1.0
    return v


_JOINT_DOFS: dict[str, list[tuple[int, str]]] = {j: [] for j in JOINTS}
for _d in layout.DOFS:
    if _d.unit == "rad" and _d.group != "root_rot":
        _JOINT_DOFS[_d.joint].append((_d.index, _d.axis))

_S1 = Skeleton.from_subject("S1")
_J = {n: i for i, n in enumerate(JOINTS)}
# the direction (rest frame) of each project joint's own bone: towards its main child or site
_BONE_REST: dict[str, np.ndarray] = {
    "pelvis": np.array([0.0, 0.0, 1.0]),
    "torso": _unit(_S1.offsets[_J["neck"]]),
    "neck": np.array([0.0, 0.0, 1.0]),  # towards the head centre
}
for _s in "lr":
    _BONE_REST[f"{_s}_clavicle"] = _unit(_S1.offsets[_J[f"{_s}_shoulder"]])
    _BONE_REST[f"{_s}_shoulder"] = _unit(_S1.offsets[_J[f"{_s}_elbow"]])
    _BONE_REST[f"{_s}_elbow"] = _unit(_S1.offsets[_J[f"{_s}_wrist"]])
    _BONE_REST[f"{_s}_wrist"] = np.array([0.0, 0.0, -1.0])
    _BONE_REST[f"{_s}_hip"] = _unit(_S1.offsets[_J[f"{_s}_knee"]])
    _BONE_REST[f"{_s}_knee"] = _unit(_S1.offsets[_J[f"{_s}_ankle"]])
    _BONE_REST[f"{_s}_ankle"] = _unit(_S1.sites[f"{_s}_toe"][1])
_HINGES = {j for j, d in _JOINT_DOFS.items() if len(d) == 1}  # knees, elbows
_HINGE_PARENT = {JOINTS[PARENT[_J[h]]]: h for h in _HINGES}  # hip -> knee, shoulder -> elbow


def _compose(values: np.ndarray, axes: list[str]) -> np.ndarray:
    R = np.broadcast_to(np.eye(3), values.shape[:1] + (3, 3)).copy()
    for k, ax in enumerate(axes):
        R = R @ axis_angle_matrices(_axis_vec(ax), values[:, k])
    return R


def decompose(R: np.ndarray, axes: list[str]) -> np.ndarray:
    """Angles (n, len(axes)) with ``R ~= R(axes[0]) R(axes[1]) ...`` (intrinsic, signed unit axes).

    Exact for three axes; for one or two the remaining innermost rotation(s) are dropped.
    """
    letters = [a[1] for a in axes]
    signs = np.array([1.0 if a[0] == "+" else -1.0 for a in axes])
    seq = letters + [c for c in "xyz" if c not in letters]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock: still an exact decomposition
        ang = Rotation.from_matrix(R).as_euler("".join(seq).upper())
    return ang[:, :len(axes)] * signs


# ------------------------------------------------------------------------------------------------
# source takes

@dataclass
class SourceTake:
    """A source skeleton animation in the project's axes (z up, +x forward, +y left) and mm."""

    name: str
    joints: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (Js, 3) rest offsets from the parent, mm, project axes
    local: np.ndarray  # (T, Js, 4) local rotations as quaternions (w x y z), project axes
    root_pos: np.ndarray  # (T, 3) root joint position, mm
    times: np.ndarray  # (T,) seconds
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        T, Js = self.local.shape[:2]
        if self.root_pos.shape != (T, 3) or self.times.shape != (T,) or self.offsets.shape != (Js, 3):
            raise ValueError(f"{self.name}: inconsistent take arrays")
        if T < 1:
            raise ValueError(f"{self.name}: no frames")

    def index(self, name: str) -> int:
        try:
            return self.joints.index(name)
        except ValueError:
            raise KeyError(f"{self.name}: source skeleton has no joint {name!r}; it has "
                           f"{', '.join(self.joints)}") from None

    @property
    def fps(self) -> float:
        """Mean frame rate, Hz."""
        return (len(self.times) - 1) / (self.times[-1] - self.times[0]) if len(self.times) > 1 else 1.0

    def fk(self) -> tuple[np.ndarray, np.ndarray]:
        """Global rotations (T, Js, 3, 3) and positions (T, Js, 3) mm of every source joint."""
        L = quat_to_matrix(self.local)
        G = np.empty_like(L)
        P = np.empty(L.shape[:2] + (3,))
        for j, p in enumerate(self.parents):
            if p < 0:
                G[:, j] = L[:, j]
                P[:, j] = self.root_pos + self.offsets[j]
            else:
                G[:, j] = G[:, p] @ L[:, j]
                P[:, j] = P[:, p] + G[:, p] @ self.offsets[j]
        return G, P

    def rest_positions(self) -> np.ndarray:
        P = np.zeros((len(self.joints), 3))
        for j, p in enumerate(self.parents):
            P[j] = self.offsets[j] + (P[p] if p >= 0 else 0.0)
        return P

    def resample(self, fps: float) -> "SourceTake":
        """Frames at ``fps`` from the first time to the last: slerp of every joint's local
        quaternion, linear root position (source level, before any retarget)."""
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"{self.name}: fps must be positive, got {fps!r}")
        t0, t1 = self.times[0], self.times[-1]
        t_new = t0 + np.arange(0.0, (t1 - t0) + 1e-9, 1.0 / fps)
        i = np.clip(np.searchsorted(self.times, t_new, side="right") - 1, 0, max(len(self.times) - 2, 0))
        if len(self.times) == 1:
            return self
        a = np.clip((t_new - self.times[i]) / (self.times[i + 1] - self.times[i]), 0.0, 1.0)
        q = slerp(self.local[i], self.local[i + 1], a[:, None])
        pos = self.root_pos[i] + a[:, None] * (self.root_pos[i + 1] - self.root_pos[i])
        return SourceTake(self.name, self.joints, self.parents, self.offsets, q, pos, t_new - t0,
                          dict(self.meta, resampled_from_fps=self.fps))


def loop_take(take: SourceTake, cycles: int) -> SourceTake:
    """Repeat a one-cycle clip whose last frame is the next cycle's first (DeepMimic ``"Loop": "wrap"``)
    ``cycles`` times: each repeat is moved by the cycle's own root displacement and turned by its
    own heading change (about the vertical), so the root keeps going; joint rotations are copied."""
    if cycles < 1 or int(cycles) != cycles:
        raise ValueError(f"{take.name}: cycles must be a positive integer, got {cycles!r}")
    if len(take.times) < 3:
        raise ValueError(f"{take.name}: a looped clip needs at least 3 frames")
    R0 = quat_to_matrix(take.local[:, 0])
    heading = np.arctan2(R0[:, 1, 0], R0[:, 0, 0])  # where the root's forward (x) axis points
    dyaw = heading[-1] - heading[0]
    Rz = axis_angle_matrices(np.array([0, 0, 1.0]), np.array(dyaw))
    n = len(take.times) - 1  # frames per cycle (the last one starts the next cycle)
    period = take.times[-1] - take.times[0]
    quats, pos, times = [], [], []
    M, off = np.eye(3), np.zeros(3)  # accumulated heading turn and root displacement
    p0 = take.root_pos[0] * [1, 1, 0]
    for k in range(int(cycles)):
        q = take.local[:n].copy()
        q[:, 0] = matrix_to_quat(M @ R0[:n])
        quats.append(q)
        pos.append((take.root_pos[:n] - p0) @ M.T + p0 + off)
        times.append(take.times[:n] + k * period)
        off = off + M @ (take.root_pos[-1] - take.root_pos[0]) * [1, 1, 0]
        M = M @ Rz
    last = take.local[:1].copy()  # closing frame: the first frame of the next cycle
    last[:, 0] = matrix_to_quat(M @ R0[:1])
    quats.append(last)
    pos.append((take.root_pos[:1] - p0) @ M.T + p0 + off)
    times.append(take.times[:1] + cycles * period)
    return SourceTake(take.name, take.joints, take.parents, take.offsets, np.concatenate(quats),
                      np.concatenate(pos), np.concatenate(times) - take.times[0],
                      dict(take.meta, looped_cycles=int(cycles), cycle_period_s=float(period)))


@dataclass(frozen=True)
class Drive:
    """How one project joint follows the source: ``source`` joint's orientation, optionally with the
    project bone laid along the source points ``aim = (from, to)``.

    Any of the three names may instead be a tuple of candidate names (skeleton releases name the
    same joint differently): the first one the file has wins (for ``to``: the first at a non-zero
    rest distance from ``from``). A BVH file that has none of the ``to`` candidates still loads:
    ``to`` falls back to ``from``'s own End Site, else to a point that continues the bone leading
    into ``from`` (see :func:`resolve_joint_map`)."""

    source: str | tuple[str, ...]
    aim: tuple[str | tuple[str, ...], str | tuple[str, ...]] | None = None


def _cands(name) -> tuple[str, ...]:
    return (name,) if isinstance(name, str) else tuple(name)


def _show(name) -> str:
    """A joint name or candidate tuple as text: ``A`` or ``A|B|C``."""
    return "|".join(_cands(name))


# ------------------------------------------------------------------------------------------------
# DeepMimic

# x_p = x_d (forward), y_p = -z_d (left), z_p = y_d (up)
C_DEEPMIMIC = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
_DM_OFFSETS_M = {  # DeepMimic humanoid3d, metres, Y up, +z = right
    "root": (0, 0, 0), "chest": (0, 0.236151, 0), "neck": (0, 0.223894, 0), "head": (0, 0.175, 0),
    "r_hip": (0, 0, 0.084887), "r_knee": (0, -0.421546, 0), "r_ankle": (0, -0.409870, 0),
    "r_shoulder": (-0.02405, 0.24350, 0.18311), "r_elbow": (0, -0.274788, 0), "r_wrist": (0, -0.258947, 0),
    "l_hip": (0, 0, -0.084887), "l_knee": (0, -0.421546, 0), "l_ankle": (0, -0.409870, 0),
    "l_shoulder": (-0.02405, 0.24350, -0.18311), "l_elbow": (0, -0.274788, 0), "l_wrist": (0, -0.258947, 0),
}
_DM_PARENT = {"root": None, "chest": "root", "neck": "chest", "head": "neck",
              "r_hip": "root", "r_knee": "r_hip", "r_ankle": "r_knee",
              "r_shoulder": "chest", "r_elbow": "r_shoulder", "r_wrist": "r_elbow",
              "l_hip": "root", "l_knee": "l_hip", "l_ankle": "l_knee",
              "l_shoulder": "chest", "l_elbow": "l_shoulder", "l_wrist": "l_elbow"}
# frame columns: name -> (first column, 4 = quaternion w x y z | 1 = revolute angle about local z)
_DM_COLUMNS = {"chest": (8, 4), "neck": (12, 4), "r_hip": (16, 4), "r_knee": (20, 1), "r_ankle": (21, 4),
               "r_shoulder": (25, 4), "r_elbow": (29, 1), "l_hip": (30, 4), "l_knee": (34, 1),
               "l_ankle": (35, 4), "l_shoulder": (39, 4), "l_elbow": (43, 1)}
DM_FRAME_WIDTH = 44

DEEPMIMIC_MAP: dict[str, Drive] = {
    "pelvis": Drive("root"),
    "torso": Drive("chest", ("chest", "neck")),
    "neck": Drive("neck", ("neck", "head")),
}
for _s in "lr":
    DEEPMIMIC_MAP.update({
        f"{_s}_shoulder": Drive(f"{_s}_shoulder", (f"{_s}_shoulder", f"{_s}_elbow")),
        f"{_s}_elbow": Drive(f"{_s}_elbow", (f"{_s}_elbow", f"{_s}_wrist")),
        f"{_s}_hip": Drive(f"{_s}_hip", (f"{_s}_hip", f"{_s}_knee")),
        f"{_s}_knee": Drive(f"{_s}_knee", (f"{_s}_knee", f"{_s}_ankle")),
        f"{_s}_ankle": Drive(f"{_s}_ankle"),
    })


def read_deepmimic(path) -> SourceTake:
    """Parse a DeepMimic clip into a :class:`SourceTake` (project axes, mm)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a DeepMimic JSON clip ({e})") from None
    if not isinstance(data, dict) or "Frames" not in data:
        raise ValueError(f"{path}: field 'Frames' missing; expected a DeepMimic clip {{\"Loop\", \"Frames\"}}")
    try:
        F = np.asarray(data["Frames"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: field 'Frames' must be a list of equal-length number lists") from None
    if F.ndim != 2 or F.shape[1] != DM_FRAME_WIDTH or len(F) < 1:
        raise ValueError(f"{path}: field 'Frames' must be (T, {DM_FRAME_WIDTH}) numbers "
                         f"(dt, root pos 3, root quat 4, 12 joints), got shape {F.shape}")
    if not np.isfinite(F).all():
        r = int(np.argwhere(~np.isfinite(F))[0, 0])
        raise ValueError(f"{path}: field 'Frames' has a non-finite value in frame {r}")
    if (F[:-1, 0] <= 0).any():
        raise ValueError(f"{path}: field 'Frames': every frame's dt (column 0) must be > 0 seconds")
    names = tuple(_DM_OFFSETS_M)
    parents = tuple(-1 if _DM_PARENT[n] is None else names.index(_DM_PARENT[n]) for n in names)
    C = C_DEEPMIMIC
    offsets = (np.array([_DM_OFFSETS_M[n] for n in names]) * 1000.0) @ C.T
    T = len(F)
    Lm = np.broadcast_to(np.eye(3), (T, len(names), 3, 3)).copy()
    Lm[:, 0] = quat_to_matrix(F[:, 4:8])
    for n, (c, w) in _DM_COLUMNS.items():
        j = names.index(n)
        if w == 4:
            Lm[:, j] = quat_to_matrix(F[:, c:c + 4])
        else:
            Lm[:, j] = axis_angle_matrices(np.array([0, 0, 1.0]), F[:, c])
    Lp = C @ Lm @ C.T  # change of basis of every local rotation
    times = np.concatenate([[0.0], np.cumsum(F[:-1, 0])])
    return SourceTake(path.name, names, parents, offsets, matrix_to_quat(Lp), (F[:, 1:4] * 1000.0) @ C.T,
                      times, {"format": "deepmimic", "loop": str(data.get("Loop", "none"))})


# ------------------------------------------------------------------------------------------------
# BVH

@dataclass
class BvhFile:
    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3) file units and axes
    channels: list[list[str]]  # per joint, e.g. ["Xposition", ..., "Zrotation", ...]; end sites: []
    frames: np.ndarray  # (T, total channels)
    frame_time: float


def parse_bvh(text: str, where: str = "bvh") -> BvhFile:
    """Parse BVH text: any channel order per joint; end sites become joints named ``<parent>_end``."""
    tokens = text.split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    i = 0

    def need(k: int, what: str):
        if i + k > len(tokens):
            raise ValueError(f"{where}: unexpected end of file reading {what}")

    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise ValueError(f"{where}: expected 'HIERARCHY' at the start of a BVH file")
    i = 1
    pending: int | None = None
    while i < len(tokens):
        t = tokens[i]
        tu = t.upper()
        if tu in ("ROOT", "JOINT"):
            need(2, "a joint name")
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            if tu == "ROOT" and stack:
                raise ValueError(f"{where}: ROOT {tokens[i + 1]!r} inside another joint")
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            pending = len(names) - 1
            i += 2
        elif tu == "END":
            need(2, "End Site")
            parent = stack[-1] if stack else -1
            names.append(f"{names[parent]}_end" if parent >= 0 else "end")
            parents.append(parent)
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            pending = len(names) - 1
            i += 2
        elif t == "{":
            if pending is None:
                raise ValueError(f"{where}: '{{' without a joint")
            stack.append(pending)
            pending = None
            i += 1
        elif t == "}":
            if not stack:
                raise ValueError(f"{where}: unbalanced '}}'")
            stack.pop()
            i += 1
        elif tu == "OFFSET":
            need(4, "OFFSET")
            try:
                offsets[stack[-1]] = [float(x) for x in tokens[i + 1:i + 4]]
            except (ValueError, IndexError):
                raise ValueError(f"{where}: OFFSET must be 3 numbers (joint {names[-1]!r})") from None
            i += 4
        elif tu == "CHANNELS":
            need(2, "CHANNELS")
            try:
                n = int(tokens[i + 1])
            except ValueError:
                raise ValueError(f"{where}: CHANNELS count must be an integer") from None
            need(2 + n, "CHANNELS")
            ch = tokens[i + 2:i + 2 + n]
            for c in ch:
                if c.lower() not in {f"{a}{k}" for a in "xyz" for k in ("position", "rotation")}:
                    raise ValueError(f"{where}: unknown channel {c!r} (expected X/Y/Z position/rotation)")
            channels[stack[-1]] = ch
            i += 2 + n
        elif tu == "MOTION":
            i += 1
            break
        else:
            raise ValueError(f"{where}: unexpected token {t!r} in HIERARCHY")
    else:
        raise ValueError(f"{where}: no MOTION section")
    if stack or not names:
        raise ValueError(f"{where}: HIERARCHY is incomplete (unbalanced braces or no joints)")
    rest = " ".join(tokens[i:])
    m = re.match(r"\s*Frames:\s*(\d+)\s+Frame\s+Time:\s*([0-9.eE+-]+)\s*(.*)$", rest, re.S)
    if not m:
        raise ValueError(f"{where}: MOTION must start with 'Frames: N' and 'Frame Time: seconds'")
    T, ft = int(m.group(1)), float(m.group(2))
    if not ft > 0:
        raise ValueError(f"{where}: 'Frame Time' must be > 0 seconds, got {ft}")
    nch = sum(len(c) for c in channels)
    try:
        vals = np.array(m.group(3).split(), dtype=np.float64)
    except ValueError:
        raise ValueError(f"{where}: MOTION data must be numbers") from None
    if T < 1 or vals.size < T * nch:
        raise ValueError(f"{where}: MOTION has {vals.size} numbers, expected Frames ({T}) x channels ({nch})")
    return BvhFile(names, parents, np.array(offsets), channels, vals[:T * nch].reshape(T, nch), ft)


def bvh_local(bvh: BvhFile) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, J, 3, 3) and translations (T, J, 3) (offset + position channels), file
    axes and units. Rotation channels compose in their listed order: ``R = R_c1 R_c2 R_c3``."""
    T, J = len(bvh.frames), len(bvh.names)
    R = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    tr = np.broadcast_to(bvh.offsets, (T, J, 3)).copy()
    col = 0
    for j, ch in enumerate(bvh.channels):
        for c in ch:
            a = "xyz".index(c[0].lower())
            v = bvh.frames[:, col]
            if c.lower().endswith("position"):
                tr[:, j, a] += v
            else:
                e = np.zeros(3)
                e[a] = 1.0
                R[:, j] = R[:, j] @ axis_angle_matrices(e, np.deg2rad(v))
            col += 1
    return R, tr


def _cmu_hand_aim(s: str, S: str) -> tuple[str, ...]:
    """Where a CMU hand bone points, first present wins (thumbs, e.g. LThumb / LeftHandThumb1, are not
    used: they branch off the hand at an angle)."""
    return (f"{s.upper()}Fingers", f"{S}HandIndex1", f"{S}HandMiddle1", f"{S}Fingers", f"{S}FingerBase_end",
            f"{S}HandIndex1_end")


def _cmu_map() -> dict[str, Drive]:
    m = {"pelvis": Drive("Hips"), "torso": Drive("Spine1", ("Spine", "Neck")),
         "neck": Drive("Head", ("Neck", "Head"))}
    for s, S in (("l", "Left"), ("r", "Right")):
        m.update({
            f"{s}_clavicle": Drive(f"{S}Shoulder"),
            f"{s}_shoulder": Drive(f"{S}Arm", (f"{S}Arm", f"{S}ForeArm")),
            f"{s}_elbow": Drive(f"{S}ForeArm", (f"{S}ForeArm", f"{S}Hand")),
            # the hand's child differs between the cgspeed releases (LFingers in the first one,
            # LeftHandIndex1 in the later ones, both under a zero-length LeftFingerBase); with none of
            # them the hand's End Site or the forearm's direction is used (resolve_joint_map)
            f"{s}_wrist": Drive(f"{S}Hand", (f"{S}Hand", _cmu_hand_aim(s, S))),
            f"{s}_hip": Drive(f"{S}UpLeg", (f"{S}UpLeg", f"{S}Leg")),
            f"{s}_knee": Drive(f"{S}Leg", (f"{S}Leg", f"{S}Foot")),
            f"{s}_ankle": Drive(f"{S}Foot"),
        })
    return m


def _biovision_map() -> dict[str, Drive]:
    m = {"pelvis": Drive("Hips"), "torso": Drive("Chest", ("Ab", "Neck")), "neck": Drive("Head", ("Neck", "Head"))}
    for s, S in (("l", "Left"), ("r", "Right")):
        m.update({
            f"{s}_clavicle": Drive(f"{S}Collar"),
            f"{s}_shoulder": Drive(f"{S}Shoulder", (f"{S}Shoulder", f"{S}Elbow")),
            f"{s}_elbow": Drive(f"{S}Elbow", (f"{S}Elbow", f"{S}Wrist")),
            f"{s}_wrist": Drive(f"{S}Wrist", (f"{S}Wrist", f"{S}Wrist_end")),
            f"{s}_hip": Drive(f"{S}Hip", (f"{S}Hip", f"{S}Knee")),
            f"{s}_knee": Drive(f"{S}Knee", (f"{S}Knee", f"{S}Ankle")),
            f"{s}_ankle": Drive(f"{S}Ankle"),
        })
    return m


# name -> joint map; load_bvh picks the first that resolves on the file (resolve_joint_map: candidate
# names, first present wins; a missing aim end falls back). Extend with your own.
BVH_JOINT_MAPS: dict[str, dict[str, Drive]] = {"cmu": _cmu_map(), "biovision": _biovision_map()}
# file length unit -> mm; "cmu" = the CMU ASF length unit (1/0.45 inch) used by the cgspeed BVH set
BVH_UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4, "cmu": 25.4 / 0.45}


_EXTENDED = "+extended"  # suffix of a synthetic aim point (see resolve_joint_map)


@dataclass
class ResolvedMap:
    """A joint map with one source joint name per field, for one skeleton."""

    drives: dict[str, Drive]  # project joint -> Drive with plain names (only the resolvable ones)
    missing: list[str]  # what the skeleton lacks, one entry per unresolvable name (candidates as A|B)
    fallbacks: dict[str, str]  # project joint -> how its aim end was replaced
    extra: dict[str, tuple[str, np.ndarray]]  # synthetic aim points: name -> (parent joint, rest offset)


def resolve_joint_map(jmap: dict[str, Drive], names, parents, rest: np.ndarray,
                      extend: bool = True) -> ResolvedMap:
    """Resolve candidate names against a skeleton (``names``, ``parents``, rest positions ``rest``).

    ``source`` and ``aim[0]``: the first candidate the skeleton has. ``aim[1]`` (only a direction,
    never a joint the project follows): the first candidate at a non-zero rest distance from
    ``aim[0]``; else ``aim[0]``'s End Site (``<aim[0]>_end``, a child of it); else, with ``extend``,
    a synthetic point rigid with ``aim[0]`` that continues the bone leading into it (for a hand:
    the forearm's direction, turned by the hand's own rotation) -- named ``<aim[0]>+extended``, to be
    added to the skeleton by the caller (``extra``).
    """
    names = list(names)
    have: dict[str, int] = {}
    for i, n in enumerate(names):
        have.setdefault(n, i)
    rest = np.asarray(rest, dtype=np.float64)

    def far(a: int, b: int) -> bool:
        return bool(np.linalg.norm(rest[b] - rest[a]) > 1e-9)

    out = ResolvedMap({}, [], {}, {})

    def first(c) -> str | None:
        for n in _cands(c):
            if n in have:
                return n
        if _show(c) not in out.missing:
            out.missing.append(_show(c))
        return None

    for pj, d in jmap.items():
        src = first(d.source)
        aim = None
        if d.aim is not None:
            a, b = first(d.aim[0]), None
            if a is not None:
                ia = have[a]
                b = next((n for n in _cands(d.aim[1]) if n in have and far(ia, have[n])), None)
                if b is None:
                    end = f"{a}_end"
                    if end in have and parents[have[end]] == ia and far(ia, have[end]):
                        b = end
                        out.fallbacks[pj] = f"{a}'s End Site (none of {_show(d.aim[1])})"
                    elif extend:
                        k = parents[ia]
                        while k >= 0 and not far(k, ia):
                            k = parents[k]
                        if k >= 0:
                            b = a + _EXTENDED
                            out.extra[b] = (a, rest[ia] - rest[k])
                            out.fallbacks[pj] = (f"the {names[k]}->{a} direction carried by {a} "
                                                 f"(none of {_show(d.aim[1])}, no End Site)")
                if b is None:
                    what = f"{_show(d.aim[1])} (or an End Site of {a})"
                    if what not in out.missing:
                        out.missing.append(what)
            aim = (a, b)
        if src is not None and (aim is None or None not in aim):
            out.drives[pj] = Drive(src, aim)
    return out


def _pick_map(names: list[str], joint_map, where: str, parents, rest) -> tuple[str, ResolvedMap]:
    """The joint map (its name and its resolution) for a skeleton; ValueError (one line) otherwise."""
    if isinstance(joint_map, dict):
        r = resolve_joint_map(joint_map, names, parents, rest)
        if r.missing:
            raise ValueError(f"{where}: joint map names joints the file lacks: {', '.join(r.missing)}")
        return "custom", r
    if joint_map is not None:
        if joint_map not in BVH_JOINT_MAPS:
            raise ValueError(f"{where}: unknown joint map {joint_map!r}; expected one of {', '.join(BVH_JOINT_MAPS)}")
        r = resolve_joint_map(BVH_JOINT_MAPS[joint_map], names, parents, rest)
        if r.missing:
            raise ValueError(f"{where}: joint map {joint_map!r} names joints the file lacks: {', '.join(r.missing)}")
        return joint_map, r
    lacks = []
    for k, m in BVH_JOINT_MAPS.items():
        r = resolve_joint_map(m, names, parents, rest)
        if not r.missing:
            return k, r
        lacks.append(f"{k} lacks {', '.join(r.missing)}")
    raise ValueError(f"{where}: no joint map fits this skeleton ({'; '.join(lacks)}; file joints: "
                     f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''}) "
                     f"-- pass joint_map={{project joint: Drive(...)}}")


def read_bvh(path, joint_map=None, units: str = "auto", up: str = "y") -> tuple[SourceTake, dict[str, Drive]]:
    """Parse a BVH file into a :class:`SourceTake` in the project's axes and mm, and its joint map
    resolved for this file (one joint name per field; see :func:`resolve_joint_map`; synthetic aim
    points it needs are added to the take as channel-less joints, and ``meta["aim_fallbacks"]`` says
    which project joints use one).

    ``up``: the file's up axis (BVH convention: y). The file's left axis is taken from its hips
    (left hip minus right hip, snapped to an axis); forward = left x up. ``units``: one of
    :data:`BVH_UNITS` or ``"auto"`` (the unit that makes thigh + shank closest to 850 mm).
    """
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read BVH ({e})") from None
    bvh = parse_bvh(text, where=str(path))
    if sum(p < 0 for p in bvh.parents) != 1:
        raise ValueError(f"{path}: expected exactly one ROOT joint")
    rest = np.zeros((len(bvh.names), 3))
    for j, p in enumerate(bvh.parents):
        rest[j] = bvh.offsets[j] + (rest[p] if p >= 0 else 0.0)
    mname, res = _pick_map(bvh.names, joint_map, str(path), bvh.parents, rest)
    jmap = res.drives
    if res.extra:  # synthetic aim points: channel-less children, like End Sites
        names, parents, offs, chans = list(bvh.names), list(bvh.parents), [bvh.offsets], list(bvh.channels)
        for n, (par, off) in res.extra.items():
            names.append(n)
            parents.append(names.index(par))
            offs.append(np.asarray(off)[None])
            chans.append([])
        bvh = BvhFile(names, parents, np.concatenate(offs), chans, bvh.frames, bvh.frame_time)
        rest = np.vstack([rest] + [rest[bvh.names.index(par)] + off for par, off in res.extra.values()])
    Rf, trf = bvh_local(bvh)
    if up not in ("x", "y", "z"):
        raise ValueError(f"{path}: up must be 'x', 'y' or 'z', got {up!r}")
    u = np.zeros(3)
    u["xyz".index(up)] = 1.0
    lh, rh = jmap["l_hip"].aim[0], jmap["r_hip"].aim[0]
    lv = rest[bvh.names.index(lh)] - rest[bvh.names.index(rh)]
    lv = lv - u * (lv @ u)
    k = int(np.argmax(np.abs(lv)))
    left = np.zeros(3)
    left[k] = np.sign(lv[k])
    if not np.any(lv) or k == "xyz".index(up):
        raise ValueError(f"{path}: cannot tell left from right: the hips {lh!r}, {rh!r} coincide")
    C = np.stack([np.cross(left, u), left, u])  # rows: forward, left, up
    leg = 0.0
    for s in "lr":
        for a, b in (jmap[f"{s}_hip"].aim, jmap[f"{s}_knee"].aim):
            leg += 0.5 * np.linalg.norm(rest[bvh.names.index(b)] - rest[bvh.names.index(a)])
    if units == "auto":
        if leg <= 0:
            raise ValueError(f"{path}: zero leg length; pass units= one of {', '.join(BVH_UNITS)}")
        units = min(BVH_UNITS, key=lambda k_: abs(np.log(leg * BVH_UNITS[k_] / 850.0)))
    if units not in BVH_UNITS:
        raise ValueError(f"{path}: units must be 'auto' or one of {', '.join(BVH_UNITS)}, got {units!r}")
    mm = BVH_UNITS[units]
    root = bvh.parents.index(-1)
    offsets = (bvh.offsets * mm) @ C.T
    offsets[root] = 0.0
    Lp = C @ Rf @ C.T
    T = len(bvh.frames)
    take = SourceTake(path.name, tuple(bvh.names), tuple(bvh.parents), offsets, matrix_to_quat(Lp),
                      (trf[:, root] * mm) @ C.T, np.arange(T) * bvh.frame_time,
                      {"format": "bvh", "joint_map": mname, "units": units, "up": up, "loop": "none",
                       "axes_to_project": C.tolist(), **({"aim_fallbacks": res.fallbacks} if res.fallbacks else {})})
    return take, jmap


# ------------------------------------------------------------------------------------------------
# retarget

def retarget(take: SourceTake, joint_map: dict[str, Drive], subject="S1", floor: str | None = "auto"
             ) -> tuple[np.ndarray, dict]:
    """Poses (T, 40) driving ``subject``'s skeleton from the source take, and a dict of facts
    (scale, floor shift). See the module docstring for the method."""
    skel = Skeleton.from_subject(get_subject(subject) if isinstance(subject, str) else subject)
    if any(not isinstance(n, str) for d in joint_map.values() for n in (d.source, *(d.aim or ()))):
        r = resolve_joint_map(joint_map, take.joints, take.parents, take.rest_positions(), extend=False)
        if r.missing:
            raise KeyError(f"{take.name}: source skeleton has none of {'; '.join(r.missing)}")
        joint_map = r.drives
    G, P = take.fk()
    T = G.shape[0]
    rest_src = take.rest_positions()
    Y = np.zeros((T, layout.STATE_DIM))
    Gact = np.empty((T, len(JOINTS), 3, 3))

    def aim_dir(d: Drive):
        a, b = take.index(d.aim[0]), take.index(d.aim[1])
        return _unit(P[:, b] - P[:, a]), _unit(rest_src[b] - rest_src[a])

    targets: dict[str, np.ndarray] = {}
    aims: dict[str, np.ndarray] = {}
    for name, d in joint_map.items():
        if name not in _J:
            raise KeyError(f"joint map: unknown project joint {name!r}; expected one of {', '.join(JOINTS)}")
        ref = G[:, take.index(d.source)]
        if d.aim is not None and name in _BONE_REST:
            cur, rst = aim_dir(d)
            b = _BONE_REST[name]
            # constant rest correction: the project's rest bone onto the source's rest bone, expressed
            # in the source joint's rest frame (source rest frames are the identity)
            Rg_rest = np.eye(3)
            Q = shortest_arc(b, Rg_rest.T @ rst)
            Gt = ref @ Q
            Gt = shortest_arc(Gt @ b, cur) @ Gt
            aims[name] = cur
        else:
            Gt = ref
        targets[name] = Gt
    # hinge twist: hip/shoulder frames put the knee/elbow axis normal to the bone plane
    for par, hinge in _HINGE_PARENT.items():
        if par in aims and hinge in aims and par in targets:
            u, v = aims[par], aims[hinge]
            h = _axis_vec(_JOINT_DOFS[hinge][0][1])
            Gt = targets[par]
            a_ref = Gt @ h
            n = np.cross(u, v)
            nn = np.linalg.norm(n, axis=-1)
            n = n * np.where(np.sum(n * a_ref, axis=-1) < 0, -1.0, 1.0)[:, None]
            ok = nn > 1e-6
            twist = np.where(ok, _signed_angle(a_ref, n, u), 0.0)
            targets[par] = axis_angle_matrices(u, twist) @ Gt
    for j, name in enumerate(JOINTS):
        p = PARENT[j]
        Gp = Gact[:, p] if p >= 0 else np.broadcast_to(np.eye(3), (T, 3, 3))
        dofs = _JOINT_DOFS[name]
        if j == 0:
            Gt = targets.get(name, Gp)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ypr = Rotation.from_matrix(Gt).as_euler("ZYX")
            Y[:, 3:6] = ypr
            Gact[:, 0] = Rotation.from_euler("ZYX", ypr).as_matrix()
            continue
        if name not in targets:
            Gact[:, j] = Gp
            continue
        if name in _HINGES:
            idx, ax = dofs[0]
            h = _axis_vec(ax)
            parent_name = JOINTS[p]
            if name in aims and parent_name in _BONE_REST:
                u = Gp @ _BONE_REST[parent_name]
                theta = _signed_angle(u, aims[name], Gp @ h)
            else:  # orientation only: the rotation's angle about the hinge (twist part)
                L = np.swapaxes(Gp, -1, -2) @ targets[name]
                theta = decompose(L, [ax])[:, 0]
            Y[:, idx] = theta
            Gact[:, j] = Gp @ axis_angle_matrices(h, theta)
            continue
        L = np.swapaxes(Gp, -1, -2) @ targets[name]
        axes = [ax for _, ax in dofs]
        vals = decompose(L, axes)
        Y[:, [i for i, _ in dofs]] = vals
        Gact[:, j] = Gp @ _compose(vals, axes)
    # continuity over time, then each DOF's mean into (-pi, pi]; yaw wrapped per the table
    rot = [d.index for d in layout.DOFS if d.unit == "rad"]
    Y[:, rot] = np.unwrap(Y[:, rot], axis=0)
    Y[:, rot] -= 2 * np.pi * np.round(Y[:, rot].mean(axis=0) / (2 * np.pi))
    Y[:, layout.YAW] = layout.wrap_angle(Y[:, layout.YAW])
    # root position: hip centres coincide after scaling by the leg-length ratio
    leg_src = 0.0
    for s in "lr":
        for k in (f"{s}_hip", f"{s}_knee"):
            a, b = joint_map[k].aim
            leg_src += 0.5 * np.linalg.norm(rest_src[take.index(b)] - rest_src[take.index(a)])
    subj = skel.subject
    scale = (subj.thigh + subj.shank) / leg_src
    hip_mid_src = 0.5 * (P[:, take.index(joint_map["l_hip"].aim[0])] + P[:, take.index(joint_map["r_hip"].aim[0])])
    hip_mid_rest = 0.5 * (skel.offsets[_J["l_hip"]] + skel.offsets[_J["r_hip"]])
    Y[:, 0:3] = scale * hip_mid_src - Gact[:, 0] @ hip_mid_rest
    shift = 0.0
    if floor == "auto":
        Rg, pg = forward_kinematics(Y, skel)
        z = np.stack([site_positions(Rg, pg, skel, f"{s}_{w}")[:, 2] for s in "lr" for w in ("toe", "heel")], 1)
        shift = -float(np.percentile(z.min(axis=1), 5))
        Y[:, 2] += shift
    elif floor is not None:
        raise ValueError(f"retarget: floor must be 'auto' or None, got {floor!r}")
    return Y, {"scale": float(scale), "floor_shift_mm": shift, "source_leg_mm": float(leg_src)}


# ------------------------------------------------------------------------------------------------
# DOF provenance

def _dof_sources(joint_map: dict[str, Drive], fmt: str) -> dict[str, str]:
    out = {}
    for d in layout.DOFS:
        if d.group == "root_pos":
            out[d.name] = "source hip centre x leg-length scale (+ floor shift on z)"
            continue
        drv = joint_map.get(d.joint)
        if drv is None:
            out[d.name] = "zero: the source has no such joint"
        elif d.joint in _HINGES and drv.aim:
            out[d.name] = f"angle between the source bones at {_show(drv.aim[0])} (in the hinge plane)"
        else:
            how = f"{_show(drv.source)} orientation"
            if drv.aim:
                how += f", bone laid along {_show(drv.aim[0])}->{_show(drv.aim[1])}"
            if d.joint in ("l_ankle", "r_ankle") and fmt in ("deepmimic", "bvh"):
                how += " (toe-in/out about the foot's vertical dropped)"
            if d.joint in ("l_wrist", "r_wrist"):
                how += " (pronation about the forearm dropped)"
            if d.joint in ("l_clavicle", "r_clavicle"):
                how += " (spin about the clavicle axis dropped)"
            out[d.name] = how
    return out


DOF_SOURCES: dict[str, dict[str, str]] = {
    "deepmimic": _dof_sources(DEEPMIMIC_MAP, "deepmimic"),
    "bvh-cmu": _dof_sources(BVH_JOINT_MAPS["cmu"], "bvh"),
    "bvh-biovision": _dof_sources(BVH_JOINT_MAPS["biovision"], "bvh"),
}


# ------------------------------------------------------------------------------------------------
# public loaders

def _finish(take: SourceTake, jmap, fps, subject, floor, sources: dict[str, str]) -> Motion:
    src_fps = take.fps
    if fps is not None:
        take = take.resample(fps)
    Y, facts = retarget(take, jmap, subject, floor)
    name = subject if isinstance(subject, str) else subject.name
    meta = dict(take.meta, source_fps=float(src_fps), **facts, dof_sources=sources, attribution=_attribution(take))
    return Motion(Y, fps if fps is not None else src_fps, name, take.name, meta)


def _attribution(take: SourceTake) -> str:
    from scenes.assets import attributions

    att = attributions()
    if take.meta.get("format") == "deepmimic":
        return att["deepmimic-shared"]["attribution"] + f" (clip {take.name})"
    if take.meta.get("joint_map") == "cmu":
        return att["cmu-bvh"]["attribution"] + f" (take {take.name})"
    return f"motion capture file {take.name} (user-supplied; see its own licence)"


def load_deepmimic(path, fps: float | None = None, subject="S1", floor: str | None = "auto") -> Motion:
    """A DeepMimic clip as a Motion (T x 40) for ``subject``; ``fps=None`` keeps the clip's rate.

    Wrists and clavicles stay zero (the DeepMimic humanoid has no such joints); ankles lose their
    toe-in/out rotation; everything else is exact (see ``meta['dof_sources']``).
    """
    return _finish(read_deepmimic(path), DEEPMIMIC_MAP, fps, subject, floor, DOF_SOURCES["deepmimic"])


def load_bvh(path, fps: float | None = None, subject="S1", joint_map=None, units: str = "auto",
             up: str = "y", floor: str | None = "auto") -> Motion:
    """A BVH take as a Motion for ``subject``. ``joint_map``: a name in :data:`BVH_JOINT_MAPS`, a dict
    ``{project joint: Drive}``, or None to pick the first map whose joints the file has (candidate
    names resolved per file; ``meta["dof_sources"]`` names the joints actually used)."""
    take, jmap = read_bvh(path, joint_map, units, up)
    return _finish(take, jmap, fps, subject, floor, _dof_sources(jmap, "bvh"))


def sniff_format(path) -> str:
    """'npz', 'bvh' or 'deepmimic' from the extension and the first bytes; ValueError otherwise."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such motion file")
    ext = path.suffix.lower()
    with open(path, "rb") as f:
        head = f.read(4096)
    if ext == ".npz" or head[:2] == b"PK":
        return "npz"
    stripped = head.lstrip()
    if ext == ".bvh" or stripped[:9].upper() == b"HIERARCHY":
        return "bvh"
    if stripped[:1] == b"{":
        return "deepmimic"
    raise ValueError(f"{path}: unknown motion format; expected a .npz Motion, a BVH file (HIERARCHY ...) "
                     f"or a DeepMimic JSON clip ({{\"Loop\", \"Frames\"}})")


def load_motion(path, fps: float | None = None, subject="S1", **kw) -> Motion:
    """Load any supported motion file as a Motion (T x 40); ``fps`` resamples (None keeps the rate)."""
    fmt = sniff_format(path)
    if fmt == "npz":
        m = Motion.load(path)
        return m.resample(fps) if fps is not None else m
    if fmt == "bvh":
        return load_bvh(path, fps, subject, **kw)
    return load_deepmimic(path, fps, subject, **kw)


# ------------------------------------------------------------------------------------------------
# plausibility

def gait_stats(motion: Motion, subject=None) -> dict:
    """Facts a human gait must satisfy: speed (m/s), gait period (s), root height range (mm), knee
    flexion range (degrees), stance foot sliding speed (m/s). Pure numpy; no thresholds applied."""
    Y = motion.poses
    skel = Skeleton.from_subject(subject or (motion.subject if motion.subject in ("S1", "S2", "S3") else "S1"))
    T, fps = len(Y), motion.fps
    out: dict = {"frames": T, "fps": fps, "duration_s": motion.duration}
    xy = Y[:, 0:2]
    if T > 1:
        path = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))) / 1000.0
        out["path_length_m"] = path
        out["speed_mps"] = path / motion.duration
        out["net_speed_mps"] = float(np.linalg.norm(xy[-1] - xy[0])) / 1000.0 / motion.duration
    out["root_height_mm"] = (float(Y[:, 2].min()), float(Y[:, 2].max()))
    kn = np.rad2deg(Y[:, [layout.index("l_knee.flexion"), layout.index("r_knee.flexion")]])
    out["knee_flexion_deg"] = (float(kn.min()), float(kn.max()))
    # gait period: autocorrelation of the left knee angle, first peak after the first zero crossing
    out["gait_period_s"] = None
    k = kn[:, 0] - kn[:, 0].mean()
    if T >= 8 and np.any(k):
        ac = np.correlate(k, k, mode="full")[T - 1:] / np.arange(T, 0, -1)
        ac = ac / ac[0]
        neg = np.nonzero(ac < 0)[0]
        if len(neg):
            lo = neg[0]
            hi = min(T - 1, int(T * 0.75), int(2.5 * fps))  # human gait periods are under 2.5 s
            if hi > lo + 1:
                seg = ac[lo:hi + 1]
                peaks = [i for i in range(1, len(seg) - 1) if seg[i] >= seg[i - 1] and seg[i] > seg[i + 1]]
                if peaks and max(seg[i] for i in peaks) > 0.3:
                    best = max(seg[i] for i in peaks)
                    pk = lo + next(i for i in peaks if seg[i] >= 0.8 * best)  # first strong peak
                    if ac[pk] > 0.3:
                        out["gait_period_s"] = pk / fps
    if out["gait_period_s"] is None and motion.meta.get("loop") == "wrap":
        out["gait_period_s"] = motion.duration + 1.0 / fps  # the clip is one cycle (last frame wraps)
        out["gait_period_note"] = "one cycle clip"
    # stance sliding: the foot (midpoint of toe tip and heel) while it is flat on the floor (toe and
    # heel both within 30 mm of the foot's lowest level, its 5th percentile); speed should be ~0
    Rg, pg = forward_kinematics(Y, skel)
    slides, stance_frac = [], []
    for s in "lr":
        toe = site_positions(Rg, pg, skel, f"{s}_toe")
        heel = site_positions(Rg, pg, skel, f"{s}_heel")
        level = np.percentile(np.minimum(toe[:, 2], heel[:, 2]), 5)
        stance = (toe[:, 2] < level + 30.0) & (heel[:, 2] < level + 30.0)
        if T > 2 and stance[1:-1].any():
            v = np.linalg.norm(np.gradient(0.5 * (toe + heel)[:, :2], axis=0), axis=1) * fps / 1000.0
            slides.append(float(np.median(v[1:-1][stance[1:-1]])))
        stance_frac.append(float(stance.mean()))
    out["stance_slide_mps"] = max(slides) if slides else None
    out["stance_fraction"] = stance_frac
    return out


def format_stats(st: dict) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    lines = [f"frames {st['frames']}, fps {st['fps']:.6g}, duration {st['duration_s']:.3f} s"]
    if "speed_mps" in st:
        lines.append(f"speed {st['speed_mps']:.3f} m/s along the path ({st['net_speed_mps']:.3f} m/s net), "
                     f"path {st['path_length_m']:.2f} m")
    lines.append(f"gait period {f(st['gait_period_s'], '.3f')} s" + (f" ({st['gait_period_note']})" if "gait_period_note" in st else ""))
    lines.append(f"root height {st['root_height_mm'][0]:.0f}..{st['root_height_mm'][1]:.0f} mm")
    lines.append(f"knee flexion {st['knee_flexion_deg'][0]:.1f}..{st['knee_flexion_deg'][1]:.1f} deg")
    lines.append(f"stance foot sliding {f(st['stance_slide_mps'], '.3f')} m/s (median over flat-foot frames), "
                 f"flat-foot fraction L {st['stance_fraction'][0]:.2f} R {st['stance_fraction'][1]:.2f}")
    return "\n".join(lines)


__all__ = ["SourceTake", "Drive", "DEEPMIMIC_MAP", "BVH_JOINT_MAPS", "BVH_UNITS", "DOF_SOURCES",
           "ResolvedMap", "resolve_joint_map", "read_deepmimic", "read_bvh", "loop_take", "parse_bvh", "bvh_local", "retarget", "load_deepmimic", "load_bvh",
           "load_motion", "sniff_format", "gait_stats", "format_stats", "quat_to_matrix", "matrix_to_quat",
           "slerp", "shortest_arc", "decompose"]
