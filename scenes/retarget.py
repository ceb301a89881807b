"""Retargeting a source take (:class:`scenes.source_take.SourceTake`) onto the project's 40-dim
skeleton, for every format (DeepMimic: :mod:`scenes.deepmimic`, BVH: :mod:`scenes.bvh`).

How it works
------------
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

What each DOF comes from is in every Motion's ``meta["dof_sources"]`` (:func:`dof_sources`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from scenes import layout
from scenes.motion import Motion
from scenes.rotations import axis_vector, compose, decompose, shortest_arc, signed_angle, unit
from scenes.skeleton import (JOINTS, PARENT, Skeleton, axis_angle_matrices, forward_kinematics, get_subject,
                             site_positions)
from scenes.source_take import SourceTake

# ------------------------------------------------------------------------------------------------
# the project's joints: DOF axes, rest bone directions, hinges

_JOINT_DOFS: dict[str, list[tuple[int, str]]] = {j: [] for j in JOINTS}
for _d in layout.DOFS:
    if _d.unit == "rad" and _d.group != "root_rot":
        _JOINT_DOFS[_d.joint].append((_d.index, _d.axis))

_S1 = Skeleton.from_subject("S1")
_J = {n: i for i, n in enumerate(JOINTS)}
# the direction (rest frame) of each project joint's own bone: towards its main child or site
_BONE_REST: dict[str, np.ndarray] = {
    "pelvis": np.array([0.0, 0.0, 1.0]),
    "torso": unit(_S1.offsets[_J["neck"]]),
    "neck": np.array([0.0, 0.0, 1.0]),  # towards the head centre
}
for _s in "lr":
    _BONE_REST[f"{_s}_clavicle"] = unit(_S1.offsets[_J[f"{_s}_shoulder"]])
    _BONE_REST[f"{_s}_shoulder"] = unit(_S1.offsets[_J[f"{_s}_elbow"]])
    _BONE_REST[f"{_s}_elbow"] = unit(_S1.offsets[_J[f"{_s}_wrist"]])
    _BONE_REST[f"{_s}_wrist"] = np.array([0.0, 0.0, -1.0])
    _BONE_REST[f"{_s}_hip"] = unit(_S1.offsets[_J[f"{_s}_knee"]])
    _BONE_REST[f"{_s}_knee"] = unit(_S1.offsets[_J[f"{_s}_ankle"]])
    _BONE_REST[f"{_s}_ankle"] = unit(_S1.sites[f"{_s}_toe"][1])
_HINGES = {j for j, d in _JOINT_DOFS.items() if len(d) == 1}  # knees, elbows
_HINGE_PARENT = {JOINTS[PARENT[_J[h]]]: h for h in _HINGES}  # hip -> knee, shoulder -> elbow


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
        return unit(P[:, b] - P[:, a]), unit(rest_src[b] - rest_src[a])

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
            h = axis_vector(_JOINT_DOFS[hinge][0][1])
            Gt = targets[par]
            a_ref = Gt @ h
            n = np.cross(u, v)
            nn = np.linalg.norm(n, axis=-1)
            n = n * np.where(np.sum(n * a_ref, axis=-1) < 0, -1.0, 1.0)[:, None]
            ok = nn > 1e-6
            twist = np.where(ok, signed_angle(a_ref, n, u), 0.0)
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
            h = axis_vector(ax)
            parent_name = JOINTS[p]
            if name in aims and parent_name in _BONE_REST:
                u = Gp @ _BONE_REST[parent_name]
                theta = signed_angle(u, aims[name], Gp @ h)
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
        Gact[:, j] = Gp @ compose(vals, axes)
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

def dof_sources(joint_map: dict[str, Drive]) -> dict[str, str]:
    """Where each of the 40 DOFs comes from under ``joint_map``, one phrase per DOF name."""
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
            if d.joint in ("l_ankle", "r_ankle"):
                how += " (toe-in/out about the foot's vertical dropped)"
            if d.joint in ("l_wrist", "r_wrist"):
                how += " (pronation about the forearm dropped)"
            if d.joint in ("l_clavicle", "r_clavicle"):
                how += " (spin about the clavicle axis dropped)"
            out[d.name] = how
    return out



# ------------------------------------------------------------------------------------------------
# a take as a Motion

def take_to_motion(take: SourceTake, joint_map: dict[str, Drive], fps: float | None, subject, floor,
                   attribution: str) -> Motion:
    """The retargeted Motion of a take for ``subject`` (``fps=None`` keeps the take's rate, else it is
    resampled at the source first); meta: the take's, the retarget facts, ``dof_sources`` and
    ``attribution``."""
    src_fps = take.fps
    if fps is not None:
        take = take.resample(fps)
    Y, facts = retarget(take, joint_map, subject, floor)
    name = subject if isinstance(subject, str) else subject.name
    meta = dict(take.meta, source_fps=float(src_fps), **facts, dof_sources=dof_sources(joint_map),
                attribution=attribution)
    return Motion(Y, fps if fps is not None else src_fps, name, take.name, meta)
