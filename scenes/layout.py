"""The 40-dim body state: the one owner of names, index slices, axes, signs, limits and the mirror map.

World frame: z up, millimetres, radians. At zero yaw the body faces +x and its left is +y.
Every joint's rest frame is aligned with the world frame, so a DOF's axis is written in world
terms for the rest pose (``'+y'`` = the body's left-pointing axis, ``'-y'`` its right-pointing one).

Sign rule for the limbs: a right-side DOF uses the axis ``-P a`` of its left partner (``P`` mirrors
y), with the same angle, so the mirror of a pose is "swap left and right" with no sign flips on the
limbs; the central DOFs about x or z (lateral bend, twist, yaw, roll) change sign.

3-DOF joints compose their rotations in the table's order (intrinsic): ``R = R(d0) R(d1) R(d2)``.
The root is ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np

LAYOUT_VERSION = "1.0"
STATE_DIM = 40


@dataclass(frozen=True)
class Dof:
    index: int
    name: str  # "<group>.<dof>", e.g. "l_hip.flexion"
    group: str
    joint: str  # skeleton joint that this DOF rotates ("" for root position)
    axis: str  # "+x", "-y", ... rotation axis in the joint's rest frame; translation axis for root_pos
    lower: float  # joint limit (mm for root_pos, radians otherwise)
    upper: float
    unit: str  # "mm" or "rad"
    mirror: int  # index of the mirrored DOF
    mirror_sign: float  # y_mirrored[mirror] = mirror_sign * y[index]
    meaning: str


_D = np.deg2rad
_INF = float("inf")

# (group, joint, [(dof, axis, lower, upper, meaning), ...]); right groups mirror the left.
_LEFT_LIMBS = [
    ("clavicle", "clavicle", [("elevation", "+x", _D(-15), _D(40), "shoulder girdle up"),
                              ("protraction", "-z", _D(-25), _D(30), "shoulder girdle forward")]),
    ("shoulder", "shoulder", [("flexion", "-y", _D(-80), _D(180), "arm forward"),
                              ("abduction", "+x", _D(-30), _D(170), "arm out to the side"),
                              ("rotation", "-z", _D(-90), _D(90), "internal rotation")]),
    ("elbow", "elbow", [("flexion", "-y", _D(0), _D(150), "forearm forward/up")]),
    ("wrist", "wrist", [("flexion", "-y", _D(-70), _D(80), "hand forward"),
                        ("deviation", "+x", _D(-30), _D(40), "hand out to the side")]),
]
_LEFT_LEGS = [
    ("hip", "hip", [("flexion", "-y", _D(-40), _D(125), "thigh forward"),
                    ("abduction", "+x", _D(-30), _D(50), "thigh out to the side"),
                    ("rotation", "-z", _D(-45), _D(45), "internal rotation")]),
    ("knee", "knee", [("flexion", "+y", _D(0), _D(150), "shank backward")]),
    ("ankle", "ankle", [("flexion", "-y", _D(-50), _D(30), "dorsiflexion, toes up"),
                        ("inversion", "-x", _D(-25), _D(35), "sole turned inward")]),
]


def _mirror_axis(axis: str) -> str:
    """-P a with P = diag(1, -1, 1): x and z axes flip, y stays."""
    sign, ax = axis[0], axis[1]
    if ax == "y":
        return axis
    return ("-" if sign == "+" else "+") + ax


def _build() -> list[Dof]:
    rows: list[tuple] = []  # (name, group, joint, axis, lo, hi, unit, meaning)
    for ax in "xyz":
        rows.append((f"root_pos.{ax}", "root_pos", "", f"+{ax}", -_INF, _INF, "mm", f"pelvis centre {ax}"))
    rows.append(("root_rot.yaw", "root_rot", "pelvis", "+z", -np.pi, np.pi, "rad", "heading, wraps at +-pi"))
    rows.append(("root_rot.pitch", "root_rot", "pelvis", "+y", _D(-90), _D(90), "rad", "lean forward"))
    rows.append(("root_rot.roll", "root_rot", "pelvis", "+x", _D(-90), _D(90), "rad", "lean to the right"))
    rows.append(("torso.flexion", "torso", "torso", "+y", _D(-30), _D(80), "rad", "bend forward"))
    rows.append(("torso.lateral", "torso", "torso", "-x", _D(-35), _D(35), "rad", "bend to the left"))
    rows.append(("torso.twist", "torso", "torso", "+z", _D(-45), _D(45), "rad", "turn to the left"))
    rows.append(("head.flexion", "head", "neck", "+y", _D(-50), _D(60), "rad", "nod forward"))
    rows.append(("head.lateral", "head", "neck", "-x", _D(-40), _D(40), "rad", "tilt to the left"))
    rows.append(("head.twist", "head", "neck", "+z", _D(-70), _D(70), "rad", "turn to the left"))
    arm_groups = _LEFT_LIMBS
    # spec order: l_clavicle, r_clavicle, l_shoulder, l_elbow, l_wrist, r_shoulder, r_elbow, r_wrist
    order = [("l", arm_groups[0]), ("r", arm_groups[0])]
    order += [("l", g) for g in arm_groups[1:]] + [("r", g) for g in arm_groups[1:]]
    order += [("l", g) for g in _LEFT_LEGS] + [("r", g) for g in _LEFT_LEGS]
    for side, (group, joint, dofs) in order:
        for dof, axis, lo, hi, meaning in dofs:
            ax = axis if side == "l" else _mirror_axis(axis)
            rows.append((f"{side}_{group}.{dof}", f"{side}_{group}", f"{side}_{joint}", ax, float(lo), float(hi),
                         "rad", meaning))
    assert len(rows) == STATE_DIM, len(rows)
    names = [r[0] for r in rows]
    out = []
    for i, (name, group, joint, axis, lo, hi, unit, meaning) in enumerate(rows):
        if name.startswith(("l_", "r_")):
            partner = ("r_" if name[0] == "l" else "l_") + name[2:]
            m, s = names.index(partner), 1.0
        else:
            m = i
            # body-frame mirror: rotations about x or z change sign, about y they stay
            s = -1.0 if (unit == "rad" and axis[1] in "xz") else 1.0
            if group == "root_pos":
                s = -1.0 if axis[1] == "y" else 1.0
        out.append(Dof(i, name, group, joint, axis, float(lo), float(hi), unit, m, s, meaning))
    return out


DOFS: tuple[Dof, ...] = tuple(_build())
NAMES: tuple[str, ...] = tuple(d.name for d in DOFS)
LOWER = np.array([d.lower for d in DOFS])
UPPER = np.array([d.upper for d in DOFS])
MIRROR_INDEX = np.array([d.mirror for d in DOFS])
MIRROR_SIGN = np.array([d.mirror_sign for d in DOFS])

ROOT = slice(0, 6)  # sub-vector 1 of the paper
POSE = slice(6, 40)  # sub-vector 2 of the paper
ROOT_POS = slice(0, 3)
ROOT_ROT = slice(3, 6)
YAW = 3


def _group_slices() -> dict[str, slice]:
    out: dict[str, slice] = {}
    for d in DOFS:
        s = out.get(d.group)
        out[d.group] = slice(d.index, d.index + 1) if s is None else slice(s.start, d.index + 1)
    return out


GROUPS: dict[str, slice] = _group_slices()

# The 15 HumanEva-style markers (names); their positions come from scenes.skeleton.
MARKERS: tuple[str, ...] = (
    "pelvis", "thorax", "head",
    "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle",
)
MARKER_MIRROR = np.array([MARKERS.index(("r_" if m[0] == "l" else "l_") + m[2:]) if m[:2] in ("l_", "r_")
                          else i for i, m in enumerate(MARKERS)])


def index(name: str) -> int:
    """Index of a DOF by its full name, e.g. ``index('l_knee.flexion') == 31``."""
    try:
        return NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown DOF {name!r}; expected one of: {', '.join(NAMES)}") from None


def validate_poses(Y, where: str = "poses") -> np.ndarray:
    """Return ``Y`` as a float64 (n, 40) array, or raise ValueError naming ``where``.

    Accepts a single pose (40,) too (returned as (1, 40)).
    """
    arr = np.asarray(Y, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != STATE_DIM:
        raise ValueError(f"{where}: expected shape (n, {STATE_DIM}) or ({STATE_DIM},), got {np.shape(Y)}")
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"{where}: non-finite value at row {r}, DOF {c} ({NAMES[c]})")
    return arr


def wrap_angle(a):
    """Wrap angles (radians) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def mirror(Y, world: bool = False) -> np.ndarray:
    """Left/right mirror of poses (n, 40) or (40,).

    ``world=False`` (default): the body is mirrored in its own sagittal plane and stays where it is,
    facing the same way (legs and arms swapped) -- the silhouette ambiguity case.
    ``world=True``: the whole scene is reflected in the world x-z plane (root y, yaw and roll flip).
    ``mirror(mirror(y)) == y`` in both cases.
    """
    arr = np.asarray(Y, dtype=np.float64)
    out = np.empty_like(arr)
    out[..., MIRROR_INDEX] = arr * MIRROR_SIGN
    if not world:
        out[..., ROOT] = arr[..., ROOT]
    return out


