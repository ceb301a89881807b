"""Skeleton, subjects' bone dimensions, vectorised forward kinematics, the 15 markers.

Joints (17) in topological order; each joint's rest frame is aligned with the world (z up, the body
faces +x, its left is +y), so rest offsets are plain vectors in mm. The 40-dim state drives them as
described by :mod:`scenes.layout`.

``forward_kinematics(Y, skeleton)`` returns, for a batch of poses (n, 40), every joint's global
rotation (n, 17, 3, 3) and position (n, 17, 3) in world mm; ``markers`` the (n, 15, 3) HumanEva-style
joint centres; ``skinning_matrices`` the (n, 17, 3, 4) matrices that take rest-pose vertices to the
posed body (linear-blend skinning: ``v' = sum_j w_j S_j [v; 1]``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from scenes import layout

JOINTS: tuple[str, ...] = (
    "pelvis", "torso", "neck",
    "l_clavicle", "l_shoulder", "l_elbow", "l_wrist",
    "r_clavicle", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle",
    "r_hip", "r_knee", "r_ankle",
)
# the clavicles hang off the torso (thorax), not the neck, so nodding the head leaves the arms alone
PARENT: tuple[int, ...] = (-1, 0, 1, 1, 3, 4, 5, 1, 7, 8, 9, 0, 11, 12, 0, 14, 15)
J = len(JOINTS)


@dataclass(frozen=True)
class Subject:
    """Bone lengths and girths of one body shape, mm. Lengths define FK; radii only the mesh."""

    name: str
    description: str
    pelvis_to_lumbar: float = 100.0
    spine: float = 420.0  # lumbar -> neck base
    neck_to_head: float = 150.0  # neck base -> head centre (head marker)
    head_top: float = 110.0  # head centre -> crown
    clavicle_drop: float = 40.0  # neck base -> sternoclavicular joint, downward
    clavicle: float = 165.0  # sternoclavicular -> shoulder, lateral
    upper_arm: float = 290.0
    forearm: float = 255.0
    hand: float = 95.0
    hip_width: float = 95.0  # pelvis centre -> hip joint, lateral
    hip_drop: float = 70.0  # pelvis centre -> hip joint, downward
    thigh: float = 430.0
    shank: float = 420.0
    ankle_height: float = 75.0  # ankle -> floor
    foot_forward: float = 150.0  # ankle -> toe tip
    foot_back: float = 55.0  # ankle -> heel
    # girths (radii, mm) used by scenes.body
    r_pelvis: tuple[float, float] = (105.0, 150.0)  # (front-back, side-side) half axes
    r_waist: tuple[float, float] = (95.0, 135.0)
    r_chest: tuple[float, float] = (110.0, 160.0)
    r_neck: float = 50.0
    r_head: tuple[float, float, float] = (95.0, 80.0, 115.0)  # x, y, z half axes
    r_upper_arm: tuple[float, float] = (48.0, 38.0)  # proximal, distal
    r_forearm: tuple[float, float] = (38.0, 28.0)
    r_hand: float = 28.0
    r_thigh: tuple[float, float] = (78.0, 52.0)
    r_shank: tuple[float, float] = (52.0, 36.0)
    r_foot: float = 38.0

    @property
    def height(self) -> float:
        """Standing height (floor to crown) in the zero pose, mm."""
        return (self.ankle_height + self.shank + self.thigh + self.hip_drop + self.pelvis_to_lumbar
                + self.spine + self.neck_to_head + self.head_top)

    @property
    def standing_pelvis_height(self) -> float:
        """Root z at which the zero pose stands on the floor (z = 0), mm."""
        return self.ankle_height + self.shank + self.thigh + self.hip_drop


def _scaled(name: str, description: str, length: float, girth: float, **extra) -> Subject:
    base = Subject(name, description)
    kw = {}
    for f in base.__dataclass_fields__.values():
        v = getattr(base, f.name)
        if f.name in ("name", "description"):
            continue
        s = girth if f.name.startswith("r_") else length
        kw[f.name] = tuple(x * s for x in v) if isinstance(v, tuple) else v * s
    kw.update(extra)
    return replace(base, **kw)


SUBJECTS: dict[str, Subject] = {
    "S1": _scaled("S1", "average build", 1.0, 1.0),
    "S2": _scaled("S2", "tall and slim, long legs", 1.03, 0.86, thigh=458.0, shank=446.0),
    "S3": _scaled("S3", "short and heavy", 0.925, 1.22, spine=380.0),
}


# Subjects measured from external assets, imported only when asked for ("module:function").
EXTERNAL_SUBJECTS: dict[str, str] = {"MH": "scenes.makehuman:mh_subject"}


def get_subject(name: str) -> Subject:
    """A built-in subject (S1-S3) or an external one (MH, fetched on first use)."""
    if name in SUBJECTS:
        return SUBJECTS[name]
    if name in EXTERNAL_SUBJECTS:
        import importlib

        mod, fn = EXTERNAL_SUBJECTS[name].split(":")
        return getattr(importlib.import_module(mod), fn)()
    raise KeyError(f"subject: unknown subject {name!r}; expected one of "
                   f"{', '.join(list(SUBJECTS) + list(EXTERNAL_SUBJECTS))}")


@dataclass(frozen=True)
class Skeleton:
    """Rest offsets (J, 3) of each joint from its parent, in mm, plus end sites."""

    subject: Subject
    offsets: np.ndarray = field(repr=False)
    rest_positions: np.ndarray = field(repr=False)  # (J, 3), root at the origin
    sites: dict = field(repr=False)  # name -> (joint index, offset in that joint's frame)

    @classmethod
    def from_subject(cls, subject: Subject | str) -> "Skeleton":
        s = get_subject(subject) if isinstance(subject, str) else subject
        off = np.zeros((J, 3))
        o = {n: i for i, n in enumerate(JOINTS)}
        off[o["torso"]] = (0, 0, s.pelvis_to_lumbar)
        off[o["neck"]] = (0, 0, s.spine)
        for side, sg in (("l", 1.0), ("r", -1.0)):
            off[o[f"{side}_clavicle"]] = (0, sg * 25.0 * s.clavicle / 165.0, s.spine - s.clavicle_drop)
            off[o[f"{side}_shoulder"]] = (0, sg * s.clavicle, 0)
            off[o[f"{side}_elbow"]] = (0, 0, -s.upper_arm)
            off[o[f"{side}_wrist"]] = (0, 0, -s.forearm)
            off[o[f"{side}_hip"]] = (0, sg * s.hip_width, -s.hip_drop)
            off[o[f"{side}_knee"]] = (0, 0, -s.thigh)
            off[o[f"{side}_ankle"]] = (0, 0, -s.shank)
        rest = np.zeros((J, 3))
        for j in range(1, J):
            rest[j] = rest[PARENT[j]] + off[j]
        sites = {"head_centre": (o["neck"], np.array([0, 0, s.neck_to_head])),
                 "crown": (o["neck"], np.array([0, 0, s.neck_to_head + s.head_top]))}
        for side in "lr":
            sites[f"{side}_hand_tip"] = (o[f"{side}_wrist"], np.array([0, 0, -s.hand]))
            sites[f"{side}_toe"] = (o[f"{side}_ankle"], np.array([s.foot_forward, 0, -s.ankle_height]))
            sites[f"{side}_heel"] = (o[f"{side}_ankle"], np.array([-s.foot_back, 0, -s.ankle_height]))
        return cls(s, off, rest, sites)

    @property
    def bone_lengths(self) -> np.ndarray:
        """Length of the bone from each joint's parent to the joint, (J,), mm (0 for the root)."""
        return np.linalg.norm(self.offsets, axis=1)