def clip_to_limits(Y) -> np.ndarray:
    """Clip joint angles to the table's limits; yaw is wrapped instead of clipped."""
    arr = np.array(Y, dtype=np.float64)
    yaw = arr[..., YAW].copy()
    arr = np.clip(arr, LOWER, UPPER)
    arr[..., YAW] = wrap_angle(yaw)
    return arr


def as_table() -> list[dict]:
    """The layout as a list of plain dicts (JSON-ready; infinite limits become None)."""
    rows = []
    for d in DOFS:
        r = asdict(d)
        for k in ("lower", "upper"):
            if not np.isfinite(r[k]):
                r[k] = None
        rows.append(r)
    return rows


def layout_json() -> str:
    return json.dumps({"layout_version": LAYOUT_VERSION, "state_dim": STATE_DIM, "dofs": as_table(),
                       "markers": list(MARKERS),
                       "sub_vectors": {"root": [ROOT.start, ROOT.stop], "pose": [POSE.start, POSE.stop]}},
                      indent=2)


def format_table() -> str:
    lines = [f"gidrmbo layout {LAYOUT_VERSION}: {STATE_DIM} DOFs (root 0:6, pose 6:40); z up, mm, radians",
             f"{'idx':>3}  {'name':<24}{'joint':<12}{'axis':<5}{'lower':>9}{'upper':>9}  {'mirror':<24}meaning"]
    for d in DOFS:
        if d.unit == "rad":
            lo, hi = f"{np.rad2deg(d.lower):8.0f}d", f"{np.rad2deg(d.upper):8.0f}d"
        else:
            lo, hi = f"{'-inf':>9}", f"{'inf':>9}"
        sign = "-" if d.mirror_sign < 0 else "+"
        mirror_txt = sign + NAMES[d.mirror] + (" (world)" if d.index < ROOT.stop and d.mirror_sign < 0 else "")
        lines.append(f"{d.index:>3}  {d.name:<24}{d.joint or '-':<12}{d.axis:<5}{lo}{hi}  "
                     f"{mirror_txt:<24}{d.meaning}")
    lines.append("mirror(y) swaps left and right in the body's own frame and keeps the root; the root signs "
                 "marked (world) apply to mirror(y, world=True), the reflection of the whole scene")
    lines.append("markers: " + ", ".join(MARKERS))
    return "\n".join(lines)