# --- DOF -> joint wiring ------------------------------------------------------------------------
_AXES = {"x": 0, "y": 1, "z": 2}


def _joint_dofs() -> list[list[tuple[int, np.ndarray]]]:
    out: list[list[tuple[int, np.ndarray]]] = [[] for _ in JOINTS]
    for d in layout.DOFS:
        if d.unit != "rad":
            continue
        v = np.zeros(3)
        v[_AXES[d.axis[1]]] = 1.0 if d.axis[0] == "+" else -1.0
        out[JOINTS.index(d.joint)].append((d.index, v))
    return out


JOINT_DOFS = _joint_dofs()


def axis_angle_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about unit axes (..., 3) (broadcast against the angles' shape)
    by angles (...), radians (Rodrigues)."""
    c, s = np.cos(angle), np.sin(angle)
    axis = np.asarray(axis, dtype=np.float64)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    C = 1.0 - c
    R = np.empty(np.broadcast_shapes(np.shape(angle), axis.shape[:-1]) + (3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    return R


def _slots() -> tuple[np.ndarray, np.ndarray]:
    """Each joint's DOFs padded to 3 slots: DOF index (J, 3) (-1 = none) and axis (J, 3, 3)."""
    idx = np.full((J, 3), -1)
    axes = np.zeros((J, 3, 3))
    axes[..., 2] = 1.0  # padding: a zero angle about any axis is the identity
    for j, dofs in enumerate(JOINT_DOFS):
        for k, (i, a) in enumerate(dofs):
            idx[j, k], axes[j, k] = i, a
    return idx, axes


SLOT_DOF, SLOT_AXIS = _slots()


def _levels() -> list[np.ndarray]:
    """Joints grouped by depth in the tree (root excluded), so FK runs one level at a time."""
    depth = [0] * J
    for j in range(1, J):
        depth[j] = depth[PARENT[j]] + 1
    return [np.array([j for j in range(J) if depth[j] == d]) for d in range(1, max(depth) + 1)]


_LEVELS = _levels()
_LEVEL_PARENTS = [np.array([PARENT[j] for j in lv]) for lv in _LEVELS]


def local_rotations(Y: np.ndarray) -> np.ndarray:
    """Each joint's rotation relative to its parent, (n, J, 3, 3): its DOFs composed intrinsically in
    table order, R = R(d0) R(d1) R(d2)."""
    Yp = np.concatenate([Y, np.zeros((Y.shape[0], 1))], axis=1)  # column -1 = the zero padding angle
    A = axis_angle_matrices(SLOT_AXIS, Yp[:, SLOT_DOF])  # (n, J, 3, 3, 3)
    return A[:, :, 0] @ A[:, :, 1] @ A[:, :, 2]


def forward_kinematics(Y, skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Global joint rotations (n, J, 3, 3) and positions (n, J, 3) in world mm for poses (n, 40)."""
    Y = layout.validate_poses(Y)
    local = local_rotations(Y)
    n = Y.shape[0]
    Rg = np.empty_like(local)
    pg = np.empty((n, J, 3))
    Rg[:, 0] = local[:, 0]
    pg[:, 0] = Y[:, layout.ROOT_POS]
    for lv, par in zip(_LEVELS, _LEVEL_PARENTS):  # one tree level at a time
        pg[:, lv] = pg[:, par] + np.einsum("njab,jb->nja", Rg[:, par], skeleton.offsets[lv])
        Rg[:, lv] = Rg[:, par] @ local[:, lv]
    return Rg, pg


def site_positions(Rg: np.ndarray, pg: np.ndarray, skeleton: Skeleton, name: str) -> np.ndarray:
    j, off = skeleton.sites[name]
    return pg[:, j] + Rg[:, j] @ off


_MARKER_JOINT = {m: JOINTS.index(m) for m in layout.MARKERS if m in JOINTS}
_MARKER_JOINT.update({"l_shoulder": JOINTS.index("l_shoulder"), "r_shoulder": JOINTS.index("r_shoulder"),
                      "thorax": JOINTS.index("neck"),
                      "l_hip": JOINTS.index("l_hip"), "r_hip": JOINTS.index("r_hip")})
for _m in ("l_elbow", "l_wrist", "r_elbow", "r_wrist", "l_knee", "l_ankle", "r_knee", "r_ankle"):
    _MARKER_JOINT[_m] = JOINTS.index(_m)


def markers(Y, skeleton: Skeleton) -> np.ndarray:
    """The 15 HumanEva-style markers (n, 15, 3), world mm, in the order of ``layout.MARKERS``.

    thorax = neck base (top of the spine), head = head centre, the others are joint centres.
    """
    Rg, pg = forward_kinematics(Y, skeleton)
    return markers_from_fk(Rg, pg, skeleton)


def markers_from_fk(Rg: np.ndarray, pg: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    out = np.empty((pg.shape[0], len(layout.MARKERS), 3))
    for i, m in enumerate(layout.MARKERS):
        out[:, i] = site_positions(Rg, pg, skeleton, "head_centre") if m == "head" else pg[:, _MARKER_JOINT[m]]
    return out


def skinning_matrices(Y, skeleton: Skeleton) -> np.ndarray:
    """(n, J, 3, 4) matrices S_j with posed = S_j @ [rest; 1], rest vertices with the root at 0."""
    Rg, pg = forward_kinematics(Y, skeleton)
    return skinning_from_fk(Rg, pg, skeleton)


def skinning_from_fk(Rg: np.ndarray, pg: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    S = np.empty(Rg.shape[:2] + (3, 4))
    S[..., :3] = Rg
    S[..., 3] = pg - np.einsum("njab,jb->nja", Rg, skeleton.rest_positions)
    return S


def standing_pose(skeleton: Skeleton, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """The zero pose standing on the floor at (x, y) mm with heading ``yaw`` rad, (40,)."""
    out = np.zeros(layout.STATE_DIM)
    out[0:3] = (x, y, skeleton.subject.standing_pelvis_height)
    out[layout.YAW] = yaw
    return out
